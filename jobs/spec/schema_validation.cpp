#include "jobs/spec/schema_validation.hpp"

#include <algorithm>
#include <map>
#include <mutex>
#include <set>
#include <stdexcept>

#include <fmt/format.h>
#include <re2/re2.h>
#include <valijson/adapters/nlohmann_json_adapter.hpp>
#include <valijson/constraint_builder.hpp>
#include <valijson/constraints/concrete_constraints.hpp>
#include <valijson/schema.hpp>
#include <valijson/schema_parser.hpp>
#include <valijson/validation_results.hpp>
#include <valijson/validator.hpp>

#include "jobs/spec/schema_embedded.hpp"

namespace volstyle::jobs::detail {

using nlohmann::json;

namespace {

using Tokens = std::vector<std::string>;

std::string pointerOf(const Tokens& tokens) {
  std::string out;
  for (const auto& t : tokens) out += "/" + jsonPointerEscape(t);
  return out;
}

bool isPrefix(const Tokens& prefix, const Tokens& tokens) {
  return prefix.size() <= tokens.size() && std::equal(prefix.begin(), prefix.end(), tokens.begin());
}

// valijson context: {"<root>", "[views]", "[1]", "[target]"}.
Tokens tokensOf(const std::vector<std::string>& context) {
  Tokens out;
  for (std::size_t i = 1; i < context.size(); ++i) {
    std::string t = context[i];
    if (t.size() >= 2 && t.front() == '[' && t.back() == ']') t = t.substr(1, t.size() - 2);
    out.push_back(std::move(t));
  }
  return out;
}

const json* instanceAt(const json& root, const Tokens& tokens) {
  const json* node = &root;
  for (const auto& t : tokens) {
    if (node->is_object()) {
      auto it = node->find(t);
      if (it == node->end()) return nullptr;
      node = &*it;
    } else if (node->is_array()) {
      std::size_t idx = 0;
      try {
        idx = std::stoul(t);
      } catch (...) {
        return nullptr;
      }
      if (idx >= node->size()) return nullptr;
      node = &(*node)[idx];
    } else {
      return nullptr;
    }
  }
  return node;
}

bool startsWith(std::string_view s, std::string_view p) { return s.substr(0, p.size()) == p; }

// valijson messages that only say "something below failed".
bool isWrapper(std::string_view d) {
  static const std::string_view wrappers[] = {
      "Failed to validate item #",
      "Failed to validate against schema associated with property name",
      "Failed to validate against schema associated with pattern",
      "Failed to validate against child schema #",
      "Failed to validate against additional properties schema",
      "Failed to validate against a conditional schema",
      "Failed to validate against any schemas allowed by anyOf",
      "Failed to validate against dependent schema",
  };
  return std::any_of(std::begin(wrappers), std::end(wrappers), [&](std::string_view w) { return startsWith(d, w); });
}

bool isOneOfFailure(std::string_view d) {
  return startsWith(d, "Failed to validate against any child schemas allowed by oneOf") ||
         startsWith(d, "Failed to validate against exactly one child schema");
}

// Text between the last pair of single quotes, for "...: 'name'." messages.
std::string quotedName(const std::string& d) {
  const auto close = d.rfind('\'');
  if (close == std::string::npos || close == 0) return {};
  const auto open = d.rfind('\'', close - 1);
  if (open == std::string::npos) return {};
  return d.substr(open + 1, close - open - 1);
}

std::string truncate(std::string s, std::size_t n = 60) {
  if (s.size() > n) s = s.substr(0, n - 3) + "...";
  return s;
}

std::string joinStrings(const std::vector<std::string>& v, std::string_view sep) {
  std::string out;
  for (std::size_t i = 0; i < v.size(); ++i) {
    if (i) out += sep;
    out += v[i];
  }
  return out;
}

std::string pointerTokenCompareKey(const std::string& t) {
  // Numeric tokens sort numerically (10 after 9).
  if (!t.empty() && std::all_of(t.begin(), t.end(), [](char c) { return c >= '0' && c <= '9'; }))
    return fmt::format("{:0>12}", t);
  return t;
}

// ----- "pattern" in linear time ------------------------------------------------------
//
// valijson 1.0 matches "pattern" with std::regex, whose libstdc++ executor
// recurses once per character: a 50 000-character job_id overflowed the stack
// (SIGSEGV in validate, run, submit, and in every serve worker that claimed
// the ticket). Spec text is untrusted, so no matching here may recurse in
// proportion to its length: the schema handed to valijson carries each
// "pattern" under kLinearPattern instead, checked by RE2 (linear time, bounded
// stack). The original schema (Impl::root) keeps "pattern" for the messages.
// valijson's other std::regex users ("format", "patternProperties") are
// refused in our schemas for the same reason.

constexpr const char* kLinearPattern = "x-volstyle-linear-pattern";

class LinearPatternConstraint : public valijson::constraints::PolyConstraint {
 public:
  explicit LinearPatternConstraint(std::shared_ptr<const re2::RE2> re) : re_(std::move(re)) {}

  bool validate(const valijson::adapters::Adapter& target, const std::vector<std::string>& context,
                valijson::ValidationResults* results) const override {
    if (!target.isString()) return true;  // strict types, as valijson's own pattern check
    if (re2::RE2::PartialMatch(target.asString(), *re_)) return true;  // JSON Schema patterns are unanchored
    // valijson's wording, so that the message mapping below treats it as before.
    if (results) results->pushError(context, "Failed to match regex specified by 'pattern' constraint.");
    return false;
  }

 private:
  Constraint* cloneInto(void* memory) const override { return new (memory) LinearPatternConstraint(*this); }
  size_t sizeOf() const override { return sizeof(LinearPatternConstraint); }

  std::shared_ptr<const re2::RE2> re_;
};

class LinearPatternBuilder : public valijson::ConstraintBuilder {
 public:
  valijson::constraints::Constraint* make(const valijson::adapters::Adapter& value) const override {
    const std::string pattern = value.asString();
    auto re = std::make_shared<const re2::RE2>(pattern, re2::RE2::Quiet);
    if (!re->ok()) throw std::logic_error(fmt::format("schema pattern \"{}\" is not valid RE2: {}", pattern, re->error()));
    return new LinearPatternConstraint(std::move(re));
  }
};

// A copy of `node` with every schema "pattern" moved to kLinearPattern.
// Values that are data, not schemas (enum, const, default, examples), are kept.
json withLinearPatterns(const json& node) {
  if (node.is_array()) {
    json out = json::array();
    for (const auto& v : node) out.push_back(withLinearPatterns(v));
    return out;
  }
  if (!node.is_object()) return node;
  json out = json::object();
  for (auto it = node.begin(); it != node.end(); ++it) {
    const std::string& k = it.key();
    if (k == "enum" || k == "const" || k == "default" || k == "examples") {
      out[k] = it.value();
    } else if (k == "pattern" && it->is_string()) {
      out[kLinearPattern] = it.value();
    } else if ((k == "format" && it->is_string()) || (k == "patternProperties" && it->is_object())) {
      throw std::logic_error("schema uses \"" + k + "\", which valijson matches with std::regex (unsafe on untrusted input)");
    } else {
      out[k] = withLinearPatterns(it.value());
    }
  }
  return out;
}

}  // namespace

std::string jsonPointerEscape(std::string_view token) {
  std::string out;
  for (char c : token) {
    if (c == '~')
      out += "~0";
    else if (c == '/')
      out += "~1";
    else
      out += c;
  }
  return out;
}

std::string describeValue(const json& v) {
  switch (v.type()) {
    case json::value_t::null: return "null";
    case json::value_t::boolean: return v.get<bool>() ? "true" : "false";
    case json::value_t::number_integer:
    case json::value_t::number_unsigned:
    case json::value_t::number_float: return "number " + v.dump();
    case json::value_t::string: return "string " + truncate(v.dump());
    case json::value_t::array: {
      if (v.empty()) return "empty array";
      std::string d = v.dump(-1, ' ', false);
      // nlohmann dumps without spaces; add them after commas for readability.
      std::string spaced;
      for (char c : d) {
        spaced += c;
        if (c == ',') spaced += ' ';
      }
      if (spaced.size() <= 48) return "array " + spaced;
      return fmt::format("array of {} items", v.size());
    }
    case json::value_t::object: {
      if (v.empty()) return "empty object";
      std::vector<std::string> keys;
      for (auto it = v.begin(); it != v.end(); ++it) keys.push_back(it.key());
      if (keys.size() > 6) {
        keys.resize(6);
        keys.push_back("...");
      }
      return "object {" + joinStrings(keys, ", ") + "}";
    }
    default: return "a value";
  }
}

std::size_t editDistance(std::string_view a, std::string_view b) {
  std::vector<std::size_t> prev(b.size() + 1), cur(b.size() + 1);
  for (std::size_t j = 0; j <= b.size(); ++j) prev[j] = j;
  for (std::size_t i = 1; i <= a.size(); ++i) {
    cur[0] = i;
    for (std::size_t j = 1; j <= b.size(); ++j) {
      const std::size_t sub = prev[j - 1] + (a[i - 1] == b[j - 1] ? 0 : 1);
      cur[j] = std::min({prev[j] + 1, cur[j - 1] + 1, sub});
    }
    std::swap(prev, cur);
  }
  return prev[b.size()];
}

struct SchemaValidator::Impl {
  json root;
  valijson::Schema schema;
  mutable std::mutex subMutex;
  mutable std::map<const json*, std::unique_ptr<SchemaValidator>> subValidators;

  // ----- schema navigation -------------------------------------------------

  const json* deref(const json* node) const {
    for (int guard = 0; node && node->is_object() && guard < 32; ++guard) {
      auto it = node->find("$ref");
      if (it == node->end() || !it->is_string()) return node;
      const std::string ref = it->get<std::string>();
      if (!startsWith(ref, "#")) return node;
      try {
        node = &root.at(json::json_pointer(ref.substr(1)));
      } catch (...) {
        return nullptr;
      }
    }
    return node;
  }

  static bool hasType(const json& node, std::string_view t) {
    auto it = node.find("type");
    if (it == node.end()) return false;
    if (it->is_string()) return *it == t;
    if (it->is_array())
      return std::any_of(it->begin(), it->end(), [&](const json& x) { return x.is_string() && x == t; });
    return false;
  }

  static std::vector<std::string> typesOf(const json& node) {
    std::vector<std::string> out;
    auto it = node.find("type");
    if (it == node.end()) return out;
    if (it->is_string()) out.push_back(it->get<std::string>());
    if (it->is_array())
      for (const auto& t : *it)
        if (t.is_string()) out.push_back(t.get<std::string>());
    return out;
  }

  static bool valueHasType(const json& v, std::string_view t) {
    if (t == "object") return v.is_object();
    if (t == "array") return v.is_array();
    if (t == "string") return v.is_string();
    if (t == "boolean") return v.is_boolean();
    if (t == "null") return v.is_null();
    if (t == "number") return v.is_number();
    if (t == "integer") return v.is_number_integer();
    return false;
  }

  // Could `value` be meant as an instance of `branch`? (by JSON type only)
  bool typeCompatible(const json* branch, const json& value) const {
    branch = deref(branch);
    if (!branch || !branch->is_object()) return true;
    const auto types = typesOf(*branch);
    if (!types.empty()) {
      return std::any_of(types.begin(), types.end(), [&](const std::string& t) {
        return valueHasType(value, t) || (t == "number" && value.is_number());
      });
    }
    if (auto e = branch->find("enum"); e != branch->end() && e->is_array())
      return std::any_of(e->begin(), e->end(), [&](const json& x) { return x.type() == value.type(); });
    return true;
  }

  // Subschemas that may describe the children of `node` (itself, or its
  // oneOf/allOf/anyOf branches).
  std::vector<const json*> alternatives(const json* node, const json* inst) const {
    std::vector<const json*> out;
    node = deref(node);
    if (!node || !node->is_object()) return out;
    out.push_back(node);
    for (const char* key : {"allOf", "oneOf", "anyOf"}) {
      auto it = node->find(key);
      if (it == node->end() || !it->is_array()) continue;
      for (const auto& b : *it) {
        const json* d = deref(&b);
        if (!d) continue;
        if (inst && std::string_view(key) != "allOf" && !typeCompatible(d, *inst)) continue;
        out.push_back(d);
      }
    }
    return out;
  }

  const json* schemaAt(const Tokens& tokens, const json& instance) const {
    const json* node = deref(&root);
    const json* inst = &instance;
    for (const auto& tok : tokens) {
      const json* next = nullptr;
      for (const json* alt : alternatives(node, inst)) {
        if (inst && inst->is_array()) {
          if (auto it = alt->find("items"); it != alt->end() && it->is_object()) next = &*it;
        } else {
          if (auto p = alt->find("properties"); p != alt->end() && p->contains(tok))
            next = &(*p)[tok];
          else if (auto ap = alt->find("additionalProperties"); ap != alt->end() && ap->is_object())
            next = &*ap;
        }
        if (next) break;
      }
      if (!next) return nullptr;
      node = deref(next);
      if (inst && inst->is_object()) {
        auto it = inst->find(tok);
        inst = it == inst->end() ? nullptr : &*it;
      } else if (inst && inst->is_array()) {
        std::size_t idx = 0;
        try {
          idx = std::stoul(tok);
        } catch (...) {
          idx = inst->size();
        }
        inst = idx < inst->size() ? &(*inst)[idx] : nullptr;
      } else {
        inst = nullptr;
      }
    }
    return node;
  }

  // ----- describing expectations --------------------------------------------

  static std::string plural(const std::string& word) {
    static const std::set<std::string> nouns = {"string", "number", "integer", "object", "array", "boolean"};
    const auto sp = word.find(' ');
    const std::string first = word.substr(0, sp);
    if (nouns.count(first)) return first + "s" + (sp == std::string::npos ? "" : word.substr(sp));
    return word;
  }

  static std::string bounds(const json& n) {
    std::string lo, hi;
    bool loEx = false, hiEx = false;
    if (auto it = n.find("exclusiveMinimum"); it != n.end() && it->is_number()) {
      lo = it->dump();
      loEx = true;
    } else if (auto it2 = n.find("minimum"); it2 != n.end() && it2->is_number()) {
      lo = it2->dump();
    }
    if (auto it = n.find("exclusiveMaximum"); it != n.end() && it->is_number()) {
      hi = it->dump();
      hiEx = true;
    } else if (auto it2 = n.find("maximum"); it2 != n.end() && it2->is_number()) {
      hi = it2->dump();
    }
    if (!lo.empty() && !hi.empty()) return fmt::format(" in {}{}, {}{}", loEx ? "(" : "[", lo, hi, hiEx ? ")" : "]");
    if (!lo.empty()) return fmt::format(" {} {}", loEx ? ">" : ">=", lo);
    if (!hi.empty()) return fmt::format(" {} {}", hiEx ? "<" : "<=", hi);
    return {};
  }

  std::string describeType(const json& n, const std::string& t) const {
    if (t == "string") {
      std::string s = "string";
      if (auto it = n.find("minLength"); it != n.end() && it->is_number() && it->get<double>() >= 1) s = "non-empty string";
      if (auto it = n.find("pattern"); it != n.end() && it->is_string()) s += " matching " + it->get<std::string>();
      return s;
    }
    if (t == "number" || t == "integer") return t + bounds(n);
    if (t == "boolean") return "true or false";
    if (t == "null") return "null";
    if (t == "array") {
      std::string items = "items";
      if (auto it = n.find("items"); it != n.end() && it->is_object()) {
        items = describe(&*it);
        items = startsWith(items, "one of ") ? "values, each " + items : plural(items);
      }
      const auto mn = n.find("minItems"), mx = n.find("maxItems");
      const bool hasMin = mn != n.end() && mn->is_number(), hasMax = mx != n.end() && mx->is_number();
      if (hasMin && hasMax && *mn == *mx) return fmt::format("array of {} {}", mn->dump(), items);
      if (hasMin && hasMax) return fmt::format("array of {} to {} {}", mn->dump(), mx->dump(), items);
      if (hasMin) return fmt::format("array of at least {} {}", mn->dump(), items);
      if (hasMax) return fmt::format("array of at most {} {}", mx->dump(), items);
      return "array of " + items;
    }
    if (t == "object") {
      std::string s = "object";
      if (auto title = n.find("title"); title != n.end() && title->is_string()) s = title->get<std::string>();
      if (auto p = n.find("properties"); p != n.end() && p->is_object() && !p->empty()) {
        std::vector<std::string> keys;
        for (auto it = p->begin(); it != p->end(); ++it) keys.push_back(it.key());
        s += " {" + joinStrings(keys, ", ") + "}";
      }
      return s;
    }
    return t;
  }

  std::string describe(const json* node) const {
    node = deref(node);
    if (!node || !node->is_object()) return "a value";
    const json& n = *node;
    if (auto c = n.find("const"); c != n.end()) return c->dump();
    if (auto e = n.find("enum"); e != n.end() && e->is_array()) {
      std::vector<std::string> vals;
      for (const auto& v : *e) vals.push_back(v.dump());
      if (vals.size() == 1) return vals[0];
      return "one of " + joinStrings(vals, ", ");
    }
    if (auto o = n.find("oneOf"); o != n.end() && o->is_array()) {
      std::vector<std::string> alts;
      for (const auto& b : *o) alts.push_back(describe(&b));
      return joinStrings(alts, " or ");
    }
    const auto types = typesOf(n);
    if (types.empty()) return "a value";
    std::vector<std::string> parts;
    for (const auto& t : types) parts.push_back(describeType(n, t));
    return joinStrings(parts, " or ");
  }

  // ----- validation -----------------------------------------------------------

  struct RawError {
    Tokens tokens;
    std::string description;
  };

  std::vector<RawError> runValijson(const json& instance) const {
    valijson::Validator validator;  // strict types: 1.0 is not an integer
    valijson::ValidationResults results;
    valijson::adapters::NlohmannJsonAdapter target(instance);
    validator.validate(schema, target, &results);
    std::vector<RawError> out;
    for (const auto& e : results) out.push_back({tokensOf(e.context), e.description});
    return out;
  }

  const SchemaValidator& subValidator(const json* branch) const {
    std::lock_guard<std::mutex> lock(subMutex);
    auto it = subValidators.find(branch);
    if (it != subValidators.end()) return *it->second;
    json doc = *branch;
    if (doc.is_object() && root.contains("definitions")) doc["definitions"] = root["definitions"];
    auto v = std::make_unique<SchemaValidator>(std::move(doc));
    const SchemaValidator& ref = *v;
    subValidators.emplace(branch, std::move(v));
    return ref;
  }

  std::vector<SchemaIssue> collect(const json& instance, const Tokens& prefix) const {
    std::vector<RawError> raw = runValijson(instance);

    // oneOf failures: handled by re-validating against the chosen branch.
    std::vector<Tokens> oneOfs;
    for (const auto& e : raw)
      if (isOneOfFailure(e.description)) oneOfs.push_back(e.tokens);
    std::sort(oneOfs.begin(), oneOfs.end(), [](const Tokens& a, const Tokens& b) { return a.size() < b.size(); });
    std::vector<Tokens> outer;
    for (const auto& t : oneOfs)
      if (std::none_of(outer.begin(), outer.end(), [&](const Tokens& o) { return isPrefix(o, t); })) outer.push_back(t);

    std::vector<SchemaIssue> issues;
    for (const auto& e : raw) {
      if (std::any_of(outer.begin(), outer.end(), [&](const Tokens& o) { return isPrefix(o, e.tokens); })) continue;
      if (isWrapper(e.description)) continue;
      issues.push_back(toIssue(e, instance, prefix));
    }
    for (const auto& o : outer) {
      auto sub = oneOfIssues(o, instance, prefix);
      issues.insert(issues.end(), sub.begin(), sub.end());
    }
    return issues;
  }

  SchemaIssue toIssue(const RawError& e, const json& instance, const Tokens& prefix) const {
    Tokens full = prefix;
    full.insert(full.end(), e.tokens.begin(), e.tokens.end());
    SchemaIssue issue;
    const std::string& d = e.description;

    if (startsWith(d, "Missing required property")) {
      const std::string name = quotedName(d);
      Tokens at = e.tokens;
      at.push_back(name);
      const json* owner = deref(schemaAt(e.tokens, instance));
      const json* field = schemaAt(at, instance);
      full.push_back(truncate(name));  // a 64 KB key stays out of the message and result.json
      issue.pointer = pointerOf(full);
      issue.expected = describe(field);
      issue.found = "nothing";
      issue.message = "missing required field, expected " + issue.expected;
      if (owner) {
        if (auto title = owner->find("title"); title != owner->end() && title->is_string()) {
          std::vector<std::string> req;
          if (auto r = owner->find("required"); r != owner->end() && r->is_array())
            for (const auto& x : *r) req.push_back(x.get<std::string>());
          issue.message += fmt::format(" (a {} needs {})", title->get<std::string>(), joinStrings(req, ", "));
        }
      }
      return issue;
    }

    if (startsWith(d, "Object contains a property that could not be validated")) {
      const std::string name = quotedName(d);
      const json* owner = deref(schemaAt(e.tokens, instance));
      std::vector<std::string> allowed;
      std::string title;
      if (owner) {
        if (auto p = owner->find("properties"); p != owner->end() && p->is_object())
          for (auto it = p->begin(); it != p->end(); ++it) allowed.push_back(it.key());
        if (auto t = owner->find("title"); t != owner->end() && t->is_string()) title = t->get<std::string>();
      }
      full.push_back(truncate(name));  // a 64 KB key stays out of the message and result.json
      issue.pointer = pointerOf(full);
      issue.expected = allowed.empty() ? "no fields" : "one of the fields " + joinStrings(allowed, ", ");
      issue.found = "\"" + truncate(name) + "\"";
      issue.message = "unknown field \"" + truncate(name) + "\"";
      if (!title.empty()) issue.message += " for a " + title;
      std::string best;
      std::size_t bestD = std::max<std::size_t>(2, name.size() / 3) + 1;
      for (const auto& a : allowed) {
        // The distance is at least the length difference: skip the O(n m) table when it cannot win.
        const std::size_t lengthGap = name.size() > a.size() ? name.size() - a.size() : a.size() - name.size();
        if (lengthGap >= bestD) continue;
        const std::size_t dist = editDistance(name, a);
        if (dist < bestD) {
          bestD = dist;
          best = a;
        }
      }
      if (!best.empty()) issue.message += ", did you mean \"" + best + "\"?";
      issue.message += " (expected " + issue.expected + ")";
      return issue;
    }

    issue.pointer = pointerOf(full);
    const json* value = instanceAt(instance, e.tokens);
    issue.found = value ? describeValue(*value) : "nothing";
    if (startsWith(d, "Elements at indexes")) {
      issue.expected = "unique items";
      issue.message = "duplicate entries (" + d.substr(std::string_view("Elements at ").size());
      if (!issue.message.empty() && issue.message.back() == '.') issue.message.pop_back();
      issue.message += ")";
      return issue;
    }
    const json* node = schemaAt(e.tokens, instance);
    issue.expected = node ? describe(node) : d;
    if (startsWith(d, "String should be no more than") && value && value->is_string()) {
      // Say the limit and the length: the value itself is quoted only in part.
      const std::string limit = d.substr(std::string_view("String should be no more than ").size());
      issue.expected = "a string of at most " + limit.substr(0, limit.find(" in length"));
      issue.found = fmt::format("a string of {} bytes", value->get_ref<const std::string&>().size());
    }
    issue.message = "expected " + issue.expected + ", found " + issue.found;
    return issue;
  }

  std::vector<SchemaIssue> oneOfIssues(const Tokens& at, const json& instance, const Tokens& prefix) const {
    Tokens full = prefix;
    full.insert(full.end(), at.begin(), at.end());
    const json* node = deref(schemaAt(at, instance));
    const json* value = instanceAt(instance, at);
    std::vector<SchemaIssue> out;
    if (!node || !value || !node->contains("oneOf")) {
      out.push_back({pointerOf(full), "a valid value", value ? describeValue(*value) : "nothing",
                     "does not match any allowed form"});
      return out;
    }
    const json& branches = (*node)["oneOf"];
    std::vector<const json*> candidates;
    for (const auto& b : branches)
      if (typeCompatible(&b, *value)) candidates.push_back(deref(&b));
    if (candidates.empty()) {
      SchemaIssue issue;
      issue.pointer = pointerOf(full);
      issue.expected = describe(node);
      issue.found = describeValue(*value);
      issue.message = "expected " + issue.expected + ", found " + issue.found;
      out.push_back(std::move(issue));
      return out;
    }
    // Valid branches: more than one means the value is ambiguous.
    std::vector<std::string> validTitles;
    for (const json* c : candidates)
      if (subValidator(c).accepts(*value)) validTitles.push_back(describe(c));
    if (validTitles.size() > 1) {
      out.push_back({pointerOf(full), "exactly one of " + joinStrings(validTitles, ", "), describeValue(*value),
                     "matches more than one allowed form: " + joinStrings(validTitles, "; ")});
      return out;
    }
    // Pick the branch the author most likely meant: most matching field names,
    // then fewest errors, then schema order.
    struct Candidate {
      const json* branch;
      int score;
      std::vector<SchemaIssue> issues;
    };
    std::vector<Candidate> all;
    for (const json* c : candidates) {
      int score = 0;
      if (value->is_object())
        if (auto p = c->find("properties"); p != c->end() && p->is_object())
          for (auto it = value->begin(); it != value->end(); ++it) score += p->contains(it.key()) ? 1 : 0;
      all.push_back({c, score, subValidator(c).impl_->collect(*value, full)});
    }
    const Candidate* best = nullptr;
    for (const auto& c : all)
      if (!best || c.score > best->score || (c.score == best->score && c.issues.size() < best->issues.size())) best = &c;
    const std::string here = pointerOf(full);

    // Several forms fit equally well and each only lacks fields: say so once.
    std::vector<const Candidate*> tied;
    for (const auto& c : all)
      if (c.score == best->score) tied.push_back(&c);
    auto onlyMissing = [&](const Candidate* c) {
      return !c->issues.empty() && std::all_of(c->issues.begin(), c->issues.end(), [&](const SchemaIssue& i) {
        return i.found == "nothing" && i.pointer.size() > here.size() && i.pointer.compare(0, here.size(), here) == 0 &&
               i.pointer.find('/', here.size() + 1) == std::string::npos;
      });
    };
    if (tied.size() > 1 && std::all_of(tied.begin(), tied.end(), onlyMissing)) {
      std::vector<std::string> alts;
      for (const Candidate* c : tied) {
        std::vector<std::string> names;
        for (const auto& i : c->issues) names.push_back(i.pointer.substr(here.size() + 1));
        std::string alt = joinStrings(names, " and ");
        if (auto t = c->branch->find("title"); t != c->branch->end() && t->is_string())
          alt += " (" + t->get<std::string>() + ")";
        alts.push_back(alt);
      }
      SchemaIssue issue;
      issue.pointer = here;
      issue.expected = describe(node);
      issue.found = describeValue(*value);
      issue.message = "incomplete: needs " + joinStrings(alts, " or ") + "; expected " + issue.expected;
      return {issue};
    }

    // A wrong value at the oneOf itself: name every allowed form.
    std::vector<SchemaIssue> issues = best->issues;
    for (auto& i : issues)
      if (i.pointer == here && startsWith(i.message, "expected ")) {
        i.expected = describe(node);
        i.message = "expected " + i.expected + ", found " + i.found;
      }
    return issues;
  }
};

SchemaValidator::SchemaValidator(json schema) : impl_(std::make_unique<Impl>()) {
  impl_->root = std::move(schema);
  const json linear = withLinearPatterns(impl_->root);
  valijson::SchemaParser parser(valijson::SchemaParser::kDraft7);
  parser.addConstraintBuilder(kLinearPattern, new LinearPatternBuilder);  // the parser owns it
  valijson::adapters::NlohmannJsonAdapter adapter(linear);
  parser.populateSchema(adapter, impl_->schema);
}

SchemaValidator::~SchemaValidator() = default;

const json& SchemaValidator::schema() const { return impl_->root; }

bool SchemaValidator::accepts(const json& instance) const {
  valijson::Validator validator;
  valijson::adapters::NlohmannJsonAdapter target(instance);
  return validator.validate(impl_->schema, target, nullptr);
}

std::vector<SchemaIssue> SchemaValidator::validate(const json& instance) const {
  auto issues = impl_->collect(instance, {});
  // Deduplicate (several constraints can fail at one location with the same
  // description, e.g. minLength and pattern) and sort by location.
  auto key = [](const SchemaIssue& i) {
    std::vector<std::string> k;
    std::string tok;
    for (std::size_t p = 1; p <= i.pointer.size(); ++p) {
      if (p == i.pointer.size() || i.pointer[p] == '/') {
        k.push_back(pointerTokenCompareKey(tok));
        tok.clear();
      } else {
        tok += i.pointer[p];
      }
    }
    return k;
  };
  std::stable_sort(issues.begin(), issues.end(), [&](const SchemaIssue& a, const SchemaIssue& b) { return key(a) < key(b); });
  std::vector<SchemaIssue> out;
  std::set<std::pair<std::string, std::string>> seen;
  for (auto& i : issues)
    if (seen.insert({i.pointer, i.message}).second) out.push_back(std::move(i));
  return out;
}

namespace {
const SchemaValidator& embedded(const unsigned char* text, const char* name) {
  // Leaks intentionally: lives for the whole process, safe at exit.
  (void)name;
  return *new SchemaValidator(json::parse(reinterpret_cast<const char*>(text)));
}
}  // namespace

const SchemaValidator& jobSchemaValidator() {
  static const SchemaValidator& v = embedded(embedded::kJobSchemaJson, "job.schema.json");
  return v;
}

const SchemaValidator& resultSchemaValidator() {
  static const SchemaValidator& v = embedded(embedded::kResultSchemaJson, "result.schema.json");
  return v;
}

}  // namespace volstyle::jobs::detail
