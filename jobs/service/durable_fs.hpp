#pragma once
// Durable file-system primitives used by the spool and by result publication.
//
// Everything the spool guarantees is built from three operations only:
// write-to-temporary + fsync, rename(2) (atomic on one file system, also over
// NFS), and fsync of the parent directory after a rename. There is no flock
// and no O_EXCL anywhere (both are unreliable on NFS).

#include <chrono>
#include <filesystem>
#include <optional>
#include <string>
#include <string_view>

namespace volstyle::jobs::durable {

namespace fs = std::filesystem;

/// fsync an open-able regular file or directory; throws std::system_error.
void syncPath(const fs::path& path);
/// fsync the directory containing `path` (after a rename or create in it).
void syncParent(const fs::path& path);
/// fsync every regular file and directory below `dir`, then `dir` itself.
void syncTree(const fs::path& dir);

/// Write `content` to `target` atomically: write a sibling temporary file,
/// fsync it, rename it over `target`, fsync the directory. Readers see the
/// old content or the new content, never a partial file.
void writeFileAtomic(const fs::path& target, std::string_view content);

/// Read a whole file; std::nullopt if it cannot be opened.
std::optional<std::string> readFile(const fs::path& path);

/// rename(2) that reports errno instead of throwing: 0 on success.
int renameErrno(const fs::path& from, const fs::path& to) noexcept;

/// renameErrno, but an ENOENT is taken as success when `to` now exists and
/// `from` does not: over NFS a retransmitted RENAME whose first reply was lost
/// reports ENOENT although it succeeded. Only use it where `to` is a name no
/// one else would create (names carrying the caller's identity).
int renameConfirmed(const fs::path& from, const fs::path& to) noexcept;

/// Set the modification time of `path` to "now" as the file system sees it
/// (UTIME_NOW; on NFS the server's clock). Returns errno, 0 on success.
int touchNow(const fs::path& path) noexcept;

/// Modification time of `path`, std::nullopt if it does not exist.
std::optional<fs::file_time_type> mtime(const fs::path& path) noexcept;

/// remove_all that never throws; returns false if something was left.
bool removeAllQuiet(const fs::path& path) noexcept;

/// Host name (gethostname), sanitised to [A-Za-z0-9.-].
std::string hostName();

/// Random lowercase hex string with `nibbles` characters.
std::string randomHex(int nibbles);

/// UTC timestamp, ISO 8601 with milliseconds: 2024-12-12T19:01:03.123Z.
std::string isoTimeUtc(std::chrono::system_clock::time_point t);
/// Compact UTC stamp usable in file names: 20241212T190103123Z.
std::string compactTimeUtc(std::chrono::system_clock::time_point t);
/// Parse isoTimeUtc's format; std::nullopt on failure.
std::optional<std::chrono::system_clock::time_point> parseIsoTimeUtc(std::string_view text);

}  // namespace volstyle::jobs::durable
