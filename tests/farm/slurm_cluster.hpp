#pragma once
// A real one-node Slurm cluster on localhost for tests: munged, slurmctld and
// slurmd started as root from Debian's slurm-wlm and munge packages, with
// every file (munge key and socket, slurm.conf, state, spool, logs) in a
// temporary directory and free TCP ports. The destructor cancels what is
// left and stops the three daemons (by the pids they wrote), also when the
// test failed half-way.

#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <vector>

namespace volstyle::testing {

/// Result of a command run by the tests: exit status (128+N for signal N) and output.
struct CommandResult {
  int status = -1;
  std::string out, err;
};

/// Runs `argv` (argv[0] from PATH) with `env` added to this process' environment.
CommandResult runCommand(const std::vector<std::string>& argv, const std::map<std::string, std::string>& env = {});

/// runCommand with stdout and stderr appended to `outputFile` instead of
/// captured (empty: captured): for programs that start daemons.
CommandResult runCommandTo(const std::vector<std::string>& argv, const std::map<std::string, std::string>& env,
                           const std::filesystem::path& outputFile);

/// Where a program is ("slurmctld" is in /usr/sbin, often not on PATH); empty if absent.
std::filesystem::path findProgram(const std::string& name);

/// One array task as `scontrol show job -o` reports it.
struct TaskState {
  std::string arrayTaskId;  ///< "3", or a range "3-7" for tasks still pending together
  std::string state;        ///< COMPLETED, FAILED, CANCELLED, PENDING, RUNNING, ...
  std::string exitCode;     ///< "2:0" (exit status : signal)
  int restarts = 0;
  std::string reason;
};

class SlurmCluster {
 public:
  /// Why the cluster cannot exist here (a missing program); nullopt if it can.
  static std::optional<std::string> missingPackages();

  /// Starts the daemons in a fresh directory under `parent`; throws
  /// std::runtime_error with the daemons' log tails when they do not come up.
  explicit SlurmCluster(const std::filesystem::path& parent);
  ~SlurmCluster();
  SlurmCluster(const SlurmCluster&) = delete;
  SlurmCluster& operator=(const SlurmCluster&) = delete;

  /// Environment for client commands (SLURM_CONF).
  std::map<std::string, std::string> env() const { return {{"SLURM_CONF", conf_.string()}}; }
  CommandResult client(std::vector<std::string> argv) const { return runCommand(argv, env()); }

  /// Every task of an array job (one record per task once it has started).
  std::vector<TaskState> tasks(const std::string& arrayJobId) const;

  /// The last `lines` lines of every daemon log, for failure messages.
  std::string logTails(int lines = 25) const;

  const std::filesystem::path& dir() const { return dir_; }
  const std::string& nodeName() const { return node_; }

 private:
  void stop() noexcept;
  std::filesystem::path dir_, conf_;
  std::string node_;
  std::vector<std::filesystem::path> pidFiles_;  // in start order; stopped in reverse
};

}  // namespace volstyle::testing
