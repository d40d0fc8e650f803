#pragma once
// Limits on untrusted JSON text before it is parsed.
//
// nlohmann::json parses deep documents iteratively, but serialising them
// (dump) and validating them (valijson) recurse once per level: a spec of
// 100000 nested arrays (200 KB) overflows the stack and kills the worker.
// Job specs, tickets and manifests nest a handful of levels; anything deeper
// than kMaxJsonDepth is refused before parsing, with where it happened.
//
// Strings (values and keys) are capped at kMaxJsonStringBytes for the same
// reason one level up: every string is matched, compared, quoted in messages
// and written into result.json, and the longest a spec needs is a path
// (PATH_MAX, 4096 bytes). The schema gives each string field its own,
// smaller maxLength (jobs/schema/job.schema.json); this cap holds for the
// fields and keys the schema does not know as well.

#include <cstddef>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

namespace volstyle::jobs {

inline constexpr int kMaxJsonDepth = 64;
inline constexpr std::size_t kMaxJsonStringBytes = 64 * 1024;

/// "nesting deeper than 64 levels at line L, column C" when `text` opens more
/// than `maxDepth` arrays/objects at once (string contents are skipped,
/// escapes honoured), or "a string longer than 65536 bytes at line L, column
/// C" when one string or key is longer than `maxStringBytes` (as written,
/// escapes counted); std::nullopt otherwise. Linear time, no allocation.
std::optional<std::string> jsonBeyondLimits(std::string_view text, int maxDepth = kMaxJsonDepth,
                                            std::size_t maxStringBytes = kMaxJsonStringBytes);

/// What jsonBeyondLimits allows, for a diagnostic's "expected".
std::string jsonLimitsText();

/// Parses `text` as nlohmann::json::parse does (throws json::exception; no
/// comments) and appends to `duplicates` the JSON pointer of every key that
/// repeats within its object. JSON readers keep one of them silently (nlohmann
/// the last), so volstyle refuses such a spec on every entry path: validate,
/// submit, run, and a file dropped into the spool (jobs/service/spool.cpp).
nlohmann::json parseJsonNotingDuplicates(std::string_view text, std::vector<std::string>& duplicates);

/// The first message of a duplicate-key refusal, for one-line errors.
std::string duplicateKeysText(const std::vector<std::string>& duplicates);

}  // namespace volstyle::jobs
