#pragma once
// The world the hostile corpus runs in: a temp root with
//   data/     the input root: a tiny valid cloud, targets, an environment map,
//             and the broken files the corpus names (written here at run time:
//             truncated copies of real files, VDBs of the wrong kind, NaN
//             images, symlinks leading out, a FIFO)
//   outside/  neither root: what symlinks and ".." try to reach
//   out/      the output root (out/escape is a symlink to outside/)
//   spool/    the spool
#include <filesystem>
#include <string>
#include <utility>
#include <vector>

namespace volstyle::hostile {

namespace fs = std::filesystem;

struct HostileWorld {
  fs::path root, data, outside, out, spool;

  /// Creates the directories and every runtime file. `name` makes the root unique.
  static HostileWorld create(const std::string& name);
  /// Every path below `dir` (recursive, symlinks not followed), sorted.
  static std::vector<std::string> listTree(const fs::path& dir);
};

/// A render job (JSON text) on data/cloud.vdb with one view of `pixels`^2.
std::string tinyRenderJob(const std::string& jobId, int pixels = 32, const std::string& extra = "");

/// Writes `text` to `f` (binary), creating its parent directories; throws when it cannot.
void writeText(const fs::path& f, const std::string& text);
/// The whole of `f` ("" when it cannot be read).
std::string readText(const fs::path& f);

/// Runs `command` through /bin/sh; returns its exit status (128+N when killed by signal N).
int runShell(const std::string& command);

/// runShell in a fresh child; also returns the peak RSS in bytes of the
/// largest process the command started (children and grandchildren included).
std::pair<int, long> runShellPeakRss(const std::string& command);

/// The ticket job-id rule of the spool (jobs/service/spool.cpp sanitizeJobId).
std::string sanitizedJobId(const std::string& id);

}  // namespace volstyle::hostile
