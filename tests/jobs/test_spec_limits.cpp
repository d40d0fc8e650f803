// Untrusted spec text may not crash, hang or mislead any entry path (issue
// "No ticket may kill a worker"): long strings in every string field of the
// schema (std::regex recursed per character: a 50 000-character job_id was a
// SIGSEGV), long unknown keys, numbers whose products overflow, reserved job
// ids, duplicate keys, and output directories nested in other outputs.

#include <gtest/gtest.h>
#include <pthread.h>

#include <algorithm>
#include <cctype>
#include <functional>
#include <set>

#include "jobs/spec/json_limits.hpp"
#include "jobs/service/result.hpp"
#include "jobs/spec/schema_validation.hpp"
#include "jobs/spec/spec.hpp"
#include "test_helpers.hpp"

namespace fs = std::filesystem;
using nlohmann::json;
using namespace volstyle::jobs;
using volstyle::jobs::test::TempDir;

namespace {

const fs::path kCorpus = VOLSTYLE_JOBS_CORPUS_DIR;

// Runs `fn` on a thread with a 1 MiB stack: anything that recurses per input
// character (std::regex needed more than 8 MiB for 50 000 characters) dies
// here for far shorter inputs than on the main thread.
void onSmallStack(const std::function<void()>& fn) {
  pthread_attr_t attr;
  pthread_attr_init(&attr);
  pthread_attr_setstacksize(&attr, 1 << 20);
  pthread_t thread;
  auto* call = new std::function<void()>(fn);
  ASSERT_EQ(pthread_create(
                &thread, &attr,
                [](void* p) -> void* {
                  auto* f = static_cast<std::function<void()>*>(p);
                  (*f)();
                  delete f;
                  return nullptr;
                },
                call),
            0);
  pthread_join(thread, nullptr);
  pthread_attr_destroy(&attr);
}

// Every instance location where the job schema accepts a string, as a JSON
// pointer (array items at index 0), found by walking properties, items, $ref
// and every oneOf/anyOf branch.
void stringLocations(const json& root, const json& node, const std::string& at, std::set<std::string>& out, int depth = 0) {
  if (depth > 32 || !node.is_object()) return;
  if (auto ref = node.find("$ref"); ref != node.end() && ref->is_string())
    return stringLocations(root, root.at(json::json_pointer(ref->get<std::string>().substr(1))), at, out, depth + 1);
  if (auto t = node.find("type"); t != node.end()) {
    const bool string = (t->is_string() && *t == "string") ||
                        (t->is_array() && std::find(t->begin(), t->end(), "string") != t->end());
    if (string) out.insert(at);
  }
  if (auto e = node.find("enum"); e != node.end())
    for (const auto& v : *e)
      if (v.is_string()) out.insert(at);
  for (const char* combinator : {"oneOf", "anyOf", "allOf"})
    if (auto c = node.find(combinator); c != node.end())
      for (const auto& b : *c) stringLocations(root, b, at, out, depth + 1);
  if (auto p = node.find("properties"); p != node.end())
    for (auto it = p->begin(); it != p->end(); ++it)
      stringLocations(root, it.value(), at + "/" + detail::jsonPointerEscape(it.key()), out, depth + 1);
  if (auto items = node.find("items"); items != node.end() && items->is_object())
    stringLocations(root, *items, at + "/0", out, depth + 1);
}

// Sets `value` at `pointer`, turning a scalar on the way into an object
// (views/0/weight is "none" in the base; weight/file is another form of it).
void setAt(json& doc, const std::string& pointer, const json& value) {
  json::json_pointer p(pointer);
  std::vector<std::string> tokens;
  for (json::json_pointer q = p; !q.empty(); q = q.parent_pointer()) tokens.insert(tokens.begin(), q.back());
  json* node = &doc;
  for (std::size_t i = 0; i + 1 < tokens.size(); ++i) {
    const std::string& t = tokens[i];
    if (node->is_array() && !t.empty() && std::all_of(t.begin(), t.end(), ::isdigit)) {
      const std::size_t idx = std::stoul(t);
      while (node->size() <= idx) node->push_back(json::object());
      node = &(*node)[idx];
    } else {
      if (!node->is_object()) *node = json::object();
      node = &(*node)[t];
    }
  }
  if (!node->is_object() && !node->is_array()) *node = json::object();
  if (node->is_array()) (*node)[std::stoul(tokens.back())] = value;
  else (*node)[tokens.back()] = value;
}

json fullSpec() { return json::parse(volstyle::jobs::test::readText(kCorpus / "valid_stylize_full.json")); }

class SpecLimits : public ::testing::Test {
 protected:
  void SetUp() override { volstyle::jobs::test::makeInputFixture(base.path()); }
  ParseResult parse(const std::string& text) const {
    ParseOptions o;
    o.base = base.path();
    return parseJobText(text, "long.json", o);
  }
  TempDir base{"volstyle_spec_limits"};
};

const Diagnostic& firstError(const ValidationReport& r) {
  for (const auto& d : r.diagnostics)
    if (d.severity == Diagnostic::Severity::Error) return d;
  static const Diagnostic none;
  return none;
}

bool hasErrorAtOrAbove(const ValidationReport& r, const std::string& pointer) {
  for (const auto& d : r.diagnostics)
    if (d.severity == Diagnostic::Severity::Error &&
        (pointer.rfind(d.pointer, 0) == 0 || d.pointer.rfind(pointer, 0) == 0))
      return true;
  return false;
}

}  // namespace

TEST(SchemaLimits, EveryFreeStringFieldHasAMaxLength) {
  // A free string (no enum) without maxLength would reach the engine at any
  // length; jobs/README.md documents each limit.
  std::vector<std::string> missing;
  std::function<void(const json&, const std::string&)> walk = [&](const json& n, const std::string& at) {
    if (n.is_array())
      for (std::size_t i = 0; i < n.size(); ++i) walk(n[i], at + "/" + std::to_string(i));
    if (!n.is_object()) return;
    if (auto t = n.find("type"); t != n.end()) {
      const bool string = (t->is_string() && *t == "string") ||
                          (t->is_array() && std::find(t->begin(), t->end(), "string") != t->end());
      if (string && !n.contains("enum") && !n.contains("maxLength")) missing.push_back(at);
    }
    for (auto it = n.begin(); it != n.end(); ++it)
      if (it.key() != "enum" && it.key() != "default") walk(it.value(), at + "/" + it.key());
  };
  walk(detail::jobSchemaValidator().schema(), "");
  EXPECT_TRUE(missing.empty()) << "string fields without maxLength: " << ::testing::PrintToString(missing);
}

TEST_F(SpecLimits, LongStringsInEveryStringFieldAreRefusedNamingTheField) {
  const json& schema = detail::jobSchemaValidator().schema();
  std::set<std::string> locations;
  stringLocations(schema, schema, "", locations);
  ASSERT_GE(locations.size(), 25u) << "the walk found too few string fields: " << ::testing::PrintToString(locations);
  // 50 000: past the length that crashed std::regex, below the text cap (the
  // schema's maxLength answers); 100 000: past kMaxJsonStringBytes (the text cap answers).
  for (const std::size_t length : {std::size_t(50000), kMaxJsonStringBytes + 1000}) {
    const std::string longText(length, 'a');
    for (const std::string& at : locations) {
      SCOPED_TRACE(at + " (" + std::to_string(length) + " characters)");
      json doc = fullSpec();
      setAt(doc, at, longText);
      const std::string text = doc.dump();
      ParseResult r;
      onSmallStack([&] { r = parse(text); });
      ASSERT_FALSE(r.report.ok()) << "a " << length << "-character string was accepted";
      if (length > kMaxJsonStringBytes) {
        ASSERT_EQ(r.report.diagnostics.size(), 1u) << r.report.format();
        EXPECT_NE(r.report.diagnostics[0].message.find("a string longer than 65536 bytes"), std::string::npos)
            << r.report.format();
      } else {
        EXPECT_TRUE(hasErrorAtOrAbove(r.report, at)) << r.report.format();
      }
      // Messages quote a bounded prefix, never the whole value.
      for (const auto& d : r.report.diagnostics) EXPECT_LT(d.format().size(), 2000u) << d.format().substr(0, 300);
    }
  }
}

TEST_F(SpecLimits, LongUnknownKeysAreRefusedWithAShortMessage) {
  for (const std::string& at : {std::string(""), std::string("/views/0"), std::string("/volume")}) {
    SCOPED_TRACE(at);
    json doc = fullSpec();
    doc[json::json_pointer(at)][std::string(60000, 'k')] = 1;
    ParseResult r;
    onSmallStack([&] { r = parse(doc.dump()); });
    ASSERT_FALSE(r.report.ok());
    ASSERT_EQ(r.report.errorCount(), 1u) << r.report.format().substr(0, 500);
    const Diagnostic& e = firstError(r.report);
    EXPECT_NE(e.message.find("unknown field"), std::string::npos) << e.format().substr(0, 500);
    EXPECT_LT(e.format().size(), 1000u);
  }
}

TEST_F(SpecLimits, LongSchemaVersionIsRefusedWithoutRecursion) {
  json doc = fullSpec();
  doc["schema_version"] = "1." + std::string(60000, '0');
  ParseResult r;
  onSmallStack([&] { r = parse(doc.dump()); });
  ASSERT_FALSE(r.report.ok());
  EXPECT_TRUE(hasErrorAtOrAbove(r.report, "/schema_version")) << r.report.format().substr(0, 500);
}

TEST(JsonLimits, StringCapCountsBytesAsWrittenAndSaysWhere) {
  const std::string ok = "{\"a\": \"" + std::string(kMaxJsonStringBytes - 1, 'x') + "\"}";
  EXPECT_FALSE(jsonBeyondLimits(ok)) << "a string at the cap is allowed";
  const std::string tooLong = "{\n  \"a\": \"" + std::string(kMaxJsonStringBytes + 1, 'x') + "\"}";
  const auto why = jsonBeyondLimits(tooLong);
  ASSERT_TRUE(why);
  EXPECT_NE(why->find("line 2, column 8"), std::string::npos) << *why;
  // Keys count too; escaped quotes do not end the string.
  EXPECT_TRUE(jsonBeyondLimits("{\"" + std::string(kMaxJsonStringBytes + 1, 'k') + "\": 1}"));
  EXPECT_TRUE(jsonBeyondLimits("[\"\\\"" + std::string(kMaxJsonStringBytes + 1, 'x') + "\"]"));
}

TEST_F(SpecLimits, NumbersBeyondTheMagnitudeLimitAreRefusedNamingTheField) {
  struct Case {
    std::string pointer;
    double value;
  };
  for (const Case& c : {Case{"/lighting/directional/0/irradiance/0", 1e308}, Case{"/volume/density_scale", 1e308},
                        Case{"/lighting/constant_radiance/1", 1e300}, Case{"/views/0/camera/position/0", -1e200},
                        Case{"/solve/regularization/laplacian", 1e13}}) {
    SCOPED_TRACE(c.pointer);
    json doc = fullSpec();
    doc[json::json_pointer(c.pointer)] = c.value;
    const ParseResult r = parse(doc.dump());
    ASSERT_FALSE(r.report.ok());
    EXPECT_EQ(r.report.exitCode(), 2);
    bool named = false;
    for (const auto& d : r.report.diagnostics) named = named || d.pointer == c.pointer;
    EXPECT_TRUE(named) << r.report.format();
  }
  json doc = fullSpec();
  doc["lighting"]["directional"][0]["irradiance"] = {1e12, 1e12, 1e12};  // the limit itself is allowed
  EXPECT_TRUE(parse(doc.dump()).report.ok()) << parse(doc.dump()).report.format();
}

TEST_F(SpecLimits, DotsOnlyJobIdsAndViewNamesAreReserved) {
  for (const char* id : {".", "..", "..."}) {
    SCOPED_TRACE(id);
    json doc = fullSpec();
    doc["job_id"] = id;
    doc["outputs"].erase("directory");  // the default out/<job_id> is what went wrong
    const ParseResult r = parse(doc.dump());
    ASSERT_FALSE(r.report.ok());
    bool named = false;
    for (const auto& d : r.report.diagnostics) named = named || (d.pointer == "/job_id" && d.message.find("reserved") != std::string::npos);
    EXPECT_TRUE(named) << r.report.format();
  }
  json doc = fullSpec();
  doc["views"][1]["name"] = "..";
  const ParseResult r = parse(doc.dump());
  ASSERT_FALSE(r.report.ok());
  EXPECT_EQ(firstError(r.report).pointer, "/views/1/name") << r.report.format();
  json dotted = fullSpec();
  dotted["job_id"] = ".hidden.ok";  // dots among other characters stay valid
  EXPECT_TRUE(parse(dotted.dump()).report.ok()) << parse(dotted.dump()).report.format();
}

TEST(JsonLimits, DuplicateKeysAreFoundWithTheirPointers) {
  std::vector<std::string> dups;
  const json j = parseJsonNotingDuplicates(R"({"a": 1, "b": {"c": 1, "c": 2}, "v": [{"x": 1}, {"x": 1, "x": 2}], "a": 3})", dups);
  EXPECT_EQ(j["a"], 3);
  EXPECT_EQ(dups, (std::vector<std::string>{"/b/c", "/v/1/x", "/a"}));
  EXPECT_NE(duplicateKeysText(dups).find("/b/c"), std::string::npos);
}

TEST(NestedOutputs, AnOutputInsideOrAroundAPublishedOneIsRefusedNamingBoth) {
  TempDir root("volstyle_nested_outputs");
  const fs::path outer = root.path() / "out";
  const fs::path inner = outer / "keepme";
  EXPECT_EQ(nestedOutputConflict(outer), "") << "nothing published yet";
  volstyle::jobs::test::writeText(outer / "result.json", "{}\n");
  // Inside a published output (at any depth).
  for (const fs::path& p : {inner, outer / "a" / "b"}) {
    const std::string why = nestedOutputConflict(p);
    EXPECT_NE(why.find("lies inside the published output directory " + outer.string()), std::string::npos) << why;
  }
  EXPECT_EQ(nestedOutputConflict(outer), "") << "republishing an output that holds no other is allowed";
  EXPECT_EQ(nestedOutputConflict(root.path() / "beside"), "");
  // Around one: out/ was published, then out/keepme/ by another job.
  volstyle::jobs::test::writeText(inner / "result.json", "{}\n");
  const std::string why = nestedOutputConflict(outer);
  EXPECT_NE(why.find("holds the published output directory " + inner.string()), std::string::npos) << why;
}

TEST_F(SpecLimits, TheSpecCheckRefusesANestedOutputDirectory) {
  volstyle::jobs::test::writeText(base.path() / "results/cloud_full/result.json", "{}\n");
  json doc = fullSpec();
  doc["outputs"]["directory"] = "results/cloud_full/inner";
  const ParseResult r = parse(doc.dump());
  ASSERT_FALSE(r.report.ok());
  EXPECT_EQ(r.report.exitCode(), 2);
  bool named = false;
  for (const auto& d : r.report.diagnostics)
    named = named || (d.pointer == "/outputs/directory" && d.message.find("lies inside the published output") != std::string::npos);
  EXPECT_TRUE(named) << r.report.format();
}
