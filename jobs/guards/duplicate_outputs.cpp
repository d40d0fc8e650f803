#include "jobs/guards/duplicate_outputs.hpp"

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "jobs/service/durable_fs.hpp"

namespace volstyle::jobs {

namespace fs = std::filesystem;

namespace {
// `inner` is `outer` or lies below it (both resolved, normal forms).
bool within(const fs::path& inner, const fs::path& outer) {
  auto i = inner.begin();
  for (auto o = outer.begin(); o != outer.end(); ++o, ++i) {
    if (o->empty()) continue;  // a trailing separator
    if (i == inner.end() || *i != *o) return false;
  }
  return true;
}
}  // namespace

OutputInFlight ticketInFlightNear(const Spool& spool, const Claim& claim, const fs::path& outputDir) {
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
    const fs::path theirs = resolvePath(fs::path(dir->get<std::string>()));
    if (theirs == mine) return {entry->ticket, theirs, OutputInFlight::Relation::Same};
    if (within(mine, theirs)) return {entry->ticket, theirs, OutputInFlight::Relation::Inside};
    if (within(theirs, mine)) return {entry->ticket, theirs, OutputInFlight::Relation::Contains};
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
  const OutputInFlight other = ticketInFlightNear(spool, claim, spec.outputs.directory);
  switch (other.relation) {
    case OutputInFlight::Relation::None: break;
    case OutputInFlight::Relation::Same:
      return fmt::format("{}: /outputs/directory: ticket {} is running with the same output directory {}; two "
                         "tickets in flight never share one (duplicate job_id?). Give the job a distinct job_id or "
                         "outputs.directory, or resubmit once the other finished",
                         display, other.ticket, spec.outputs.directory.string());
    case OutputInFlight::Relation::Inside:
    case OutputInFlight::Relation::Contains:
      return fmt::format("{}: /outputs/directory: {} {} the output directory {} of ticket {}, which is running; "
                         "each output is published and replaced whole, so one would delete the other. Choose an "
                         "output directory beside it, not {} it",
                         display, spec.outputs.directory.string(),
                         other.relation == OutputInFlight::Relation::Inside ? "lies inside" : "contains",
                         other.directory.string(), other.ticket,
                         other.relation == OutputInFlight::Relation::Inside ? "inside" : "around");
  }
  return {};
}

}  // namespace volstyle::jobs
