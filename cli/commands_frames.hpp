#pragma once
#include <CLI/CLI.hpp>

namespace volstyle::cli {

// `volstyle frames JOB.json`: the frame numbers of a frame job, one per line
// (or as a Slurm --array list), for farm submitters.
void addFramesCommand(CLI::App& app);

}  // namespace volstyle::cli
