#pragma once
// The job subcommands of `volstyle`: run, validate, submit, serve, status.
//
//   CLI::App app{"volstyle ..."};
//   volstyle::cli::addJobCommands(app, myExecutor);     // engine-backed executor
//   CLI11_PARSE(app, argc, argv);                         // or try/catch + app.exit(e)
//   return 0;
//
// Each command's callback ends the process status through CLI11: a non-zero
// exit code is thrown as CLI::RuntimeError(code), which CLI11_PARSE /
// App::exit() turn into the return value without printing anything. So
// main() must return app.exit(e) for a caught CLI::ParseError (CLI11_PARSE
// does exactly that).

#include <CLI/CLI.hpp>

#include "jobs/service/executor.hpp"
#include "jobs/guards/resource_limits.hpp"
#include "jobs/spec/spec.hpp"

namespace volstyle::cli {

struct JobCommandOptions {
  /// Engine-backed semantic checks (image size, camera vs volume bounds) used
  /// by run/validate/submit/serve; leave empty to skip those checks.
  jobs::SemanticHooks hooks;
  /// Reads a job's volume footprint for the memory estimate of run/serve
  /// (jobs/guards/volume_footprint.hpp); empty: no memory check.
  jobs::FootprintReader volumeFootprint;
};

void addJobCommands(CLI::App& app, jobs::JobExecutor executor, JobCommandOptions options = {});

}  // namespace volstyle::cli
