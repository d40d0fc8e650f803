// The job spec: schema and parser agree, the broken-spec corpus fails with the
// expected pointer and message, the resolved spec round-trips, defaults agree
// with the schema, relative paths resolve against the base.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <numbers>
#include <set>

#include "jobs/spec/schema_validation.hpp"
#include "jobs/spec/spec.hpp"
#include "test_helpers.hpp"

namespace fs = std::filesystem;
using nlohmann::json;
using namespace volstyle::jobs;
using volstyle::jobs::test::TempDir;

namespace {

const fs::path kCorpus = VOLSTYLE_JOBS_CORPUS_DIR;

enum class Layer {
  Valid,     ///< accepted (warnings allowed)
  Syntax,    ///< not JSON / duplicate keys: neither layer sees a document
  Schema,    ///< rejected by the JSON Schema itself (valijson alone rejects it)
  Semantic,  ///< schema-valid, rejected by volstyle's semantic checks
};

struct Expect {
  std::string pointer;
  std::string substring;
};

struct Case {
  std::string file;
  Layer layer;
  int exitCode;
  bool hooks;                       ///< run with the fake image-size / bounds hooks
  std::vector<Expect> errors;       ///< exactly these errors (pointer + substring), in any order
  std::vector<Expect> warnings = {};
};

// The corpus table: file -> expected diagnostics. Every file in corpus/ must
// appear here (checked below).
const std::vector<Case>& corpusTable() {
  static const std::vector<Case> cases = {
      {"valid_stylize_minimal.json", Layer::Valid, 0, false, {}},
      {"valid_stylize_full.json",
       Layer::Valid,
       0,
       false,
       {},
       {{"/solve/regularization", "schema_version 1.0 weights are absolute"}}},
      {"valid_stylize_extinction.json", Layer::Valid, 0, false, {}},
      {"valid_render_matrix.json", Layer::Valid, 0, false, {}},
      {"valid_render_novel_only.json", Layer::Valid, 0, false, {}},
      {"warn_render_with_solve.json",
       Layer::Valid,
       0,
       false,
       {},
       {{"/schema_version", "spec is schema_version 1.3 but this volstyle knows 1.1"},
        {"/solve", "ignored for task \"render\""}}},

      {"bad_json_syntax.json", Layer::Syntax, 2, false, {{"", "invalid JSON: parse error at line 5, column 1"}}},
      {"duplicate_key.json",
       Layer::Syntax,
       2,
       false,
       {{"/job_id", "duplicate field"}, {"/volume/density_scale", "duplicate field"}}},
      {"not_object.json", Layer::Schema, 2, false, {{"", "expected volstyle job spec {"}}},

      {"missing_required.json",
       Layer::Schema,
       2,
       false,
       {{"/task", "missing required field, expected one of \"stylize\", \"render\""},
        {"/volume", "missing required field, expected object {"},
        {"/views/0/target/file", "missing required field, expected non-empty string"}}},
      {"unknown_field_top.json",
       Layer::Schema,
       2,
       false,
       {{"/colour", "unknown field \"colour\""}, {"/job_id", "missing required field"}}},
      {"unknown_field_nested.json",
       Layer::Schema,
       2,
       false,
       {{"/volume/density_scael", "unknown field \"density_scael\", did you mean \"density_scale\"?"},
        {"/views/0/camera/fov_deg", "unknown field \"fov_deg\" for a look-at camera, did you mean \"fov_y_deg\"?"},
        {"/views/0/camera/fov_y_deg", "the camera has no lens: set fov_y_deg, or focal_length and horizontal_aperture"},
        {"/views/0/target/color_space", "did you mean \"colorspace\"?"},
        {"/solve/regularisation", "did you mean \"regularization\"?"}}},
      {"wrong_types.json",
       Layer::Schema,
       2,
       false,
       {{"/frame", "expected integer, found number 1.5"},
        {"/allow_cpu_fallback", "expected true or false, found string \"yes\""},
        {"/volume/file", "expected non-empty string, found number 42"},
        {"/volume/density_scale", "expected number > 0, found string \"1\""},
        {"/lighting/light_directions", "expected integer in [1, 65536], found number 256.0"},
        {"/lighting/directional", "expected array of objects {direction, irradiance}, found object {direction}"},
        {"/views/0/camera/look_at", "expected array of 3 numbers, found string \"origin\""},
        {"/outputs/renders", "expected array of values, each one of \"targets\", \"novel\", \"volume\""}}},
      {"bad_version_major.json",
       Layer::Semantic,  // the version gate runs before the schema (a v2 spec is not judged by v1 rules)
       2,
       false,
       {{"/schema_version", "unsupported schema_version \"2.0\": this volstyle reads schema_version 1.x"}}},
      {"bad_version_format.json",
       Layer::Schema,
       2,
       false,
       {{"/schema_version", "expected string matching ^1\\.[0-9]+$, found number 1.0"}}},
      {"bad_job_id.json",
       Layer::Schema,
       2,
       false,
       {{"/job_id", "expected non-empty string matching ^[A-Za-z0-9._-]+$, found string \"my job/v1\""}}},
      {"bad_enum.json",
       Layer::Schema,
       2,
       false,
       {{"/task", "expected one of \"stylize\", \"render\", found string \"stylise\""},
        {"/volume/up_axis", "expected one of \"y\", \"z\", found string \"Y\""},
        {"/solve/method", "found string \"cg\""},
        {"/solve/unknowns", "found string \"colour\""},
        {"/render/basis", "expected one of \"trilinear\", \"box\""},
        {"/render/precision", "expected one of \"fp32\", \"fp16\""}}},
      {"bad_rgb.json",
       Layer::Schema,
       2,
       false,
       {{"/volume/density_scale", "expected number > 0, found number 0"},
        {"/medium/albedo", "expected array of 3 numbers in [0, 1], found array [0.5, 0.5]"},
        {"/medium/anisotropy", "expected number in (-1, 1), found number 1"},
        {"/medium/emission/0", "expected number >= 0, found number -1"},
        {"/lighting/constant_radiance", "expected array of 3 numbers >= 0, found array [1, 1, 1, 1]"},
        {"/lighting/directional/0/irradiance/1", "expected number >= 0, found string \"1\""}}},
      {"bad_resolution.json",
       Layer::Schema,
       2,
       false,
       {{"/views/0/camera/fov_y_deg", "expected number in (0, 180), found number 0"},
        {"/views/0/camera/resolution/0", "expected integer in [1, 65536], found number 0"},
        {"/views/1/camera/fov_y_deg", "found number 180"},
        {"/views/1/camera/resolution/1", "expected integer in [1, 65536], found number -2"},
        {"/views/2/camera/resolution", "expected array of 2 integers in [1, 65536], found array [512]"}}},
      {"bad_camera_form.json",
       Layer::Schema,
       2,
       false,
       {{"/views/0/camera/camera_to_world", "unknown field \"camera_to_world\" for a look-at camera"},
        {"/views/1/camera",
         "incomplete: needs look_at and position (look-at camera) or camera_to_world (matrix camera)"},
        {"/views/2/camera/camera_to_world", "expected array of 16 numbers, found array [1, 0, 0, 0, 0, 1"},
        {"/views/3/camera", "expected look-at camera {"}}},
      {"bad_weight.json",
       Layer::Schema,
       2,
       false,
       {{"/views/0/weight", "expected one of \"alpha\", \"none\" or object {file}, found string \"alpha_channel\""},
        {"/views/1/weight", "expected one of \"alpha\", \"none\" or object {file}, found number 5"},
        {"/views/2/weight/fiel", "unknown field \"fiel\", did you mean \"file\"?"},
        {"/views/2/weight/file", "missing required field"},
        {"/solve/regularization/prior_value", "expected \"original\" or number >= 0, found string \"initial\""},
        {"/solve/qo", "expected number >= 0 or array of 3 numbers >= 0, found string \"zero\""}},
       {{"/solve/qo", "only used with unknowns \"extinction\""}}},
      {"bad_misc_values.json",
       Layer::Schema,
       2,
       false,
       {{"/device", "expected non-empty string or integer >= 0, found string \"\""},
        {"/volume/file", "expected non-empty string, found string \"\""},
        {"/volume/density_grid", "expected non-empty string"},
        {"/render/steps_per_voxel", "expected number in (0, 64], found number 0"},
        {"/render/early_termination_transmittance", "expected number in [0, 1), found number 1"},
        {"/outputs/renders", "duplicate entries"},
        {"/outputs/renders/2", "found string \"novle\""},
        {"/outputs/novel_views/count", "expected integer in [0, 1024], found number -1"},
        {"/outputs/novel_views/elevation_deg", "expected number in [-90, 90], found number 95"}}},

      // valid_stylize_extinction.json gives no render.scattering: "auto" keeps
      // single scattering there; "multiple" is refused.
      {"bad_extinction_multiple.json",
       Layer::Semantic,
       2,
       false,
       {{"/render/scattering", "extinction solves model single scattering only"}}},
      {"empty_views_stylize.json",
       Layer::Semantic,
       2,
       false,
       {{"/views", "task \"stylize\" needs at least one view with a target"}}},
      {"stylize_no_views_field.json",
       Layer::Semantic,
       2,
       false,
       {{"/views", "missing required field: task \"stylize\" needs at least one view"}}},
      {"missing_target_stylize.json",
       Layer::Semantic,
       2,
       false,
       {{"/views/1/target", "missing required field: task \"stylize\" needs a target image for every view"}}},
      {"camera_degenerate.json",
       Layer::Semantic,
       2,
       false,
       {{"/views/0/camera/look_at", "look_at [1, 2, 3] equals position"},
        {"/views/1/camera/up", "up [0, 2, 0] is parallel to the view direction [0, -5, 0]"},
        {"/views/2/camera/up", "the default up [0, 1, 0] (volume.up_axis \"y\") is parallel"},
        {"/views/3/camera/up", "up must not be the zero vector"},
        {"/views/4/camera/camera_to_world", "the last row must be [0, 0, 0, 1]"},
        {"/views/5/camera/camera_to_world", "singular"}}},
      {"cloud.json",
       Layer::Semantic,
       3,
       false,
       {{"/volume/file", "file not found: volumes/cloud_missing.vdb"},
        {"/lighting/environment/file", "file not found: /nonexistent/hdri/sky.exr"},
        {"/views/1/target/file", "file not found: shots/v1.exr"},
        {"/views/1/weight/file", "file not found: shots/w1.exr"}}},
      {"bad_paths_invalid.json",
       Layer::Semantic,
       2,  // a directory where a file belongs is a spec error, not a missing input
       false,
       {{"/views/0/target/file", "is a directory, expected a file: a_directory.exr"},
        {"/views/1/target/file", "file not found: shots/missing.exr"},
        {"/outputs/directory", "exists and is not a directory"}}},
      {"outputs_not_volstyle.json",
       Layer::Semantic,
       2,
       false,
       {{"/outputs/directory", "exists and is not a volstyle output directory (no result.json)"}}},
      {"bad_colorspace.json",
       Layer::Semantic,
       2,
       false,
       {{"/views/0/target/colorspace", "unknown colour space \"sRGB-ish\""},
        {"/views/1/target/colorspace", "cannot infer the colour space of \"v2.bmp\" from its extension"}}},
      {"duplicate_view_names.json",
       Layer::Semantic,
       2,
       false,
       {{"/views/1/name", "duplicate view name \"front\" (also used by /views/0/name)"}}},
      {"zero_light_direction.json",
       Layer::Semantic,
       2,
       false,
       {{"/lighting/directional/1/direction", "must not be the zero vector"}}},
      {"render_nothing.json",
       Layer::Semantic,
       2,
       false,
       {{"/views", "task \"render\" has nothing to render"}}},
      {"resolution_mismatch.json",
       Layer::Semantic,
       2,
       true,
       {{"/views/0/target/file", "image is 1920x1080 pixels but /views/0/camera/resolution is [960, 540]"},
        {"/solve/masks/0/file", "image is 32x32 pixels but /solve/masks/0/camera/resolution is [64, 64]"}}},
      {"camera_vs_volume.json",
       Layer::Semantic,
       2,
       true,
       {{"/views/1/camera", "the camera faces away from the volume"},
        {"/views/2/camera", "is outside the camera's field of view"},
        {"/views/4/camera", "the camera faces away from the volume"}},
       {{"/views/3/camera", "the camera is inside the volume's bounding box"}}},
      {"camera_lens_and_exr.json",
       Layer::Semantic,
       2,
       true,
       {{"/views/0/camera/focal_length", "either as fov_y_deg or as focal_length + horizontal_aperture, not both"},
        {"/views/1/camera/horizontal_aperture", "a filmback needs both focal_length and horizontal_aperture"},
        {"/views/2/camera/vertical_aperture", "the film aperture 36 x 24 has aspect 1.5000 but the resolution 64 x 64 has 1.0000"},
        {"/views/5/camera/from_exr", "no usable camera in w0.exr: no worldToCamera attribute"},
        {"/views/6/camera/from_exr", "file not found: shots/nope.exr"}}},
      {"many_errors.json",
       Layer::Schema,
       2,
       false,
       {{"/volume/density_scale", "expected number > 0"},
        {"/volume/file", "file not found: missing.vdb"},
        {"/views/0/camera/look_at", "equals position"},
        {"/views/0/target/colorspace", "unknown colour space \"nope\""},
        {"/views/1/extra", "unknown field \"extra\""},
        {"/views/1/target/file", "file not found: shots/v1.exr"},
        {"/solve/max_iterations", "expected integer in [1, 100000], found number 0"},
        {"/outputs/renders/1", "found string \"pictures\""}}},
  };
  return cases;
}

SemanticHooks fakeHooks() {
  SemanticHooks h;
  h.imageSize = [](const fs::path& p) -> std::optional<std::pair<int, int>> {
    const std::string name = p.filename().string();
    if (name == "v0.exr") return std::pair{1920, 1080};
    if (name == "w0.exr") return std::pair{960, 540};
    if (name == "m0.png") return std::pair{32, 32};
    return std::nullopt;
  };
  h.volumeBounds = [](const VolumeSpec&) -> std::optional<Bounds3> { return Bounds3{{-1, -1, -1}, {1, 1, 1}}; };
  h.exrCamera = [](const fs::path& p) -> ExrCameraResult {
    if (p.filename() != "v0.exr") return {std::nullopt, "no worldToCamera attribute"};
    CameraSpec c;
    c.form = CameraSpec::Form::Matrix;
    c.cameraToWorld = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 4, 0, 0, 0, 1};
    c.fovYDeg = 40;
    c.width = 1920;
    c.height = 1080;
    return {c, ""};
  };
  return h;
}

class SpecTest : public ::testing::Test {
 protected:
  void SetUp() override { volstyle::jobs::test::makeInputFixture(base.path()); }
  ParseResult parseCorpus(const std::string& file, bool hooks = false) const {
    ParseOptions o;
    o.base = base.path();
    if (hooks) o.hooks = fakeHooks();
    return parseJobText(volstyle::jobs::test::readText(kCorpus / file), file, o);
  }
  TempDir base{"volstyle_spec"};
};

std::string describe(const ValidationReport& r) { return r.format(); }

bool has(const ValidationReport& r, Diagnostic::Severity s, const Expect& e) {
  return std::any_of(r.diagnostics.begin(), r.diagnostics.end(), [&](const Diagnostic& d) {
    return d.severity == s && d.pointer == e.pointer && d.message.find(e.substring) != std::string::npos;
  });
}

std::size_t countOf(const ValidationReport& r, Diagnostic::Severity s) {
  return static_cast<std::size_t>(
      std::count_if(r.diagnostics.begin(), r.diagnostics.end(), [&](const Diagnostic& d) { return d.severity == s; }));
}

}  // namespace

TEST_F(SpecTest, EveryCorpusFileIsInTheTable) {
  std::set<std::string> inTable;
  for (const auto& c : corpusTable()) inTable.insert(c.file);
  for (const auto& entry : fs::directory_iterator(kCorpus))
    EXPECT_TRUE(inTable.count(entry.path().filename().string())) << entry.path() << " has no row in corpusTable()";
  for (const auto& f : inTable) EXPECT_TRUE(fs::exists(kCorpus / f)) << f;
}

TEST_F(SpecTest, CorpusFailsWithExpectedPointerAndMessage) {
  for (const auto& c : corpusTable()) {
    SCOPED_TRACE(c.file);
    const ParseResult r = parseCorpus(c.file, c.hooks);
    EXPECT_EQ(r.report.exitCode(), c.exitCode) << describe(r.report);
    EXPECT_EQ(r.spec.has_value(), c.exitCode == 0);
    for (const auto& e : c.errors)
      EXPECT_TRUE(has(r.report, Diagnostic::Severity::Error, e))
          << "missing error " << e.pointer << ": " << e.substring << "\ngot:\n"
          << describe(r.report);
    for (const auto& w : c.warnings)
      EXPECT_TRUE(has(r.report, Diagnostic::Severity::Warning, w))
          << "missing warning " << w.pointer << ": " << w.substring << "\ngot:\n"
          << describe(r.report);
    // All errors at once, and nothing else (no wrapper noise, no duplicates).
    EXPECT_EQ(countOf(r.report, Diagnostic::Severity::Error), c.errors.size()) << describe(r.report);
    EXPECT_EQ(countOf(r.report, Diagnostic::Severity::Warning), c.warnings.size()) << describe(r.report);
    // Every error names the file, what was expected and what was found.
    for (const auto& d : r.report.diagnostics) {
      if (d.severity != Diagnostic::Severity::Error) continue;
      EXPECT_EQ(d.file, c.file);
      EXPECT_FALSE(d.expected.empty()) << d.format();
      EXPECT_FALSE(d.found.empty()) << d.format();
      EXPECT_EQ(d.format().rfind(c.file + ": " + (d.pointer.empty() ? "" : d.pointer + ": "), 0), 0u) << d.format();
    }
  }
}

TEST_F(SpecTest, SchemaAndParserAgree) {
  const auto& schema = volstyle::jobs::detail::jobSchemaValidator();
  for (const auto& c : corpusTable()) {
    SCOPED_TRACE(c.file);
    if (c.layer == Layer::Syntax) continue;
    const json doc = json::parse(volstyle::jobs::test::readText(kCorpus / c.file));
    const bool accepted = schema.accepts(doc);
    if (c.layer == Layer::Schema) {
      EXPECT_FALSE(accepted) << "the schema alone should reject it";
    }
    if (c.layer == Layer::Valid) {
      EXPECT_TRUE(accepted);
    }
    if (c.layer == Layer::Semantic && c.file != "bad_version_major.json") {
      EXPECT_TRUE(accepted) << "only semantic checks should reject it";
    }
    // Whatever the parser accepts, the schema accepts, also in resolved form.
    const ParseResult r = parseCorpus(c.file, c.hooks);
    if (r.spec) {
      EXPECT_TRUE(accepted);
      EXPECT_TRUE(schema.accepts(toJson(*r.spec))) << toJson(*r.spec).dump(2);
    }
  }
}

TEST_F(SpecTest, ExamplesValidate) {
  const fs::path examples = VOLSTYLE_JOBS_EXAMPLES_DIR;
  int n = 0;
  if (fs::is_directory(examples))
    for (const auto& e : fs::directory_iterator(examples)) {
      if (e.path().extension() != ".json") continue;
      ++n;
      ParseOptions o;
      o.base = examples;
      o.checkFiles = false;  // examples run on data the project generates first
      const ParseResult r = parseJobFile(e.path(), o);
      EXPECT_TRUE(r.report.ok()) << r.report.format();
    }
  std::printf("[          ] %d example job(s) in %s\n", n, examples.string().c_str());
}

TEST_F(SpecTest, ResolvedSpecRoundTrips) {
  for (const auto& c : corpusTable()) {
    if (c.layer != Layer::Valid) continue;
    SCOPED_TRACE(c.file);
    const ParseResult r1 = parseCorpus(c.file);
    ASSERT_TRUE(r1.spec) << r1.report.format();
    const json j1 = toJson(*r1.spec);
    // The resolved form is base independent: parse it against another base.
    ParseOptions other;
    other.base = "/definitely/not/the/base";
    const ParseResult r2 = parseJobText(j1.dump(), "resolved.json", other);
    ASSERT_TRUE(r2.spec) << r2.report.format();
    EXPECT_EQ(*r2.spec, *r1.spec);
    EXPECT_EQ(toJson(*r2.spec), j1);
    // Every path in it is absolute.
    EXPECT_TRUE(r1.spec->volume.file.is_absolute());
    EXPECT_TRUE(r1.spec->outputs.directory.is_absolute());
    for (const auto& v : r1.spec->views) {
      if (v.target) {
        EXPECT_TRUE(v.target->file.is_absolute());
      }
    }
  }
}

namespace {
// Walk the schema, yielding (instance pointer, default) for every "default".
void collectDefaults(const json& root, const json& node, const std::string& at, std::vector<std::pair<std::string, json>>& out,
                     int depth = 0) {
  if (depth > 20 || !node.is_object()) return;
  const json* n = &node;
  if (n->contains("$ref")) n = &root.at(json::json_pointer((*n)["$ref"].get<std::string>().substr(1)));
  if (auto p = n->find("properties"); p != n->end())
    for (auto it = p->begin(); it != p->end(); ++it) {
      const std::string child = at + "/" + it.key();
      if (it.value().contains("default")) out.emplace_back(child, it.value()["default"]);
      collectDefaults(root, it.value(), child, out, depth + 1);
    }
  if (auto i = n->find("items"); i != n->end() && i->is_object()) collectDefaults(root, *i, at + "/0", out, depth + 1);
}

bool sameValue(const json& expected, const json& actual) {
  if (expected.is_number() && actual.is_array() && actual.size() == 3)  // qo: 0 -> [0, 0, 0]
    return std::all_of(actual.begin(), actual.end(), [&](const json& a) { return sameValue(expected, a); });
  if (expected.is_number() && actual.is_number()) return std::abs(expected.get<double>() - actual.get<double>()) < 1e-12;
  return expected == actual;
}
}  // namespace

TEST_F(SpecTest, DefaultsMatchTheSchema) {
  // A minimal stylize spec (one view, one mask, one light, no optional field
  // set) resolves to the schema's documented defaults.
  json doc = json::parse(volstyle::jobs::test::readText(kCorpus / "valid_stylize_minimal.json"));
  doc["schema_version"] = "1.1";  // the schema documents this version's defaults
  doc["solve"] = {{"masks", json::array({{{"camera", doc["views"][0]["camera"]}, {"file", "masks/m0.png"}}})}};
  doc["lighting"] = {{"directional", json::array({{{"direction", {0, 1, 0}}, {"irradiance", {1, 1, 1}}}})},
                     {"environment", {{"file", "env.exr"}}}};
  ParseOptions o;
  o.base = base.path();
  const ParseResult r = parseJobJson(doc, "minimal.json", o);
  ASSERT_TRUE(r.spec) << r.report.format();
  const json resolved = toJson(*r.spec);

  std::vector<std::pair<std::string, json>> defaults;
  collectDefaults(jobSchema(), jobSchema(), "", defaults);
  ASSERT_GT(defaults.size(), 30u);
  int checked = 0;
  for (const auto& [ptr, value] : defaults) {
    if (value.is_object() && value.empty()) continue;  // "{}": its members carry the defaults
    SCOPED_TRACE(ptr);
    const json::json_pointer jp(ptr);
    if (doc.contains(jp)) continue;  // given in the input, not defaulted
    ASSERT_TRUE(resolved.contains(jp)) << "resolved spec lacks " << ptr;
    EXPECT_TRUE(sameValue(value, resolved.at(jp))) << "schema default " << value.dump() << " vs resolved "
                                                    << resolved.at(jp).dump();
    ++checked;
  }
  EXPECT_GE(checked, 29);  // every documented leaf default was checked
  // Computed defaults.
  EXPECT_EQ(r.spec->outputs.directory, base.path() / "out" / "cloud_grade_v1");
  EXPECT_EQ(r.spec->views[0].target->colorspace, "");  // decided from the file at run time
  EXPECT_EQ(r.spec->views[0].camera.up, (Vec3{0, 1, 0}));
  // Render jobs carry no solve block.
  const ParseResult render = parseCorpus("valid_render_novel_only.json");
  ASSERT_TRUE(render.spec);
  EXPECT_FALSE(render.spec->solve.has_value());
  EXPECT_FALSE(toJson(*render.spec).contains("solve"));
}

// A view's weight defaults to "none" from schema 1.1 (a volstyle render's
// alpha is coverage, not confidence); a 1.0 spec that does not say keeps
// 1.0's "alpha"; a weight given is read as given in either.
TEST_F(SpecTest, ViewWeightDefaultFollowsTheSchemaVersion) {
  json doc = json::parse(volstyle::jobs::test::readText(kCorpus / "valid_stylize_minimal.json"));
  ParseOptions o;
  o.base = base.path();
  auto weightOf = [&](const std::string& version, const json& weight) {
    json d = doc;
    d["schema_version"] = version;
    if (!weight.is_null()) d["views"][0]["weight"] = weight;
    const ParseResult r = parseJobJson(d, "w.json", o);
    EXPECT_TRUE(r.spec) << r.report.format();
    return r.spec ? r.spec->views[0].weight.kind : WeightSpec::Kind::Image;
  };
  EXPECT_EQ(weightOf("1.1", nullptr), WeightSpec::Kind::None);
  EXPECT_EQ(weightOf("1.0", nullptr), WeightSpec::Kind::Alpha);
  EXPECT_EQ(weightOf("1.1", "alpha"), WeightSpec::Kind::Alpha);
  EXPECT_EQ(weightOf("1.0", "none"), WeightSpec::Kind::None);
}

TEST_F(SpecTest, RelativePathsResolveAgainstTheBase) {
  const ParseResult r = parseCorpus("valid_stylize_full.json");
  ASSERT_TRUE(r.spec) << r.report.format();
  const JobSpec& s = *r.spec;
  EXPECT_EQ(s.volume.file, base.path() / "cloud.vdb");
  EXPECT_EQ(s.lighting.environment->file, base.path() / "env.exr");
  EXPECT_EQ(s.views[1].weight.file, base.path() / "shots/w0.exr");
  EXPECT_EQ(s.outputs.directory, base.path() / "results/cloud_full");
  // Absolute paths stay as written.
  const ParseResult cloud = parseCorpus("cloud.json");
  EXPECT_TRUE(has(cloud.report, Diagnostic::Severity::Error,
                  {"/lighting/environment/file", "file not found: /nonexistent/hdri/sky.exr"}));
  // The message names the path as written and where it was looked for.
  EXPECT_TRUE(has(cloud.report, Diagnostic::Severity::Error,
                  {"/views/1/target/file", "(looked for " + (base.path() / "shots/v1.exr").string() + ")"}));
  // An empty base is the current directory.
  const fs::path cwd = fs::current_path();
  fs::current_path(base.path());
  const ParseResult fromCwd = parseJobText(volstyle::jobs::test::readText(kCorpus / "valid_stylize_minimal.json"), "m.json");
  fs::current_path(cwd);
  ASSERT_TRUE(fromCwd.spec) << fromCwd.report.format();
  EXPECT_EQ(fromCwd.spec->volume.file, base.path() / "cloud.vdb");
  // Without file checks a spec naming files that do not exist yet is valid.
  ParseOptions noFiles;
  noFiles.base = base.path();
  noFiles.checkFiles = false;
  EXPECT_TRUE(parseJobText(volstyle::jobs::test::readText(kCorpus / "cloud.json"), "cloud.json", noFiles).report.ok());
}

TEST_F(SpecTest, BriefErrorFormat) {
  const ParseResult r = parseCorpus("cloud.json");
  bool found = false;
  for (const auto& d : r.report.diagnostics)
    if (d.format().rfind("cloud.json: /views/1/target/file: file not found: shots/v1.exr", 0) == 0) found = true;
  EXPECT_TRUE(found) << r.report.format();
  EXPECT_EQ(r.report.exitCode(), 3);  // only missing inputs: retry later
  const json j = r.report.toJson();
  EXPECT_EQ(j["exit_code"], 3);
  EXPECT_EQ(j["diagnostics"][0]["kind"], "missing_input");
}

TEST_F(SpecTest, ColourSpacesAndCameras) {
  const ParseResult r = parseCorpus("valid_stylize_full.json");
  ASSERT_TRUE(r.spec);
  EXPECT_EQ(r.spec->views[0].target->colorspace, "acescg");        // canonical spelling of "ACEScg"
  EXPECT_EQ(r.spec->views[1].target->colorspace, "");  // not given: decided from the file when the job reads it
  EXPECT_EQ(r.spec->device, "NVIDIA");
  EXPECT_EQ(r.spec->frame, 1001);
  EXPECT_EQ(r.spec->views[1].camera.form, CameraSpec::Form::Matrix);
  EXPECT_EQ(r.spec->solve->regularization.priorValue, 0.25);
  EXPECT_EQ(r.spec->render.precision, Precision::Fp16);
  EXPECT_FALSE(r.spec->outputs.wants(RenderKind::Novel));
  EXPECT_EQ(defaultColorSpaceFor("a/b.EXR"), "scene_linear");
  EXPECT_EQ(defaultColorSpaceFor("x.tiff"), "srgb_texture");
  EXPECT_FALSE(defaultColorSpaceFor("x.bmp"));
  EXPECT_NE(std::find(knownColorSpaces().begin(), knownColorSpaces().end(), "scene_linear"), knownColorSpaces().end());

  // up_axis "z" makes [0, 0, 1] the default up.
  json doc = json::parse(volstyle::jobs::test::readText(kCorpus / "valid_stylize_minimal.json"));
  doc["volume"]["up_axis"] = "z";
  doc["views"][0]["camera"] = {{"position", {0, -4, 0}}, {"look_at", {0, 0, 0}}, {"fov_y_deg", 40}, {"resolution", {64, 64}}};
  ParseOptions o;
  o.base = base.path();
  const ParseResult z = parseJobJson(doc, "z.json", o);
  ASSERT_TRUE(z.spec) << z.report.format();
  EXPECT_EQ(z.spec->views[0].camera.up, (Vec3{0, 0, 1}));

  // The device index form becomes a string in the resolved spec.
  const ParseResult m = parseCorpus("valid_render_matrix.json");
  ASSERT_TRUE(m.spec);
  EXPECT_EQ(m.spec->device, "0");

  // Look-at camera frame: at (0,0,5) looking at the origin, camera -z is world -z.
  CameraSpec cam;
  cam.position = {0, 0, 5};
  cam.lookAt = {0, 0, 0};
  cam.up = {0, 1, 0};
  const Mat4 w = cam.worldFromCamera();
  const Mat4 expected{1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 5, 0, 0, 0, 1};
  for (int i = 0; i < 16; ++i) EXPECT_NEAR(w[i], expected[i], 1e-12) << i;
}

TEST_F(SpecTest, FilmbackAndExrCamerasResolveAndRoundTrip) {
  json doc = json::parse(volstyle::jobs::test::readText(kCorpus / "camera_lens_and_exr.json"));
  json views = json::array({doc["views"][3], doc["views"][4]});  // filmback_ok, exr_ok
  doc["views"] = views;
  ParseOptions o;
  o.base = base.path();
  o.hooks = fakeHooks();
  const ParseResult r = parseJobJson(doc, "lens.json", o);
  ASSERT_TRUE(r.spec) << r.report.format();
  const CameraSpec& film = r.spec->views[0].camera;
  ASSERT_TRUE(film.filmback);
  // 35 mm lens, 36 mm wide film, 96x64 pixels: tan(fovY/2) = 18/35 * 64/96.
  EXPECT_NEAR(film.fovYDeg, 2.0 * std::atan(18.0 / 35.0 * 64.0 / 96.0) * 180.0 / std::numbers::pi, 1e-12);
  const CameraSpec& exr = r.spec->views[1].camera;
  EXPECT_EQ(exr.form, CameraSpec::Form::FromExr);
  ASSERT_TRUE(exr.resolved());
  EXPECT_EQ(exr.width, 1920);
  EXPECT_EQ(exr.worldFromCamera()[11], 4.0);
  // The resolved spec keeps the lens as written and the EXR as the camera's source.
  const json resolved = toJson(*r.spec);
  EXPECT_EQ(resolved["views"][0]["camera"]["focal_length"], 35.0);
  EXPECT_FALSE(resolved["views"][0]["camera"].contains("fov_y_deg"));
  EXPECT_EQ(resolved["views"][1]["camera"], (json{{"from_exr", (base.path() / "shots/v0.exr").string()}}));
  const ParseResult again = parseJobJson(resolved, "resolved.json", o);
  ASSERT_TRUE(again.spec) << again.report.format();
  EXPECT_EQ(*again.spec, *r.spec);
}

TEST_F(SpecTest, MissingJobFile) {
  const ParseResult r = parseJobFile(base.path() / "nope.json");
  EXPECT_EQ(r.report.exitCode(), 3);
  EXPECT_NE(r.report.format().find("job file not found"), std::string::npos);
}
