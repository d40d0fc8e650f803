#pragma once
// Path confinement: which files a job may read and where it may write.
//
// A spec is untrusted input that names files. Under a PathPolicy
//   * every INPUT path (volume, environment map, targets, weight images,
//     cameras from EXR headers, solve masks) must resolve to a path below one
//     of the input roots;
//   * the OUTPUT directory must resolve to a path strictly below one of the
//     output roots (strictly: its staging sibling "<parent>/.<name>.partial~..."
//     and the rename that publishes it must stay inside the root too), and
//     never below a forbidden root (the spool itself: a job must not write
//     tickets).
// "Resolve" means std::filesystem::weakly_canonical: the longest existing
// prefix goes through realpath (every symlink followed, ".." applied to the
// real directory), the rest is normalised lexically. The check runs on the
// resolved path, so neither ".." nor a symlink (to a file, or a directory
// component) can lead outside. The roots are canonicalised the same way.
//
// After a successful check the job runs on the RESOLVED paths (confineJobPaths
// returns a copy of the spec with them), so what is opened is what was
// checked. What is left: a user who can write inside a root can still swap a
// directory component for a symlink between the check and the open (a race
// of milliseconds); jobs/SECURITY.md says so.
//
// Errors are spec diagnostics (exit code 2, not retried) naming the JSON
// pointer of the field, the path as written, what it resolved to and the roots.

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "jobs/spec/spec.hpp"

namespace volstyle::jobs {

struct PathPolicy {
  bool enabled = false;                            ///< false: every path allowed (no checks)
  std::vector<std::filesystem::path> inputRoots;   ///< canonical; inputs must resolve below one
  std::vector<std::filesystem::path> outputRoots;  ///< canonical; outputs.directory must resolve strictly below one
  std::vector<std::filesystem::path> forbiddenOutputRoots;  ///< canonical; nothing may be written below these

  /// A policy from roots as given (relative ones against the current
  /// directory). Throws std::invalid_argument naming `option` and the root
  /// when a root does not exist or is not a directory.
  static PathPolicy fromRoots(const std::vector<std::filesystem::path>& inputRoots,
                              const std::vector<std::filesystem::path>& outputRoots,
                              const std::vector<std::filesystem::path>& forbiddenOutputRoots = {},
                              const std::string& inputOption = "--input-root",
                              const std::string& outputOption = "--output-root");
  /// One line for the worker's start-up log.
  std::string describe() const;
};

/// weakly_canonical of an absolute (or cwd-relative) path; never throws (a
/// path that cannot be resolved at all comes back lexically normalised).
std::filesystem::path resolvePath(const std::filesystem::path& path);
/// True if `resolved` is `root` or below it (component-wise, both canonical).
bool isWithin(const std::filesystem::path& resolved, const std::filesystem::path& root);

/// True if `path` may be read under `policy`; `why` gets the reason if not.
bool inputAllowed(const std::filesystem::path& path, const PathPolicy& policy, std::string* why = nullptr);
/// True if `dir` may be an output directory under `policy`.
bool outputAllowed(const std::filesystem::path& dir, const PathPolicy& policy, std::string* why = nullptr);

struct ConfinedJob {
  std::optional<JobSpec> spec;       ///< the spec with every path resolved; set iff errors is empty
  std::vector<Diagnostic> errors;    ///< one per offending field
};

/// Check every path of a resolved spec; `displayName` prefixes diagnostics.
ConfinedJob confineJobPaths(const JobSpec& spec, const PathPolicy& policy, const std::string& displayName);

/// The same hooks, but any that would read a file outside the input roots
/// answers "cannot tell" (std::nullopt / an error) without opening it:
/// validation reads image and volume headers, and it must not read what the
/// job may not.
SemanticHooks confineHooks(SemanticHooks hooks, const PathPolicy& policy);

}  // namespace volstyle::jobs
