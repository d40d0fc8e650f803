#include "jobs/spec/json_limits.hpp"

#include <set>

#include <fmt/format.h>

#include "jobs/spec/schema_validation.hpp"

namespace volstyle::jobs {

std::optional<std::string> jsonBeyondLimits(std::string_view text, int maxDepth, std::size_t maxStringBytes) {
  int depth = 0;
  bool inString = false, escaped = false;
  std::size_t line = 1, column = 0;
  std::size_t stringStart = 0, stringLine = 0, stringColumn = 0;
  for (std::size_t i = 0; i < text.size(); ++i) {
    const char c = text[i];
    ++column;
    if (c == '\n') {
      ++line;
      column = 0;
    }
    if (inString) {
      if (escaped) escaped = false;
      else if (c == '\\') escaped = true;
      else if (c == '"') inString = false;
      if (inString && i - stringStart > maxStringBytes)
        return fmt::format("a string longer than {} bytes at line {}, column {}", maxStringBytes, stringLine,
                           stringColumn);
      continue;
    }
    if (c == '"') {
      inString = true;
      stringStart = i;
      stringLine = line;
      stringColumn = column;
    } else if (c == '[' || c == '{') {
      if (++depth > maxDepth)
        return fmt::format("nesting deeper than {} levels at line {}, column {}", maxDepth, line, column);
    } else if (c == ']' || c == '}') {
      if (depth > 0) --depth;
    }
  }
  return std::nullopt;
}

std::string jsonLimitsText() {
  return fmt::format("at most {} nested arrays/objects and strings of at most {} bytes", kMaxJsonDepth,
                     kMaxJsonStringBytes);
}

namespace {

struct OpenValue {
  bool isArray = false;
  std::size_t index = 0;
  std::string key;
  std::set<std::string> keys;
};

std::string pointerOf(const std::vector<OpenValue>& stack) {
  std::string out;
  for (const auto& f : stack) out += "/" + (f.isArray ? std::to_string(f.index) : detail::jsonPointerEscape(f.key));
  return out;
}

// Keys per open object, without building a document: nlohmann 3.11's DOM
// parser with a callback scans the parent container at every object's end
// (to drop discarded values), which made a spec of 100 000 views quadratic
// (~27 s before its memory estimate could refuse it); this handler is linear.
struct DuplicateKeySax {
  std::vector<OpenValue> stack;
  std::vector<std::string>& duplicates;

  void afterValue() {
    if (!stack.empty() && stack.back().isArray) ++stack.back().index;
  }
  bool null() { return afterValue(), true; }
  bool boolean(bool) { return afterValue(), true; }
  bool number_integer(nlohmann::json::number_integer_t) { return afterValue(), true; }
  bool number_unsigned(nlohmann::json::number_unsigned_t) { return afterValue(), true; }
  bool number_float(nlohmann::json::number_float_t, const std::string&) { return afterValue(), true; }
  bool string(std::string&) { return afterValue(), true; }
  bool binary(nlohmann::json::binary_t&) { return afterValue(), true; }
  bool start_object(std::size_t) { return stack.push_back(OpenValue{false, 0, {}, {}}), true; }
  bool key(std::string& k) {
    auto& f = stack.back();
    f.key = k;
    if (!f.keys.insert(k).second) duplicates.push_back(pointerOf(stack));
    return true;
  }
  bool end_object() {
    stack.pop_back();
    afterValue();
    return true;
  }
  bool start_array(std::size_t) { return stack.push_back(OpenValue{true, 0, {}, {}}), true; }
  bool end_array() {
    stack.pop_back();
    afterValue();
    return true;
  }
  bool parse_error(std::size_t, const std::string&, const nlohmann::detail::exception&) { return false; }
};

}  // namespace

nlohmann::json parseJsonNotingDuplicates(std::string_view text, std::vector<std::string>& duplicates) {
  using json = nlohmann::json;
  // The document first: it throws json::exception on a syntax error (and on
  // numbers like 1e400), as callers expect; then the keys, in a second linear pass.
  json doc = json::parse(text.begin(), text.end(), nullptr, /*allow_exceptions=*/true, /*ignore_comments=*/false);
  DuplicateKeySax sax{{}, duplicates};
  json::sax_parse(text.begin(), text.end(), &sax, json::input_format_t::json, /*strict=*/true, /*ignore_comments=*/false);
  return doc;
}

std::string duplicateKeysText(const std::vector<std::string>& duplicates) {
  std::string out = "duplicate field";
  if (duplicates.size() > 1) out += "s";
  for (std::size_t i = 0; i < duplicates.size() && i < 5; ++i) out += (i ? ", " : " ") + duplicates[i];
  if (duplicates.size() > 5) out += fmt::format(" and {} more", duplicates.size() - 5);
  return out + ": each appears more than once in its object (remove one; JSON readers keep only one)";
}

}  // namespace volstyle::jobs
