#pragma once
// Limits on untrusted JSON text before it is parsed.
//
// nlohmann::json parses deep documents iteratively, but serialising them
// (dump) and validating them (valijson) recurse once per level: a spec of
// 100000 nested arrays (200 KB) overflows the stack and kills the worker.
// Job specs, tickets and manifests nest a handful of levels; anything deeper
// than kMaxJsonDepth is refused before parsing, with where it happened.

#include <optional>
#include <string>
#include <string_view>

namespace volstyle::jobs {

inline constexpr int kMaxJsonDepth = 64;

/// "nesting deeper than 64 levels at line L, column C" when `text` opens more
/// than `maxDepth` arrays/objects at once (string contents are skipped,
/// escapes honoured); std::nullopt otherwise. Linear time, no allocation.
std::optional<std::string> excessiveJsonNesting(std::string_view text, int maxDepth = kMaxJsonDepth);

}  // namespace volstyle::jobs
