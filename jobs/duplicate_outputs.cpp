#include "jobs/duplicate_outputs.hpp"

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "jobs/durable_fs.hpp"

namespace volstyle::jobs {

namespace fs = std::filesystem;

std::string ticketInFlightWithOutput(const Spool& spool, const Claim& claim, const fs::path& outputDir) {
  const fs::path mine = resolvePath(outputDir);
  std::error_code ec;
  for (auto it = fs::directory_iterator(spool.dir("cur"), ec); !ec && it != fs::directory_iterator(); it.increment(ec)) {
    const auto entry = EntryName::parse(it->path().filename().string());
    if (!entry || entry->ticket == claim.ticket()) continue;
    const auto text = durable::readFile(it->path() / "spec.json");
    if (!text) continue;  // moved on meanwhile
    const nlohmann::json spec = nlohmann::json::parse(*text, nullptr, false);
    if (!spec.is_object() || !spec.contains("outputs") || !spec["outputs"].is_object()) continue;
    const auto dir = spec["outputs"].find("directory");
    if (dir == spec["outputs"].end() || !dir->is_string()) continue;
    if (resolvePath(fs::path(dir->get<std::string>())) == mine) return entry->ticket;
  }
  return {};
}

std::string guardTicket(const Spool& spool, const Claim& claim, JobSpec& spec, const PathPolicy& paths) {
  const std::string display = claim.ticket() + "/spec.json";
  ConfinedJob confined = confineJobPaths(spec, paths, display);
  if (!confined.spec) {
    std::string out;
    for (const auto& d : confined.errors) out += (out.empty() ? "" : "; ") + d.format();
    return out;
  }
  spec = std::move(*confined.spec);
  if (const std::string other = ticketInFlightWithOutput(spool, claim, spec.outputs.directory); !other.empty())
    return fmt::format("{}: /outputs/directory: ticket {} is running with the same output directory {}; two tickets "
                       "in flight never share one (duplicate job_id?). Give the job a distinct job_id or "
                       "outputs.directory, or resubmit once the other finished",
                       display, other, spec.outputs.directory.string());
  return {};
}

}  // namespace volstyle::jobs
