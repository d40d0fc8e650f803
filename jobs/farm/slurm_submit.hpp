#pragma once
// Submitting a Slurm job array (the side effects of `volstyle submit --slurm`;
// the text it writes comes from jobs/farm/slurm.hpp).
//
// A submission directory on the shared file system holds everything the
// tasks read, so they depend neither on the submitter's working directory
// nor on the spec files staying where they were:
//
//   DIR/jobs/NNNN_<job_id>.json   the resolved specs (absolute paths, defaults)
//   DIR/tasks.tsv                 SLURM_ARRAY_TASK_ID -> job spec, frame
//   DIR/volstyle.sbatch           the batch script
//   DIR/logs/                     per-task logs (unless --log-dir elsewhere)
//   DIR/submitted.json            array job id, sbatch command, time (after sbatch)

#include <filesystem>
#include <ostream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "jobs/farm/slurm.hpp"
#include "jobs/spec/spec.hpp"

namespace volstyle::jobs::slurm {

/// One resolved job to run: its spec and the frames to run it at (empty: once, whole).
struct PlannedJob {
  std::string jobId;
  nlohmann::json resolvedSpec;
  std::vector<long> frames;
};

/// What a submission wrote (or, for a dry run, would write).
struct Submission {
  std::filesystem::path directory, script, taskList, logDir;
  std::vector<ArrayTask> tasks;
  std::string scriptText, taskListText;
  std::string arrayJobId;  ///< set by submitToSlurm
};

/// Spec file names inside DIR/jobs: "0001_shot010.json" (index, job id made file-safe).
std::string specFileName(std::size_t position, const std::string& jobId);

/// The array tasks for `jobs` as they will lie in `directory`: one job with
/// frames -> tasksForFrames (indices = frames where Slurm allows); otherwise
/// tasks 1..N over every (job, frame) pair, a job without frames once.
std::vector<ArrayTask> planTasks(const std::vector<PlannedJob>& jobs, const std::filesystem::path& directory,
                                 long maxArrayIndex = kDefaultMaxArrayIndex);

/// Plans the submission in `directory` (absolute); writes nothing. `options`'
/// taskList is set here, and logDir defaults to DIR/logs when empty.
Submission planSubmission(const std::vector<PlannedJob>& jobs, const std::filesystem::path& directory,
                          ArrayOptions options);

/// Writes the planned files (specs, task list, script; creates the log
/// directory). Throws InputError naming the file that could not be written.
void writeSubmission(const Submission& s, const std::vector<PlannedJob>& jobs);

/// Runs `sbatch --parsable SCRIPT` (sbatch from PATH, or `sbatch` if given),
/// returns the array job id and records it in DIR/submitted.json. Throws
/// std::runtime_error with sbatch's exit status and stderr when it fails.
std::string submitToSlurm(Submission& s, const std::string& sbatch = "sbatch");

/// Absolute path of the running executable (/proc/self/exe), for the script.
std::filesystem::path currentExecutable();

/// `volstyle submit --slurm`: what the command line asked for.
struct SlurmSubmitRequest {
  bool enabled = false;             ///< --slurm
  bool dryRun = false;              ///< print the script and task list, write and submit nothing
  std::vector<std::string> jobs;    ///< the job spec files
  ParseOptions parse;               ///< --base, file checks, semantic hooks
  std::string slurmDir;             ///< submission directory (default ./volstyle-slurm/<name>-<stamp>-<hex>)
  std::string logDir;               ///< per-task logs (default SLURM_DIR/logs)
  std::string jobName;              ///< default: the first job's job_id
  std::string volstyle;             ///< binary on the nodes (default: this one)
  std::string sbatch = "sbatch";    ///< the sbatch command
  ArrayOptions array;               ///< partition, time, signal lead, requeues, ...
};

/// Validates every spec (nothing is submitted unless all are valid), plans
/// the array (a frame job: one task per frame), writes the submission and
/// runs sbatch; prints the array job id (or, dry run, the script and the task
/// list) on `out`. Returns the exit code: 0 submitted, 1 sbatch or the file
/// system failed, 2 an invalid spec or Slurm option, 3 a missing input.
int submitJobs(const SlurmSubmitRequest& request, std::ostream& out);

/// A fresh submission directory name: "<job name>-<UTC yyyymmddThhmmss>-<4 hex>".
std::string submissionDirName(const std::string& jobName);

}  // namespace volstyle::jobs::slurm
