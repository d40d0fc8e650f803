#include "cli/commands_jobs.hpp"

#include <cstdio>
#include <iostream>
#include <memory>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "cli/base_option.hpp"
#include "cli/device_flags.hpp"
#include "cli/guard_flags.hpp"
#include "cli/submit_slurm_options.hpp"
#include "jobs/service/exit_codes.hpp"
#include "jobs/farm/frame_jobs.hpp"
#include "jobs/service/progress.hpp"
#include "jobs/service/spool.hpp"
#include "jobs/service/worker.hpp"

namespace volstyle::cli {

namespace fs = std::filesystem;
using namespace volstyle::jobs;

namespace {

struct Shared {
  JobExecutor executor;
  JobCommandOptions options;
};

void finish(int code) {
  std::fflush(stdout);
  if (code != 0) throw CLI::RuntimeError(code);
}

// Run a command body; unexpected exceptions become exit code 1 with a log line
// (CLI11's own exceptions, including the exit-code carrier, pass through).
std::function<void()> guarded(std::function<void()> body) {
  return [body = std::move(body)] {
    try {
      body();
    } catch (const CLI::Error&) {
      throw;
    } catch (const std::exception& e) {
      setupLogging(spdlog::level::info);
      spdlog::error("{}", e.what());
      throw CLI::RuntimeError(toInt(ExitCode::Failure));
    }
  };
}

void addLogLevel(CLI::App* cmd, std::string& level) {
  cmd->add_option("--log-level", level, "Log level on stderr: trace, debug, info, warn, error, off")
      ->check(CLI::IsMember({"trace", "debug", "info", "warn", "warning", "error", "off"}))
      ->capture_default_str();
}

void applyLogLevel(const std::string& level) { setupLogging(parseLogLevel(level).value_or(spdlog::level::info)); }

std::string footer(std::string_view examples, std::string_view exitCodes = kExitCodeHelp) {
  return fmt::format("\nExamples:\n{}\n{}", examples, exitCodes);
}

constexpr std::string_view kValidateExitCodes =
    "Exit codes:\n"
    "  0  valid (warnings allowed)\n"
    "  2  invalid spec (at least one error other than a missing input)\n"
    "  3  only missing input files\n";
constexpr std::string_view kSubmitExitCodes =
    "Exit codes:\n"
    "  0  submitted (the ticket name is on stdout)\n"
    "  1  the spool could not be written\n"
    "  2  invalid spec: not submitted\n"
    "  3  missing input file: not submitted (see --allow-missing-inputs)\n";
constexpr std::string_view kServeExitCodes =
    "Exit codes:\n"
    "  0  stopped cleanly (signal, --once or --max-jobs)\n"
    "  1  the spool could not be used\n"
    "  128+N  killed by a second signal N (claims are recovered after the lease)\n"
    "Job outcomes (recorded in each ticket's result.json, not the exit code of serve):\n"
    "  0 done, 1 failure (retried), 2 invalid spec (not retried), 3 missing input (retried),\n"
    "  4 no usable device (retried)\n";
constexpr std::string_view kStatusExitCodes =
    "Exit codes:\n"
    "  0  listed\n"
    "  1  the spool could not be read\n";

}  // namespace

void addJobCommands(CLI::App& app, JobExecutor executor, JobCommandOptions options) {
  auto shared = std::make_shared<Shared>(Shared{std::move(executor), std::move(options)});

  // ----- run -----
  {
    struct Args {
      std::string job, base, out, progress = "auto", logLevel = "info";
      std::optional<int> frame;
      DeviceFlags device;
      GuardFlags guard;
    };
    auto a = std::make_shared<Args>();
    CLI::App* cmd = app.add_subcommand(
        "run",
        "Run one job in the foreground, as a farm manager calls it. Validates the spec, runs it, and publishes the "
        "output directory atomically: outputs are written into a hidden staging directory next to it and renamed "
        "into place with result.json (the result manifest) written last, so a directory with result.json is "
        "complete. Progress goes to stdout as ALF_PROGRESS n% lines (a bar on a terminal), the log to stderr. "
        "SIGTERM/SIGINT stop the job at the next iteration boundary and publish nothing (exit 1).");
    cmd->add_option("JOB.json", a->job, "The job spec")->required();
    addBaseOption(cmd, a->base);
    cmd->add_option("--out", a->out,
                    "Output directory, overriding outputs.directory (relative to the current directory)");
    cmd->add_option("--progress", a->progress, "Progress style on stdout: auto (bar on a terminal, else alf), alf, bar, log, none")
        ->check(CLI::IsMember({"auto", "alf", "bar", "log", "none"}))
        ->capture_default_str();
    cmd->add_option("--frame", a->frame,
                    "Frame job: run only this frame (exit 2 if it is not in the job's frames); without it every "
                    "frame runs in order, each published on its own");
    addDeviceFlags(cmd, a->device);
    addGuardFlags(cmd, a->guard, /*serve=*/false);
    addLogLevel(cmd, a->logLevel);
    cmd->footer(footer("  volstyle run shots/cloud.json\n"
                       "  volstyle run smoke_seq.json --frame 17 --device GPU-8932f937 --no-cpu-fallback\n"
                       "  volstyle run cloud.json --base /show/seq010 --out /tmp/cloud_test\n"
                       "  volstyle run cloud.json --progress alf   # force farm-style progress lines"));
    cmd->callback(guarded([a, shared] {
      applyLogLevel(a->logLevel);
      const auto& stop = installStopSignalHandlers();
      RunOptions ro;
      ro.jobFile = a->job;
      ro.base = a->base;
      if (!a->out.empty()) ro.outDir = fs::path(a->out);
      ro.hooks = shared->options.hooks;
      ro.progress = parseProgressStyle(a->progress).value_or(ProgressStyle::Auto);
      ro.frame = a->frame;
      ro.deviceOverrides = a->device.overrides();
      // Confinement and limits (cli/guard_flags.hpp); a bad setting is exit 2.
      jobs::ResourceLimits limits;
      try {
        ro.paths = pathPolicyFrom(a->guard, std::nullopt);
        limits = limitsFrom(a->guard, /*serve=*/false);
      } catch (const std::invalid_argument& e) {
        spdlog::error("{}", e.what());
        finish(toInt(ExitCode::InvalidSpec));
      }
      ro.hooks = probeVolumesFirst(confineHooks(ro.hooks, ro.paths), shared->options.volumeFootprint, limits.maxHostBytes);
      finish(runJobOnce(ro, withResourceLimits(shared->executor, limits, shared->options.volumeFootprint), stop));
    }));
  }

  // ----- validate -----
  {
    struct Args {
      std::string job, base, logLevel = "warn";
      bool json = false, printResolved = false, noCheckFiles = false;
    };
    auto a = std::make_shared<Args>();
    CLI::App* cmd = app.add_subcommand(
        "validate",
        "Check a job spec without running it: JSON syntax, the schema (job.schema.json; unknown fields are "
        "errors), and semantic checks (views, cameras, colour spaces, input files exist, image sizes). Every "
        "problem is printed at once on stdout, one per line, as FILE: /json/pointer: message. Input files are "
        "checked for existence, image headers (size) and the volume's bounds, not every pixel and voxel: a file "
        "whose data is corrupt can pass validate and fail run with exit 3.");
    cmd->add_option("JOB.json", a->job, "The job spec")->required();
    addBaseOption(cmd, a->base);
    cmd->add_flag("--json", a->json, "Print the report as JSON ({ok, exit_code, diagnostics[]})");
    cmd->add_flag("--print-resolved", a->printResolved,
                  "If valid, print the resolved spec (defaults filled in, absolute paths) on stdout");
    cmd->add_flag("--no-check-files", a->noCheckFiles, "Do not check that input files exist");
    addLogLevel(cmd, a->logLevel);
    cmd->footer(footer("  volstyle validate cloud.json\n"
                       "  volstyle validate cloud.json --json | jq .diagnostics\n"
                       "  volstyle validate cloud.json --print-resolved > cloud.resolved.json\n"
                       "Output lines look like:\n"
                       "  cloud.json: /views/1/target/file: file not found: shots/v1.exr",
                       kValidateExitCodes));
    cmd->callback(guarded([a, shared] {
      applyLogLevel(a->logLevel);
      ParseOptions po;
      po.base = a->base;
      po.checkFiles = !a->noCheckFiles;
      po.hooks = shared->options.hooks;
      ParseResult r = parseJobFile(a->job, po);
      const int code = r.report.exitCode();
      if (a->json) {
        std::cout << r.report.toJson().dump(2) << "\n";
      } else {
        std::cout << r.report.format();
        const std::size_t errors = r.report.errorCount();
        const std::size_t warnings = r.report.diagnostics.size() - errors;
        if (errors == 0)
          std::cerr << fmt::format("{}: ok{}\n", a->job, warnings ? fmt::format(" ({} warning(s))", warnings) : "");
        else
          std::cerr << fmt::format("{}: {} error(s), {} warning(s) (exit {} {})\n", a->job, errors, warnings, code,
                                   exitCodeName(code));
      }
      if (a->printResolved && r.spec) std::cout << toJson(*r.spec).dump(2) << "\n";
      finish(code);
    }));
  }

  // ----- submit -----
  {
    struct Args {
      std::string job, spool, base, logLevel = "info";
      bool allowMissing = false;
      std::vector<std::string> jobs;  // the positional JOB.json list; spool mode takes one
      slurm::SlurmSubmitRequest slurm;
    };
    auto a = std::make_shared<Args>();
    CLI::App* cmd = app.add_subcommand(
        "submit",
        "Validate a job spec and enqueue it atomically in a spool directory (written in SPOOL/tmp, fsynced, "
        "renamed into SPOOL/new). What is enqueued is the RESOLVED spec: defaults filled in and every relative "
        "path made absolute against --base, so the job no longer depends on where it was submitted from. Prints "
        "the ticket name on stdout. Invalid specs are not enqueued. With --slurm the resolved specs go into a "
        "submission directory instead and one Slurm job array runs them, a task per job (or per frame of a frame "
        "job); the array job id is printed.");
    cmd->add_option("JOB.json", a->jobs, "The job spec (with --slurm: one or more)")->required();
    cmd->add_option("--spool", a->spool, "Spool directory (created if missing); required without --slurm");
    addBaseOption(cmd, a->base);
    cmd->add_flag("--allow-missing-inputs", a->allowMissing,
                  "Enqueue even if input files do not exist yet (e.g. written by an upstream farm job)");
    addSlurmSubmitOptions(cmd, a->slurm);
    addLogLevel(cmd, a->logLevel);
    cmd->footer(footer("  volstyle submit --spool /farm/spool/volstyle cloud.json\n"
                       "  ticket=$(volstyle submit --spool /farm/spool cloud.json --base /show/seq010)\n"
                       "  volstyle submit --slurm -p cpu --time 1:00:00 --slurm-dir /farm/slurm/seq010 shots/*.json\n"
                       "  volstyle submit --slurm --dry-run smoke_seq.json   # a frame job: one array task per frame",
                       kSubmitExitCodes));
    cmd->callback(guarded([a, shared] {
      applyLogLevel(a->logLevel);
      if (a->slurm.enabled) {
        if (!a->spool.empty()) {
          spdlog::error("submit: --spool and --slurm exclude each other");
          finish(toInt(ExitCode::InvalidSpec));
        }
        a->slurm.jobs = a->jobs;
        a->slurm.parse.base = a->base;
        a->slurm.parse.checkFiles = !a->allowMissing;
        a->slurm.parse.hooks = shared->options.hooks;
        finish(slurm::submitJobs(a->slurm, std::cout));
        return;
      }
      if (a->spool.empty() || a->jobs.size() != 1) {
        spdlog::error("submit: {}", a->spool.empty() ? "--spool DIR is required (or --slurm)"
                                                     : "a spool submission takes one JOB.json (--slurm takes several)");
        finish(toInt(ExitCode::InvalidSpec));
      }
      a->job = a->jobs.front();
      ParseOptions po;
      po.base = a->base;
      po.checkFiles = !a->allowMissing;
      po.hooks = shared->options.hooks;
      ParseResult r = parseJobFile(a->job, po);
      for (const auto& d : r.report.diagnostics) {
        if (d.severity == Diagnostic::Severity::Error) spdlog::error("{}", d.format());
        else spdlog::warn("{}", d.format());
      }
      if (!r.spec) {
        spdlog::error("{}: not submitted ({} error(s))", a->job, r.report.errorCount());
        finish(r.report.exitCode());
        return;
      }
      try {
        Spool spool(a->spool);
        // A frame job becomes one ticket per frame (each publishes its own directory).
        std::vector<JobSpec> tickets{*r.spec};
        if (r.spec->frames) {
          tickets.clear();
          for (int f : framesOf(*r.spec)) tickets.push_back(specForFrame(*r.spec, f));
        }
        for (const JobSpec& one : tickets) {
          const std::string ticket = spool.submit(toJson(one), one.jobId);
          std::cout << ticket << "\n";
          spdlog::info("submitted {}{} to {}", ticket, one.frame && r.spec->frames ? fmt::format(" (frame {})", *one.frame) : "",
                       spool.root().string());
        }
      } catch (const std::exception& e) {
        spdlog::error("cannot submit to {}: {}", a->spool, e.what());
        finish(toInt(ExitCode::Failure));
      }
      finish(0);
    }));
  }

  // ----- serve -----
  {
    struct Args {
      std::string spool, base, progress = "log", logLevel = "info";
      double lease = 60.0, poll = 1.0, retryBackoff = 10.0;
      int maxAttempts = 3, maxJobs = 0;
      bool once = false;
      DeviceFlags device;
      GuardFlags guard;
    };
    auto a = std::make_shared<Args>();
    CLI::App* cmd = app.add_subcommand(
        "serve",
        "Run the worker loop on a spool: claim the oldest queued ticket (an atomic rename into SPOOL/cur naming "
        "this host and pid), run it, publish its outputs (result.json last) and move it to SPOOL/done, or to "
        "SPOOL/failed with the reason. A heartbeat file is touched every lease/4; claims of workers whose "
        "heartbeat is older than the lease are recovered (requeued, or failed after --max-attempts). Any number "
        "of workers, on one host or on hosts sharing the directory, can serve one spool. A bad job never stops "
        "the worker. SIGTERM/SIGINT: the running job stops at its next iteration boundary and is requeued "
        "without counting the attempt; a second signal exits at once. Exit code 0 after a clean stop.");
    cmd->add_option("--spool", a->spool, "Spool directory (created if missing)")->required();
    cmd->add_option("--lease", a->lease, "Seconds without heartbeat after which a claim is recovered")
        ->check(CLI::PositiveNumber)
        ->capture_default_str();
    cmd->add_option("--max-attempts", a->maxAttempts, "Attempts before a ticket goes to failed/")
        ->check(CLI::Range(1, 1000))
        ->capture_default_str();
    cmd->add_option("--retry-backoff", a->retryBackoff,
                    "Seconds a requeued ticket waits before its next attempt, doubled per attempt (at most 10 "
                    "minutes): a transient cause (a read-only or full output, a busy device) gets time to clear. "
                    "0 = retry at once")
        ->check(CLI::NonNegativeNumber)
        ->capture_default_str();
    cmd->add_flag("--once", a->once,
                  "Exit when the spool is idle: nothing queued and nothing claimed by any worker (batch / CI use)");
    cmd->add_option("--max-jobs", a->maxJobs, "Exit after this many jobs (0 = no limit)")
        ->check(CLI::NonNegativeNumber)
        ->capture_default_str();
    cmd->add_option("--poll", a->poll, "Seconds between scans of an empty queue")
        ->check(CLI::PositiveNumber)
        ->capture_default_str();
    cmd->add_option("--base", a->base,
                    "Base directory for relative paths in specs dropped into SPOOL/new by hand (submitted specs "
                    "are already absolute)");
    cmd->add_option("--progress", a->progress, "Progress style: log (default), alf, bar, none")
        ->check(CLI::IsMember({"auto", "alf", "bar", "log", "none"}))
        ->capture_default_str();
    addDeviceFlags(cmd, a->device);
    addGuardFlags(cmd, a->guard, /*serve=*/true);
    addLogLevel(cmd, a->logLevel);
    cmd->footer(footer("  volstyle serve --spool /farm/spool/volstyle\n"
                       "  volstyle serve --spool /farm/spool --lease 120 --max-attempts 5\n"
                       "  volstyle serve --spool ./spool --once          # drain the queue, then exit",
                       kServeExitCodes));
    cmd->callback(guarded([a, shared] {
      applyLogLevel(a->logLevel);
      const auto& stop = installStopSignalHandlers();
      WorkerOptions wo;
      wo.spool = a->spool;
      wo.base = a->base;
      wo.lease = std::chrono::milliseconds(static_cast<long long>(a->lease * 1000.0));
      wo.pollInterval = std::chrono::milliseconds(static_cast<long long>(a->poll * 1000.0));
      wo.maxAttempts = a->maxAttempts;
      wo.retryBackoff = std::chrono::milliseconds(static_cast<long long>(a->retryBackoff * 1000.0));
      wo.once = a->once;
      wo.maxJobs = a->maxJobs;
      wo.hooks = shared->options.hooks;
      wo.progress = parseProgressStyle(a->progress).value_or(ProgressStyle::Log);
      wo.deviceOverrides = a->device.overrides();
      // Confinement (on by default for serve) and limits: cli/guard_flags.hpp.
      jobs::ResourceLimits limits;
      try {
        wo.paths = pathPolicyFrom(a->guard, fs::path(a->spool));
        limits = limitsFrom(a->guard, /*serve=*/true);
      } catch (const std::invalid_argument& e) {
        spdlog::error("{}", e.what());
        finish(toInt(ExitCode::InvalidSpec));
      }
      wo.hooks = probeVolumesFirst(confineHooks(wo.hooks, wo.paths), shared->options.volumeFootprint, limits.maxHostBytes);
      spdlog::info("limits per job: {}", limits.describe());
      const JobExecutor limited = withResourceLimits(shared->executor, limits, shared->options.volumeFootprint);
      try {
        runWorker(wo, limited, stop);
      } catch (const std::exception& e) {
        spdlog::error("worker stopped: {}", e.what());
        finish(toInt(ExitCode::Failure));
      }
      finish(0);
    }));
  }

  // ----- status -----
  {
    struct Args {
      std::string spool;
      double lease = 60.0;
      bool json = false, all = false;
    };
    auto a = std::make_shared<Args>();
    CLI::App* cmd = app.add_subcommand(
        "status",
        "Show what a spool holds: queued tickets (with attempts so far), running ones (owner host and pid, how "
        "long, heartbeat age, STALE if past the lease), done ones (output directory) and failed ones (exit code "
        "and reason). Read-only.");
    cmd->add_option("--spool", a->spool, "Spool directory")->required()->check(CLI::ExistingDirectory);
    cmd->add_option("--lease", a->lease, "Lease (seconds) used to flag stale claims")
        ->check(CLI::PositiveNumber)
        ->capture_default_str();
    cmd->add_flag("--json", a->json, "Print JSON instead of text");
    cmd->add_flag("--all", a->all, "List every done/failed ticket (default: the newest 20 of each)");
    cmd->footer(footer("  volstyle status --spool /farm/spool/volstyle\n"
                       "  volstyle status --spool /farm/spool --json | jq '.counts'",
                       kStatusExitCodes));
    cmd->callback(guarded([a] {
      setupLogging(spdlog::level::warn);
      Spool spool(a->spool);
      const std::size_t limit = a->all || a->json ? static_cast<std::size_t>(-1) : 20;
      const SpoolStatus s = spool.status(std::chrono::milliseconds(static_cast<long long>(a->lease * 1000.0)), limit);
      if (a->json) std::cout << s.toJson().dump(2) << "\n";
      else std::cout << s.format();
      finish(0);
    }));
  }
}

}  // namespace volstyle::cli
