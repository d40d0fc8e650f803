#pragma once
// Result manifests (jobs/schema/result.schema.json) and the atomic publication
// of an output directory.
//
// A job writes its outputs into a *staging* directory next to the final one
// (same file system, so rename works): "<parent>/.<name>.partial~<tag>".
// Publication then
//   1. writes result.json (the manifest) into the staging directory, last,
//   2. fsyncs every file and directory of the staging tree,
//   3. renames the staging directory onto the final name (an existing output
//      directory of an earlier run is first renamed aside, then deleted),
//   4. fsyncs the parent directory.
// Readers therefore see either no directory, the previous complete one, or the
// new complete one; a directory with result.json is complete.

#include <chrono>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

namespace volstyle::jobs {

inline constexpr std::string_view kResultManifestName = "result.json";

/// volstyle's version ("0.1.0"), as recorded in manifests.
std::string softwareVersion();

struct OutputFile {
  std::string path;  ///< relative to the output directory, '/'-separated
  std::uintmax_t bytes = 0;
};

struct ManifestInfo {
  std::string jobId;
  std::optional<std::string> ticket;  ///< spool ticket (serve only)
  std::optional<std::string> claim;   ///< spool claim name (serve only)
  int attempt = 1;
  bool done = false;
  int exitCode = 1;
  std::string message;
  std::optional<int> frame;
  std::string device;
  nlohmann::json metrics = nlohmann::json::object();
  std::optional<std::chrono::system_clock::time_point> submittedAt;
  std::chrono::system_clock::time_point startedAt{};
  std::chrono::system_clock::time_point finishedAt{};
  std::filesystem::path outputDirectory;  ///< final (published) directory
  std::vector<OutputFile> outputs;
  nlohmann::json spec = nlohmann::json::object();  ///< resolved spec (or the raw one if it did not parse)
  nlohmann::json history = nlohmann::json::array();
  std::vector<std::string> warnings;
};

/// Build a manifest that validates against result.schema.json.
nlohmann::json makeResultManifest(const ManifestInfo& info);
/// Problems of `manifest` against result.schema.json, one line each; empty = valid.
std::vector<std::string> validateResultManifest(const nlohmann::json& manifest);
/// The embedded result schema.
const nlohmann::json& resultSchema();

/// Every regular file below `dir` except result.json, sorted, relative paths.
std::vector<OutputFile> listOutputs(const std::filesystem::path& dir);

/// True if `dir` does not exist, is an empty directory, or is a published
/// volstyle output directory (has result.json): only those are replaced.
bool isReplaceableOutput(const std::filesystem::path& dir);

/// "" when publishing `dir` as a whole replaces no other job's output, else
/// the reason, naming the other directory: `dir` lies inside a published
/// volstyle output directory (replacing that one later would delete this
/// one), or `dir` is one and holds another published output below its top
/// level (replacing `dir` would delete that). Symlinks are not followed.
/// The spec check (validate, submit, run, adoption) and the publication
/// itself both ask, so no entry path can nest two outputs.
std::string nestedOutputConflict(const std::filesystem::path& dir);

/// "<parent>/.<name>.partial~<tag>" for final directory "<parent>/<name>".
std::filesystem::path stagingDirFor(const std::filesystem::path& finalDir, std::string_view tag);

enum class PublishResult {
  Published,    ///< finalDir now is the staging tree, with result.json
  StagingGone,  ///< the staging directory vanished (revoked by the spool): nothing published
};

/// Publish `staging` as `finalDir` (steps 1-4 above). Throws on I/O errors and
/// when finalDir exists but is not replaceable (isReplaceableOutput); `tag`
/// names temporary siblings.
PublishResult publishStagedDirectory(const std::filesystem::path& staging, const std::filesystem::path& finalDir,
                                     const nlohmann::json& manifest, std::string_view tag);

}  // namespace volstyle::jobs
