// `volstyle colour`: which OCIO config is active, its colour spaces and roles,
// and the built-in config's text (to start a facility config from).
#pragma once

#include <CLI/CLI.hpp>

namespace volstyle::cli {
void addColourCommand(CLI::App& app);
}
