// Errors that carry where they came from. The CLI and the job runner map each
// kind to a farm exit code (jobs/exit_codes.hpp).
#pragma once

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

// A setting that cannot work (bad camera, zero resolution, ...). what() names the setting.
class SettingError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

}  // namespace volstyle
