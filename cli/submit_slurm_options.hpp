#pragma once
// The Slurm options of `volstyle submit` (header-only so that every target
// compiling cli/commands_jobs.cpp gets them without a build change).

#include <string>

#include <CLI/CLI.hpp>

#include "jobs/farm/slurm_submit.hpp"

namespace volstyle::cli {

inline void addSlurmSubmitOptions(CLI::App* cmd, jobs::slurm::SlurmSubmitRequest& r) {
  const std::string g = "Slurm (with --slurm; see jobs/farm/README.md)";
  auto& o = r.array;
  cmd->add_flag("--slurm", r.enabled,
                "Submit one Slurm job array (sbatch) instead of using a spool: a task per job, or per frame of a "
                "frame job, each running `volstyle run`. Exit 2 ends a task FAILED; 1, 3, 4 requeue it "
                "(scontrol requeue) up to --max-requeues times")
      ->group(g);
  cmd->add_option("--slurm-dir", r.slurmDir,
                  "Submission directory, on a file system every node sees: resolved specs, task list, batch script, "
                  "logs (default: ./volstyle-slurm/<job name>-<UTC stamp>-<hex>)")
      ->group(g);
  cmd->add_option("--log-dir", r.logDir,
                  "Per-task logs <job name>_<array job id>_<task>.out (progress) and .err (log) (default: SLURM_DIR/logs)")
      ->group(g);
  cmd->add_option("--job-name,-J", r.jobName, "Slurm job name (default: the first job's job_id)")->group(g);
  cmd->add_option("--partition,-p", o.partition, "sbatch --partition")->group(g);
  cmd->add_option("--time,-t", o.timeLimit, "sbatch --time: MIN, HH:MM:SS, D-HH:MM, ...")->group(g);
  cmd->add_option("--signal-lead", o.signalLeadSeconds,
                  "Seconds before the time limit at which a task stops at an iteration boundary and requeues itself "
                  "(--signal=B:USR1@N; 0: off)")
      ->capture_default_str()
      ->group(g);
  cmd->add_option("--max-requeues", o.maxRequeues, "Requeues of a task that failed retryably (exit 1, 3, 4)")
      ->capture_default_str()
      ->group(g);
  cmd->add_option("--max-parallel", o.maxParallel, "At most this many tasks at once (--array=...%N; 0: no limit)")
      ->group(g);
  cmd->add_option("--cpus-per-task,-c", o.cpusPerTask, "sbatch --cpus-per-task")->group(g);
  cmd->add_option("--mem", o.mem, "sbatch --mem, e.g. 8G")->group(g);
  cmd->add_option("--gres", o.gres, "sbatch --gres, e.g. gpu:1")->group(g);
  cmd->add_option("--account,-A", o.account, "sbatch --account")->group(g);
  cmd->add_option("--qos", o.qos, "sbatch --qos")->group(g);
  cmd->add_option("--sbatch-option", o.extraDirectives,
                  "Any other sbatch option, one #SBATCH line each (repeatable): --sbatch-option=--constraint=vulkan")
      ->expected(1)
      ->multi_option_policy(CLI::MultiOptionPolicy::TakeAll)
      ->allow_extra_args(false)
      ->group(g);
  cmd->add_option("--volstyle", r.volstyle, "The volstyle binary the tasks run (default: this one, by absolute path)")
      ->group(g);
  cmd->add_option("--sbatch", r.sbatch, "The sbatch command")->capture_default_str()->group(g);
  cmd->add_flag("--dry-run", r.dryRun, "Print the batch script and the task list; write and submit nothing")->group(g);
}

}  // namespace volstyle::cli
