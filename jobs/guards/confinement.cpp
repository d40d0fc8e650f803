#include "jobs/guards/confinement.hpp"

#include <stdexcept>
#include <system_error>

#include <fmt/format.h>

namespace volstyle::jobs {

namespace fs = std::filesystem;

namespace {

std::string joinRoots(const std::vector<fs::path>& roots) {
  if (roots.empty()) return "none";
  std::string out;
  for (const auto& r : roots) {
    if (!out.empty()) out += ", ";
    out += r.string();
  }
  return out;
}

std::vector<fs::path> canonicalRoots(const std::vector<fs::path>& roots, const std::string& option) {
  std::vector<fs::path> out;
  for (const auto& r : roots) {
    std::error_code ec;
    const fs::path c = fs::canonical(fs::absolute(r), ec);
    if (ec) throw std::invalid_argument(fmt::format("{} {}: {}", option, r.string(), ec.message()));
    if (!fs::is_directory(c, ec)) throw std::invalid_argument(fmt::format("{} {}: not a directory", option, r.string()));
    out.push_back(c);
  }
  return out;
}

const fs::path* rootHolding(const fs::path& resolved, const std::vector<fs::path>& roots) {
  for (const auto& r : roots)
    if (isWithin(resolved, r)) return &r;
  return nullptr;
}

// One path field of the spec: checked, and replaced by its resolved form.
struct PathField {
  std::string pointer;
  fs::path* path;
  bool output = false;
};

}  // namespace

PathPolicy PathPolicy::fromRoots(const std::vector<fs::path>& inputRoots, const std::vector<fs::path>& outputRoots,
                                 const std::vector<fs::path>& forbiddenOutputRoots, const std::string& inputOption,
                                 const std::string& outputOption) {
  PathPolicy p;
  p.enabled = true;
  p.inputRoots = canonicalRoots(inputRoots, inputOption);
  p.outputRoots = canonicalRoots(outputRoots, outputOption);
  for (const auto& f : forbiddenOutputRoots) p.forbiddenOutputRoots.push_back(resolvePath(fs::absolute(f)));
  return p;
}

std::string PathPolicy::describe() const {
  if (!enabled) return "path confinement off: jobs may read and write any path this process can";
  std::string s = fmt::format("inputs only below: {}; outputs only below: {}", joinRoots(inputRoots), joinRoots(outputRoots));
  if (!forbiddenOutputRoots.empty()) s += fmt::format("; never below: {}", joinRoots(forbiddenOutputRoots));
  return s;
}

fs::path resolvePath(const fs::path& path) {
  std::error_code ec;
  const fs::path abs = fs::absolute(path, ec);
  if (ec) return path.lexically_normal();
  fs::path r = fs::weakly_canonical(abs, ec);
  if (ec) return abs.lexically_normal();
  return r.lexically_normal();
}

bool isWithin(const fs::path& resolved, const fs::path& root) {
  auto r = root.begin(), p = resolved.begin();
  for (; r != root.end(); ++r, ++p) {
    if (r->empty()) continue;  // a trailing separator of the root
    if (p == resolved.end() || *p != *r) return false;
  }
  return true;
}

bool inputAllowed(const fs::path& path, const PathPolicy& policy, std::string* why) {
  if (!policy.enabled) return true;
  const fs::path resolved = resolvePath(path);
  if (rootHolding(resolved, policy.inputRoots)) {
    // Inputs are regular files: a FIFO or device would block or feed the
    // reader forever, a directory is a mistake. (Absent is allowed: it may be
    // produced later, and the loader reports it as missing.)
    std::error_code ec;
    const auto st = fs::status(resolved, ec);
    if (ec || !fs::exists(st) || fs::is_regular_file(st)) return true;
    if (why) *why = fmt::format("input is not a regular file: {}", path.string());
    return false;
  }
  if (why)
    *why = fmt::format("input outside the allowed input roots: {}{} (allowed: {})", path.string(),
                       resolved == path ? "" : " resolves to " + resolved.string(), joinRoots(policy.inputRoots));
  return false;
}

bool outputAllowed(const fs::path& dir, const PathPolicy& policy, std::string* why) {
  if (!policy.enabled) return true;
  const fs::path resolved = resolvePath(dir);
  const std::string shown = dir.string() + (resolved == dir ? "" : " resolves to " + resolved.string());
  for (const auto& f : policy.forbiddenOutputRoots)
    if (isWithin(resolved, f)) {
      if (why) *why = fmt::format("output directory inside {}, where jobs may not write: {}", f.string(), shown);
      return false;
    }
  const fs::path* root = rootHolding(resolved, policy.outputRoots);
  if (!root) {
    if (why)
      *why = fmt::format("output directory outside the allowed output roots: {} (allowed: {})", shown,
                         joinRoots(policy.outputRoots));
    return false;
  }
  if (resolved == *root) {
    // Publication renames the directory and stages it as a sibling: the root
    // itself would put both outside the root.
    if (why) *why = fmt::format("the output directory must be below the output root, not the root itself: {}", shown);
    return false;
  }
  return true;
}

ConfinedJob confineJobPaths(const JobSpec& spec, const PathPolicy& policy, const std::string& displayName) {
  ConfinedJob out;
  JobSpec s = spec;
  if (!policy.enabled) {
    out.spec = std::move(s);
    return out;
  }
  std::vector<PathField> fields;
  fields.push_back({"/volume/file", &s.volume.file});
  if (s.lighting.environment) fields.push_back({"/lighting/environment/file", &s.lighting.environment->file});
  auto cameraFields = [&](const std::string& at, CameraSpec& c) {
    if (c.form == CameraSpec::Form::FromExr) fields.push_back({at + "/from_exr", &c.exrFile});
  };
  for (size_t i = 0; i < s.views.size(); ++i) {
    ViewSpec& v = s.views[i];
    const std::string at = fmt::format("/views/{}", i);
    cameraFields(at + "/camera", v.camera);
    if (v.target) fields.push_back({at + "/target/file", &v.target->file});
    if (v.weight.kind == WeightSpec::Kind::Image) fields.push_back({at + "/weight/file", &v.weight.file});
  }
  if (s.solve)
    for (size_t i = 0; i < s.solve->masks.size(); ++i) {
      const std::string at = fmt::format("/solve/masks/{}", i);
      cameraFields(at + "/camera", s.solve->masks[i].camera);
      fields.push_back({at + "/file", &s.solve->masks[i].file});
    }
  fields.push_back({"/outputs/directory", &s.outputs.directory, true});

  for (const PathField& f : fields) {
    std::string why;
    const bool ok = f.output ? outputAllowed(*f.path, policy, &why) : inputAllowed(*f.path, policy, &why);
    if (!ok) {
      Diagnostic d;
      d.file = displayName;
      d.pointer = f.pointer;
      d.expected = f.output ? "a directory below " + joinRoots(policy.outputRoots)
                            : "a file below " + joinRoots(policy.inputRoots);
      d.found = resolvePath(*f.path).string();
      d.message = why;
      out.errors.push_back(std::move(d));
      continue;
    }
    // Inputs run on exactly what was checked. The output directory keeps its
    // lexical form (the spool stages and publishes by that name, and it
    // resolves to the checked place).
    if (!f.output) *f.path = resolvePath(*f.path);
  }
  if (out.errors.empty()) out.spec = std::move(s);
  return out;
}

SemanticHooks confineHooks(SemanticHooks hooks, const PathPolicy& policy) {
  if (!policy.enabled) return hooks;
  if (hooks.imageSize)
    hooks.imageSize = [inner = hooks.imageSize, policy](const fs::path& p) -> std::optional<std::pair<int, int>> {
      if (!inputAllowed(p, policy)) return std::nullopt;
      return inner(p);
    };
  if (hooks.volumeBounds)
    hooks.volumeBounds = [inner = hooks.volumeBounds, policy](const VolumeSpec& v) -> std::optional<Bounds3> {
      if (!inputAllowed(v.file, policy)) return std::nullopt;
      return inner(v);
    };
  if (hooks.exrCamera)
    hooks.exrCamera = [inner = hooks.exrCamera, policy](const fs::path& p) -> ExrCameraResult {
      std::string why;
      if (!inputAllowed(p, policy, &why)) return ExrCameraResult{std::nullopt, why};
      return inner(p);
    };
  return hooks;
}

}  // namespace volstyle::jobs
