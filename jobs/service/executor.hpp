#pragma once
// The seam between the job machinery (run / serve) and the engine.
//
// An executor runs one resolved job. Contract:
//  * write every output file below `outDir` (it exists and is empty; it is a
//    staging directory that becomes the published output directory only if
//    the executor returns Done; do not write result.json, the caller does);
//  * report progress through `progress`;
//  * poll `stopRequested` at iteration boundaries; when it is set, return
//    promptly with Status::Retry (the job is requeued / the run exits 1 and
//    nothing is published);
//  * never call exit(); exceptions are caught and treated as Retry with exit
//    code 1.
// Status::Failed means "retrying cannot help" (invalid spec 2, or a
// deterministic failure); Status::Retry means "another attempt, maybe on
// another node, may succeed" (missing input 3, no device 4, crash 1).

#include <atomic>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "jobs/service/exit_codes.hpp"
#include "jobs/service/progress.hpp"
#include "jobs/spec/spec.hpp"

namespace volstyle::jobs {

struct JobOutcome {
  enum class Status { Done, Failed, Retry };
  Status status = Status::Failed;
  int exitCode = 1;                                     ///< see exit_codes.hpp; 0 iff Done
  std::string message;                                  ///< one line for TDs ("solved in 5 iterations")
  nlohmann::json metrics = nlohmann::json::object();    ///< free-form engine metrics for the manifest
  std::vector<std::filesystem::path> outputs;           ///< informational; the manifest lists outDir's files
  std::string device;                                   ///< device the job ran on, e.g. "NVIDIA H100 (Vulkan 1.3)"

  static JobOutcome done(std::string message = {}, nlohmann::json metrics = nlohmann::json::object()) {
    JobOutcome o;
    o.status = Status::Done;
    o.exitCode = 0;
    o.message = std::move(message);
    o.metrics = std::move(metrics);
    return o;
  }
  static JobOutcome failed(ExitCode code, std::string message) {
    JobOutcome o;
    o.status = Status::Failed;
    o.exitCode = toInt(code);
    o.message = std::move(message);
    return o;
  }
  static JobOutcome retry(ExitCode code, std::string message) {
    JobOutcome o;
    o.status = Status::Retry;
    o.exitCode = toInt(code);
    o.message = std::move(message);
    return o;
  }
};

using JobExecutor = std::function<JobOutcome(const JobSpec& resolved, const std::filesystem::path& outDir,
                                             ProgressSink& progress, const std::atomic<bool>& stopRequested)>;

}  // namespace volstyle::jobs
