// Errors that carry where they came from. The CLI and the job runner map each
// kind to a farm exit code (jobs/service/exit_codes.hpp).
#pragma once

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <stdexcept>
#include <string>

namespace volstyle {

// An input file that is missing, unreadable, corrupt or of the wrong kind.
// what() is one line: "<file>: <problem>".
class InputError : public std::runtime_error {
 public:
  InputError(const std::filesystem::path& file, const std::string& problem)
      : std::runtime_error(file.string() + ": " + problem), file_(file), problem_(problem) {}
  const std::filesystem::path& file() const { return file_; }
  const std::string& problem() const { return problem_; }

 private:
  std::filesystem::path file_;
  std::string problem_;
};

// An output file that cannot be written (disk full, quota, permissions, a
// vanished directory). Not the job's fault and not its inputs': the runner
// reports it as exit 1 (retry, maybe elsewhere), never as a missing input.
// what() is one line: "<file>: <problem>".
class OutputError : public std::runtime_error {
 public:
  OutputError(const std::filesystem::path& file, const std::string& problem)
      : std::runtime_error(file.string() + ": " + problem), file_(file) {}
  const std::filesystem::path& file() const { return file_; }

 private:
  std::filesystem::path file_;
};

// A stop was requested (SIGTERM, the wall-clock limit) and the device work
// in progress was cut at a submission boundary (vk::Context::setStopFlag).
// The job runner treats it as its own stop points: nothing is published.
class Interrupted : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// The system's reason for a failed write, when errno holds one that a farm
// admin acts on (OIIO's and OpenVDB's messages often lack it: "cannot write
// EXR ()" on a full disk): " (No space left on device)"; "" otherwise.
inline std::string writeErrnoText() {
  const int e = errno;
  if (e == ENOSPC || e == EDQUOT || e == EFBIG || e == EACCES || e == EROFS || e == EIO || e == ENOENT)
    return std::string(" (") + std::strerror(e) + ")";
  return {};
}

// A setting that cannot work (bad camera, zero resolution, ...). what() names the setting.
class SettingError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

}  // namespace volstyle
