#include "jobs/service/durable_fs.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <ctime>
#include <fstream>
#include <random>
#include <sstream>
#include <system_error>

#include <fmt/format.h>

namespace volstyle::jobs::durable {

namespace {

[[noreturn]] void throwErrno(int err, const std::string& what, const fs::path& path) {
  throw std::system_error(err, std::generic_category(), fmt::format("{} {}", what, path.string()));
}

class Fd {
 public:
  explicit Fd(int fd) : fd_(fd) {}
  ~Fd() {
    if (fd_ >= 0) ::close(fd_);
  }
  Fd(const Fd&) = delete;
  Fd& operator=(const Fd&) = delete;
  int get() const { return fd_; }
  int release() {
    int f = fd_;
    fd_ = -1;
    return f;
  }

 private:
  int fd_;
};

}  // namespace

void syncPath(const fs::path& path) {
  Fd fd(::open(path.c_str(), O_RDONLY | O_CLOEXEC));
  if (fd.get() < 0) throwErrno(errno, "cannot open for fsync", path);
  if (::fsync(fd.get()) != 0 && errno != EINVAL && errno != EROFS)
    throwErrno(errno, "fsync failed for", path);
}

void syncParent(const fs::path& path) {
  fs::path parent = path.parent_path();
  if (parent.empty()) parent = ".";
  syncPath(parent);
}

void syncTree(const fs::path& dir) {
  for (auto it = fs::recursive_directory_iterator(dir); it != fs::recursive_directory_iterator(); ++it) {
    const auto st = it->symlink_status();
    if (fs::is_regular_file(st) || fs::is_directory(st)) syncPath(it->path());
  }
  syncPath(dir);
}

void writeFileAtomic(const fs::path& target, std::string_view content) {
  const fs::path tmp = target.parent_path() / fmt::format(".{}.tmp-{}-{}", target.filename().string(), ::getpid(), randomHex(6));
  {
    Fd fd(::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644));
    if (fd.get() < 0) throwErrno(errno, "cannot create", tmp);
    const char* p = content.data();
    std::size_t left = content.size();
    while (left > 0) {
      const ssize_t n = ::write(fd.get(), p, left);
      if (n < 0) {
        if (errno == EINTR) continue;
        const int err = errno;
        ::unlink(tmp.c_str());
        throwErrno(err, "cannot write", tmp);
      }
      p += n;
      left -= static_cast<std::size_t>(n);
    }
    if (::fsync(fd.get()) != 0) {
      const int err = errno;
      ::unlink(tmp.c_str());
      throwErrno(err, "fsync failed for", tmp);
    }
    if (::close(fd.release()) != 0) {
      const int err = errno;
      ::unlink(tmp.c_str());
      throwErrno(err, "close failed for", tmp);
    }
  }
  if (::rename(tmp.c_str(), target.c_str()) != 0) {
    const int err = errno;
    ::unlink(tmp.c_str());
    throwErrno(err, "cannot rename into place", target);
  }
  syncParent(target);
}

std::optional<std::string> readFile(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return std::nullopt;
  std::ostringstream ss;
  ss << in.rdbuf();
  if (in.bad()) return std::nullopt;
  return std::move(ss).str();
}

int renameErrno(const fs::path& from, const fs::path& to) noexcept {
  return ::rename(from.c_str(), to.c_str()) == 0 ? 0 : errno;
}

int renameConfirmed(const fs::path& from, const fs::path& to) noexcept {
  const int err = renameErrno(from, to);
  if (err != ENOENT) return err;
  std::error_code ec1, ec2;
  const bool toExists = fs::exists(fs::symlink_status(to, ec1));
  const bool fromExists = fs::exists(fs::symlink_status(from, ec2));
  return toExists && !fromExists ? 0 : err;
}

int touchNow(const fs::path& path) noexcept {
  if (::utimensat(AT_FDCWD, path.c_str(), nullptr, 0) == 0) return 0;
  return errno;
}

std::optional<fs::file_time_type> mtime(const fs::path& path) noexcept {
  std::error_code ec;
  auto t = fs::last_write_time(path, ec);
  if (ec) return std::nullopt;
  return t;
}

bool removeAllQuiet(const fs::path& path) noexcept {
  std::error_code ec;
  fs::remove_all(path, ec);
  return !ec;
}

std::string hostName() {
  char buf[256] = {};
  if (::gethostname(buf, sizeof buf - 1) != 0) return "unknown-host";
  std::string out;
  for (const char* p = buf; *p; ++p) {
    const char c = *p;
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '.' || c == '-';
    out.push_back(ok ? c : '-');
  }
  return out.empty() ? "unknown-host" : out;
}

std::string randomHex(int nibbles) {
  static thread_local std::mt19937_64 rng([] {
    std::random_device rd;
    return (static_cast<std::uint64_t>(rd()) << 32) ^ rd() ^
           static_cast<std::uint64_t>(std::chrono::steady_clock::now().time_since_epoch().count()) ^
           (static_cast<std::uint64_t>(::getpid()) << 16);
  }());
  static const char* digits = "0123456789abcdef";
  std::string s;
  s.reserve(static_cast<std::size_t>(nibbles));
  for (int i = 0; i < nibbles; ++i) s.push_back(digits[rng() & 15u]);
  return s;
}

namespace {
std::tm utcTm(std::chrono::system_clock::time_point t, int& millis) {
  const auto ms = std::chrono::duration_cast<std::chrono::milliseconds>(t.time_since_epoch()).count();
  std::time_t secs = static_cast<std::time_t>(ms / 1000);
  millis = static_cast<int>(ms % 1000);
  if (millis < 0) {
    millis += 1000;
    --secs;
  }
  std::tm tm{};
  ::gmtime_r(&secs, &tm);
  return tm;
}
}  // namespace

std::string isoTimeUtc(std::chrono::system_clock::time_point t) {
  int millis = 0;
  const std::tm tm = utcTm(t, millis);
  return fmt::format("{:04}-{:02}-{:02}T{:02}:{:02}:{:02}.{:03}Z", tm.tm_year + 1900, tm.tm_mon + 1, tm.tm_mday, tm.tm_hour,
                     tm.tm_min, tm.tm_sec, millis);
}

std::string compactTimeUtc(std::chrono::system_clock::time_point t) {
  int millis = 0;
  const std::tm tm = utcTm(t, millis);
  return fmt::format("{:04}{:02}{:02}T{:02}{:02}{:02}{:03}Z", tm.tm_year + 1900, tm.tm_mon + 1, tm.tm_mday, tm.tm_hour, tm.tm_min,
                     tm.tm_sec, millis);
}

std::optional<std::chrono::system_clock::time_point> parseIsoTimeUtc(std::string_view text) {
  int y, mo, d, h, mi, s, ms = 0;
  const std::string str(text);
  if (std::sscanf(str.c_str(), "%4d-%2d-%2dT%2d:%2d:%2d.%3dZ", &y, &mo, &d, &h, &mi, &s, &ms) < 6) return std::nullopt;
  std::tm tm{};
  tm.tm_year = y - 1900;
  tm.tm_mon = mo - 1;
  tm.tm_mday = d;
  tm.tm_hour = h;
  tm.tm_min = mi;
  tm.tm_sec = s;
  const std::time_t secs = ::timegm(&tm);
  if (secs == static_cast<std::time_t>(-1)) return std::nullopt;
  return std::chrono::system_clock::from_time_t(secs) + std::chrono::milliseconds(ms);
}

}  // namespace volstyle::jobs::durable
