#include "stylize/stylize.hpp"

#include "core/errors.hpp"
#include "operators/device_scene.hpp"
#include "operators/ray_operator.hpp"
#include "solve/device_space.hpp"

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <chrono>
#include <cmath>
#include <limits>

namespace volstyle {

namespace {
constexpr float kUnbounded = 3.0e38f;  // "no upper bound" in float bound vectors

double luminance(glm::dvec3 c) { return 0.2126 * c.r + 0.7152 * c.g + 0.0722 * c.b; }

}  // namespace

// DESIGN.md: "unknowns restricted to voxels that matter".
std::vector<uint8_t> voxelsThatMatter(const Medium& m, Basis basis) {
  const SparseGrid& g = m.grid;
  std::vector<uint8_t> matters(g.slotCount(), 0);
  const int reach = basis == Basis::Trilinear ? 1 : 0;
  for (uint32_t s = 0; s < g.slotCount(); ++s) {
    if (m.sigmaT.at(s) <= 0.0f) continue;
    glm::ivec3 v = g.voxelOfSlot(s);
    for (int dz = -reach; dz <= reach; ++dz)
      for (int dy = -reach; dy <= reach; ++dy)
        for (int dx = -reach; dx <= reach; ++dx) {
          uint32_t n = g.slot(v + glm::ivec3(dx, dy, dz));
          if (n != kInvalidSlot) matters[n] = 1;
        }
  }
  return matters;
}

namespace {

// Pixel (column, row) a world point projects to, or nullopt when behind the camera
// or outside the image.
std::optional<glm::ivec2> project(const Camera& cam, glm::dvec3 world) {
  glm::dvec3 p = glm::dvec3(glm::inverse(cam.worldFromCamera) * glm::dvec4(world, 1.0));
  if (p.z >= -1e-9) return std::nullopt;
  double t = std::tan(glm::radians(cam.fovYDegrees) * 0.5), aspect = double(cam.width) / cam.height;
  double nx = (p.x / -p.z) / (t * aspect), ny = (p.y / -p.z) / t;
  int px = int(std::floor((nx + 1.0) * 0.5 * cam.width)), py = int(std::floor((1.0 - ny) * 0.5 * cam.height));
  if (px < 0 || py < 0 || px >= cam.width || py >= cam.height) return std::nullopt;
  return glm::ivec2(px, py);
}
}  // namespace

SolveMethod parseSolveMethod(const std::string& s) {
  if (s == "bounded") return SolveMethod::Bounded;
  if (s == "cgls") return SolveMethod::Cgls;
  if (s == "cgls_clamp") return SolveMethod::CglsClamp;
  throw SettingError("solve method must be bounded, cgls or cgls_clamp, got \"" + s + "\"");
}

const char* name(SolveMethod m) {
  switch (m) {
    case SolveMethod::Bounded: return "bounded";
    case SolveMethod::Cgls: return "cgls";
    case SolveMethod::CglsClamp: return "cgls_clamp";
  }
  return "?";
}

StylizeResult stylize(const vk::Context& ctx, const Medium& medium, const EnvironmentMap& env,
                      const std::vector<DirectionalLight>& lights, const std::vector<TargetView>& targets,
                      const StylizeSettings& settings) {
  if (targets.empty()) throw SettingError("stylize needs at least one target view");
  for (const auto& t : targets)
    if (t.target.width != t.camera.width || t.target.height != t.camera.height)
      throw SettingError(fmt::format("view '{}': target is {}x{} but the camera renders {}x{}", t.name, t.target.width,
                                     t.target.height, t.camera.width, t.camera.height));

  StylizeResult result;
  result.medium = medium;
  const Linearisation lin = settings.unknowns;
  const SparseGrid& grid = medium.grid;
  const size_t slots = grid.slotCount();

  DeviceScene scene(ctx, medium, env);
  auto t0 = std::chrono::steady_clock::now();
  scene.computeInscatter(sampleLightDirections(env, lights, settings.lightDirections, settings.lightSeed), settings.march);
  result.inscatterSeconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();

  std::vector<Camera> cams;
  for (const auto& t : targets) cams.push_back(t.camera);
  RayOperator op(scene, cams, settings.march);
  const size_t nRes = op.residualSize(), nUnk = op.unknownSize(lin);

  // Targets and weights in residual layout (RGB + an unused 4th component).
  std::vector<float> target(nRes, 0.0f), weight(nRes, 0.0f);
  for (size_t v = 0; v < targets.size(); ++v) {
    const auto& tv = targets[v];
    for (size_t p = 0; p < tv.camera.pixelCount(); ++p) {
      size_t k = (op.pixelOffset(v) + p) * kPixelComponents;
      float w = tv.weight.empty() ? 1.0f : tv.weight[p];
      bool bad = !std::isfinite(w) || w < 0.0f;
      for (int c = 0; c < 3; ++c) bad = bad || !std::isfinite(tv.target.rgba[p * 4 + c]);
      if (bad) {
        ++result.maskedPixels;
        continue;
      }
      for (int c = 0; c < 3; ++c) {
        target[k + c] = tv.target.rgba[p * 4 + c];
        weight[k + c] = w;
      }
    }
  }
  if (result.maskedPixels > 0)
    result.warnings.push_back(fmt::format("{} target pixels hold NaN/Inf or a negative weight: given weight 0",
                                          result.maskedPixels));

  // Starting coefficients: the medium's own field(s).
  std::vector<float> a0(nUnk);
  if (lin == Linearisation::Emission || lin == Linearisation::Joint)
    std::copy(medium.emission.values.begin(), medium.emission.values.end(), a0.begin());
  if (lin == Linearisation::Albedo) std::copy(medium.albedo.values.begin(), medium.albedo.values.end(), a0.begin());
  if (lin == Linearisation::Joint)
    std::copy(medium.albedo.values.begin(), medium.albedo.values.end(), a0.begin() + slots * 3);
  if (lin == Linearisation::Extinction)
    for (size_t s = 0; s < slots; ++s)
      for (int c = 0; c < 3; ++c) a0[s * 3 + c] = medium.sigmaT.values[s];

  solve::DeviceSpace space(op, lin, std::vector<float>(nUnk, 0.0f), [&] {
    std::vector<float> upper(nUnk, kUnbounded);
    size_t albedoStart = lin == Linearisation::Joint ? slots * 3 : (lin == Linearisation::Albedo ? 0 : nUnk);
    for (size_t i = albedoStart; i < nUnk; ++i) upper[i] = 1.0f;  // albedo <= 1
    return upper;
  }());

  // Observations o (DESIGN.md): what the unknown part of the render must add up to.
  std::vector<float> obs(nRes, 0.0f);
  std::vector<float> freeMask(nUnk, 0.0f);
  if (lin != Linearisation::Extinction) {
    auto a0v = space.unknownFrom(a0);
    auto wa0 = space.residual();
    space.applyW(a0v, wa0);
    vk::DeviceBuffer renderBuf(ctx, nRes * 4, "current render");
    op.render(renderBuf);
    auto R = renderBuf.view<const float>();
    auto W0 = space.download(wa0);
    for (size_t k = 0; k < nRes; ++k)
      if (k % kPixelComponents != 3) obs[k] = target[k] - R[k] + W0[k];
    auto matters = voxelsThatMatter(medium, settings.march.basis);
    for (int b = 0; b < unknownBlocks(lin); ++b)
      for (size_t s = 0; s < slots; ++s)
        for (int c = 0; c < 3; ++c) freeMask[b * slots * 3 + s * 3 + c] = matters[s];
  } else {
    // Log-domain tomography: o = -ln((L - Qo) / (Lbg - Qo)) per channel.
    size_t invalid = 0;
    for (size_t v = 0; v < targets.size(); ++v) {
      const Camera& cam = targets[v].camera;
      for (int py = 0; py < cam.height; ++py)
        for (int px = 0; px < cam.width; ++px) {
          size_t k = (op.pixelOffset(v) + size_t(py) * cam.width + px) * kPixelComponents;
          glm::dvec3 bg = env.radiance(glm::dmat3(cam.worldFromCamera) * cam.directionCamera(px, py));
          for (int c = 0; c < 3; ++c) {
            if (weight[k + c] == 0.0f) continue;
            double num = target[k + c] - settings.qo[c], den = bg[c] - settings.qo[c];
            if (num <= 0.0 || den <= 0.0) {
              weight[k + c] = 0.0f;
              ++invalid;
              continue;
            }
            obs[k + c] = float(-std::log(num / den));
          }
        }
    }
    if (invalid > 0)
      result.warnings.push_back(fmt::format(
          "extinction: {} pixel channels are at or below Qo, or their background is (log of a non-positive number): "
          "given weight 0", invalid));
    result.maskedPixels += invalid;
    // The medium radiance the log linearisation assumes constant.
    std::vector<float> ls = scene.downloadInscatter();
    double qmin = std::numeric_limits<double>::infinity(), qmax = 0, qsum = 0;
    size_t count = 0;
    for (size_t s = 0; s < slots; ++s) {
      if (medium.sigmaT.values[s] <= 0) continue;
      glm::dvec3 q(0.0);
      for (int c = 0; c < 3; ++c) q[c] = medium.emission.at(uint32_t(s), c) + medium.albedo.at(uint32_t(s), c) * ls[s * 3 + c];
      double l = luminance(q);
      qmin = std::min(qmin, l);
      qmax = std::max(qmax, l);
      qsum += l;
      ++count;
    }
    if (count > 0 && qsum > 0) {
      result.qoVariation = (qmax - qmin) / (qsum / count);
      if (result.qoVariation > 0.1)
        result.warnings.push_back(fmt::format(
            "extinction: the medium radiance Qo varies by {:.0f}% of its mean ({:.4g}..{:.4g}); the log-domain "
            "solve assumes it constant (assumed Qo luminance {:.4g}), so expect errors growing with that variation",
            100 * result.qoVariation, qmin, qmax, luminance(glm::dvec3(settings.qo))));
    }
    // Visual hull: a voxel may hold extinction only where no view sees the
    // background through it unattenuated (optical depth ~0 at its pixel).
    glm::dmat4 worldFromGrid = grid.worldFromGrid();
    for (size_t s = 0; s < slots; ++s) {
      glm::dvec3 x(worldFromGrid * glm::dvec4(glm::dvec3(grid.voxelOfSlot(uint32_t(s))), 1.0));
      bool inside = true;
      for (size_t v = 0; v < targets.size() && inside; ++v) {
        auto px = project(targets[v].camera, x);
        if (!px) continue;
        size_t k = (op.pixelOffset(v) + size_t(px->y) * targets[v].camera.width + px->x) * kPixelComponents;
        // Carve only where the view has information: a weighted pixel that shows
        // the background unattenuated. Masked pixels say nothing.
        bool seesThrough = false, informed = false;
        for (int c = 0; c < 3; ++c) {
          informed = informed || weight[k + c] > 0;
          seesThrough = seesThrough || (weight[k + c] > 0 && obs[k + c] <= 1e-6f);
        }
        inside = !(informed && seesThrough);
      }
      for (int c = 0; c < 3; ++c) freeMask[s * 3 + c] = inside ? 1.0f : 0.0f;
    }
  }
  // User masks carve every block (the paper's visual hull, §5.1).
  if (!settings.masks.empty()) {
    glm::dmat4 worldFromGrid = grid.worldFromGrid();
    for (size_t s = 0; s < slots; ++s) {
      glm::dvec3 x(worldFromGrid * glm::dvec4(glm::dvec3(grid.voxelOfSlot(uint32_t(s))), 1.0));
      bool inside = true;
      for (const auto& mask : settings.masks) {
        if (mask.inside.size() != mask.camera.pixelCount())
          throw SettingError("mask image size does not match its camera resolution");
        auto px = project(mask.camera, x);
        if (px && mask.inside[size_t(px->y) * mask.camera.width + px->x] < 0.5f) inside = false;
      }
      if (!inside)
        for (int b = 0; b < unknownBlocks(lin); ++b)
          for (int c = 0; c < 3; ++c) freeMask[b * slots * 3 + s * 3 + c] = 0.0f;
    }
  }
  result.totalUnknowns = nUnk;
  for (float f : freeMask) result.freeUnknowns += f > 0 ? 1 : 0;

  std::vector<float> prior = settings.priorIsOriginal ? a0 : std::vector<float>(nUnk, settings.priorValue);
  auto oV = space.residualFrom(obs), wV = space.residualFrom(weight);
  auto maskV = space.unknownFrom(freeMask), priorV = space.unknownFrom(prior);
  auto a = space.unknownFrom(a0);
  std::optional<solve::DeviceSpace::Vec> precond;
  if (settings.precondition) {
    // M = Wᵀ D² W m + λ terms, m the free mask (the row sums of the free part of A).
    auto wm = space.residual();
    space.applyW(maskV, wm);
    space.mul(wV, wm);
    auto rowSum = space.unknown();
    space.applyWt(wm, rowSum);
    std::vector<float> inv = space.download(rowSum);
    const auto& reg = settings.regularisation;
    const double shift = reg.magnitude + reg.prior + 42.0 * reg.laplacian;
    for (float& v : inv) {
      double m = double(v) + shift;
      v = m > 0.0 && std::isfinite(m) ? float(1.0 / m) : 1.0f;  // unseen unknowns: no scaling
    }
    precond = space.unknownFrom(inv);
  }
  solve::LeastSquaresProblem<solve::DeviceSpace::Vec> problem{oV, wV, settings.regularisation, &priorV, &maskV,
                                                              precond ? &*precond : nullptr};
  solve::SolveSettings ss;
  ss.maxIterations = settings.maxIterations;
  ss.projectedGradientRelativeTolerance = settings.tolerance;
  ss.onIteration = settings.onIteration;
  ss.residualRefreshInterval = settings.residualRefreshInterval;
  switch (settings.method) {
    case SolveMethod::Bounded: result.report = solve::solveBounded(space, problem, a, ss); break;
    case SolveMethod::Cgls: result.report = solve::solveCgls(space, problem, a, ss); break;
    case SolveMethod::CglsClamp: result.report = solve::solveCglsClampingEachStep(space, problem, a, ss); break;
  }
  if (settings.method == SolveMethod::Cgls) space.project(a);  // unconstrained-then-clamp: outputs must obey the bounds
  std::vector<float> sol = space.download(a);
  for (float& v : sol)
    if (!std::isfinite(v)) throw std::runtime_error("solver produced a non-finite coefficient; nothing written");

  const double dNorm = std::max(result.report.weightedObservationNorm, 1e-300);
  if (!result.report.log.empty()) result.initialRelativeResidual = result.report.log.front().residualNorm / dNorm;
  result.finalRelativeResidual = result.report.solution.residualNorm / dNorm;

  Medium& out = result.medium;
  auto targetResidual = [&](const std::vector<ImageRGBA>& imgs) {
    double num = 0, den = 0;
    for (size_t v = 0; v < targets.size(); ++v)
      for (size_t p = 0; p < cams[v].pixelCount(); ++p)
        for (int c = 0; c < 3; ++c) {
          size_t k = (op.pixelOffset(v) + p) * kPixelComponents + c;
          double d = imgs[v].rgba[p * 4 + c] - target[k];
          num += weight[k] * d * d;
          den += weight[k] * double(target[k]) * target[k];
        }
    return std::sqrt(num / std::max(den, 1e-300));
  };
  result.originalRenders =
      renderViews(ctx, medium, env, lights, cams, settings.march, settings.lightDirections, settings.lightSeed);
  result.initialTargetResidual = targetResidual(result.originalRenders);
  if (lin == Linearisation::Emission || lin == Linearisation::Joint)
    std::copy(sol.begin(), sol.begin() + slots * 3, out.emission.values.begin());
  if (lin == Linearisation::Albedo) std::copy(sol.begin(), sol.end(), out.albedo.values.begin());
  if (lin == Linearisation::Joint) std::copy(sol.begin() + slots * 3, sol.end(), out.albedo.values.begin());
  if (lin == Linearisation::Extinction)
    // The renderer holds one extinction; per-channel solutions are averaged (reported).
    for (size_t s = 0; s < slots; ++s) out.sigmaT.values[s] = (sol[s * 3] + sol[s * 3 + 1] + sol[s * 3 + 2]) / 3.0f;
  result.resultRenders = renderViews(ctx, out, env, lights, cams, settings.march, settings.lightDirections, settings.lightSeed);
  result.finalTargetResidual = targetResidual(result.resultRenders);
  return result;
}

std::vector<ImageRGBA> renderViews(const vk::Context& ctx, const Medium& medium, const EnvironmentMap& env,
                                   const std::vector<DirectionalLight>& lights, const std::vector<Camera>& cameras,
                                   const MarchSettings& march, int lightDirections, uint64_t lightSeed) {
  DeviceScene scene(ctx, medium, env);
  scene.computeInscatter(sampleLightDirections(env, lights, lightDirections, lightSeed), march);
  RayOperator op(scene, cameras, march);
  vk::DeviceBuffer px(ctx, op.residualSize() * 4, "renders");
  op.render(px);
  auto v = px.view<const float>();
  std::vector<ImageRGBA> out;
  for (size_t i = 0; i < cameras.size(); ++i) {
    ImageRGBA img{cameras[i].width, cameras[i].height, {}};
    size_t first = op.pixelOffset(i) * kPixelComponents;
    img.rgba.assign(v.begin() + first, v.begin() + first + cameras[i].pixelCount() * kPixelComponents);
    for (size_t p = 0; p < cameras[i].pixelCount(); ++p) img.rgba[p * 4 + 3] = 1.0f - img.rgba[p * 4 + 3];
    out.push_back(std::move(img));
  }
  return out;
}

}  // namespace volstyle
