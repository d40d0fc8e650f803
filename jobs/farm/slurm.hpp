#pragma once
// Slurm job arrays for volstyle (pure: text in, text out; nothing here runs
// sbatch or touches the file system — jobs/farm/slurm_submit.hpp does).
//
// A submission is a set of array tasks. Each task is one `volstyle run` of a
// job spec, optionally of one frame of it (`--frame F`). The batch script
// looks its task up by SLURM_ARRAY_TASK_ID in a task list file (one line per
// task: "INDEX<TAB>JOB<TAB>FRAME"), so the script is the same for every task
// and a set of unrelated jobs, or one job over a frame range, are one array.
//
// Array indices are the frame numbers when every frame fits Slurm's index
// range (0 .. MaxArraySize-1; squeue then shows "<array>_<frame>"), else
// 1..N in list order.
//
// Exit codes -> Slurm (the mapping the script implements; see
// jobs/farm/README.md#slurm):
//   0        the task ends COMPLETED
//   2        invalid spec: the task ends FAILED (ExitCode 2), never requeued
//   1, 3, 4  and deaths by signal: `scontrol requeue` of this array task while
//            SLURM_RESTART_COUNT < maxRequeues, else FAILED with that code
// The graceful-stop signal is SIGUSR1 to the batch shell only
// (`--signal=B:USR1@lead`): the script forwards it to volstyle as one SIGTERM,
// volstyle stops at the next iteration boundary, publishes nothing, exits 1,
// and the task is requeued with a fresh time limit. SIGTERM is not forwarded:
// scancel and the time limit already send it to every process of the job, and
// a second SIGTERM makes volstyle exit at once without cleaning up.

#include <filesystem>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace volstyle::jobs::slurm {

/// One array task: which job spec it runs and, for frame-range jobs, which frame.
struct ArrayTask {
  long index = 0;                  ///< SLURM_ARRAY_TASK_ID
  std::filesystem::path job;       ///< absolute path of the (resolved) job spec
  std::optional<long> frame;       ///< passed as `volstyle run JOB --frame F`
  bool operator==(const ArrayTask&) const = default;
};

/// Slurm's default MaxArraySize is 1001: indices 0..1000.
inline constexpr long kDefaultMaxArrayIndex = 1000;

/// Tasks 1..N, one per job spec, in order.
std::vector<ArrayTask> tasksForJobs(const std::vector<std::filesystem::path>& jobs);

/// One task per frame of `job`. Indices are the frames themselves when they
/// are distinct and all in [0, maxArrayIndex], else 1..N in order. Throws
/// SettingError naming "frames" when `frames` is empty or has duplicates.
std::vector<ArrayTask> tasksForFrames(const std::filesystem::path& job, const std::vector<long>& frames,
                                      long maxArrayIndex = kDefaultMaxArrayIndex);

/// The `--array` value for these indices, compressed into Slurm's syntax:
/// {1..8} -> "1-8", {1,3,..,99} -> "1-99:2", {3,7,10,11,12} -> "3,7,10-12".
/// Throws SettingError when `indices` is empty or has a negative entry.
std::string arraySpec(std::vector<long> indices);

/// Expands an `--array` value ("1-99:2,200") back into indices (sorted,
/// unique); used by tests and to check `arraySpec`. Throws SettingError
/// (naming "array") on malformed text.
std::vector<long> expandArraySpec(std::string_view spec);

/// The task list file's text: a comment header, then "INDEX\tJOB\tFRAME\n"
/// per task (FRAME empty without a frame). Throws SettingError when a job path
/// holds a tab or newline (the file could not be read back).
std::string taskListText(const std::vector<ArrayTask>& tasks);

/// Reads a task list back (the inverse of taskListText). Throws SettingError
/// naming `file` and the line on malformed lines.
std::vector<ArrayTask> parseTaskList(std::string_view text, const std::string& file);

/// POSIX shell single-quoting: abc -> 'abc', it's -> 'it'\''s'.
std::string shellQuote(std::string_view s);

/// Whether `s` is a Slurm time limit: "MIN", "MIN:SS", "HH:MM:SS", "D-HH",
/// "D-HH:MM", "D-HH:MM:SS", "UNLIMITED" or "INFINITE".
bool isValidTimeLimit(std::string_view s);

/// What the batch script does with a `volstyle run` exit code (also the
/// documented mapping; the script's bash mirrors it, tests check both agree).
enum class Disposition {
  Complete,  ///< exit 0: COMPLETED
  Fail,      ///< FAILED, not requeued
  Requeue,   ///< `scontrol requeue` this array task
};
Disposition dispositionFor(int exitCode, int restartCount, int maxRequeues);

/// Everything the batch script needs besides the task list.
struct ArrayOptions {
  std::string jobName = "volstyle";        ///< --job-name (%x in log names)
  std::filesystem::path volstyle;          ///< absolute path of the binary the tasks run
  std::filesystem::path taskList;          ///< absolute path of the task list file
  std::filesystem::path logDir;            ///< per-task logs: %x_%A_%a.out (progress) / .err (log)
  std::string partition;                   ///< --partition (empty: the cluster default)
  std::string timeLimit;                   ///< --time (empty: the partition default)
  std::string account, qos;                ///< --account, --qos
  int signalLeadSeconds = 120;             ///< SIGUSR1 this long before the time limit (0: none)
  int maxRequeues = 3;                     ///< requeues of a retryable task before it fails
  int maxParallel = 0;                     ///< "%N" throttle on the array (0: none)
  int cpusPerTask = 0;                     ///< --cpus-per-task (0: default)
  std::string mem;                         ///< --mem (empty: default)
  std::string gres;                        ///< --gres, e.g. "gpu:1"
  std::string progress = "alf";            ///< `volstyle run --progress`
  std::vector<std::string> extraDirectives;///< more sbatch options, one per #SBATCH line ("--constraint=vk")
};

/// Checks `options` (names the offending option in a SettingError):
/// absolute paths, time limit syntax, non-negative counts, no newlines.
void validate(const ArrayOptions& options);

/// The sbatch script for `tasks`. Validates `options` first.
std::string batchScript(const std::vector<ArrayTask>& tasks, const ArrayOptions& options);

}  // namespace volstyle::jobs::slurm
