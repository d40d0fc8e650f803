#include "jobs/spec/spec.hpp"

#include <charconv>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <fstream>
#include <limits>
#include <numbers>
#include <map>
#include <set>
#include <sstream>

#include <fmt/format.h>
#include <re2/re2.h>

#include "jobs/farm/frame_jobs.hpp"
#include "jobs/farm/frames.hpp"
#include "jobs/spec/json_limits.hpp"
#include "jobs/service/result.hpp"
#include "jobs/spec/schema_validation.hpp"
#include "jobs/spec/utf8_text.hpp"

namespace volstyle::jobs {

namespace fs = std::filesystem;
using nlohmann::json;

// ----- enums ---------------------------------------------------------------------

std::string_view toString(Task t) { return t == Task::Stylize ? "stylize" : "render"; }
std::string_view toString(RegularizationScale s) { return s == RegularizationScale::Data ? "data" : "absolute"; }
std::string_view toString(UpAxis a) { return a == UpAxis::Y ? "y" : "z"; }
std::string_view toString(Unknowns u) {
  switch (u) {
    case Unknowns::Emission: return "emission";
    case Unknowns::Albedo: return "albedo";
    case Unknowns::EmissionAlbedo: return "emission+albedo";
    case Unknowns::Extinction: return "extinction";
  }
  return "emission+albedo";
}
std::string_view toString(SolveMethod m) {
  switch (m) {
    case SolveMethod::Bounded: return "bounded";
    case SolveMethod::Cgls: return "cgls";
    case SolveMethod::CglsClamp: return "cgls_clamp";
  }
  return "bounded";
}
std::string_view toString(ExplainResidual e) {
  switch (e) {
    case ExplainResidual::Auto: return "auto";
    case ExplainResidual::Always: return "always";
    case ExplainResidual::Never: return "never";
  }
  return "auto";
}
std::string_view toString(Basis b) { return b == Basis::Trilinear ? "trilinear" : "box"; }
std::string_view toString(Precision p) { return p == Precision::Fp32 ? "fp32" : "fp16"; }
std::string_view toString(Traversal t) { return t == Traversal::March ? "march" : "exact"; }
std::string_view toString(Scattering s) {
  return s == Scattering::Single ? "single" : s == Scattering::Multiple ? "multiple" : "auto";
}
std::string_view toString(RenderKind k) {
  switch (k) {
    case RenderKind::Targets: return "targets";
    case RenderKind::Novel: return "novel";
    case RenderKind::Volume: return "volume";
  }
  return "targets";
}

bool OutputsSpec::wants(RenderKind k) const { return std::find(renders.begin(), renders.end(), k) != renders.end(); }

namespace {

template <class E, std::size_t N>
std::optional<E> enumFrom(const std::string& s, const std::array<E, N>& all) {
  for (E e : all)
    if (toString(e) == s) return e;
  return std::nullopt;
}

constexpr std::array<Task, 2> kTasks{Task::Stylize, Task::Render};
constexpr std::array<UpAxis, 2> kAxes{UpAxis::Y, UpAxis::Z};
constexpr std::array<Unknowns, 4> kUnknowns{Unknowns::Emission, Unknowns::Albedo, Unknowns::EmissionAlbedo,
                                            Unknowns::Extinction};
constexpr std::array<SolveMethod, 3> kMethods{SolveMethod::Bounded, SolveMethod::Cgls, SolveMethod::CglsClamp};
constexpr std::array<ExplainResidual, 3> kExplainResidual{ExplainResidual::Auto, ExplainResidual::Always,
                                                          ExplainResidual::Never};
constexpr std::array<Basis, 2> kBases{Basis::Trilinear, Basis::Box};
constexpr std::array<Precision, 2> kPrecisions{Precision::Fp32, Precision::Fp16};
constexpr std::array<Traversal, 2> kTraversals{Traversal::March, Traversal::Exact};
constexpr std::array<Scattering, 3> kScatterings{Scattering::Single, Scattering::Multiple, Scattering::Auto};
constexpr std::array<RenderKind, 3> kRenderKinds{RenderKind::Targets, RenderKind::Novel, RenderKind::Volume};
constexpr std::array<RegularizationScale, 2> kRegularizationScales{RegularizationScale::Data, RegularizationScale::Absolute};

// ----- small vector maths ----------------------------------------------------------

Vec3 sub(const Vec3& a, const Vec3& b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
double dot(const Vec3& a, const Vec3& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
Vec3 cross(const Vec3& a, const Vec3& b) {
  return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}
double norm(const Vec3& a) { return std::sqrt(dot(a, a)); }
Vec3 normalized(const Vec3& a) {
  const double n = norm(a);
  return n > 0 ? Vec3{a[0] / n, a[1] / n, a[2] / n} : a;
}

std::string fmtVec(const Vec3& v) { return fmt::format("[{}, {}, {}]", v[0], v[1], v[2]); }

Vec3 upVector(UpAxis a) { return a == UpAxis::Y ? Vec3{0, 1, 0} : Vec3{0, 0, 1}; }

std::string lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return s;
}

}  // namespace

Mat4 CameraSpec::worldFromCamera() const {
  if (form == Form::Matrix || form == Form::FromExr) return cameraToWorld;
  const Vec3 f = normalized(sub(lookAt, position));
  const Vec3 r = normalized(cross(f, up));
  const Vec3 u = cross(r, f);
  return {r[0], u[0], -f[0], position[0],  //
          r[1], u[1], -f[1], position[1],  //
          r[2], u[2], -f[2], position[2],  //
          0,    0,    0,     1};
}

double fovYDegFromFilmback(const FilmbackSpec& f, int width, int height) {
  const double tanHalfX = 0.5 * f.horizontalAperture / f.focalLength;
  return 2.0 * std::atan(tanHalfX * double(height) / double(std::max(1, width))) * 180.0 / std::numbers::pi;
}

// ----- colour spaces ---------------------------------------------------------------

const std::vector<std::string>& knownColorSpaces() {
  // Names of the OpenColorIO ACES studio config and its roles, plus common
  // aliases. To be replaced by the list of the active OCIO config.
  static const std::vector<std::string> names = {
      "scene_linear", "data",       "raw",       "lin_srgb", "lin_rec709", "lin_ap1", "lin_ap0",
      "acescg",       "aces2065-1", "acescct",   "srgb_texture", "srgb",  "rec709",  "g22_rec709",
      "linear",       "utility - raw"};
  return names;
}

std::optional<std::string> defaultColorSpaceFor(const fs::path& file) {
  const std::string ext = lower(file.extension().string());
  if (ext == ".exr" || ext == ".hdr") return "scene_linear";
  if (ext == ".png" || ext == ".jpg" || ext == ".jpeg" || ext == ".tif" || ext == ".tiff") return "srgb_texture";
  return std::nullopt;
}

// ----- diagnostics -------------------------------------------------------------

std::string Diagnostic::format() const {
  std::string out = file + ": ";
  if (!pointer.empty()) out += pointer + ": ";
  if (severity == Severity::Warning) out += "warning: ";
  out += message;
  return oneLine(out);  // field names from the spec may hold control characters
}

json Diagnostic::toJson() const {
  return json{{"severity", severity == Severity::Error ? "error" : "warning"},
              {"kind", kind == Kind::Invalid ? "invalid_spec" : "missing_input"},
              {"file", file},
              {"pointer", pointer},
              {"expected", expected},
              {"found", found},
              {"message", message}};
}

bool ValidationReport::ok() const { return errorCount() == 0; }

std::size_t ValidationReport::errorCount() const {
  return static_cast<std::size_t>(std::count_if(diagnostics.begin(), diagnostics.end(),
                                                [](const Diagnostic& d) { return d.severity == Diagnostic::Severity::Error; }));
}

int ValidationReport::exitCode() const {
  bool missing = false;
  for (const auto& d : diagnostics) {
    if (d.severity != Diagnostic::Severity::Error) continue;
    if (d.kind == Diagnostic::Kind::Invalid) return 2;
    missing = true;
  }
  return missing ? 3 : 0;
}

std::string ValidationReport::format() const {
  std::string out;
  for (const auto& d : diagnostics) out += d.format() + "\n";
  return out;
}

json ValidationReport::toJson() const {
  json arr = json::array();
  for (const auto& d : diagnostics) arr.push_back(d.toJson());
  return json{{"ok", ok()}, {"exit_code", exitCode()}, {"diagnostics", arr}};
}

const json& jobSchema() { return detail::jobSchemaValidator().schema(); }

// ----- the checker ---------------------------------------------------------------

namespace {

using Severity = Diagnostic::Severity;
using Kind = Diagnostic::Kind;

std::string ptr(const std::string& base, std::string_view token) {
  return base + "/" + detail::jsonPointerEscape(token);
}
std::string ptr(const std::string& base, std::size_t index) { return base + "/" + std::to_string(index); }

bool pointerWithin(const std::string& p, const std::string& prefix) {
  return p.size() >= prefix.size() && p.compare(0, prefix.size(), prefix) == 0 &&
         (p.size() == prefix.size() || p[prefix.size()] == '/');
}

class Checker {
 public:
  Checker(const json& doc, std::string name, const ParseOptions& opt) : doc_(doc), name_(std::move(name)), opt_(opt) {
    base_ = opt.base.empty() ? fs::current_path() : fs::absolute(opt.base);
    base_ = base_.lexically_normal();
  }

  void addIssues(std::vector<Diagnostic> diags) {
    for (auto& d : diags) report_.diagnostics.push_back(std::move(d));
  }

  ParseResult run() {
    ParseResult result;
    if (!checkVersion()) {
      result.report = std::move(report_);
      return result;
    }
    for (const auto& issue : detail::jobSchemaValidator().validate(doc_)) {
      error(issue.pointer, issue.message, issue.expected, issue.found);
      schemaBad_.push_back(issue.pointer);
    }
    checkMagnitudes(doc_, "");
    if (doc_.is_object()) {
      extract();
      semantic();
    }
    // Document order is not recoverable from a parsed object; sort by pointer
    // (numeric-aware) so related errors sit together and output is stable.
    std::stable_sort(report_.diagnostics.begin(), report_.diagnostics.end(),
                     [](const Diagnostic& a, const Diagnostic& b) { return pointerKey(a.pointer) < pointerKey(b.pointer); });
    result.report = std::move(report_);
    if (result.report.ok()) result.spec = std::move(spec_);
    return result;
  }

  static std::vector<std::string> pointerKey(const std::string& p) {
    std::vector<std::string> key;
    std::size_t i = 0;
    while (i < p.size()) {
      const std::size_t j = p.find('/', i + 1);
      std::string tok = p.substr(i + 1, j == std::string::npos ? std::string::npos : j - i - 1);
      if (!tok.empty() && std::all_of(tok.begin(), tok.end(), [](char c) { return c >= '0' && c <= '9'; }))
        tok = std::string(12 - std::min<std::size_t>(12, tok.size()), '0') + tok;
      key.push_back(std::move(tok));
      if (j == std::string::npos) break;
      i = j;
    }
    return key;
  }

 private:
  int docMinor_ = kSchemaMinor;  ///< the spec's own schema_version minor (checkVersion)
  const json& doc_;
  std::string name_;
  const ParseOptions& opt_;
  fs::path base_;
  ValidationReport report_;
  std::vector<std::string> schemaBad_;  // pointers with schema errors
  JobSpec spec_;
  bool stylize_ = true;
  std::optional<std::vector<int>> frameList_;  // the frames of a frame job (jobs/farm/frames.hpp)

  // ----- reporting -----
  void add(Severity s, Kind k, const std::string& pointer, std::string message, std::string expected = {},
           std::string found = {}) {
    Diagnostic d;
    d.severity = s;
    d.kind = k;
    d.file = name_;
    d.pointer = pointer;
    d.expected = std::move(expected);
    d.found = std::move(found);
    d.message = std::move(message);
    report_.diagnostics.push_back(std::move(d));
  }
  void error(const std::string& p, std::string m, std::string e = {}, std::string f = {}) {
    add(Severity::Error, Kind::Invalid, p, std::move(m), std::move(e), std::move(f));
  }
  void warning(const std::string& p, std::string m) { add(Severity::Warning, Kind::Invalid, p, std::move(m)); }

  /// No schema error at, above or below `p`: the value there is well-formed.
  bool clean(const std::string& p) const {
    for (const auto& b : schemaBad_)
      if (pointerWithin(b, p) || pointerWithin(p, b)) return false;
    return true;
  }

  // Every number within kMaxSpecMagnitude, named where it is (after the
  // schema, which reports its own tighter bounds first). Depth is bounded by
  // jsonBeyondLimits before parsing.
  void checkMagnitudes(const json& node, const std::string& p) {
    if (node.is_number()) {
      const double x = node.get<double>();
      if (!(std::abs(x) <= kMaxSpecMagnitude) && clean(p))
        error(p,
              fmt::format("number {} is beyond volstyle's range: every number in a spec is at most {:g} in "
                          "magnitude, so that the products and squared sums of the render stay finite",
                          node.dump(), kMaxSpecMagnitude),
              fmt::format("a number in [-{:g}, {:g}]", kMaxSpecMagnitude, kMaxSpecMagnitude), "number " + node.dump());
    } else if (node.is_array()) {
      for (std::size_t i = 0; i < node.size(); ++i) checkMagnitudes(node[i], ptr(p, i));
    } else if (node.is_object()) {
      for (auto it = node.begin(); it != node.end(); ++it) checkMagnitudes(it.value(), ptr(p, it.key()));
    }
  }

  // ----- layer 2: version -----
  bool checkVersion() {
    if (!doc_.is_object()) return true;  // the schema reports "expected object"
    auto it = doc_.find("schema_version");
    if (it == doc_.end() || !it->is_string()) return true;  // the schema reports it
    // RE2, not std::regex: libstdc++'s matcher recurses per character and a
    // long schema_version overflowed the stack (jobs/spec/schema_validation.cpp).
    static const re2::RE2 re(R"(([0-9]+)\.([0-9]+))");
    const std::string v = it->get<std::string>();
    std::string majorDigits, minorDigits;
    if (!re2::RE2::FullMatch(v, re, &majorDigits, &minorDigits)) return true;  // pattern error from the schema
    // Digits only (the regex); a part too long for an int is as unsupported as
    // any other number (std::stoi would throw out_of_range: a fuzz finding).
    const auto versionPart = [](const std::string& digits) {
      int value = 0;
      const auto r = std::from_chars(digits.data(), digits.data() + digits.size(), value);
      return r.ec == std::errc() ? value : std::numeric_limits<int>::max();
    };
    const int major = versionPart(majorDigits);
    const int minor = versionPart(minorDigits);
    docMinor_ = minor;
    if (major != kSchemaMajor) {
      error("/schema_version",
            fmt::format("unsupported schema_version \"{}\": this volstyle reads schema_version {}.x", v, kSchemaMajor),
            fmt::format("\"{}.x\"", kSchemaMajor), "\"" + v + "\"");
      return false;
    }
    if (minor > kSchemaMinor)
      warning("/schema_version", fmt::format("spec is schema_version {} but this volstyle knows {}; fields added "
                                             "after {} are reported as unknown",
                                             v, kSchemaVersion, kSchemaVersion));
    return true;
  }

  // ----- layer 3: typed extraction (lenient: malformed values keep defaults) -----
  static const json* member(const json& obj, const char* key) {
    if (!obj.is_object()) return nullptr;
    auto it = obj.find(key);
    return it == obj.end() ? nullptr : &*it;
  }
  static void readString(const json& obj, const char* key, std::string& out) {
    if (auto v = member(obj, key); v && v->is_string()) out = v->get<std::string>();
  }
  static void readNumber(const json& obj, const char* key, double& out) {
    if (auto v = member(obj, key); v && v->is_number()) out = v->get<double>();
  }
  static void readInt(const json& obj, const char* key, int& out) {
    if (auto v = member(obj, key); v && v->is_number_integer()) {
      const auto x = v->get<long long>();
      if (x >= std::numeric_limits<int>::min() && x <= std::numeric_limits<int>::max()) out = static_cast<int>(x);
    }
  }
  static void readBool(const json& obj, const char* key, bool& out) {
    if (auto v = member(obj, key); v && v->is_boolean()) out = v->get<bool>();
  }
  static bool toVec3(const json* v, Vec3& out) {
    if (!v || !v->is_array() || v->size() != 3) return false;
    for (std::size_t i = 0; i < 3; ++i)
      if (!(*v)[i].is_number()) return false;
    for (std::size_t i = 0; i < 3; ++i) out[i] = (*v)[i].get<double>();
    return true;
  }
  static void readVec3(const json& obj, const char* key, Vec3& out) { toVec3(member(obj, key), out); }
  template <class E, std::size_t N>
  static void readEnum(const json& obj, const char* key, E& out, const std::array<E, N>& all) {
    if (auto v = member(obj, key); v && v->is_string())
      if (auto e = enumFrom(v->get<std::string>(), all)) out = *e;
  }

  fs::path resolve(const std::string& written) const {
    const fs::path p(written);
    return (p.is_absolute() ? p : base_ / p).lexically_normal();
  }

  // Reads a path field, resolves it; checks the file when `input`.
  std::optional<fs::path> readPath(const json& obj, const char* key, const std::string& p, bool input) {
    auto v = member(obj, key);
    if (!v || !v->is_string() || v->get<std::string>().empty()) return std::nullopt;
    const std::string written = v->get<std::string>();
    const fs::path resolved = resolve(written);
    if (hasFramePattern(written)) {
      if (clean(p)) checkFramePath(p, written, resolved, input);
      return resolved;
    }
    if (input && clean(p)) checkInputFile(p, written, resolved);
    return resolved;
  }

  // ----- frame jobs (jobs/farm/frames.hpp, jobs/farm/frame_jobs.hpp) -----
  void readFrames(const json& d) {
    auto f = member(d, "frames");
    if (!f || !clean("/frames")) return;
    const std::string text = f->is_string() ? f->get<std::string>() : f->dump();
    FrameRangeResult r = parseFrameRange(text);
    if (!r.ok()) {
      error("/frames", r.error, "a frame range such as \"1-100x2\"", "\"" + text + "\"");
      return;
    }
    if (spec_.frame)
      error("/frame", "give either frame (one frame, recorded only) or frames (a frame sequence), not both",
            "frame or frames", "both");
    spec_.frames = text;
    frameList_ = std::move(r.frames);
  }

  // A path with a frame token: only in a frame job; an input must exist for
  // every frame (missing ones listed compactly).
  void checkFramePath(const std::string& p, const std::string& written, const fs::path& resolved, bool input) {
    if (!frameList_) {
      if (doc_.contains("frames")) return;  // an invalid range, reported at /frames
      error(p, "\"" + written + "\" holds a frame pattern (#, $F, %d) but the job has no \"frames\" range",
            "a path without frame tokens, or a top-level \"frames\"", "\"" + written + "\"");
      return;
    }
    if (!input || !opt_.checkFiles) return;
    const std::vector<int> missing = missingFrameFiles(resolved, *frameList_);
    if (!missing.empty())
      add(Severity::Error, Kind::MissingInput, p, missingFramesMessage(written, resolved, missing),
          "an existing file for every frame", "\"" + written + "\"");
  }

  // The file of the first frame, for checks that read one file (image sizes,
  // volume bounds); the path itself for other jobs.
  fs::path firstFrameFile(const fs::path& file) const {
    if (!frameList_ || frameList_->empty() || !hasFramePattern(file.string())) return file;
    return fs::path(substituteFrame(file.string(), frameList_->front()));
  }

  void checkInputFile(const std::string& p, const std::string& written, const fs::path& resolved) {
    if (!opt_.checkFiles) return;
    std::error_code ec;
    const auto st = fs::status(resolved, ec);
    const std::string where = fs::path(written) == resolved ? std::string{} : " (looked for " + resolved.string() + ")";
    if (!fs::exists(st)) {
      add(Severity::Error, Kind::MissingInput, p, "file not found: " + written + where, "an existing file",
          "\"" + written + "\"");
    } else if (fs::is_directory(st)) {
      error(p, "is a directory, expected a file: " + written + where, "a file", "a directory");
    } else if (::access(resolved.c_str(), R_OK) != 0) {
      add(Severity::Error, Kind::MissingInput, p, "cannot read file: " + written + where, "a readable file",
          "\"" + written + "\"");
    }
  }

  CameraSpec readCamera(const json& cam, const std::string& p) {
    CameraSpec c;
    c.up = upVector(spec_.volume.upAxis);
    if (!cam.is_object()) return c;
    if (cam.contains("from_exr")) {
      c.form = CameraSpec::Form::FromExr;
      c.width = c.height = 0;
      if (auto f = readPath(cam, "from_exr", ptr(p, "from_exr"), true)) c.exrFile = *f;
      std::error_code ec;
      if (opt_.hooks.exrCamera && clean(ptr(p, "from_exr")) && fs::is_regular_file(firstFrameFile(c.exrFile), ec)) {
        ExrCameraResult r = opt_.hooks.exrCamera(firstFrameFile(c.exrFile));
        if (r.camera) {
          c.cameraToWorld = r.camera->cameraToWorld;
          c.fovYDeg = r.camera->fovYDeg;
          c.width = r.camera->width;
          c.height = r.camera->height;
        } else {
          error(ptr(p, "from_exr"), "no usable camera in " + c.exrFile.filename().string() + ": " + r.error,
                "an EXR with worldToCamera and worldToNDC attributes", "\"" + c.exrFile.string() + "\"");
        }
      }
      return c;
    }
    c.form = cam.contains("camera_to_world") ? CameraSpec::Form::Matrix : CameraSpec::Form::LookAt;
    readVec3(cam, "position", c.position);
    readVec3(cam, "look_at", c.lookAt);
    readVec3(cam, "up", c.up);
    if (auto m = member(cam, "camera_to_world"); m && m->is_array() && m->size() == 16 &&
                                                 std::all_of(m->begin(), m->end(), [](const json& x) { return x.is_number(); }))
      for (std::size_t i = 0; i < 16; ++i) c.cameraToWorld[i] = (*m)[i].get<double>();
    readNumber(cam, "fov_y_deg", c.fovYDeg);
    if (auto r = member(cam, "resolution"); r && r->is_array() && r->size() == 2 && (*r)[0].is_number_integer() &&
                                            (*r)[1].is_number_integer()) {
      c.width = (*r)[0].get<int>();
      c.height = (*r)[1].get<int>();
    }
    readLens(cam, c, p);
    if (clean(p)) checkCamera(cam, c, p);
    return c;
  }

  // The lens: exactly one of fov_y_deg or a filmback (focal_length +
  // horizontal_aperture [+ vertical_aperture]).
  void readLens(const json& cam, CameraSpec& c, const std::string& p) {
    const bool fov = cam.contains("fov_y_deg");
    const bool focal = cam.contains("focal_length"), hAp = cam.contains("horizontal_aperture"),
               vAp = cam.contains("vertical_aperture");
    if (fov && (focal || hAp || vAp)) {
      error(ptr(p, focal ? "focal_length" : hAp ? "horizontal_aperture" : "vertical_aperture"),
            "give the lens either as fov_y_deg or as focal_length + horizontal_aperture, not both",
            "one lens description", "both");
      return;
    }
    if (!fov && !focal && !hAp) {
      error(ptr(p, "fov_y_deg"), "the camera has no lens: set fov_y_deg, or focal_length and horizontal_aperture",
            "fov_y_deg or focal_length + horizontal_aperture", "nothing");
      return;
    }
    if (fov) return;
    if (!focal || !hAp) {
      error(ptr(p, focal ? "horizontal_aperture" : "focal_length"),
            std::string("a filmback needs both focal_length and horizontal_aperture; ") +
                (focal ? "horizontal_aperture" : "focal_length") + " is missing",
            "focal_length and horizontal_aperture", "only one of them");
      return;
    }
    FilmbackSpec f;
    readNumber(cam, "focal_length", f.focalLength);
    readNumber(cam, "horizontal_aperture", f.horizontalAperture);
    if (vAp) {
      double v = 0.0;
      readNumber(cam, "vertical_aperture", v);
      f.verticalAperture = v;
    }
    c.filmback = f;
    if (!clean(p) || c.width <= 0 || c.height <= 0) return;
    c.fovYDeg = fovYDegFromFilmback(f, c.width, c.height);
    if (f.verticalAperture) {
      const double filmAspect = f.horizontalAperture / *f.verticalAperture;
      const double imageAspect = double(c.width) / double(c.height);
      if (std::abs(filmAspect / imageAspect - 1.0) > 1e-3)
        error(ptr(p, "vertical_aperture"),
              fmt::format("the film aperture {} x {} has aspect {:.4f} but the resolution {} x {} has {:.4f}; volstyle "
                          "renders square pixels with the horizontal aperture spanning the width, so this camera "
                          "would not match the DCC's (drop vertical_aperture or fix the resolution)",
                          f.horizontalAperture, *f.verticalAperture, filmAspect, c.width, c.height, imageAspect),
              fmt::format("aspect {:.4f}", imageAspect), fmt::format("aspect {:.4f}", filmAspect));
    }
  }

  void checkCamera(const json& cam, const CameraSpec& c, const std::string& p) {
    if (c.form == CameraSpec::Form::LookAt) {
      const Vec3 dir = sub(c.lookAt, c.position);
      const double scale = std::max({1.0, norm(c.position), norm(c.lookAt)});
      if (norm(dir) <= 1e-9 * scale) {
        error(ptr(p, "look_at"),
              fmt::format("look_at {} equals position: the camera has no view direction", fmtVec(c.lookAt)),
              "a point different from position", fmtVec(c.lookAt));
        return;
      }
      const bool givenUp = cam.contains("up");
      if (norm(c.up) == 0.0) {
        error(ptr(p, "up"), "up must not be the zero vector", "a non-zero vector", fmtVec(c.up));
        return;
      }
      const double s = norm(cross(normalized(dir), normalized(c.up)));
      if (s < 1e-6) {
        if (givenUp)
          error(ptr(p, "up"),
                fmt::format("up {} is parallel to the view direction {}; choose an up vector across it", fmtVec(c.up),
                            fmtVec(dir)),
                "a vector not parallel to look_at - position", fmtVec(c.up));
        else
          error(ptr(p, "up"),
                fmt::format("the default up {} (volume.up_axis \"{}\") is parallel to the view direction {}; set "
                            "camera.up",
                            fmtVec(c.up), toString(spec_.volume.upAxis), fmtVec(dir)),
                "a vector not parallel to look_at - position", "nothing");
      }
    } else {
      const Mat4& m = c.cameraToWorld;
      const bool affine = std::abs(m[12]) < 1e-9 && std::abs(m[13]) < 1e-9 && std::abs(m[14]) < 1e-9 &&
                          std::abs(m[15] - 1.0) < 1e-9;
      if (!affine) {
        error(ptr(p, "camera_to_world"),
              fmt::format("the last row must be [0, 0, 0, 1] (row-major matrix), found [{}, {}, {}, {}]", m[12], m[13],
                          m[14], m[15]),
              "[0, 0, 0, 1] as the last row", fmt::format("[{}, {}, {}, {}]", m[12], m[13], m[14], m[15]));
        return;
      }
      const double det = m[0] * (m[5] * m[10] - m[6] * m[9]) - m[1] * (m[4] * m[10] - m[6] * m[8]) +
                         m[2] * (m[4] * m[9] - m[5] * m[8]);
      if (std::abs(det) < 1e-12) {
        error(ptr(p, "camera_to_world"), "the rotation part is singular (zero determinant)", "an invertible 3x3 part",
              "determinant 0");
      } else if (det < 0) {
        warning(ptr(p, "camera_to_world"), "the matrix mirrors (negative determinant); expected a right-handed camera");
      }
    }
  }

  // The spec from the document, section by section (each reads its own part
  // of doc_ and reports at its own pointers).
  void extract() {
    const json& d = doc_;
    readHeader(d);
    readVolumeSection(d);
    readMediumSection(d);
    readLightingSection(d);
    readViewsSection(d);
    readSolveSection(d);
    readRenderSection(d);
    readOutputsSection(d);
  }

  // job_id, task, frames, device.
  void readHeader(const json& d) {
    // The resolved spec conforms to the schema version this build knows (any
    // field of a newer minor version was reported as unknown).
    spec_.schemaVersion = std::string(kSchemaVersion);
    readString(d, "job_id", spec_.jobId);
    readEnum(d, "task", spec_.task, kTasks);
    stylize_ = spec_.task == Task::Stylize;
    if (auto f = member(d, "frame"); f && f->is_number_integer()) {
      int frame = 0;
      readInt(d, "frame", frame);
      spec_.frame = frame;
    }
    readFrames(d);  // before any path: patterned paths are checked per frame
    if (auto dev = member(d, "device")) {
      if (dev->is_string()) spec_.device = dev->get<std::string>();
      if (dev->is_number_integer()) spec_.device = std::to_string(dev->get<long long>());
    }
    readBool(d, "allow_cpu_fallback", spec_.allowCpuFallback);
  }

  // "volume": the file and the grids it names.
  void readVolumeSection(const json& d) {
    if (auto v = member(d, "volume"); v && v->is_object()) {
      VolumeSpec& vol = spec_.volume;
      if (auto f = readPath(*v, "file", "/volume/file", true)) vol.file = *f;
      readString(*v, "density_grid", vol.densityGrid);
      if (auto g = member(*v, "albedo_grid"); g && g->is_string()) vol.albedoGrid = g->get<std::string>();
      if (auto g = member(*v, "emission_grid"); g && g->is_string()) vol.emissionGrid = g->get<std::string>();
      if (auto g = member(*v, "refractive_index_grid"); g && g->is_string()) vol.refractiveIndexGrid = g->get<std::string>();
      if (auto g = member(*v, "anisotropy_grid"); g && g->is_string()) vol.anisotropyGrid = g->get<std::string>();
      readNumber(*v, "density_scale", vol.densityScale);
      readEnum(*v, "up_axis", vol.upAxis, kAxes);
      const std::string ext = lower(vol.file.extension().string());
      if (!vol.file.empty() && ext != ".vdb" && ext != ".nvdb" && clean("/volume/file"))
        warning("/volume/file", "expected an OpenVDB file (.vdb), found extension \"" + ext + "\"");
    }
  }

  // "medium": constant albedo and emission where the volume has no grids for them.
  void readMediumSection(const json& d) {
    if (auto m = member(d, "medium"); m && m->is_object()) {
      readVec3(*m, "albedo", spec_.medium.albedo);
      readVec3(*m, "emission", spec_.medium.emission);
      readNumber(*m, "anisotropy", spec_.medium.anisotropy);  // (-1, 1): the schema's bounds
    }
  }

  // "lighting": environment map, constant radiance, directional lights, light directions.
  void readLightingSection(const json& d) {
    if (auto l = member(d, "lighting"); l && l->is_object()) {
      LightingSpec& L = spec_.lighting;
      if (auto e = member(*l, "environment"); e && e->is_object()) {
        EnvironmentSpec env;
        if (auto f = readPath(*e, "file", "/lighting/environment/file", true)) env.file = *f;
        env.colorspace = readColourSpace(*e, "/lighting/environment", env.file);
        readNumber(*e, "intensity", env.intensity);
        readNumber(*e, "rotation_deg", env.rotationDeg);
        L.environment = env;
      }
      readVec3(*l, "constant_radiance", L.constantRadiance);
      if (auto dirs = member(*l, "directional"); dirs && dirs->is_array()) {
        for (std::size_t i = 0; i < dirs->size(); ++i) {
          const json& item = (*dirs)[i];
          const std::string p = ptr("/lighting/directional", i);
          DirectionalLight light;
          if (item.is_object()) {
            readVec3(item, "direction", light.direction);
            readVec3(item, "irradiance", light.irradiance);
          }
          if (clean(ptr(p, "direction")) && item.contains("direction") && norm(light.direction) == 0.0)
            error(ptr(p, "direction"), "the light direction must not be the zero vector", "a non-zero vector",
                  fmtVec(light.direction));
          L.directional.push_back(light);
        }
      }
      readInt(*l, "light_directions", L.lightDirections);
    }
  }

  // "views": cameras and, for stylize, their painted targets.
  void readViewsSection(const json& d) {
    if (auto views = member(d, "views"); views && views->is_array()) {
      for (std::size_t i = 0; i < views->size(); ++i) spec_.views.push_back(readView((*views)[i], ptr("/views", i)));
    }
  }

  // "solve" (stylize only; its defaults follow the schema version).
  void readSolveSection(const json& d) {
    if (auto s = member(d, "solve"); s && s->is_object()) {
      if (!stylize_) warning("/solve", "ignored for task \"render\"");
      SolveSpec solve = readSolve(*s);
      if (stylize_) spec_.solve = solve;
    } else if (stylize_) {
      spec_.solve = defaultSolve();
    }
  }

  // "render": march settings, render.auto and what it keeps as given, and the
  // checks that tie the render settings to the volume and the task.
  void readRenderSection(const json& d) {
    if (auto r = member(d, "render"); r && r->is_object()) {
      readNumber(*r, "steps_per_voxel", spec_.render.stepsPerVoxel);
      readEnum(*r, "basis", spec_.render.basis, kBases);
      readEnum(*r, "traversal", spec_.render.traversal, kTraversals);
      readEnum(*r, "precision", spec_.render.precision, kPrecisions);
      readNumber(*r, "early_termination_transmittance", spec_.render.earlyTerminationTransmittance);
      readBool(*r, "auto", spec_.render.automatic);
      readNumber(*r, "accuracy", spec_.render.accuracy);
      readInt(*r, "solve_coarsening", spec_.render.solveCoarsening);
      readInt(*r, "solve_refinement", spec_.render.solveRefinement);
      readEnum(*r, "scattering", spec_.render.scattering, kScatterings);
    }
    // render.auto: which of the fields it would choose the spec gives (those
    // win). A `pinned` list (what resolved specs carry) says it explicitly.
    const json* pinnedList = nullptr;
    if (auto r = member(d, "render"); r && r->is_object()) pinnedList = member(*r, "pinned");
    if (spec_.render.automatic && pinnedList && pinnedList->is_array()) {
      for (const auto& f : *pinnedList)
        if (f.is_string()) spec_.render.pinned.push_back(f.get<std::string>());
    } else if (spec_.render.automatic) {
      for (std::string_view field : kAutoFields) {
        const json* at = &d;
        std::string_view rest = field.substr(1);
        while (at && !rest.empty()) {
          const auto slash = rest.find('/');
          at = member(*at, std::string(rest.substr(0, slash)).c_str());
          rest = slash == std::string_view::npos ? std::string_view{} : rest.substr(slash + 1);
        }
        if (at) spec_.render.pinned.emplace_back(field);
      }
    }
    // A finer solve grid: 1, 2 or 4 per axis, on its own (a coarser one is the other way).
    if (spec_.render.solveRefinement != 1 && clean("/render/solve_refinement")) {
      if (spec_.render.solveRefinement != 2 && spec_.render.solveRefinement != 4)
        error("/render/solve_refinement", fmt::format("must be 1, 2 or 4, got {}", spec_.render.solveRefinement));
      else if (spec_.task != Task::Stylize)
        error("/render/solve_refinement", "refines the grid a stylize job solves on; a render job renders the input");
      else if (spec_.render.isPinned("/render/solve_coarsening") && spec_.render.solveCoarsening > 1)
        error("/render/solve_refinement", "cannot be combined with /render/solve_coarsening above 1: give one of them");
      else if (spec_.volume.refractiveIndexGrid)
        error("/render/solve_refinement", "is not available with /volume/refractive_index_grid (the index field keeps "
                                          "the input grid)");
    }
    // The orders of scattering depend on σt: an extinction solve keeps single
    // scattering ("auto" chooses it there and says so).
    if (spec_.render.scattering == Scattering::Multiple && stylize_ && spec_.solve &&
        spec_.solve->unknowns == Unknowns::Extinction && clean("/render/scattering"))
      error("/render/scattering",
            "extinction solves model single scattering only (the orders of scattering depend on the extinction being "
            "solved); use \"single\" or \"auto\"",
            "\"single\" or \"auto\" with solve.unknowns \"extinction\"", "string \"multiple\"");
    // Curved rays follow the ray equation step by step; the exact traversal walks straight cells.
    if (spec_.volume.refractiveIndexGrid && spec_.render.traversal == Traversal::Exact && clean("/render/traversal"))
      error("/render/traversal",
            "\"exact\" cannot follow curved rays; with /volume/refractive_index_grid use \"march\" (the default)");
  }

  // "outputs": where and what a job writes.
  void readOutputsSection(const json& d) {
    spec_.outputs.directory = base_ / "out" / (spec_.jobId.empty() ? "job" : spec_.jobId);
    if (auto o = member(d, "outputs"); o && o->is_object()) {
      if (auto dir = readPath(*o, "directory", "/outputs/directory", false)) spec_.outputs.directory = *dir;
      if (auto r = member(*o, "renders"); r && r->is_array()) {
        spec_.outputs.renders.clear();
        for (const auto& k : *r)
          if (k.is_string())
            if (auto e = enumFrom(k.get<std::string>(), kRenderKinds)) spec_.outputs.renders.push_back(*e);
      }
      if (auto n = member(*o, "novel_views"); n && n->is_object()) {
        readInt(*n, "count", spec_.outputs.novelViews.count);
        readNumber(*n, "elevation_deg", spec_.outputs.novelViews.elevationDeg);
        readNumber(*n, "distance_scale", spec_.outputs.novelViews.distanceScale);
      }
    }
    // Frames of a frame job never share an output directory (frame_jobs.hpp).
    if (frameList_) spec_.outputs.directory = frameOutputPattern(spec_.outputs.directory);
  }

  // `colorspace` of an image input at `p`: the name given (checked against the
  // active OCIO config's names, spelled as the config spells it), or the default
  // for the file's extension.
  std::string readColourSpace(const json& obj, const std::string& p, const fs::path& file) {
    if (auto cs = member(obj, "colorspace"); cs && cs->is_string()) {
      std::string name = cs->get<std::string>();
      if (!clean(ptr(p, "colorspace"))) return name;
      const std::vector<std::string> known =
          opt_.hooks.colourSpaceNames ? opt_.hooks.colourSpaceNames() : knownColorSpaces();
      auto it = std::find_if(known.begin(), known.end(), [&](const std::string& k) { return lower(k) == lower(name); });
      if (it != known.end()) return *it;
      std::vector<std::string> quoted;
      for (const auto& k : known) quoted.push_back("\"" + k + "\"");
      error(ptr(p, "colorspace"), fmt::format("unknown colour space \"{}\" (known: {})", name, fmt::join(quoted, ", ")),
            "a known colour space name", "\"" + name + "\"");
      return name;
    }
    // Not given: "" = the file's own declaration (an EXR's colorInteropID /
    // volstyle:colourSpace), else the default by sample type, decided when the
    // job reads the file (io/target_image.hpp). Only the extension is checked here.
    if (file.empty() || defaultColorSpaceFor(file)) return {};
    if (clean(ptr(p, "file")))
      error(ptr(p, "colorspace"),
            fmt::format("cannot infer the colour space of \"{}\" from its extension; set colorspace",
                        file.filename().string()),
            "a colour space name", "nothing");
    return {};
  }

  ViewSpec readView(const json& v, const std::string& p) {
    ViewSpec view;
    if (!v.is_object()) return view;
    readString(v, "name", view.name);
    if (auto cam = member(v, "camera")) view.camera = readCamera(*cam, ptr(p, "camera"));
    if (auto t = member(v, "target"); t && t->is_object()) {
      TargetSpec target;
      const std::string tp = ptr(p, "target");
      if (auto f = readPath(*t, "file", ptr(tp, "file"), true)) target.file = *f;
      target.colorspace = readColourSpace(*t, tp, target.file);
      view.target = target;
    }
    if (docMinor_ < 1) view.weight.kind = WeightSpec::Kind::Alpha;  // schema 1.0's default
    if (auto w = member(v, "weight")) {
      if (w->is_string()) {
        view.weight.kind = w->get<std::string>() == "none" ? WeightSpec::Kind::None : WeightSpec::Kind::Alpha;
      } else if (w->is_object()) {
        view.weight.kind = WeightSpec::Kind::Image;
        if (auto f = readPath(*w, "file", ptr(ptr(p, "weight"), "file"), true)) view.weight.file = *f;
      }
    }
    return view;
  }

  // Schema 1.0's defaults where 1.1 changed them (what a 1.0 spec that does
  // not say meant when it was written).
  SolveSpec defaultSolve() const {
    SolveSpec solve;
    if (docMinor_ < 1) solve.maxIterations = 20;
    return solve;
  }

  SolveSpec readSolve(const json& s) {
    SolveSpec solve = defaultSolve();
    readEnum(s, "unknowns", solve.unknowns, kUnknowns);
    readEnum(s, "method", solve.method, kMethods);
    readInt(s, "max_iterations", solve.maxIterations);
    readNumber(s, "tolerance", solve.tolerance);
    readNumber(s, "target_noise", solve.targetNoise);
    readEnum(s, "explain_residual", solve.explainResidual, kExplainResidual);
    if (auto r = member(s, "regularization"); r && r->is_object()) {
      readNumber(*r, "laplacian", solve.regularization.laplacian);
      readNumber(*r, "magnitude", solve.regularization.magnitude);
      readNumber(*r, "prior", solve.regularization.prior);
      readEnum(*r, "scale", solve.regularization.scale, kRegularizationScales);
      // Schema 1.0 had absolute weights only: a 1.0 spec that gives weights
      // keeps that reading unless it names a scale (1.1 added data-relative
      // weights and made them the default).
      const bool weightsGiven = r->contains("laplacian") || r->contains("magnitude") || r->contains("prior");
      if (docMinor_ < 1 && weightsGiven && !r->contains("scale")) {
        solve.regularization.scale = RegularizationScale::Absolute;
        warning("/solve/regularization",
                "schema_version 1.0 weights are absolute (factors of the sums of squares, which mean something else "
                "on every scene): read so here. Set \"scale\": \"data\" (schema 1.1) for weights relative to the "
                "data term, which mean the same on any scene");
      }
      if (auto pv = member(*r, "prior_value"); pv && pv->is_number()) solve.regularization.priorValue = pv->get<double>();
    }
    const bool extinction = solve.unknowns == Unknowns::Extinction;
    if (auto masks = member(s, "masks"); masks && masks->is_array()) {
      if (!extinction && !masks->empty() && stylize_)
        warning("/solve/masks", "masks are only used with unknowns \"extinction\"");
      for (std::size_t i = 0; i < masks->size(); ++i) {
        const json& m = (*masks)[i];
        const std::string p = ptr("/solve/masks", i);
        MaskSpec mask;
        if (m.is_object()) {
          if (auto cam = member(m, "camera")) mask.camera = readCamera(*cam, ptr(p, "camera"));
          if (auto f = readPath(m, "file", ptr(p, "file"), true)) mask.file = *f;
        }
        solve.masks.push_back(mask);
      }
    }
    if (auto q = member(s, "qo")) {
      if (q->is_number()) solve.qo = {q->get<double>(), q->get<double>(), q->get<double>()};
      else toVec3(q, solve.qo);
      if (!extinction && stylize_) warning("/solve/qo", "qo is only used with unknowns \"extinction\"");
    }
    return solve;
  }

  // ----- layer 4: semantic checks across fields -----
  void semantic() {
    const bool viewsClean = clean("/views");
    // Task-dependent rules only when the task itself is valid (no cascades).
    if (!clean("/task") || !doc_.contains("task")) {
      hookChecks();
      return semanticCommon();
    }
    if (stylize_ && !doc_.contains("views")) {
      error("/views", "missing required field: task \"stylize\" needs at least one view with a target",
            "array of at least 1 view", "nothing");
    } else if (stylize_ && viewsClean && spec_.views.empty()) {
      error("/views", "task \"stylize\" needs at least one view with a target", "array of at least 1 view",
            "empty array");
    }
    if (!stylize_ && clean("/views") && spec_.views.empty() &&
        !(spec_.outputs.wants(RenderKind::Novel) && spec_.outputs.novelViews.count > 0) && clean("/outputs"))
      error("/views", "task \"render\" has nothing to render: no views and no novel views", "at least one view",
            "empty array");

    if (auto views = member(doc_, "views"); views && views->is_array() && stylize_) {
      for (std::size_t i = 0; i < views->size(); ++i)
        if ((*views)[i].is_object() && !(*views)[i].contains("target"))
          error(ptr(ptr("/views", i), "target"),
                "missing required field: task \"stylize\" needs a target image for every view",
                "object {file, colorspace}", "nothing");
    }
    semanticCommon();
    hookChecks();
  }

  // "." and ".." match the name pattern but are not names: as a job id the
  // default output directory out/. is the shared output root itself (serve
  // published onto it), out/.. its parent; as a view name a hidden file.
  static bool onlyDots(const std::string& name) {
    return !name.empty() && name.find_first_not_of('.') == std::string::npos;
  }

  void semanticCommon() {
    if (onlyDots(spec_.jobId) && clean("/job_id"))
      error("/job_id", fmt::format("job_id \"{}\" is reserved: it names a directory, not a job (give it a letter or digit)",
                                   spec_.jobId),
            "a name with a letter, digit, '_' or '-'", "\"" + spec_.jobId + "\"");
    std::map<std::string, std::size_t> names;
    if (auto views = member(doc_, "views"); views && views->is_array()) {
      for (std::size_t i = 0; i < spec_.views.size() && i < views->size(); ++i) {
        const std::string p = ptr("/views", i);
        const ViewSpec& v = spec_.views[i];
        if (!(*views)[i].is_object()) continue;
        if (onlyDots(v.name) && clean(ptr(p, "name")))
          error(ptr(p, "name"), fmt::format("view name \"{}\" is reserved (it names a directory, not a view)", v.name),
                "a name with a letter, digit, '_' or '-'", "\"" + v.name + "\"");
        if (!v.name.empty() && clean(ptr(p, "name"))) {
          auto [it, inserted] = names.emplace(v.name, i);
          if (!inserted)
            error(ptr(p, "name"),
                  fmt::format("duplicate view name \"{}\" (also used by /views/{}/name)", v.name, it->second),
                  "a name unique within the job", "\"" + v.name + "\"");
        }
      }
    }

    if (clean("/outputs/directory")) {
      std::error_code ec;
      // A frame job: every frame's own directory (the first bad one is reported).
      std::vector<fs::path> outs{spec_.outputs.directory};
      if (frameList_) {
        outs.clear();
        for (int f : *frameList_) outs.emplace_back(substituteFrame(spec_.outputs.directory.string(), f));
      }
      const std::size_t errorsBefore = report_.errorCount();
      for (const fs::path& out : outs) {
      if (report_.errorCount() > errorsBefore) break;
      const std::string where =
          doc_.contains("outputs") && doc_["outputs"].contains("directory") ? "/outputs/directory" : "/job_id";
      if (fs::exists(out, ec) && !fs::is_directory(out, ec))
        error(where, "the output directory " + out.string() + " exists and is not a directory",
              "a directory or nothing", "a file");
      else if (!isReplaceableOutput(out))
        error(where,
              "the output directory " + out.string() +
                  " exists and is not a volstyle output directory (no result.json); volstyle replaces its output "
                  "directory as a whole, so choose a new or empty one",
              "a new, empty or earlier volstyle output directory", "a directory with other files");
      else if (const std::string conflict = nestedOutputConflict(out); !conflict.empty())
        error(where, "the output directory " + conflict, "a directory outside every other published output",
              "nested outputs");
      }
    }
  }

  void checkImageSize(const fs::path& pattern, const std::string& filePtr, const CameraSpec& cam,
                      const std::string& camPtr) {
    const fs::path file = firstFrameFile(pattern);
    if (!opt_.hooks.imageSize || file.empty() || !clean(filePtr) || !clean(camPtr) || !cam.resolved()) return;
    std::error_code ec;
    if (!fs::is_regular_file(file, ec)) return;
    const auto size = opt_.hooks.imageSize(file);
    if (!size) return;
    if (size->first != cam.width || size->second != cam.height)
      error(filePtr,
            fmt::format("image is {}x{} pixels but {}/resolution is [{}, {}]", size->first, size->second, camPtr,
                        cam.width, cam.height),
            fmt::format("an image of {}x{} pixels", cam.width, cam.height),
            fmt::format("{}x{} pixels", size->first, size->second));
  }

  void checkVisibility(const Bounds3& b, const CameraSpec& cam, const std::string& camPtr) {
    if (!clean(camPtr) || !cam.resolved()) return;
    const Mat4 m = cam.worldFromCamera();
    const Vec3 right = normalized({m[0], m[4], m[8]});
    const Vec3 up = normalized({m[1], m[5], m[9]});
    const Vec3 back = normalized({m[2], m[6], m[10]});
    const Vec3 pos{m[3], m[7], m[11]};
    if (norm(right) == 0 || norm(up) == 0 || norm(back) == 0) return;
    const double tanY = std::tan(cam.fovYDeg * std::numbers::pi / 360.0);
    const double tanX = tanY * cam.width / std::max(1, cam.height);
    int behind = 0, outR = 0, outL = 0, outT = 0, outB = 0;
    for (int c = 0; c < 8; ++c) {
      const Vec3 corner{(c & 1) ? b.max[0] : b.min[0], (c & 2) ? b.max[1] : b.min[1], (c & 4) ? b.max[2] : b.min[2]};
      const Vec3 d = sub(corner, pos);
      const double x = dot(d, right), y = dot(d, up), depth = -dot(d, back);
      behind += depth <= 0;
      outR += x > tanX * depth;
      outL += x < -tanX * depth;
      outT += y > tanY * depth;
      outB += y < -tanY * depth;
    }
    const bool inside = pos[0] >= b.min[0] && pos[0] <= b.max[0] && pos[1] >= b.min[1] && pos[1] <= b.max[1] &&
                        pos[2] >= b.min[2] && pos[2] <= b.max[2];
    const std::string box = fmt::format("{} .. {}", fmtVec(b.min), fmtVec(b.max));
    if (inside) {
      warning(camPtr, "the camera is inside the volume's bounding box " + box);
    } else if (behind == 8) {
      error(camPtr, "the camera faces away from the volume (bounding box " + box + " is behind it)",
            "a camera looking at the volume", "the volume behind the camera");
    } else if (outR == 8 || outL == 8 || outT == 8 || outB == 8) {
      error(camPtr, "the volume (bounding box " + box + ") is outside the camera's field of view",
            "a camera that sees the volume", "the volume outside the frame");
    }
  }

  void hookChecks() {
    for (std::size_t i = 0; i < spec_.views.size(); ++i) {
      const ViewSpec& v = spec_.views[i];
      const std::string p = ptr("/views", i);
      const std::string camPtr = ptr(p, "camera");
      if (v.target) checkImageSize(v.target->file, ptr(ptr(p, "target"), "file"), v.camera, camPtr);
      if (v.weight.kind == WeightSpec::Kind::Image)
        checkImageSize(v.weight.file, ptr(ptr(p, "weight"), "file"), v.camera, camPtr);
    }
    if (spec_.solve)
      for (std::size_t i = 0; i < spec_.solve->masks.size(); ++i) {
        const std::string p = ptr("/solve/masks", i);
        checkImageSize(spec_.solve->masks[i].file, ptr(p, "file"), spec_.solve->masks[i].camera, ptr(p, "camera"));
      }

    if (!opt_.hooks.volumeBounds || !clean("/volume")) return;
    std::error_code ec;
    VolumeSpec firstVolume = spec_.volume;  // a frame job: the first frame's volume
    firstVolume.file = firstFrameFile(spec_.volume.file);
    if (!fs::is_regular_file(firstVolume.file, ec)) return;
    const auto bounds = opt_.hooks.volumeBounds(firstVolume);
    if (!bounds) return;
    for (std::size_t i = 0; i < spec_.views.size(); ++i)
      checkVisibility(*bounds, spec_.views[i].camera, ptr(ptr("/views", i), "camera"));
    if (spec_.solve)
      for (std::size_t i = 0; i < spec_.solve->masks.size(); ++i)
        checkVisibility(*bounds, spec_.solve->masks[i].camera, ptr(ptr("/solve/masks", i), "camera"));
  }
};

}  // namespace

ParseResult parseJobJson(const json& document, const std::string& displayName, const ParseOptions& options) {
  Checker checker(document, displayName, options);
  return checker.run();
}

ParseResult parseJobText(std::string_view text, const std::string& displayName, const ParseOptions& options) {
  std::vector<std::string> duplicates;
  // Deep nesting would overflow the stack in dump / schema validation, and
  // very long strings cost every check that reads them (jobs/spec/json_limits.hpp).
  if (auto beyond = jsonBeyondLimits(text)) {
    ParseResult r;
    Diagnostic d;
    d.file = displayName;
    d.message = "invalid JSON: " + *beyond;
    d.expected = jsonLimitsText();
    d.found = beyond->rfind("nesting", 0) == 0 ? "deeper nesting" : "a longer string";
    r.report.diagnostics.push_back(d);
    return r;
  }
  json doc;
  try {
    doc = parseJsonNotingDuplicates(text, duplicates);
  } catch (const json::exception& e) {  // parse_error, and out_of_range (406) for numbers like 1e400
    std::string what = e.what();
    // "[json.exception.parse_error.101] parse error at line 3, column 5: ..." -> "parse error at line 3, ..."
    if (auto pos = what.find("] "); pos != std::string::npos) what = what.substr(pos + 2);
    ParseResult r;
    Diagnostic d;
    d.file = displayName;
    d.message = "invalid JSON: " + validUtf8(what);  // the message quotes the raw bytes read
    d.expected = "a JSON document";
    d.found = "a syntax error";
    r.report.diagnostics.push_back(d);
    return r;
  }
  ParseResult r = parseJobJson(doc, displayName, options);
  if (!duplicates.empty()) {
    std::vector<Diagnostic> dups;
    for (const auto& p : duplicates) {
      Diagnostic d;
      d.file = displayName;
      d.pointer = p;
      d.message = "duplicate field: it appears more than once in its object (remove one; JSON readers keep only one)";
      d.expected = "each field once";
      d.found = "a repeated field";
      dups.push_back(d);
    }
    r.report.diagnostics.insert(r.report.diagnostics.begin(), dups.begin(), dups.end());
    r.spec.reset();
  }
  return r;
}

ParseResult parseJobFile(const fs::path& file, const ParseOptions& options) {
  std::ifstream in(file, std::ios::binary);
  if (!in) {
    ParseResult r;
    Diagnostic d;
    d.kind = Diagnostic::Kind::MissingInput;
    d.file = file.string();
    std::error_code ec;
    d.message = fs::exists(file, ec) ? "cannot read the job file" : "job file not found";
    d.expected = "a readable JSON file";
    d.found = "nothing";
    r.report.diagnostics.push_back(d);
    return r;
  }
  std::ostringstream ss;
  ss << in.rdbuf();
  return parseJobText(ss.str(), file.string(), options);
}

// ----- serialisation --------------------------------------------------------------

namespace {
json vec(const std::array<double, 3>& v) { return json::array({v[0], v[1], v[2]}); }

json cameraJson(const CameraSpec& c) {
  json j;
  if (c.form == CameraSpec::Form::FromExr) return {{"from_exr", c.exrFile.string()}};
  if (c.form == CameraSpec::Form::LookAt) {
    j["position"] = vec(c.position);
    j["look_at"] = vec(c.lookAt);
    j["up"] = vec(c.up);
  } else {
    j["camera_to_world"] = json(c.cameraToWorld);
  }
  if (c.filmback) {
    j["focal_length"] = c.filmback->focalLength;
    j["horizontal_aperture"] = c.filmback->horizontalAperture;
    if (c.filmback->verticalAperture) j["vertical_aperture"] = *c.filmback->verticalAperture;
  } else {
    j["fov_y_deg"] = c.fovYDeg;
  }
  j["resolution"] = json::array({c.width, c.height});
  return j;
}
}  // namespace

bool RenderSettings::isPinned(std::string_view pointer) const {
  return std::find(pinned.begin(), pinned.end(), pointer) != pinned.end();
}

json toJson(const JobSpec& s) {
  json j;
  j["schema_version"] = s.schemaVersion;
  j["job_id"] = s.jobId;
  j["task"] = toString(s.task);
  if (s.frame) j["frame"] = *s.frame;
  if (s.frames) j["frames"] = *s.frames;
  j["device"] = s.device;
  j["allow_cpu_fallback"] = s.allowCpuFallback;

  json vol{{"file", s.volume.file.string()},
           {"density_grid", s.volume.densityGrid},
           {"density_scale", s.volume.densityScale},
           {"up_axis", toString(s.volume.upAxis)}};
  if (s.volume.albedoGrid) vol["albedo_grid"] = *s.volume.albedoGrid;
  if (s.volume.emissionGrid) vol["emission_grid"] = *s.volume.emissionGrid;
  if (s.volume.refractiveIndexGrid) vol["refractive_index_grid"] = *s.volume.refractiveIndexGrid;
  if (s.volume.anisotropyGrid) vol["anisotropy_grid"] = *s.volume.anisotropyGrid;
  j["volume"] = vol;

  j["medium"] = {{"albedo", vec(s.medium.albedo)}, {"emission", vec(s.medium.emission)}, {"anisotropy", s.medium.anisotropy}};

  json light;
  if (s.lighting.environment) {
    light["environment"] = {{"file", s.lighting.environment->file.string()},
                            {"intensity", s.lighting.environment->intensity},
                            {"rotation_deg", s.lighting.environment->rotationDeg}};
    if (!s.lighting.environment->colorspace.empty())
      light["environment"]["colorspace"] = s.lighting.environment->colorspace;
  }
  light["constant_radiance"] = vec(s.lighting.constantRadiance);
  light["directional"] = json::array();
  for (const auto& d : s.lighting.directional)
    light["directional"].push_back({{"direction", vec(d.direction)}, {"irradiance", vec(d.irradiance)}});
  light["light_directions"] = s.lighting.lightDirections;
  j["lighting"] = light;

  j["views"] = json::array();
  for (const auto& v : s.views) {
    json view{{"name", v.name}, {"camera", cameraJson(v.camera)}};
    if (v.target) {
      view["target"] = {{"file", v.target->file.string()}};
      if (!v.target->colorspace.empty()) view["target"]["colorspace"] = v.target->colorspace;
    }
    switch (v.weight.kind) {
      case WeightSpec::Kind::Alpha: view["weight"] = "alpha"; break;
      case WeightSpec::Kind::None: view["weight"] = "none"; break;
      case WeightSpec::Kind::Image: view["weight"] = {{"file", v.weight.file.string()}}; break;
    }
    j["views"].push_back(view);
  }

  if (s.solve) {
    const SolveSpec& sv = *s.solve;
    json reg{{"laplacian", sv.regularization.laplacian},
             {"magnitude", sv.regularization.magnitude},
             {"prior", sv.regularization.prior},
             {"scale", toString(sv.regularization.scale)}};
    reg["prior_value"] = sv.regularization.priorValue ? json(*sv.regularization.priorValue) : json("original");
    json masks = json::array();
    for (const auto& m : sv.masks) masks.push_back({{"camera", cameraJson(m.camera)}, {"file", m.file.string()}});
    j["solve"] = {{"unknowns", toString(sv.unknowns)},
                  {"method", toString(sv.method)},
                  {"max_iterations", sv.maxIterations},
                  {"tolerance", sv.tolerance},
                  {"target_noise", sv.targetNoise},
                  {"explain_residual", toString(sv.explainResidual)},
                  {"regularization", reg},
                  {"masks", masks},
                  {"qo", vec(sv.qo)}};
  }

  j["render"] = {{"steps_per_voxel", s.render.stepsPerVoxel},
                 {"basis", toString(s.render.basis)},
                 {"traversal", toString(s.render.traversal)},
                 {"precision", toString(s.render.precision)},
                 {"early_termination_transmittance", s.render.earlyTerminationTransmittance},
                 {"auto", s.render.automatic},
                 {"accuracy", s.render.accuracy},
                 {"solve_coarsening", s.render.solveCoarsening},
                 {"solve_refinement", s.render.solveRefinement},
                 {"scattering", toString(s.render.scattering)}};
  // Every value is written (defaults filled in); with auto on, `pinned` says
  // which of them auto keeps, so the resolved spec parses back to the same pins.
  if (s.render.automatic) j["render"]["pinned"] = s.render.pinned;

  json renders = json::array();
  for (auto k : s.outputs.renders) renders.push_back(toString(k));
  j["outputs"] = {{"directory", s.outputs.directory.string()},
                  {"renders", renders},
                  {"novel_views",
                   {{"count", s.outputs.novelViews.count},
                    {"elevation_deg", s.outputs.novelViews.elevationDeg},
                    {"distance_scale", s.outputs.novelViews.distanceScale}}}};
  return j;
}

}  // namespace volstyle::jobs
