// Subcommands that talk to the engine directly: devices, render.
#pragma once

#include <CLI/CLI.hpp>

namespace volstyle::cli {
void addEngineCommands(CLI::App& app);
}
