// Collecting what a spawned child writes: both pipes read to EOF through poll
// (so a chatty child cannot block on a full pipe while we wait on the other),
// then the child reaped. Used where volstyle runs other programs (sbatch) and
// by the tests that run daemons and clients.
#pragma once

#include <sys/types.h>

#include <string>

namespace volstyle::jobs {

struct ChildOutput {
  int status = -1;  ///< exit status, or 128+N when killed by signal N
  std::string out, err;
};

/// Reads `outFd` and `errFd` (the read ends of the child's stdout/stderr
/// pipes; the caller has closed the write ends) until both reach EOF, closes
/// them, and waits for `pid`.
ChildOutput collectChild(pid_t pid, int outFd, int errFd);

}  // namespace volstyle::jobs
