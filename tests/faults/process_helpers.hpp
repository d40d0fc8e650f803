#pragma once
// Child processes for the fault and soak tests: the real `volstyle` binary run
// through /bin/sh (so a test can redirect its output and set its environment),
// started with fork + exec (the command line is built before fork: the child
// only calls async-signal-safe functions), plus /proc readings of a live worker.

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>

namespace volstyle::faults_test {

inline const std::string kCli = VOLSTYLE_CLI;

// Start `sh -c "exec <command>"`; returns the child's pid (the volstyle process itself).
inline pid_t spawnShell(const std::string& command) {
  const std::string script = "exec " + command;
  const pid_t pid = ::fork();
  if (pid == 0) {
    ::execl("/bin/sh", "sh", "-c", script.c_str(), static_cast<char*>(nullptr));
    ::_exit(127);
  }
  return pid;
}

// Exit code of a finished child: its status, 128 + signal when killed, -1 on error.
inline int waitExit(pid_t pid) {
  int status = 0;
  if (::waitpid(pid, &status, 0) != pid) return -1;
  if (WIFEXITED(status)) return WEXITSTATUS(status);
  if (WIFSIGNALED(status)) return 128 + WTERMSIG(status);
  return -1;
}

// Run a shell command to completion; its exit code.
inline int runShell(const std::string& command) { return waitExit(spawnShell(command)); }

inline std::string readFile(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// Open file descriptors of a live process (entries of /proc/PID/fd).
inline long openFds(pid_t pid) {
  std::error_code ec;
  long n = 0;
  for (auto it = std::filesystem::directory_iterator("/proc/" + std::to_string(pid) + "/fd", ec);
       !ec && it != std::filesystem::directory_iterator(); it.increment(ec))
    ++n;
  return ec ? -1 : n;
}

// Resident set size of a live process in KiB (VmRSS of /proc/PID/status), -1 if gone.
inline long rssKiB(pid_t pid) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/status");
  std::string key;
  while (in >> key) {
    if (key == "VmRSS:") {
      long kb = -1;
      in >> kb;
      return kb;
    }
    std::string rest;
    std::getline(in, rest);
  }
  return -1;
}

// A fresh directory under the temp dir, removed by the destructor unless the
// test failed (then it is kept and its path printed, for the post-mortem).
class ScratchDir {
 public:
  explicit ScratchDir(const std::string& tag)
      : path_(std::filesystem::temp_directory_path() / ("volstyle_" + tag + "_" + std::to_string(::getpid()))) {
    std::filesystem::remove_all(path_);
    std::filesystem::create_directories(path_);
  }
  ~ScratchDir() {
    if (keep_) return;
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  void keep() { keep_ = true; }
  const std::filesystem::path& path() const { return path_; }
  std::filesystem::path operator/(const std::string& p) const { return path_ / p; }

 private:
  std::filesystem::path path_;
  bool keep_ = false;
};

}  // namespace volstyle::faults_test
