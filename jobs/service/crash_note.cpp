#include "jobs/service/crash_note.hpp"

#include <fcntl.h>
#include <signal.h>
#include <unistd.h>

#include <array>
#include <atomic>
#include <climits>
#include <cstring>
#include <fstream>
#include <mutex>
#include <vector>

namespace volstyle::jobs {

namespace {

constexpr std::array<int, 5> kFatalSignals{SIGSEGV, SIGBUS, SIGFPE, SIGILL, SIGABRT};

// The armed path, written by the worker thread, read by the handler. Two
// buffers so that arming never rewrites the one a handler may be reading.
char gPaths[2][PATH_MAX];
std::atomic<int> gArmed{-1};  // index into gPaths, -1 = disarmed

const char* signalName(int sig) {
  switch (sig) {
    case SIGSEGV: return "SIGSEGV";
    case SIGBUS: return "SIGBUS";
    case SIGFPE: return "SIGFPE";
    case SIGILL: return "SIGILL";
    case SIGABRT: return "SIGABRT";
    default: return "signal";
  }
}

// Async-signal-safe: open/write/close, no allocation, no stdio.
void onFatalSignal(int sig) {
  const int armed = gArmed.load();
  if (armed >= 0) {
    char text[64] = "signal ";
    std::size_t n = std::strlen(text);
    char digits[12];
    int d = 0;
    for (int v = sig; v > 0 && d < 11; v /= 10) digits[d++] = char('0' + v % 10);
    while (d > 0) text[n++] = digits[--d];
    const char* name = signalName(sig);
    text[n++] = ' ';
    text[n++] = '(';
    for (const char* c = name; *c && n < sizeof text - 3; ++c) text[n++] = *c;
    text[n++] = ')';
    text[n++] = '\n';
    const int fd = ::open(gPaths[armed], O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
    if (fd >= 0) {
      [[maybe_unused]] const ssize_t w = ::write(fd, text, n);
      ::fsync(fd);
      ::close(fd);
    }
  }
  // Die of the same signal, as without the handler (exit status, core dump).
  ::signal(sig, SIG_DFL);
  ::raise(sig);
}

}  // namespace

void installCrashNoteHandlers() {
  static std::once_flag once;
  std::call_once(once, [] {
    // Large enough for the handler above; the thread's own stack may be exhausted.
    static std::vector<char> altStack(std::max<std::size_t>(SIGSTKSZ, 64 * 1024));
    stack_t ss{};
    ss.ss_sp = altStack.data();
    ss.ss_size = altStack.size();
    ::sigaltstack(&ss, nullptr);
    struct sigaction sa {};
    sa.sa_handler = onFatalSignal;
    sigemptyset(&sa.sa_mask);
    sa.sa_flags = SA_ONSTACK | SA_RESETHAND;
    for (int sig : kFatalSignals) ::sigaction(sig, &sa, nullptr);
  });
}

void armCrashNote(const std::filesystem::path& file) {
  const std::string s = file.string();
  if (s.size() >= PATH_MAX) return disarmCrashNote();
  const int next = gArmed.load() == 0 ? 1 : 0;
  std::memcpy(gPaths[next], s.c_str(), s.size() + 1);
  gArmed.store(next);
}

void disarmCrashNote() { gArmed.store(-1); }

std::optional<std::string> readCrashNote(const std::filesystem::path& file) {
  std::ifstream in(file);
  if (!in) return std::nullopt;
  std::string line;
  std::getline(in, line);
  if (line.size() > 64) line.resize(64);
  return line.empty() ? std::string("a fatal signal") : line;
}

}  // namespace volstyle::jobs
