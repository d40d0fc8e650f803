#pragma once
// Process exit codes of `volstyle run`, `validate`, `submit` (and the exit code
// recorded in every result manifest). Farm managers key retry policy on them:
//
//   0 done           the job finished and its outputs are published
//   1 failure        any other failure (crash, I/O error, outputs not writable,
//                    interrupted, over the wall-clock limit): retry
//   2 invalid_spec   the job spec is wrong: do NOT retry, fix the spec
//   3 missing_input  an input file is missing or unreadable: retry later
//   4 no_device      no usable GPU / Vulkan device (and no CPU fallback allowed),
//                    or the device failed the job (lost, out of memory): retry
//                    on another node

#include <string_view>

namespace volstyle::jobs {

enum class ExitCode : int {
  Done = 0,
  Failure = 1,
  InvalidSpec = 2,
  MissingInput = 3,
  NoDevice = 4,
};

constexpr int toInt(ExitCode c) { return static_cast<int>(c); }

/// Stable machine name of an exit code ("done", "failure", "invalid_spec",
/// "missing_input", "no_device"); codes outside 0..4 map to "failure".
constexpr std::string_view exitCodeName(int code) {
  switch (code) {
    case 0: return "done";
    case 2: return "invalid_spec";
    case 3: return "missing_input";
    case 4: return "no_device";
    default: return "failure";
  }
}
constexpr std::string_view exitCodeName(ExitCode code) { return exitCodeName(toInt(code)); }

/// One-line meaning, for --help texts and logs.
constexpr std::string_view exitCodeDescription(int code) {
  switch (code) {
    case 0: return "done: the job finished and its outputs are published";
    case 2: return "invalid spec: fix the job spec, do not retry";
    case 3: return "missing input: an input file is missing or unreadable; retry later";
    case 4: return "no usable device (no GPU matched and CPU fallback is off), or the device was lost / ran out of memory; retry on another node";
    default: return "other failure (crash, I/O error, interrupted); retry";
  }
}

/// Whether a farm manager (or the spool) should retry a job that exited so.
constexpr bool isRetryable(int code) { return code != 0 && code != 2; }

/// The exit-code table as printed in --help footers.
inline constexpr std::string_view kExitCodeHelp =
    "Exit codes:\n"
    "  0  done: finished, outputs published\n"
    "  1  other failure (crash, I/O error, interrupted): retry\n"
    "  2  invalid spec: fix the spec, do not retry\n"
    "  3  missing input file: retry later\n"
    "  4  no usable device, or device lost / out of device memory: retry on another node\n";

}  // namespace volstyle::jobs
