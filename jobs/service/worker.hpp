#pragma once
// Running jobs: one job in the foreground (`volstyle run`) and the spool worker
// loop (`volstyle serve`).

#include <atomic>
#include <chrono>
#include <filesystem>
#include <optional>

#include "jobs/guards/confinement.hpp"
#include "jobs/service/device_overrides.hpp"
#include "jobs/service/executor.hpp"
#include "jobs/service/progress.hpp"
#include "jobs/spec/spec.hpp"

namespace volstyle::jobs {

struct RunOptions {
  std::filesystem::path jobFile;
  std::filesystem::path base;                  ///< for relative paths; empty = cwd
  std::optional<std::filesystem::path> outDir; ///< overrides outputs.directory (relative to cwd)
  SemanticHooks hooks;
  ProgressStyle progress = ProgressStyle::Auto;
  /// A frame job: run only this frame (exit 2 if not in its range); unset:
  /// every frame in order, each published on its own (jobs/farm/frame_jobs.hpp).
  std::optional<int> frame;
  DeviceOverrides deviceOverrides;  ///< --device, --allow-cpu / --no-cpu-fallback
  PathPolicy paths;                 ///< input/output roots (jobs/guards/confinement.hpp); off by default for run
};

/// Validate, execute into a staging directory, publish atomically with
/// result.json written last. Diagnostics and progress go to the log / stdout.
/// Returns the process exit code (exit_codes.hpp); when `stop` is set the
/// executor is asked to stop, nothing is published and 1 is returned.
int runJobOnce(const RunOptions& options, const JobExecutor& executor, const std::atomic<bool>& stop);

struct WorkerOptions {
  std::filesystem::path spool;
  std::filesystem::path base;  ///< for relative paths in specs dropped into new/ by hand; empty = cwd
  std::chrono::milliseconds lease{60000};             ///< a claim whose owner's heartbeat is older is recovered
  std::chrono::milliseconds heartbeatInterval{0};     ///< 0: lease / 4
  std::chrono::milliseconds pollInterval{1000};       ///< idle wait between scans of new/
  std::chrono::milliseconds dropMinAge{2000};         ///< dropped files younger than this are left alone
  int maxAttempts = 3;                                ///< counted attempts before a ticket goes to failed/
  std::chrono::milliseconds retryBackoff{0};          ///< see Spool::claimNext (serve's default: 10 s)
  bool once = false;     ///< exit when the spool is idle (nothing queued, nothing claimed by anyone)
  int maxJobs = 0;       ///< exit after this many claimed jobs (0 = no limit)
  bool sameHostLiveness = true;  ///< see Spool::RecoveryOptions
  SemanticHooks hooks;
  ProgressStyle progress = ProgressStyle::Log;
  DeviceOverrides deviceOverrides;  ///< --device, --allow-cpu / --no-cpu-fallback, for every ticket
  PathPolicy paths;                 ///< input/output roots (jobs/guards/confinement.hpp); the CLI turns it on for serve
};

struct WorkerStats {
  int claimed = 0;
  int done = 0;
  int failed = 0;       ///< moved to failed/ by this worker
  int requeued = 0;     ///< retryable failures put back (attempt counted)
  int abandoned = 0;    ///< stopped by a signal, put back (attempt not counted)
  int lostClaims = 0;   ///< recovered by another worker while running (results discarded)
  int recovered = 0;    ///< stale claims of other workers this worker recovered
  int adopted = 0;      ///< dropped files turned into tickets
};

/// The serve loop: adopt dropped files, recover stale claims, claim the
/// oldest ticket, run it, publish or fail or requeue it, repeat. A heartbeat
/// thread touches the worker's heartbeat file every heartbeatInterval and
/// notices a lost claim. A bad job never stops the loop. Returns when `stop`
/// is set (the running job is abandoned to retry at its next iteration
/// boundary), or per `once` / `maxJobs`.
WorkerStats runWorker(const WorkerOptions& options, const JobExecutor& executor, const std::atomic<bool>& stop);

/// Install SIGTERM/SIGINT handlers: the first signal sets the returned flag
/// (stop at the next iteration boundary, leave nothing half-written); a second
/// one exits at once with 128 + signal (the spool's lease recovers the job).
const std::atomic<bool>& installStopSignalHandlers();

}  // namespace volstyle::jobs
