#include "stylize/stylize.hpp"

#include "core/errors.hpp"
#include "operators/device_scene.hpp"
#include "operators/ray_operator.hpp"
#include "solve/device_space.hpp"

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>

namespace volstyle {

namespace {
constexpr float kUnbounded = 3.0e38f;  // "no upper bound" in float bound vectors
// The diagonal of L L for the 6-neighbour Laplacian stencil (deg^2 + deg).
constexpr double kLaplacianDiagonal = 42.0;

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

namespace {

// Above this fraction of the changeable voxels seen by one view only, warn
// about stripes along that view's rays (paper §6).
constexpr double kOneViewWarnFraction = 0.1;
// Above this fraction seen by no view, warn (the counts are always in
// StylizeResult::coverage): a dense core hides ~1-2 % in ordinary jobs.
constexpr double kUnseenWarnFraction = 0.01;
// A view counts as made worse when its residual grew by 5 % and by 0.005 at least.
constexpr double kWorseViewFactor = 1.05;
constexpr double kWorseViewMinimum = 0.005;
// A cause of unreachable paint is named once it holds 5 % of the final squared residual.
constexpr double kUnreachableWarnShare = 0.05;
// The painting counts as not reached (and its residual is explained by cause,
// StylizeSettings::explainResidual Auto) above 2 % RMS of the painted radiance.
constexpr double kNotReachedRelative = 0.02;

const char* quantityOf(Linearisation lin) {
  switch (lin) {
    case Linearisation::Emission: return "emission";
    case Linearisation::Albedo: return "albedo";
    case Linearisation::Joint: return "emission and albedo";
    case Linearisation::Extinction: return "extinction";
  }
  return "?";
}

// Coverage (failure_checks.hpp): per view, the column sums of W (the solve's
// linearisation) and of the geometric W (path lengths, the extinction
// linearisation) over the view's weighted pixels. Each colour channel carries
// one view (W is diagonal in the channels for every linearisation), so this
// costs 2 ceil(views / 3) Wᵀ (half that for extinction). Voxels no view sees
// are held fixed when nothing else couples them to the data (λ_L = 0).
void measureCoverage(RayOperator& op, Linearisation lin, const StylizeSettings& settings, double maxOpticalDepth,
                     const std::vector<TargetView>& targets, const std::vector<float>& weight, size_t slots,
                     std::vector<float>& freeMask, StylizeResult& result) {
  const vk::Context& ctx = op.scene().context();
  const size_t views = targets.size(), nRes = op.residualSize(), nUnk = op.unknownSize(lin);
  const int blocks = unknownBlocks(lin);
  std::vector<uint8_t> candidate(slots, 0);
  for (int b = 0; b < blocks; ++b)
    for (size_t s = 0; s < slots; ++s)
      for (int c = 0; c < 3; ++c) candidate[s] |= freeMask[b * slots * 3 + s * 3 + c] > 0.0f;

  std::vector<std::vector<double>> columns(views, std::vector<double>(slots, 0.0));
  std::vector<std::vector<double>> crossings(views, std::vector<double>(slots, 0.0));
  vk::DeviceBuffer indicator(ctx, nRes * sizeof(float), "coverage: pixels of up to 3 views");
  vk::DeviceBuffer columnSums(ctx, nUnk * sizeof(float), "coverage: W column sums");
  vk::DeviceBuffer pathSums(ctx, slots * 3 * sizeof(float), "coverage: path-length column sums");
  std::vector<float> host(nRes), downloaded(nUnk), paths(slots * 3);
  for (size_t first = 0; first < views; first += 3) {
    std::fill(host.begin(), host.end(), 0.0f);
    for (size_t v = first; v < std::min(views, first + 3); ++v) {
      const int c = int(v - first);
      for (size_t p = 0; p < targets[v].camera.pixelCount(); ++p) {
        const size_t k = (op.pixelOffset(v) + p) * kPixelComponents + c;
        host[k] = weight[k] > 0.0f ? 1.0f : 0.0f;
      }
    }
    indicator.upload(host.data(), nRes * sizeof(float));
    op.applyWt(lin, indicator, columnSums);
    columnSums.download(downloaded.data(), nUnk * sizeof(float));
    if (lin != Linearisation::Extinction) {
      op.applyWt(Linearisation::Extinction, indicator, pathSums);
      pathSums.download(paths.data(), slots * 3 * sizeof(float));
    }
    for (size_t v = first; v < std::min(views, first + 3); ++v) {
      const int c = int(v - first);
      for (size_t s = 0; s < slots; ++s) {
        for (int b = 0; b < blocks; ++b) columns[v][s] += std::abs(double(downloaded[b * slots * 3 + s * 3 + c]));
        crossings[v][s] = lin == Linearisation::Extinction ? columns[v][s] : double(paths[s * 3 + c]);
      }
    }
  }
  std::vector<uint8_t> seen;
  CoverageSummary& cov = result.coverage = summariseCoverage(columns, crossings, candidate, seen);
  // Hidden by optical depth needs an optical depth of ~9 on some view's ray;
  // where no target pixel's ray holds that much (a fire of at most 7.4), the
  // unseen but crossed voxels are merely too faint: no view would help.
  if (maxOpticalDepth < -std::log(kSeenRelativeColumn)) {
    cov.tooFaint = cov.hiddenByOpticalDepth;
    cov.hiddenByOpticalDepth = 0;
  }

  const bool laplacianFills = settings.regularisation.laplacian > 0.0;
  if (!laplacianFills)
    for (size_t s = 0; s < slots; ++s)
      if (candidate[s] && !seen[s]) {
        ++result.unseenVoxelsHeld;
        for (int b = 0; b < blocks; ++b)
          for (int c = 0; c < 3; ++c) freeMask[b * slots * 3 + s * 3 + c] = 0.0f;
      }
  const char* quantity = quantityOf(lin);
  if (cov.fraction(cov.seenByNone) > kUnseenWarnFraction) {
    std::string hidden =
        cov.hiddenByOpticalDepth > 0
            ? fmt::format(" ({} of them lie behind so much extinction that their change would not show: optical "
                          "depth above ~{:.0f} from every view)",
                          cov.hiddenByOpticalDepth, -std::log(kSeenRelativeColumn))
            : "";
    if (cov.tooFaint > 0)
      hidden += fmt::format(" ({} of them are in view but hold too little extinction for their {} to show: the "
                            "largest optical depth through the volume is {:.1f}, so none is hidden)",
                            cov.tooFaint, quantity, maxOpticalDepth);
    // A view helps only the voxels no view's rays cross at all.
    const bool viewWouldHelp = cov.seenByNone > cov.hiddenByOpticalDepth + cov.tooFaint;
    result.warnings.push_back(fmt::format(
        "coverage: {} of {} voxels the solve could change ({:.1f}%) are seen by no target view{}: their {} {} {}.{}",
        cov.seenByNone, cov.voxels, 100.0 * cov.fraction(cov.seenByNone), hidden, quantity,
        lin == Linearisation::Joint ? "are" : "is",
        laplacianFills ? "filled in smoothly from their seen neighbours by the Laplacian regularisation"
                       : "kept as they were (no view and no regularisation constrains them)",
        viewWouldHelp ? " Add a view that sees them if they matter" : ""));
  }
  if (cov.fraction(cov.seenByOne) > kOneViewWarnFraction) {
    size_t most = 0;
    for (size_t v = 1; v < views; ++v)
      if (cov.seenOnlyBy[v] > cov.seenOnlyBy[most]) most = v;
    result.warnings.push_back(fmt::format(
        "coverage: {} of {} voxels ({:.1f}%) are seen by one target view only ({} by '{}' alone): a painting can "
        "only set their {} along that view's rays, which shows as stripes from other angles (paper §6). Add a view "
        "from another side, or raise regularization.laplacian (now {:.3g}) to smooth across rays, at the cost of "
        "detail",
        cov.seenByOne, cov.voxels, 100.0 * cov.fraction(cov.seenByOne), cov.seenOnlyBy[most], targets[most].name,
        quantity, settings.regularisation.laplacian));
  }
}

// A target view whose residual grew: the other views' paintings ask for a
// change of the same voxels that this one does not want (often a view the TD
// left unpainted). The joint least-squares answer trades it off; say so.
void warnAboutViewsMadeWorse(const std::vector<TargetView>& targets, StylizeResult& result) {
  for (size_t v = 0; v < targets.size(); ++v) {
    const double before = result.initialViewResiduals[v], after = result.finalViewResiduals[v];
    if (!(after > before * kWorseViewFactor && after - before > kWorseViewMinimum)) continue;
    result.warnings.push_back(fmt::format(
        "view '{}' matches its target worse after the solve than before (weighted relative RMS {:.3g} -> {:.3g}): the "
        "other views' paintings ask the same voxels for a change this view does not show. Paint this view "
        "consistently with the others, lower its weight if it does not matter, or give it more weight (views.weight) "
        "if it must stay as it is",
        targets[v].name, before, after));
  }
}

// One plain sentence per cause that holds a noticeable share of the final
// residual, with what would reach those pixels.
void warnAboutUnreachablePaint(Linearisation lin, const ReachReport& r, std::vector<std::string>& warnings) {
  const char* quantity = quantityOf(lin);
  if (r.share(r.darkerThanReachable) >= kUnreachableWarnShare)
    warnings.push_back(fmt::format(
        "{:.0f}% of the remaining residual is in {} pixel channels painted darker than any {} within its bounds can "
        "make them ({}): darken them with less extinction in front (solve.unknowns \"extinction\") or less light",
        100.0 * r.share(r.darkerThanReachable), r.darkerChannels, quantity,
        lin == Linearisation::Albedo ? "albedo 0 is the darkest" : "emission can only add light"));
  if (r.share(r.brighterWithoutDensity) >= kUnreachableWarnShare)
    warnings.push_back(fmt::format(
        "{:.0f}% of the remaining residual is in {} pixel channels painted brighter where the view's rays cross no "
        "density the solve can change (paint over empty space): the volume needs density there, or paint only over "
        "the volume",
        100.0 * r.share(r.brighterWithoutDensity), r.emptyChannels));
  if (r.share(r.brighterThanAlbedoOne) >= kUnreachableWarnShare)
    warnings.push_back(fmt::format(
        "{:.0f}% of the remaining residual is in {} pixel channels painted brighter than albedo 1 can scatter: solve "
        "for emission too (solve.unknowns \"emission+albedo\"), or raise the lighting",
        100.0 * r.share(r.brighterThanAlbedoOne), r.albedoChannels));
}

// One plain sentence per measured cause (residual_causes.hpp) that holds a
// noticeable share of the residual, with its action. Beyond reach is said by
// warnAboutUnreachablePaint, split by what would reach it.
void warnAboutResidualCauses(const std::vector<TargetView>& targets, const StylizeSettings& settings,
                             StylizeResult& result) {
  const ResidualCauses& c = result.causes;
  auto& warnings = result.warnings;
  if (c.share(c.moreIterations) >= kUnreachableWarnShare)
    warnings.push_back(fmt::format(
        "{:.0f}% of the remaining residual goes with more iterations ({} more steps removed it): raise "
        "solve.max_iterations (now {})",
        100.0 * c.share(c.moreIterations), c.stageIterations, settings.maxIterations));
  if (c.share(c.regularisation) >= kUnreachableWarnShare) {
    const auto& reg = settings.regularisation;
    warnings.push_back(fmt::format(
        "{:.0f}% of the remaining residual is what the regularisation holds back (the same solve without it removes "
        "it): lower solve.regularization (now laplacian {:.3g}, magnitude {:.3g}, prior {:.3g}) if the painted detail "
        "matters more than a smooth volume from unpainted angles",
        100.0 * c.share(c.regularisation), reg.laplacian, reg.magnitude, reg.prior));
  }
  if (c.share(c.conflictingViews) >= kUnreachableWarnShare && !c.viewConflict.empty()) {
    size_t most = 0;
    for (size_t v = 1; v < c.viewConflict.size(); ++v)
      if (c.viewConflict[v] > c.viewConflict[most]) most = v;
    warnings.push_back(fmt::format(
        "{:.0f}% of the remaining residual is the views asking the same voxels for different changes (each view "
        "solved alone reaches it), most of it in view '{}' ({:.0f}%): paint the views consistently with each other, "
        "or give the view that must match more weight (views.weight)",
        100.0 * c.share(c.conflictingViews), targets[most].name, 100.0 * c.share(c.viewConflict[most])));
  }
  if (c.share(c.finerThanGrid) >= kUnreachableWarnShare)
    warnings.push_back(fmt::format(
        "{:.0f}% of the remaining residual is paint that even one view solved alone does not reach within the "
        "bounds: it changes faster from pixel to pixel than the unknowns' footprint in the image{}: solve on a finer "
        "grid (render.solve_refinement 2: up to 8x the voxels and the time), or paint at the volume's detail",
        100.0 * c.share(c.finerThanGrid),
        c.stagesConverged ? ""
                          : fmt::format(" (or needs more iterations: the measuring solves stopped at their {} steps)",
                                        c.stageIterations)));
}

// The reach report (stylize.hpp ReachReport) and, per residual entry, the
// weighted distance² of the target beyond its reachable interval: lo = the
// render with the free unknowns at 0 (one W of the frozen ones, plus the part
// no unknown changes, t − o), hi = lo + W·1 over the free albedo unknowns, or
// unbounded where a free emission unknown shows. Emission, albedo, joint.
ReachReport measureReach(solve::DeviceSpace& space, Linearisation lin, const std::vector<float>& freeMask,
                         const std::vector<float>& a0, size_t slots, const std::vector<float>& target,
                         const std::vector<float>& obs, const std::vector<float>& weight,
                         std::vector<float>& beyondReachSquared) {
  const size_t nUnk = a0.size(), nRes = target.size();
  std::vector<float> frozen(nUnk), albedoOnes(nUnk, 0.0f), emissionOnes(nUnk, 0.0f);
  const size_t albedoStart = lin == Linearisation::Joint ? slots * 3 : (lin == Linearisation::Albedo ? 0 : nUnk);
  for (size_t i = 0; i < nUnk; ++i) {
    frozen[i] = freeMask[i] > 0.0f ? 0.0f : a0[i];
    (i >= albedoStart ? albedoOnes : emissionOnes)[i] = freeMask[i] > 0.0f ? 1.0f : 0.0f;
  }
  auto applied = [&](const std::vector<float>& x) {
    auto xv = space.unknownFrom(x);
    auto y = space.residual();
    space.applyW(xv, y);
    return space.download(y);
  };
  std::vector<float> reachLo = applied(frozen);
  for (size_t k = 0; k < nRes; ++k) reachLo[k] += target[k] - obs[k];
  const std::vector<float> reachAlbedo = applied(albedoOnes), reachEmission = applied(emissionOnes);
  ReachReport reach;
  reach.measured = true;
  for (size_t k = 0; k < nRes; ++k) {
    if (k % kPixelComponents == 3 || !(weight[k] > 0.0f)) continue;
    const double t = target[k];
    const double lo = reachLo[k], tol = 1e-6 * std::max(1.0, std::abs(t));
    const bool emissionShows = reachEmission[k] > 0.0f;
    const double hi = emissionShows ? std::numeric_limits<double>::infinity() : lo + reachAlbedo[k];
    double d2 = 0.0;
    if (t < lo - tol) {
      d2 = weight[k] * (lo - t) * (lo - t);
      reach.darkerThanReachable += d2;
      ++reach.darkerChannels;
    } else if (t > hi + tol) {
      d2 = weight[k] * (t - hi) * (t - hi);
      if (reachAlbedo[k] > 0.0f) {
        reach.brighterThanAlbedoOne += d2;
        ++reach.albedoChannels;
      } else {
        reach.brighterWithoutDensity += d2;
        ++reach.emptyChannels;
      }
    }
    beyondReachSquared[k] = float(d2);
  }
  return reach;
}

// Immerkær noise estimates per view; an unregularised solve without a noise
// level will fit noise it sees (semi-convergence).
void warnAboutNoise(const std::vector<TargetView>& targets, const StylizeSettings& settings, StylizeResult& result) {
  const auto& reg = settings.regularisation;
  const bool unregularised = reg.laplacian == 0.0 && reg.magnitude == 0.0 && reg.prior == 0.0;
  for (const TargetView& t : targets) {
    const double sigma = estimateNoiseSigma(t.target, t.weight);
    result.targetNoiseEstimate.push_back(sigma);
    double sum = 0.0;
    size_t count = 0;
    for (size_t p = 0; p < t.camera.pixelCount(); ++p) {
      if (!t.weight.empty() && !(t.weight[p] > 0.0f)) continue;
      const float* px = &t.target.rgba[p * 4];
      const double l = luminance(glm::dvec3(px[0], px[1], px[2]));
      if (!std::isfinite(l)) continue;
      sum += l;
      ++count;
    }
    const double mean = count > 0 ? sum / double(count) : 0.0;
    if (unregularised && settings.targetNoise == 0.0 && mean > 0.0 && sigma > kNoiseWarnRelative * mean)
      result.warnings.push_back(fmt::format(
          "view '{}': the painting looks noisy (estimated noise {:.3g}, {:.1f}% of its mean luminance) and the solve "
          "has no regularisation: after a few iterations it fits the noise, and the volume gets worse from other "
          "angles (semi-convergence). Set solve.target_noise to the noise level to stop in time, or add "
          "regularisation",
          t.name, sigma, 100.0 * sigma / mean));
  }
}

// τ · sqrt(E‖D n‖²) for noise of σ = settings.targetNoise per target pixel
// channel: σ² Σ D² in the linear domain; through −ln(L − Qo) the noise scales
// by 1 / |L − Qo| (first order).
double discrepancyLevel(const StylizeSettings& settings, const std::vector<float>& target,
                        const std::vector<float>& weight, size_t nRes) {
  const double sigma2 = settings.targetNoise * settings.targetNoise;
  double expected = 0.0;
  for (size_t k = 0; k < nRes; ++k) {
    if (!(weight[k] > 0.0f)) continue;
    if (settings.unknowns == Linearisation::Extinction) {
      const double d = std::abs(double(target[k]) - settings.qo[int(k % kPixelComponents)]);
      expected += weight[k] * sigma2 / std::max(d * d, 1e-30);
    } else {
      expected += weight[k] * sigma2;
    }
  }
  return settings.discrepancyFactor * std::sqrt(expected);
}

// Plain words for the stops that mean something went wrong.
void warnAboutSolverStop(const solve::SolveReport& report, std::vector<std::string>& warnings) {
  const int steps = report.solution.iteration;
  switch (report.stopReason) {
    case solve::StopReason::NonFinite:
      warnings.push_back(fmt::format(
          "the solver stopped because a value became NaN or Inf ({}); the volume keeps the last finite iterate "
          "(after {} steps){}. Check the targets and lighting for extreme values",
          report.stopMessage, steps, steps == 0 ? ", i.e. it is unchanged" : ""));
      break;
    case solve::StopReason::Divergence:
      warnings.push_back(fmt::format(
          "the solver stopped because the objective rose ({}); this should not happen and points at a numerical "
          "problem in the operators. The volume keeps the best iterate (after {} steps)",
          report.stopMessage, steps));
      break;
    case solve::StopReason::ZeroCurvature:
      if (steps == 0)
        warnings.push_back(fmt::format(
            "the solver could not take a step ({}): the targets do not depend on the unknowns it may change; the "
            "volume is unchanged",
            report.stopMessage));
      break;
    default: break;
  }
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
  PhaseTimer phases;  // result.phases: where the time goes
  result.medium = medium;
  const Linearisation lin = settings.unknowns;
  const SparseGrid& grid = medium.grid;
  const size_t slots = grid.slotCount();

  std::vector<Camera> cams;
  for (const auto& t : targets) cams.push_back(t.camera);
  // An anisotropic phase: one in-scatter field per camera that is rendered here.
  std::vector<Camera> viewers = cams;
  viewers.insert(viewers.end(), settings.alsoRender.begin(), settings.alsoRender.end());

  DeviceScene scene(ctx, medium, env, settings.march.storage);  // fp16 fields as decided (storage_decision.hpp)
  auto t0 = std::chrono::steady_clock::now();
  // One set of light samples for the in-scatter, its orders and (extinction) its recomputation.
  const std::vector<LightDirection> lightSamples =
      sampleLightDirections(env, lights, settings.lightDirections, settings.lightSeed);
  scene.computeInscatter(lightSamples, settings.march, viewers);
  std::vector<double> heldOrders;  // multiple scattering: the orders the current pass holds (Σ_{k≥2} L_k)
  std::vector<double> heldMoment;  // and their first moment (anisotropic phase), or empty
  double heldShare = 0.0;          // and their share of what the medium sends out
  // The orders' transport (σt and the lights, which the solve does not change), made once for every pass.
  std::unique_ptr<ScatteringTransport> transport;
  ScatteringOrderSettings passOrders;
  if (settings.multipleScattering) {
    if (lin == Linearisation::Extinction)
      throw SettingError("multiple scattering is not modelled for extinction solves (the orders depend on σt)");
    transport = std::make_unique<ScatteringTransport>(ctx, medium, env, lightSamples, settings.march,
                                                      settings.multipleScattering->coarsening, &scene);
    ScatteringOrders orders = transport->orders(medium, *settings.multipleScattering);
    orders.seconds += transport->setupSeconds();
    // Every pass's orders: the length of this series (ScatteringOrderSettings::fixedOrders).
    passOrders = *settings.multipleScattering;
    passOrders.fixedOrders = orders.orders;
    passOrders.extrapolate = passOrders.extrapolate && orders.extrapolatedShare > 0.0;
    scene.setMultipleScattering(orders.beyondSingle, orders.beyondSingleMoment);
    heldOrders = std::move(orders.beyondSingle);
    heldMoment = std::move(orders.beyondSingleMoment);
    orders.beyondSingle.clear();
    orders.beyondSingleMoment.clear();
    heldShare = orders.multipleShare;
    result.scattering = std::move(orders);
  }
  result.inscatterSeconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  phases.mark("upload and in-scatter");

  RayOperator op(scene, cams, settings.march);
  const size_t nRes = op.residualSize(), nUnk = op.unknownSize(lin);
  if (op.gathersAdjoint(lin)) {  // set-up, timed apart from the solve's Wᵀ
    t0 = std::chrono::steady_clock::now();
    op.prepareAdjoint();
    result.adjointSetupSeconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  }
  phases.mark("ray operator and Wt set-up");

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
  // The largest optical depth along any target pixel's ray (emission, albedo);
  // extinction solves change it, so there it is left unknown (infinite).
  double maxOpticalDepth = lin == Linearisation::Extinction ? std::numeric_limits<double>::infinity() : 0.0;
  double startRenderNorm2 = 0.0;  // ‖D R‖² over RGB, R the start's render (emission, albedo): the model error's scale
  // Emission, albedo: o = target − R + W a_start, R the render of the scene as
  // it holds the start (a later pass of a multiple-scattering solve starts elsewhere).
  auto observeFrom = [&](const std::vector<float>& start) {
    auto a0v = space.unknownFrom(start);
    auto wa0 = space.residual();
    space.applyW(a0v, wa0);
    vk::DeviceBuffer renderBuf(ctx, nRes * 4, "current render");
    op.render(renderBuf);
    auto R = renderBuf.view<const float>();
    auto W0 = space.download(wa0);
    startRenderNorm2 = 0.0;
    for (size_t k = 0; k < nRes; ++k)
      if (k % kPixelComponents != 3) {
        obs[k] = target[k] - R[k] + W0[k];
        startRenderNorm2 += double(weight[k]) * R[k] * R[k];  // weights are final here (only extinction masks later)
      } else if (R[k] > 0.0f) maxOpticalDepth = std::max(maxOpticalDepth, -std::log(double(R[k])));  // alpha holds T
      else maxOpticalDepth = std::numeric_limits<double>::infinity();
  };
  if (lin != Linearisation::Extinction) {
    observeFrom(a0);
    auto matters = voxelsThatMatter(medium, settings.march.basis);
    for (int b = 0; b < unknownBlocks(lin); ++b)
      for (size_t s = 0; s < slots; ++s)
        for (int c = 0; c < 3; ++c) freeMask[b * slots * 3 + s * 3 + c] = matters[s];
  } else {
    // Log-domain tomography: o = -ln((L - Qo) / (Lbg - Qo)) per channel. Pixel
    // channels without a logarithm (failure_checks.hpp) get weight 0 and are
    // counted per view and cause.
    result.logDomainRejected.assign(targets.size(), {});
    for (size_t v = 0; v < targets.size(); ++v) {
      const Camera& cam = targets[v].camera;
      LogDomainCounts& rejected = result.logDomainRejected[v];
      size_t weighted = 0;
      double qoAboveBackground = 0.0, background = 0.0;
      for (int py = 0; py < cam.height; ++py)
        for (int px = 0; px < cam.width; ++px) {
          size_t k = (op.pixelOffset(v) + size_t(py) * cam.width + px) * kPixelComponents;
          glm::dvec3 bg = env.radiance(glm::dmat3(cam.worldFromCamera) * cam.directionCamera(px, py));
          for (int c = 0; c < 3; ++c) {
            if (weight[k + c] == 0.0f) continue;
            ++weighted;
            qoAboveBackground += settings.qo[c] > bg[c] ? 1.0 : 0.0;
            background += 1.0;
            const LogDomainObservation o = logDomainObservation(target[k + c], bg[c], settings.qo[c]);
            switch (o.kind) {
              case LogDomainPixel::Valid: obs[k + c] = float(o.opticalDepth); continue;
              case LogDomainPixel::AtOrBeyondQo: ++rejected.atOrBeyondQo; break;
              case LogDomainPixel::BeyondBackground: ++rejected.beyondBackground; break;
              case LogDomainPixel::BackgroundAtQo: ++rejected.backgroundAtQo; break;
            }
            weight[k + c] = 0.0f;
          }
        }
      result.maskedPixels += rejected.total();
      std::string text = describeLogDomainRejections(targets[v].name, rejected, weighted,
                                                     qoAboveBackground > 0.5 * background);
      if (!text.empty()) result.warnings.push_back(std::move(text));
    }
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
      result.qoMeanLuminance = qsum / count;
      result.qoVariation = (qmax - qmin) / result.qoMeanLuminance;
      const double assumed = luminance(glm::dvec3(settings.qo));
      if (result.qoVariation > kQoVariationWarn)
        result.warnings.push_back(fmt::format(
            "extinction: the medium's own radiance (emission + albedo x in-scattered light, the Qo of the log-domain "
            "solve) varies by {:.0f}% of its mean across the volume (luminance {:.4g}..{:.4g}), but the solve assumes "
            "it constant (solve.qo, luminance {:.4g}). The extinction error grows with this variation; solve for "
            "emission and/or albedo instead, or make the medium's radiance uniform before solving for extinction",
            100 * result.qoVariation, qmin, qmax, assumed));
      else if (std::abs(assumed - result.qoMeanLuminance) > kQoVariationWarn * result.qoMeanLuminance)
        result.warnings.push_back(fmt::format(
            "extinction: solve.qo (luminance {:.4g}) differs from the medium's own radiance (mean luminance {:.4g}) "
            "by {:.0f}%: set solve.qo to the medium's radiance, or the solved extinction is biased",
            assumed, result.qoMeanLuminance, 100 * std::abs(assumed - result.qoMeanLuminance) / result.qoMeanLuminance));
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
  phases.mark("observations and masks");
  const auto coverageStart = std::chrono::steady_clock::now();
  measureCoverage(op, lin, settings, maxOpticalDepth, targets, weight, slots, freeMask, result);
  result.coverageSeconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - coverageStart).count();
  phases.mark("coverage");
  result.totalUnknowns = nUnk;
  for (float f : freeMask) result.freeUnknowns += f > 0 ? 1 : 0;
  // Extinction: a voxel carved away by the visual hull or a mask is one some
  // view sees the background through unattenuated, so it holds no extinction.
  // It is set to 0, not held at its start (80 % of truly empty voxels kept the
  // start's 0.05; residual 0.087 with masks against 0.032 without).
  if (lin == Linearisation::Extinction)
    for (size_t i = 0; i < nUnk; ++i)
      if (freeMask[i] == 0.0f) a0[i] = 0.0f;
  warnAboutNoise(targets, settings, result);

  std::vector<float> prior = settings.priorIsOriginal ? a0 : std::vector<float>(nUnk, settings.priorValue);
  auto oV = space.residualFrom(obs), wV = space.residualFrom(weight);
  auto maskV = space.unknownFrom(freeMask), priorV = space.unknownFrom(prior);
  auto a = space.unknownFrom(a0);
  // The row sums of the free part of the data Hessian, Wᵀ D² W m (m the free
  // mask): the preconditioner's M without the λ terms, and the data term's
  // curvature that data-relative weights are measured in (one W, one Wᵀ).
  std::vector<float> rowSums;
  if (settings.precondition || settings.regularisationScale == StylizeSettings::RegularisationScale::Data) {
    auto wm = space.residual();
    space.applyW(maskV, wm);
    space.mul(wV, wm);
    auto rowSum = space.unknown();
    space.applyWt(wm, rowSum);
    rowSums = space.download(rowSum);
  }
  result.effectiveRegularisation = settings.regularisation;
  if (settings.regularisationScale == StylizeSettings::RegularisationScale::Data) {
    double sum = 0.0;
    size_t seen = 0;
    for (size_t i = 0; i < nUnk; ++i)
      if (freeMask[i] > 0.0f && rowSums[i] > 0.0f && std::isfinite(rowSums[i])) {
        sum += rowSums[i];
        ++seen;
      }
    result.dataCurvature = seen > 0 ? sum / double(seen) : 0.0;
    const double s = result.dataCurvature;
    result.effectiveRegularisation = {settings.regularisation.laplacian * s / kLaplacianDiagonal,
                                      settings.regularisation.magnitude * s, settings.regularisation.prior * s};
  }
  const solve::Regularisation& reg = result.effectiveRegularisation;
  std::optional<solve::DeviceSpace::Vec> precond;
  if (settings.precondition) {
    std::vector<float> inv = rowSums;
    const double shift = reg.magnitude + reg.prior + kLaplacianDiagonal * reg.laplacian;
    for (float& v : inv) {
      const double m = double(v) + shift;
      // Unseen unknowns: no scaling. So too where 1 / m overflows float: a W
      // column that (nearly) vanished behind a huge optical depth would
      // otherwise put Inf into M⁻¹ and stop the solve before it starts.
      // Capped at 1e15, not at the float maximum: the Space's finiteness check
      // squares the entries (DeviceSpace::allFinite is a dot product), and
      // entries above ~1e19 would read as Inf.
      const double inverse = m > 0.0 && std::isfinite(m) ? 1.0 / m : 1.0;
      v = float(std::min(inverse, 1e15));
    }
    precond = space.unknownFrom(inv);
  }
  solve::LeastSquaresProblem<solve::DeviceSpace::Vec> problem{oV, wV, reg, &priorV, &maskV,
                                                              precond ? &*precond : nullptr};
  solve::SolveSettings ss;
  ss.maxIterations = settings.maxIterations;
  ss.projectedGradientRelativeTolerance = settings.tolerance;
  ss.onIteration = settings.onIteration;
  ss.residualRefreshInterval = settings.residualRefreshInterval;
  double observationNorm2 = 0.0;  // ‖D o‖²
  for (size_t k = 0; k < nRes; ++k) observationNorm2 += double(weight[k]) * obs[k] * obs[k];
  // Float rounding floor of the objective (see SolveSettings::divergenceAbsoluteTolerance).
  ss.divergenceAbsoluteTolerance = 0.5 * 1e-10 * observationNorm2;
  if (settings.targetNoise > 0.0) {
    result.discrepancyLevel = discrepancyLevel(settings, target, weight, nRes);
    ss.residualAbsoluteTolerance = result.discrepancyLevel;
  }
  if (settings.modelError > 0.0 && lin != Linearisation::Extinction) {
    // render.accuracy is relative to the whole render (RGB over the views):
    // the model's error in the residual is at most that fraction of ‖D R‖.
    result.modelErrorLevel = settings.modelError * std::sqrt(startRenderNorm2);
    result.modelErrorRelative = observationNorm2 > 0.0 ? result.modelErrorLevel / std::sqrt(observationNorm2) : 0.0;
    if (result.modelErrorLevel > ss.residualAbsoluteTolerance) {
      ss.residualAbsoluteTolerance = result.modelErrorLevel;
      ss.residualAbsoluteToleranceMeaning = fmt::format(
          "the forward model's own error (render.accuracy {:.3g} of the render, {:.3g} of what the unknowns "
          "change): iterating further would fit the model's error, not the painting",
          settings.modelError, result.modelErrorRelative);
    }
  }
  phases.mark("preconditioner and stop levels");

  // Σ D² (render − target)² and Σ D² target² of each target view: the views'
  // and the whole's relative residuals, and the reach report's total, from one pass.
  struct Sums {
    double residual2 = 0.0, target2 = 0.0;
  };
  auto viewSums = [&](const std::vector<ImageRGBA>& imgs) {
    std::vector<Sums> out(targets.size());
    for (size_t v = 0; v < targets.size(); ++v)
      for (size_t p = 0; p < cams[v].pixelCount(); ++p)
        for (int c = 0; c < 3; ++c) {
          size_t k = (op.pixelOffset(v) + p) * kPixelComponents + c;
          double d = imgs[v].rgba[p * 4 + c] - target[k];
          out[v].residual2 += weight[k] * d * d;
          out[v].target2 += weight[k] * double(target[k]) * target[k];
        }
    return out;
  };
  auto relative = [](double residual2, double target2) { return std::sqrt(residual2 / std::max(target2, 1e-300)); };
  auto targetResidual = [&](const std::vector<Sums>& sums) {
    Sums all;
    for (const Sums& s : sums) all.residual2 += s.residual2, all.target2 += s.target2;
    return relative(all.residual2, all.target2);
  };
  // The solved unknowns written into a medium's emission and/or albedo.
  auto placeSolution = [&](Medium& m, const std::vector<float>& sol) {
    if (lin == Linearisation::Emission || lin == Linearisation::Joint)
      std::copy(sol.begin(), sol.begin() + slots * 3, m.emission.values.begin());
    if (lin == Linearisation::Albedo) std::copy(sol.begin(), sol.end(), m.albedo.values.begin());
    if (lin == Linearisation::Joint) std::copy(sol.begin() + slots * 3, sol.end(), m.albedo.values.begin());
  };
  auto runSolve = [&] {
    switch (settings.method) {
      case SolveMethod::Bounded: result.report = solve::solveBounded(space, problem, a, ss); break;
      case SolveMethod::Cgls: result.report = solve::solveCgls(space, problem, a, ss); break;
      case SolveMethod::CglsClamp: result.report = solve::solveCglsClampingEachStep(space, problem, a, ss); break;
    }
    if (settings.method == SolveMethod::Cgls) space.project(a);  // unconstrained-then-clamp: outputs must obey the bounds
  };
  // With multiple scattering the scene moves on to later passes' media: the
  // input is rendered now.
  if (settings.multipleScattering) result.originalRenders = renderViews(scene, cams, settings.march);
  std::vector<float> passA0 = a0;  // the start of the last pass (a0 until a second pass)
  auto passStart = std::chrono::steady_clock::now();
  runSolve();
  // Multiple scattering: the answer with its own orders; while they move its
  // residual, solve again from a damped start (scattering_passes.hpp), in the
  // same scene, operator and preconditioner.
  if (settings.multipleScattering) {
    Medium start = medium;
    for (int pass = 1;; ++pass) {
      Medium answer = medium;
      placeSolution(answer, space.download(a));
      scene.uploadEmission(answer.emission);
      scene.uploadAlbedo(answer.albedo);
      ScatteringPass record;
      record.iterations = result.report.solution.iteration;
      record.heldResidual = targetResidual(viewSums(renderViews(scene, cams, settings.march)));
      ScatteringOrders own = transport->orders(answer, passOrders);
      scene.setMultipleScattering(own.beyondSingle, own.beyondSingleMoment);
      const std::vector<double> ownOrders = std::move(own.beyondSingle), ownMoment = std::move(own.beyondSingleMoment);
      own.beyondSingle.clear();
      own.beyondSingleMoment.clear();
      const double ownShare = own.multipleShare;
      result.scattering = std::move(own);
      record.ownResidual = targetResidual(viewSums(renderViews(scene, cams, settings.march)));
      const auto now = std::chrono::steady_clock::now();
      record.seconds = std::chrono::duration<double>(now - passStart).count();
      passStart = now;
      result.scatteringPasses.push_back(record);
      if (settings.onScatteringPass) settings.onScatteringPass(record);
      if (settings.scatteringPasses.converged(record) || pass >= settings.scatteringPasses.maxPasses) break;
      // The next start and its orders, the same step between the held ones and
      // the answer's: first order in the step (the orders are smooth in ρ and
      // Le), and one orders computation per pass instead of two. The answer's
      // own orders, which every reported residual and render uses, are always
      // computed exactly.
      const double omega = dampingStep(heldShare);
      start = dampedStart(start, answer, heldShare);
      for (size_t i = 0; i < heldOrders.size(); ++i) heldOrders[i] = (1.0 - omega) * heldOrders[i] + omega * ownOrders[i];
      for (size_t i = 0; i < heldMoment.size(); ++i) heldMoment[i] = (1.0 - omega) * heldMoment[i] + omega * ownMoment[i];
      heldShare = (1.0 - omega) * heldShare + omega * ownShare;
      scene.setMultipleScattering(heldOrders, heldMoment);
      scene.uploadEmission(start.emission);
      scene.uploadAlbedo(start.albedo);
      if (lin == Linearisation::Emission || lin == Linearisation::Joint)
        std::copy(start.emission.values.begin(), start.emission.values.end(), passA0.begin());
      if (lin == Linearisation::Albedo) std::copy(start.albedo.values.begin(), start.albedo.values.end(), passA0.begin());
      if (lin == Linearisation::Joint)
        std::copy(start.albedo.values.begin(), start.albedo.values.end(), passA0.begin() + slots * 3);
      observeFrom(passA0);
      oV = space.residualFrom(obs);
      a = space.unknownFrom(passA0);
      runSolve();
    }
  }
  phases.mark("solve");
  // The reachable interval of every pixel channel and each channel's
  // distance² beyond it (ReachReport): three W.
  std::vector<float> beyondReachSquared(nRes, 0.0f);
  if (lin != Linearisation::Extinction)
    result.reach = measureReach(space, lin, freeMask, passA0, slots, target, obs, weight, beyondReachSquared);
  phases.mark("reach");
  if (lin != Linearisation::Extinction && settings.explainResidual != StylizeSettings::ExplainResidual::Never) {
    const bool reachedLevel = result.report.stopReason == solve::StopReason::Residual &&
                              ss.residualAbsoluteTolerance > 0.0 &&
                              result.report.solution.residualNorm <= ss.residualAbsoluteTolerance;
    double target2 = 0.0;  // ‖D t‖²: W a − o is the render minus the target
    for (size_t k = 0; k < nRes; ++k) target2 += double(weight[k]) * target[k] * target[k];
    const double relative = result.report.solution.residualNorm / std::sqrt(std::max(target2, 1e-300));
    if (settings.explainResidual == StylizeSettings::ExplainResidual::Always ||
        (!reachedLevel && relative > kNotReachedRelative)) {
      ResidualCausesInput in{space, problem, a};
      in.stoppedAtIterationCap = result.report.stopReason == solve::StopReason::MaxIterations;
      in.stopRules = ss;
      in.stageIterations = settings.explainIterations;
      in.observations = obs;
      in.weights = weight;
      in.beyondReachSquared = beyondReachSquared;
      for (size_t v = 0; v < targets.size(); ++v)
        in.viewEntries.push_back({op.pixelOffset(v) * kPixelComponents,
                                  (op.pixelOffset(v) + cams[v].pixelCount()) * kPixelComponents});
      if (settings.precondition) in.dataRowSums = rowSums;
      result.causes = explainResidual(in);
      phases.mark("residual causes");
    }
  }
  std::vector<float> sol = space.download(a);
  warnAboutSolverStop(result.report, result.warnings);
  if (result.modelErrorLevel > 0.0 && result.report.solution.residualNorm <= result.modelErrorLevel) {
    // Before any step, whichever rule fired first (an exact match stops on
    // the gradient): the targets already matched within the model's error.
    // With multiple scattering, before any step of any pass (a later pass
    // that takes none still returns what the earlier ones moved).
    result.matchedWithinModelError = result.iterations() == 0;
    result.stoppedAtModelError = result.matchedWithinModelError ||
                                 (result.report.stopReason == solve::StopReason::Residual &&
                                  result.modelErrorLevel >= result.discrepancyLevel);
  }
  if (!std::all_of(sol.begin(), sol.end(), [](float v) { return std::isfinite(v); })) {
    // The solver returns its last finite iterate, so this means a broken Space;
    // never write NaN into a volume.
    sol = a0;
    result.solutionDiscarded = true;
    result.warnings.push_back(
        "the solver's result holds NaN or Inf values: it was discarded and the volume is returned unchanged");
  }

  const double dNorm = std::max(result.report.weightedObservationNorm, 1e-300);
  if (!result.report.log.empty()) result.initialRelativeResidual = result.report.log.front().residualNorm / dNorm;
  result.finalRelativeResidual = result.report.solution.residualNorm / dNorm;

  Medium& out = result.medium;
  // Single scattering: `scene` still holds the input medium and its in-scatter
  // field: render it as it is.
  if (!settings.multipleScattering) result.originalRenders = renderViews(scene, cams, settings.march);
  const std::vector<Sums> originalSums = viewSums(result.originalRenders);
  result.initialTargetResidual = targetResidual(originalSums);
  placeSolution(out, sol);
  if (lin == Linearisation::Extinction)
    // The renderer holds one extinction; per-channel solutions are averaged (reported).
    for (size_t s = 0; s < slots; ++s) out.sigmaT.values[s] = (sol[s * 3] + sol[s * 3 + 1] + sol[s * 3 + 2]) / 3.0f;
  // The result in the same scene: the in-scatter field depends on extinction
  // only, so it is recomputed (same light directions) only when σt changed.
  if (lin == Linearisation::Extinction) {
    scene.uploadSigmaT(out.sigmaT);
    scene.computeInscatter(lightSamples, settings.march, viewers);
  } else {
    scene.uploadEmission(out.emission);
    scene.uploadAlbedo(out.albedo);
  }
  result.resultRenders = renderViews(scene, cams, settings.march);
  if (!settings.alsoRender.empty()) result.alsoRendered = renderViews(scene, settings.alsoRender, settings.march);
  const std::vector<Sums> resultSums = viewSums(result.resultRenders);
  result.finalTargetResidual = targetResidual(resultSums);
  for (size_t v = 0; v < targets.size(); ++v) {
    result.initialViewResiduals.push_back(relative(originalSums[v].residual2, originalSums[v].target2));
    result.finalViewResiduals.push_back(relative(resultSums[v].residual2, resultSums[v].target2));
  }
  phases.mark(settings.alsoRender.empty() ? "renders of the views, before and after"
                                           : "renders of the views, before and after, and of the extra cameras");
  warnAboutViewsMadeWorse(targets, result);
  if (result.reach.measured) {
    for (const Sums& s : resultSums) result.reach.finalSquared += s.residual2;
    warnAboutUnreachablePaint(lin, result.reach, result.warnings);
  }
  if (result.causes.measured) warnAboutResidualCauses(targets, settings, result);
  result.phases = phases.phases();
  return result;
}

std::vector<ImageRGBA> renderViews(const vk::Context& ctx, const Medium& medium, const EnvironmentMap& env,
                                   const std::vector<DirectionalLight>& lights, const std::vector<Camera>& cameras,
                                   const MarchSettings& march, int lightDirections, uint64_t lightSeed,
                                   const std::optional<ScatteringOrderSettings>& multiple) {
  if (cameras.empty()) return {};
  DeviceScene scene(ctx, medium, env, march.storage);
  const std::vector<Camera> first(cameras.begin(), cameras.begin() + std::min<size_t>(cameras.size(), DeviceScene::kViewersPerPass));
  const std::vector<LightDirection> samples = sampleLightDirections(env, lights, lightDirections, lightSeed);
  scene.computeInscatter(samples, march, first);
  if (multiple) {
    const ScatteringOrders orders = multipleScattering(ctx, medium, env, samples, march, *multiple, &scene);
    scene.setMultipleScattering(orders.beyondSingle, orders.beyondSingleMoment);
  }
  return renderViews(scene, cameras, march);
}

namespace {
// The RGBA images of `op`'s views from its pixel buffer (alpha = 1 - T).
std::vector<ImageRGBA> imagesFrom(const RayOperator& op, vk::DeviceBuffer& px) {
  auto v = px.view<const float>();
  std::vector<ImageRGBA> out;
  for (size_t i = 0; i < op.views().size(); ++i) {
    const Camera& cam = op.views()[i];
    ImageRGBA img{cam.width, cam.height, {}};
    size_t first = op.pixelOffset(i) * kPixelComponents;
    img.rgba.assign(v.begin() + first, v.begin() + first + cam.pixelCount() * kPixelComponents);
    for (size_t p = 0; p < cam.pixelCount(); ++p) img.rgba[p * 4 + 3] = 1.0f - img.rgba[p * 4 + 3];
    out.push_back(std::move(img));
  }
  return out;
}
}  // namespace

std::vector<ImageRGBA> renderViews(DeviceScene& scene, const std::vector<Camera>& cameras,
                                   const MarchSettings& march) {
  return renderViews(scene, cameras, march, [](size_t) {});
}

std::vector<ImageRGBA> renderViews(DeviceScene& scene, const std::vector<Camera>& cameras, const MarchSettings& march,
                                   const std::function<void(size_t)>& beforeEach) {
  // A view-dependent in-scatter (anisotropic phase) the scene lacks for some of
  // the cameras is computed for them DeviceScene::kViewersPerPass at a time, each group
  // rendered before the next replaces its fields.
  const size_t group = scene.hasInscatterFor(cameras) ? std::max<size_t>(cameras.size(), 1) : DeviceScene::kViewersPerPass;
  std::vector<ImageRGBA> out;
  for (size_t first = 0; first < cameras.size(); first += group) {
    const std::vector<Camera> part(cameras.begin() + first, cameras.begin() + std::min(cameras.size(), first + group));
    scene.ensureInscatterFor(part);
    RayOperator op(scene, part, march);
    vk::DeviceBuffer px(scene.context(), op.residualSize() * 4, "renders");
    for (size_t i = 0; i < part.size(); ++i) {
      beforeEach(first + i);
      op.renderView(i, px);
    }
    for (ImageRGBA& img : imagesFrom(op, px)) out.push_back(std::move(img));
  }
  return out;
}

}  // namespace volstyle
