#pragma once
// JSON Schema (draft-07) validation with valijson, turned into errors a TD can
// act on: each issue has the JSON pointer of the offending field, what the
// schema expected there and what was found.
//
// valijson reports every failed constraint plus "wrapper" errors for each
// enclosing object/array; for a oneOf it reports the errors of *all* branches.
// This module keeps the leaf errors, describes the expectation from the schema
// node at the error's location, and for a failed oneOf picks the branch the
// value was most likely meant to be (by JSON type, then by matching field
// names) and reports only that branch's errors.

#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

namespace volstyle::jobs::detail {

struct SchemaIssue {
  std::string pointer;   ///< RFC 6901 pointer into the instance ("" = root)
  std::string expected;  ///< what the schema wants there
  std::string found;     ///< what the instance has there ("nothing" if absent)
  std::string message;   ///< full human text, e.g. "expected number > 0, found number 0"
};

class SchemaValidator {
 public:
  /// `schema` must be a draft-07 schema whose $refs are local ("#/definitions/...").
  explicit SchemaValidator(nlohmann::json schema);
  ~SchemaValidator();
  SchemaValidator(const SchemaValidator&) = delete;
  SchemaValidator& operator=(const SchemaValidator&) = delete;

  /// All issues of `instance`, sorted by pointer; empty if it validates.
  std::vector<SchemaIssue> validate(const nlohmann::json& instance) const;
  /// Plain valijson verdict (no post-processing), used by tests.
  bool accepts(const nlohmann::json& instance) const;

  const nlohmann::json& schema() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// The embedded job and result schemas (parsed once, thread-safe).
const SchemaValidator& jobSchemaValidator();
const SchemaValidator& resultSchemaValidator();

std::string jsonPointerEscape(std::string_view token);
/// "number 0", "string \"abc\"", "array [1, 2]", "object {a, b}", ...
std::string describeValue(const nlohmann::json& value);
/// Levenshtein distance, for "did you mean" suggestions.
std::size_t editDistance(std::string_view a, std::string_view b);

}  // namespace volstyle::jobs::detail
