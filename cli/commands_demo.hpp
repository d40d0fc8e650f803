// `volstyle demo`: generate the bundled example's data (a procedural cloud and
// two painted target views) for jobs/examples/*.json.
#pragma once

#include <CLI/CLI.hpp>

namespace volstyle::cli {
void addDemoCommand(CLI::App& app);
}
