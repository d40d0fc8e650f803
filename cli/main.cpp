// volstyle: the command-line front end, thin over jobs/ and engine/.
#include "commands_engine.hpp"
#include "core/errors.hpp"
#include "vk/context.hpp"

#include "commands_colour.hpp"
#include "commands_demo.hpp"
#include "commands_frames.hpp"
#include "commands_jobs.hpp"
#include "jobs/run/runner.hpp"
#include "jobs/guards/volume_footprint.hpp"

#include <CLI/CLI.hpp>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include <iostream>

int main(int argc, char** argv) {
  // The sandboxed VDB probe of the memory estimate (jobs/guards/volume_footprint.hpp): not a user command.
  if (argc >= 2 && argv[1] == volstyle::jobs::kFootprintProbeCommand) return volstyle::jobs::footprintProbeMain(argc, argv);
  // Logs go to stderr with a level prefix; stdout carries results and progress lines.
  auto logger = spdlog::stderr_color_mt("volstyle");
  logger->set_pattern("[%l] %v");
  spdlog::set_default_logger(logger);

  CLI::App app{"volstyle: stylize volumes (emission, albedo, extinction) so that single-scattering renders\n"
               "match painted target views. Runs on Vulkan: a GPU, or Mesa's lavapipe on CPU nodes."};
  app.require_subcommand(1);
  bool verbose = false;
  app.add_flag("-v,--verbose", verbose, "debug logging");
  app.footer("Exit codes: 0 done, 1 other failure, 2 invalid spec (do not retry), 3 missing or unreadable input,\n"
             "4 no usable device. Run 'volstyle COMMAND --help' for each command.");
  app.parse_complete_callback([&] {
    if (verbose) spdlog::set_level(spdlog::level::debug);
  });
  volstyle::cli::addEngineCommands(app);
  volstyle::cli::addJobCommands(app, volstyle::jobs::makeEngineExecutor(),
                                {.hooks = volstyle::jobs::engineHooks(),
                                 .volumeFootprint = volstyle::jobs::readVolumeFootprint});
  volstyle::cli::addDemoCommand(app);
  volstyle::cli::addFramesCommand(app);
  volstyle::cli::addColourCommand(app);
  try {
    app.parse(argc, argv);
  } catch (const CLI::RuntimeError& e) {
    return e.get_exit_code();  // a job command's own exit code (already reported)
  } catch (const CLI::ParseError& e) {
    int rc = app.exit(e);    // prints help or the usage error
    return rc == 0 ? 0 : 2;  // usage errors count as an invalid spec
  } catch (const volstyle::InputError& e) {
    spdlog::error("{}", e.what());
    return 3;
  } catch (const volstyle::SettingError& e) {
    spdlog::error("{}", e.what());
    return 2;
  } catch (const volstyle::vk::NoUsableDevice& e) {
    spdlog::error("{}", e.what());
    return 4;
  } catch (const std::exception& e) {
    spdlog::error("{}", e.what());
    return 1;
  }
  return 0;
}
