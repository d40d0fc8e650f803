#pragma once
// A note a dying worker leaves in the claim it was running.
//
// A ticket that crashes what it runs (a parser bug, a driver fault) kills the
// `serve` worker; after the lease another worker recovers the claim, runs it,
// dies too, and so on through every attempt and every worker of the farm
// (16 workers lost in one run of the hostile corpus before the std::regex
// stack overflow was fixed). So while a worker runs a ticket, a handler for
// the fatal signals (SIGSEGV, SIGBUS, SIGFPE, SIGILL, SIGABRT) writes
// "signal 11 (SIGSEGV)" into the claim's crash note, then lets the signal
// kill the process as before. The recoverer (Spool::recoverEntry) fails a
// claim with a crash note at once, naming the signal, instead of retrying it.
//
// The handler runs on an alternate signal stack of the thread that installed
// it (the worker loop, where specs are parsed), so a stack overflow there
// still leaves the note; a crash on another thread leaves it too unless that
// thread's own stack overflowed. SIGKILL (the OOM killer) leaves none: those
// claims are retried after the lease as before.
#include <filesystem>
#include <optional>
#include <string>

namespace volstyle::jobs {

inline constexpr const char* kCrashNoteFile = "crashed";

/// Installs the fatal-signal handlers and this thread's alternate stack (once per process).
void installCrashNoteHandlers();

/// While armed, a fatal signal writes its note to `file` (copied; paths
/// beyond PATH_MAX are not armed). Disarm when the ticket leaves this worker.
void armCrashNote(const std::filesystem::path& file);
void disarmCrashNote();

/// The note's text ("signal 11 (SIGSEGV)"), or nullopt when there is none.
std::optional<std::string> readCrashNote(const std::filesystem::path& file);

}  // namespace volstyle::jobs
