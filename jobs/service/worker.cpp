#include "jobs/service/worker.hpp"

#include <signal.h>
#include <unistd.h>

#include <mutex>
#include <thread>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "jobs/service/durable_fs.hpp"
#include "jobs/service/crash_note.hpp"
#include "jobs/guards/duplicate_outputs.hpp"
#include "jobs/farm/frame_jobs.hpp"
#include "jobs/service/result.hpp"
#include "jobs/service/spool.hpp"

namespace volstyle::jobs {

namespace fs = std::filesystem;
using nlohmann::json;
using std::chrono::milliseconds;

namespace {

std::atomic<bool> gStop{false};
std::atomic<int> gSignals{0};

extern "C" void onStopSignal(int sig) {
  if (gSignals.fetch_add(1) >= 1) ::_exit(128 + sig);
  gStop.store(true);
}

void sleepUnless(milliseconds total, const std::atomic<bool>& stop) {
  const auto until = std::chrono::steady_clock::now() + total;
  while (!stop.load() && std::chrono::steady_clock::now() < until)
    std::this_thread::sleep_for(std::min<milliseconds>(milliseconds(20), total));
}

JobOutcome runExecutor(const JobExecutor& executor, const JobSpec& spec, const fs::path& staging,
                       ProgressSink& progress, const std::atomic<bool>& stop) {
  try {
    JobOutcome o = executor(spec, staging, progress, stop);
    if (o.status == JobOutcome::Status::Done) o.exitCode = 0;
    else if (o.exitCode == 0) o.exitCode = 1;
    return o;
  } catch (const std::exception& e) {
    return JobOutcome::retry(ExitCode::Failure, std::string("the job threw an exception: ") + e.what());
  } catch (...) {
    return JobOutcome::retry(ExitCode::Failure, "the job threw an unknown exception");
  }
}

std::string oneLine(const ValidationReport& report) {
  // The first errors in full, then a count: a spec with 100 000 bad views
  // must not make a result.json message of megabytes.
  constexpr std::size_t kShown = 20;
  std::string out;
  std::size_t errors = 0;
  for (const auto& d : report.diagnostics) {
    if (d.severity != Diagnostic::Severity::Error) continue;
    if (++errors > kShown) continue;
    if (!out.empty()) out += "; ";
    out += d.format();
  }
  if (errors > kShown) out += fmt::format("; and {} more error(s) (volstyle validate lists them all)", errors - kShown);
  return out;
}

std::vector<std::string> warningsOf(const ValidationReport& report) {
  std::vector<std::string> out;
  for (const auto& d : report.diagnostics)
    if (d.severity == Diagnostic::Severity::Warning) out.push_back(d.format());
  return out;
}

void logReport(const ValidationReport& report) {
  for (const auto& d : report.diagnostics) {
    if (d.severity == Diagnostic::Severity::Error) spdlog::error("{}", d.format());
    else spdlog::warn("{}", d.format());
  }
}

// Heartbeat thread of a worker: touches hb/<me>, notices a lost claim and
// forwards the global stop flag into the per-job stop flag.
class Heartbeat {
 public:
  Heartbeat(Spool& spool, WorkerId me, milliseconds interval, milliseconds lease, const std::atomic<bool>& globalStop)
      : spool_(spool), me_(std::move(me)), interval_(interval), lease_(lease), globalStop_(globalStop) {
    thread_ = std::thread([this] { loop(); });
  }
  ~Heartbeat() {
    quit_ = true;
    thread_.join();
  }
  void watch(const Claim* claim) {
    std::lock_guard<std::mutex> lock(mutex_);
    claim_ = claim;
    lost_ = false;
    jobStop_ = globalStop_.load();
  }
  void unwatch() {
    std::lock_guard<std::mutex> lock(mutex_);
    claim_ = nullptr;
  }
  bool lost() const { return lost_.load(); }
  const std::atomic<bool>& jobStop() const { return jobStop_; }

 private:
  void loop() {
    auto nextBeat = std::chrono::steady_clock::now();
    while (!quit_) {
      const auto now = std::chrono::steady_clock::now();
      if (now >= nextBeat) {
        if (!spool_.heartbeat(me_, lease_)) spdlog::warn("cannot touch the heartbeat file of {}", me_.str());
        std::lock_guard<std::mutex> lock(mutex_);
        if (claim_ && !claim_->stillOwned()) {
          if (!lost_) spdlog::warn("claim {} was taken over by another worker; stopping this attempt", claim_->name());
          lost_ = true;
          jobStop_ = true;
        }
        nextBeat = now + interval_;
      }
      if (globalStop_.load()) jobStop_ = true;
      std::this_thread::sleep_for(std::min<milliseconds>(milliseconds(20), interval_));
    }
  }

  Spool& spool_;
  WorkerId me_;
  milliseconds interval_;
  milliseconds lease_;
  const std::atomic<bool>& globalStop_;
  std::mutex mutex_;
  const Claim* claim_ = nullptr;
  std::atomic<bool> lost_{false};
  std::atomic<bool> jobStop_{false};
  std::atomic<bool> quit_{false};
  std::thread thread_;
};

}  // namespace

const std::atomic<bool>& installStopSignalHandlers() {
  struct sigaction sa{};
  sa.sa_handler = onStopSignal;
  sigemptyset(&sa.sa_mask);
  sa.sa_flags = SA_RESTART;
  ::sigaction(SIGTERM, &sa, nullptr);
  ::sigaction(SIGINT, &sa, nullptr);
  // A file-size limit (ulimit -f) or a full quota must fail the write with
  // EFBIG, not kill the worker: the job is then requeued, nothing published.
  ::signal(SIGXFSZ, SIG_IGN);
  return gStop;
}

// ----- run ------------------------------------------------------------------------

// One concrete job (a frame job's frame, or a job without frames): stage, run, publish.
static int runResolvedJob(const JobSpec& spec, const std::vector<std::string>& warnings, const RunOptions& options,
                          const JobExecutor& executor, const std::atomic<bool>& stop);

int runJobOnce(const RunOptions& options, const JobExecutor& executor, const std::atomic<bool>& stop) {
  ParseOptions po;
  po.base = options.base;
  po.hooks = options.hooks;
  ParseResult parsed = parseJobFile(options.jobFile, po);
  logReport(parsed.report);
  if (!parsed.report.ok()) {
    spdlog::error("{}: {} error(s); not running (exit {} {})", options.jobFile.string(), parsed.report.errorCount(),
                  parsed.report.exitCode(), exitCodeName(parsed.report.exitCode()));
    return parsed.report.exitCode();
  }
  JobSpec spec = std::move(*parsed.spec);
  applyDeviceOverrides(spec, options.deviceOverrides);
  if (options.outDir) spec.outputs.directory = fs::absolute(*options.outDir).lexically_normal();
  if (options.outDir && spec.frames) spec.outputs.directory = frameOutputPattern(spec.outputs.directory);
  const std::vector<std::string> warnings = warningsOf(parsed.report);
  // A frame job runs one frame (--frame) or each in turn, each published on its own.
  return runFrameJob(spec, options.frame, [&](const JobSpec& one) {
    // Path confinement per frame (each frame names its own files): exit 2.
    ConfinedJob confined = confineJobPaths(one, options.paths, options.jobFile.string());
    if (!confined.spec) {
      for (const auto& d : confined.errors) spdlog::error("{}", d.format());
      return toInt(ExitCode::InvalidSpec);
    }
    return runResolvedJob(*confined.spec, warnings, options, executor, stop);
  }, stop);
}

int runResolvedJob(const JobSpec& spec, const std::vector<std::string>& warnings, const RunOptions& options,
                   const JobExecutor& executor, const std::atomic<bool>& stop) {
  const WorkerId me = WorkerId::forThisProcess();
  const fs::path finalDir = spec.outputs.directory;
  const std::string tag = "run~" + me.str();
  const fs::path staging = stagingDirFor(finalDir, tag);
  try {
    fs::create_directories(finalDir.parent_path());
    fs::create_directory(staging);
  } catch (const std::exception& e) {
    spdlog::error("cannot create the staging directory {}: {}", staging.string(), e.what());
    return toInt(ExitCode::Failure);
  }

  spdlog::info("running job {} ({}) -> {}", spec.jobId, toString(spec.task), finalDir.string());
  ConsoleProgress progress(options.progress);
  const auto started = std::chrono::system_clock::now();
  JobOutcome outcome = runExecutor(executor, spec, staging, progress, stop);
  progress.finish();
  const auto finished = std::chrono::system_clock::now();

  if (outcome.status != JobOutcome::Status::Done) {
    durable::removeAllQuiet(staging);
    if (stop.load()) {
      spdlog::error("job {} interrupted; nothing was published (exit 1)", spec.jobId);
      return toInt(ExitCode::Failure);
    }
    spdlog::error("job {} failed (exit {} {}): {}", spec.jobId, outcome.exitCode, exitCodeName(outcome.exitCode),
                  outcome.message);
    return outcome.exitCode;
  }

  ManifestInfo info;
  info.jobId = spec.jobId;
  info.done = true;
  info.exitCode = 0;
  info.message = outcome.message;
  info.frame = spec.frame;
  info.device = outcome.device;
  info.metrics = outcome.metrics;
  info.startedAt = started;
  info.finishedAt = finished;
  info.outputDirectory = finalDir;
  info.spec = toJson(spec);
  info.warnings = warnings;
  try {
    durable::syncTree(staging);
    info.outputs = listOutputs(staging);
    if (publishStagedDirectory(staging, finalDir, makeResultManifest(info), tag) != PublishResult::Published) {
      spdlog::error("the staging directory {} vanished; nothing was published", staging.string());
      return toInt(ExitCode::Failure);
    }
  } catch (const std::exception& e) {
    spdlog::error("publishing {} failed: {}", finalDir.string(), e.what());
    durable::removeAllQuiet(staging);
    return toInt(ExitCode::Failure);
  }
  spdlog::info("job {} done: {} output file(s) published in {}{}", spec.jobId, info.outputs.size(), finalDir.string(),
               outcome.message.empty() ? "" : " (" + outcome.message + ")");
  return 0;
}

// ----- serve ----------------------------------------------------------------------

namespace {

class Worker {
 public:
  Worker(const WorkerOptions& o, const JobExecutor& ex, const std::atomic<bool>& stop)
      : opt_(o), executor_(ex), stop_(stop), spool_(o.spool), me_(WorkerId::forThisProcess()), progress_(o.progress) {}

  WorkerStats run() {
    const milliseconds interval =
        opt_.heartbeatInterval.count() > 0 ? opt_.heartbeatInterval : std::max<milliseconds>(opt_.lease / 4, milliseconds(10));
    installCrashNoteHandlers();
    spool_.registerWorker(me_, opt_.lease);
    // Nothing is created outside the output roots, not even a staging directory.
    if (opt_.paths.enabled) {
      spool_.setOutputGuard([paths = opt_.paths](const fs::path& dir) { return outputAllowed(dir, paths); });
      spdlog::info("worker {}: {}", me_.str(), opt_.paths.describe());
    }
    spdlog::info("worker {} serving spool {} (lease {:.1f}s, heartbeat {:.1f}s, max attempts {})", me_.str(),
                 spool_.root().string(), opt_.lease.count() / 1000.0, interval.count() / 1000.0, opt_.maxAttempts);
    {
      Heartbeat hb(spool_, me_, interval, opt_.lease, stop_);
      hb_ = &hb;
      loop();
      hb_ = nullptr;
    }
    // Removing the heartbeat file also makes a claim this worker could not give
    // back (stuck_) stale at once for every other worker.
    spool_.unregisterWorker(me_);
    spdlog::info("worker {} exiting: {} claimed, {} done, {} failed, {} requeued, {} abandoned, {} lost, {} recovered",
                 me_.str(), stats_.claimed, stats_.done, stats_.failed, stats_.requeued, stats_.abandoned,
                 stats_.lostClaims, stats_.recovered);
    return stats_;
  }

 private:
  const WorkerOptions& opt_;
  const JobExecutor& executor_;
  const std::atomic<bool>& stop_;
  Spool spool_;
  WorkerId me_;
  ConsoleProgress progress_;
  Heartbeat* hb_ = nullptr;
  WorkerStats stats_;
  bool stuck_ = false;

  void loop() {
    Spool::RecoveryOptions ro;
    ro.lease = opt_.lease;
    ro.maxAttempts = opt_.maxAttempts;
    ro.sameHostLiveness = opt_.sameHostLiveness;
    const Spool::Resolver resolver = [this](const json& raw) {
      ParseOptions po;
      po.base = opt_.base;
      po.checkFiles = false;
      ParseResult r = parseJobJson(raw, "dropped spec", po);
      return r.spec ? toJson(*r.spec) : raw;
    };
    int jobs = 0;
    while (!stop_.load()) {
      std::optional<Claim> claim;
      try {
        for (const auto& ev : spool_.adoptDropped(me_, resolver, opt_.dropMinAge)) {
          ++stats_.adopted;
          spdlog::info("adopted {} ({})", ev.ticket, ev.detail);
        }
        for (const auto& ev : spool_.recoverStale(me_, ro)) {
          ++stats_.recovered;
          spdlog::warn("recovered stale claim of {}: {} ({})", ev.ticket, toString(ev.kind), ev.detail);
        }
        claim = spool_.claimNext(me_, opt_.retryBackoff);
      } catch (const std::exception& e) {
        spdlog::error("spool error: {}", e.what());
        sleepUnless(opt_.pollInterval, stop_);
        continue;
      }
      if (!claim) {
        if (opt_.once && spool_.idle()) {
          spdlog::info("spool is idle; --once: exiting");
          break;
        }
        sleepUnless(opt_.pollInterval, stop_);
        continue;
      }
      ++stats_.claimed;
      // A fatal signal while this ticket runs leaves a note in its claim, so
      // that the worker recovering it fails it instead of dying too (jobs/service/crash_note.hpp).
      armCrashNote(claim->path() / kCrashNoteFile);
      try {
        process(*claim);
      } catch (const std::exception& e) {
        // Never let one job stop the worker: give the ticket back (counted).
        hb_->unwatch();
        spdlog::error("job {}: {}", claim->ticket(), e.what());
        try {
          if (claim->stillOwned()) retry(*claim, baseInfo(*claim), toInt(ExitCode::Failure), e.what(), true);
        } catch (const std::exception& e2) {
          spdlog::error("job {}: cannot requeue it either ({}); it stays claimed until this worker exits",
                        claim->ticket(), e2.what());
          stuck_ = true;
        }
      }
      disarmCrashNote();
      hb_->unwatch();
      if (stuck_) {
        spdlog::error("exiting so that another worker recovers the claim this one could not finish");
        break;
      }
      if (opt_.maxJobs > 0 && ++jobs >= opt_.maxJobs) {
        spdlog::info("processed {} job(s); --max-jobs reached", jobs);
        break;
      }
    }
  }

  ManifestInfo baseInfo(const Claim& claim) const {
    ManifestInfo info;
    info.jobId = claim.jobId();
    info.ticket = claim.ticket();
    info.claim = claim.entry().claimName();
    info.attempt = claim.attempt();
    info.submittedAt = claim.submittedAt();
    info.spec = claim.spec().is_object() ? claim.spec() : json::object();
    info.history = claim.history();
    return info;
  }

  json historyEntry(const Claim& claim, std::string_view outcome, int code, const std::string& message) const {
    return json{{"attempt", claim.attempt()},
                {"owner", me_.str()},
                {"outcome", outcome},
                {"exit_code", code},
                {"message", message},
                {"at", durable::isoTimeUtc(std::chrono::system_clock::now())}};
  }

  void fail(Claim& claim, ManifestInfo info, int code, const std::string& message) {
    info.done = false;
    info.exitCode = code;
    info.message = message;
    info.finishedAt = std::chrono::system_clock::now();
    if (claim.finishFailed(makeResultManifest(info)) == Claim::Result::Ok) {
      ++stats_.failed;
      spdlog::error("job {} failed (exit {} {}): {}", claim.ticket(), code, exitCodeName(code), message);
    } else {
      ++stats_.lostClaims;
    }
  }

  void retry(Claim& claim, ManifestInfo info, int code, const std::string& message, bool count) {
    const json entry = historyEntry(claim, count ? "retry" : "abandoned", code, message);
    info.done = false;
    info.exitCode = code;
    info.message = fmt::format("gave up after {} attempt(s); last: {}", claim.attempt(), message);
    info.finishedAt = std::chrono::system_clock::now();
    info.history.push_back(entry);
    switch (claim.requeue(count, opt_.maxAttempts, makeResultManifest(info), entry)) {
      case Claim::RequeueResult::Requeued:
        if (count) {
          ++stats_.requeued;
          spdlog::warn("job {} attempt {} failed (exit {} {}): {}; requeued", claim.ticket(), claim.attempt(), code,
                       exitCodeName(code), message);
        } else {
          ++stats_.abandoned;
          spdlog::warn("job {} abandoned ({}); requeued without counting the attempt", claim.ticket(), message);
        }
        break;
      case Claim::RequeueResult::Failed:
        ++stats_.failed;
        spdlog::error("job {} failed: {}", claim.ticket(), info.message);
        break;
      case Claim::RequeueResult::LostClaim: ++stats_.lostClaims; break;
    }
  }

  void process(Claim& claim) {
    ManifestInfo info = baseInfo(claim);
    info.startedAt = std::chrono::system_clock::now();
    spdlog::info("claimed {} (attempt {})", claim.ticket(), claim.attempt());

    if (!claim.specError().empty()) return fail(claim, info, toInt(ExitCode::InvalidSpec), "spec.json: " + claim.specError());
    ParseOptions po;
    po.base = opt_.base;
    po.hooks = opt_.hooks;
    ParseResult parsed = parseJobJson(claim.spec(), claim.ticket() + "/spec.json", po);
    info.warnings = warningsOf(parsed.report);
    for (const auto& d : parsed.report.diagnostics)
      if (d.severity == Diagnostic::Severity::Warning) spdlog::warn("{}", d.format());
    if (!parsed.report.ok()) {
      const int code = parsed.report.exitCode();
      if (code == toInt(ExitCode::InvalidSpec)) return fail(claim, info, code, oneLine(parsed.report));
      return retry(claim, info, code, oneLine(parsed.report), true);
    }
    JobSpec spec = *parsed.spec;
    applyDeviceOverrides(spec, opt_.deviceOverrides);
    // Hostile inputs (jobs/guards/confinement.hpp, jobs/guards/duplicate_outputs.hpp): paths
    // checked after resolving, the job runs on the resolved ones; no two
    // tickets in flight share an output directory.
    if (std::string why = guardTicket(spool_, claim, spec, opt_.paths); !why.empty())
      return fail(claim, info, toInt(ExitCode::InvalidSpec), why);
    info.spec = toJson(spec);
    info.frame = spec.frame;
    if (spec.frames)  // one ticket publishes one directory: `volstyle submit` enqueues a ticket per frame
      return fail(claim, info, toInt(ExitCode::InvalidSpec),
                  fmt::format("a frame job (frames \"{}\") cannot run as one ticket: submit it with `volstyle submit`, "
                              "which enqueues one ticket per frame",
                              *spec.frames));
    if (claim.stagingDir().empty())
      return retry(claim, info, toInt(ExitCode::Failure), claim.stagingError(), true);

    hb_->watch(&claim);
    progress_.reset(claim.ticket());
    JobOutcome outcome = runExecutor(executor_, spec, claim.stagingDir(), progress_, hb_->jobStop());
    progress_.finish();
    hb_->unwatch();
    info.finishedAt = std::chrono::system_clock::now();
    info.device = outcome.device;
    info.metrics = outcome.metrics;

    if (hb_->lost() || !claim.stillOwned()) {
      ++stats_.lostClaims;
      spdlog::warn("job {}: claim lost while running; results discarded (another worker retries it)", claim.ticket());
      durable::removeAllQuiet(claim.stagingDir());
      return;
    }
    switch (outcome.status) {
      case JobOutcome::Status::Done: {
        durable::syncTree(claim.stagingDir());
        info.done = true;
        info.exitCode = 0;
        info.message = outcome.message;
        info.outputDirectory = claim.outputDir();
        info.outputs = listOutputs(claim.stagingDir());
        if (claim.publishDone(makeResultManifest(info)) == Claim::Result::Ok) {
          ++stats_.done;
          spdlog::info("job {} done -> {}", claim.ticket(), claim.outputDir().string());
          if (claim.bookkeepingPending()) stuck_ = true;
        } else {
          ++stats_.lostClaims;
          spdlog::warn("job {}: claim lost before publication; results discarded", claim.ticket());
        }
        return;
      }
      case JobOutcome::Status::Failed: return fail(claim, info, outcome.exitCode, outcome.message);
      case JobOutcome::Status::Retry:
        if (stop_.load()) return retry(claim, info, outcome.exitCode, "worker stopped by a signal: " + outcome.message, false);
        return retry(claim, info, outcome.exitCode, outcome.message, true);
    }
  }
};

}  // namespace

WorkerStats runWorker(const WorkerOptions& options, const JobExecutor& executor, const std::atomic<bool>& stop) {
  Worker w(options, executor, stop);
  return w.run();
}

}  // namespace volstyle::jobs
