#pragma once
// Frame jobs: a JobSpec with "frames" turned into one concrete job per frame.
//
// A frame job's resolved spec keeps its frame patterns (jobs/farm/frames.hpp) in
// every path that may hold one: volume.file, lighting.environment.file,
// views[].target.file, views[].weight.file, views[].camera.from_exr,
// solve.masks[].file and solve.masks[].camera.from_exr, and
// outputs.directory. specForFrame() substitutes them; the result is an
// ordinary job (no "frames", "frame" = F) that the executor runs as any other.
//
// Output directories never collide: when outputs.directory (default
// <base>/out/<job_id>) has no frame token, the frame is a subdirectory,
// "<directory>/####" (frame padded to 4). Each frame publishes its own
// directory atomically, so rerunning one frame republishes only that one.

#include <atomic>
#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "jobs/spec/spec.hpp"

namespace volstyle::jobs {

/// The frames of a frame job, ascending; empty for a job without "frames"
/// (or with an invalid range, which parsing already rejected).
std::vector<int> framesOf(const JobSpec& spec);

/// The concrete job of one frame: every frame token replaced by `frame`,
/// `frames` cleared, `frame` set. `frame` need not be checked here.
JobSpec specForFrame(const JobSpec& spec, int frame);

/// outputs.directory of a frame job: `dir` if it has a frame token, else dir/####.
std::filesystem::path frameOutputPattern(const std::filesystem::path& dir);

/// For a patterned input path: the frames whose file is missing or unreadable
/// (not a readable regular file), ascending.
std::vector<int> missingFrameFiles(const std::filesystem::path& pattern, const std::vector<int>& frames);

/// "frames 7, 9-12 missing: smoke.0007.vdb, smoke.0009.vdb, ... (looked for /abs/smoke.####.vdb)".
std::string missingFramesMessage(const std::string& written, const std::filesystem::path& resolvedPattern,
                                 const std::vector<int>& missing);

/// `volstyle run`'s frame rule. A frame job runs `onlyFrame` (exit 2 when it
/// is not in the range) or every frame in order, each through `runOne` (which
/// publishes it on its own); the other frames still run when one fails, and
/// the first failure's exit code is returned. A job without frames runs once,
/// unless `onlyFrame` is given (exit 2: nothing to select). Stops between
/// frames when `stop` is set (exit 1).
int runFrameJob(const JobSpec& spec, std::optional<int> onlyFrame, const std::function<int(const JobSpec&)>& runOne,
                const std::atomic<bool>& stop);

}  // namespace volstyle::jobs
