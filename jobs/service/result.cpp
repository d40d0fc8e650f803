#include "jobs/service/result.hpp"

#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <system_error>

#include <fmt/format.h>

#include "jobs/service/durable_fs.hpp"
#include "jobs/service/exit_codes.hpp"
#include "jobs/spec/schema_validation.hpp"

#ifndef VOLSTYLE_VERSION
#define VOLSTYLE_VERSION "0.0.0-unknown"
#endif

namespace volstyle::jobs {

namespace fs = std::filesystem;
using nlohmann::json;

std::string softwareVersion() { return VOLSTYLE_VERSION; }

json makeResultManifest(const ManifestInfo& info) {
  using namespace std::chrono;
  json m;
  m["schema_version"] = "1.0";
  m["job_id"] = info.jobId;
  if (info.ticket) m["ticket"] = *info.ticket;
  if (info.claim) m["claim"] = *info.claim;
  m["attempt"] = std::max(1, info.attempt);
  m["status"] = info.done ? "done" : "failed";
  const int code = info.done ? 0 : (info.exitCode >= 1 && info.exitCode <= 4 ? info.exitCode : 1);
  m["exit_code"] = code;
  m["exit_name"] = exitCodeName(code);
  m["message"] = info.message;
  if (info.frame) m["frame"] = *info.frame;
  m["device"] = info.device;
  m["software"] = {{"name", "volstyle"}, {"version", softwareVersion()}};
  m["worker"] = {{"host", durable::hostName()}, {"pid", static_cast<long long>(::getpid())}};
  json t;
  if (info.submittedAt) t["submitted_at"] = durable::isoTimeUtc(*info.submittedAt);
  t["started_at"] = durable::isoTimeUtc(info.startedAt);
  t["finished_at"] = durable::isoTimeUtc(info.finishedAt);
  t["elapsed_s"] = std::max(0.0, duration<double>(info.finishedAt - info.startedAt).count());
  if (info.submittedAt) t["queued_s"] = std::max(0.0, duration<double>(info.startedAt - *info.submittedAt).count());
  m["timings"] = t;
  m["metrics"] = info.metrics.is_object() ? info.metrics : json{{"value", info.metrics}};
  if (!info.outputDirectory.empty()) m["output_directory"] = info.outputDirectory.string();
  m["outputs"] = json::array();
  for (const auto& o : info.outputs) m["outputs"].push_back({{"path", o.path}, {"bytes", o.bytes}});
  if (!info.history.empty()) m["history"] = info.history;
  if (!info.warnings.empty()) m["warnings"] = info.warnings;
  m["spec"] = info.spec.is_object() ? info.spec : json::object();
  return m;
}

std::vector<std::string> validateResultManifest(const json& manifest) {
  std::vector<std::string> out;
  for (const auto& i : detail::resultSchemaValidator().validate(manifest))
    out.push_back((i.pointer.empty() ? std::string("(root)") : i.pointer) + ": " + i.message);
  return out;
}

const json& resultSchema() { return detail::resultSchemaValidator().schema(); }

std::vector<OutputFile> listOutputs(const fs::path& dir) {
  std::vector<OutputFile> out;
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return out;
  for (auto it = fs::recursive_directory_iterator(dir, ec); !ec && it != fs::recursive_directory_iterator();
       it.increment(ec)) {
    if (!it->is_regular_file()) continue;
    const std::string rel = it->path().lexically_relative(dir).generic_string();
    if (rel == kResultManifestName) continue;
    out.push_back({rel, it->file_size()});
  }
  std::sort(out.begin(), out.end(), [](const OutputFile& a, const OutputFile& b) { return a.path < b.path; });
  return out;
}

bool isReplaceableOutput(const fs::path& dir) {
  std::error_code ec;
  const auto st = fs::symlink_status(dir, ec);
  if (ec || !fs::exists(st)) return true;
  if (!fs::is_directory(st)) return false;
  if (fs::is_empty(dir, ec) && !ec) return true;
  return fs::is_regular_file(dir / std::string(kResultManifestName), ec);
}

namespace {
bool isPublishedOutput(const fs::path& dir) {
  std::error_code ec;
  return fs::is_directory(fs::symlink_status(dir, ec)) && fs::is_regular_file(dir / std::string(kResultManifestName), ec);
}
}  // namespace

std::string nestedOutputConflict(const fs::path& dir) {
  std::error_code ec;
  const fs::path full = fs::absolute(dir, ec).lexically_normal();
  if (ec) return {};
  // Inside another output: one stat per ancestor.
  for (fs::path up = full.parent_path(); !up.empty(); up = up.parent_path()) {
    if (isPublishedOutput(up))
      return fmt::format("{} lies inside the published output directory {} of another job; publishing that job "
                         "again would replace it whole and delete this one: choose a directory outside it",
                         full.string(), up.string());
    if (up == up.root_path()) break;
  }
  // Holding another output: walk what is there (a volstyle output holds a few
  // hundred files; a bounded walk refuses anything far bigger).
  if (!isPublishedOutput(full)) return {};
  constexpr std::size_t kMaxEntries = 100000;
  std::size_t entries = 0;
  for (auto it = fs::recursive_directory_iterator(full, fs::directory_options::skip_permission_denied, ec);
       !ec && it != fs::recursive_directory_iterator(); it.increment(ec)) {
    if (++entries > kMaxEntries)
      return fmt::format("{} holds more than {} entries, far more than a volstyle output; it is not replaced",
                         full.string(), kMaxEntries);
    if (it->is_symlink(ec)) continue;
    if (it->is_directory(ec) && isPublishedOutput(it->path()))
      return fmt::format("{} holds the published output directory {} of another job; replacing it would delete "
                         "that one: move that output elsewhere or choose another directory",
                         full.string(), it->path().string());
  }
  return {};
}

fs::path stagingDirFor(const fs::path& finalDir, std::string_view tag) {
  const fs::path clean = finalDir.lexically_normal();
  fs::path name = clean.filename();
  if (name.empty()) name = clean.parent_path().filename();
  const fs::path parent = clean.filename().empty() ? clean.parent_path().parent_path() : clean.parent_path();
  return parent / fmt::format(".{}.partial~{}", name.string(), tag);
}

PublishResult publishStagedDirectory(const fs::path& staging, const fs::path& finalDir, const json& manifest,
                                     std::string_view tag) {
  std::error_code ec;
  if (!fs::is_directory(staging, ec)) return PublishResult::StagingGone;
  durable::writeFileAtomic(staging / std::string(kResultManifestName), manifest.dump(2) + "\n");
  durable::syncTree(staging);

  if (const std::string conflict = nestedOutputConflict(finalDir); !conflict.empty())
    throw std::runtime_error("refusing to publish: " + conflict);
  const fs::path parent = finalDir.parent_path();
  std::vector<fs::path> asides;
  for (int tries = 0;; ++tries) {
    const int err = durable::renameErrno(staging, finalDir);
    if (err == 0) break;
    if (err == ENOENT) {
      // A retransmitted rename (NFS) may report ENOENT although it succeeded:
      // then finalDir holds exactly our manifest.
      std::error_code ec2;
      if (!fs::exists(staging, ec2))
        if (auto text = durable::readFile(finalDir / std::string(kResultManifestName)))
          if (json::parse(*text, nullptr, false) == manifest) break;
      // Revoked while we were publishing: put back what we moved aside.
      for (auto it = asides.rbegin(); it != asides.rend(); ++it)
        if (durable::renameErrno(*it, finalDir) == 0) break;
      return PublishResult::StagingGone;
    }
    if ((err == ENOTEMPTY || err == EEXIST || err == EISDIR || err == ENOTDIR) && tries < 16) {
      // An earlier result is in the way: rename it aside (deleted below) --
      // but only if it is one (a published directory always has result.json).
      if (!isReplaceableOutput(finalDir))
        throw std::runtime_error("refusing to replace " + finalDir.string() +
                                 ": it exists and is not a volstyle output directory (no result.json)");
      const fs::path aside = parent / fmt::format(".{}.replaced~{}~{}", finalDir.filename().string(), tag,
                                                  durable::randomHex(6));
      const int e2 = durable::renameErrno(finalDir, aside);
      if (e2 == 0) asides.push_back(aside);
      else if (e2 != ENOENT)
        throw std::system_error(e2, std::generic_category(), "cannot move the previous output aside: " + finalDir.string());
      continue;
    }
    throw std::system_error(err, std::generic_category(),
                            "cannot rename " + staging.string() + " to " + finalDir.string());
  }
  // Published. Nothing below may throw: the caller must not mistake a
  // published directory for a failed publication.
  try {
    durable::syncPath(parent);
  } catch (const std::exception&) {
    // The rename is done; durability of the directory entry is best effort here.
  }
  for (const auto& a : asides) durable::removeAllQuiet(a);
  return PublishResult::Published;
}

}  // namespace volstyle::jobs
