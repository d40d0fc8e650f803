#include "jobs/json_limits.hpp"

#include <fmt/format.h>

namespace volstyle::jobs {

std::optional<std::string> excessiveJsonNesting(std::string_view text, int maxDepth) {
  int depth = 0;
  bool inString = false, escaped = false;
  size_t line = 1, column = 0;
  for (const char c : text) {
    ++column;
    if (c == '\n') {
      ++line;
      column = 0;
    }
    if (inString) {
      if (escaped) escaped = false;
      else if (c == '\\') escaped = true;
      else if (c == '"') inString = false;
      continue;
    }
    if (c == '"') inString = true;
    else if (c == '[' || c == '{') {
      if (++depth > maxDepth)
        return fmt::format("nesting deeper than {} levels at line {}, column {}", maxDepth, line, column);
    } else if (c == ']' || c == '}') {
      if (depth > 0) --depth;
    }
  }
  return std::nullopt;
}

}  // namespace volstyle::jobs
