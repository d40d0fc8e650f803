#include "stylize/auto_settings.hpp"

#include "operators/cpu_twin.hpp"
#include "operators/device_scene.hpp"
#include "operators/traversal.hpp"
#include "volume/resample.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <functional>
#include <map>

namespace volstyle::autoset {

namespace {

// σt at a grid-space point with the basis of `basis` (for counting only: where
// early termination stops a ray).
double sigmaAt(const Medium& m, Basis basis, glm::dvec3 p) {
  const auto& g = m.grid;
  auto at = [&](glm::ivec3 v) {
    uint32_t s = g.slot(v);
    return s == kInvalidSlot ? 0.0 : double(m.sigmaT.at(s));
  };
  if (basis == Basis::Box) return at(glm::ivec3(glm::floor(p + 0.5)));
  glm::dvec3 fl = glm::floor(p);
  glm::ivec3 v0(fl);
  glm::dvec3 f = p - fl;
  double s = 0;
  for (int c = 0; c < 8; ++c) {
    glm::ivec3 o(c & 1, (c >> 1) & 1, (c >> 2) & 1);
    double w = (o.x ? f.x : 1 - f.x) * (o.y ? f.y : 1 - f.y) * (o.z ? f.z : 1 - f.z);
    if (w > 0) s += w * at(v0 + o);
  }
  return s;
}

double voxelSizeWorld(const SparseGrid& g) {
  return std::cbrt(std::abs(glm::determinant(glm::dmat3(g.worldFromIndex()))));
}

// Relative RMS of a − b over the RGB components of renders (4 per pixel), relative to b.
double relativeRmsRgb(const std::vector<double>& a, const std::vector<double>& b) {
  double num = 0, den = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    if (i % kPixelComponents == 3) continue;
    num += (a[i] - b[i]) * (a[i] - b[i]);
    den += b[i] * b[i];
  }
  return den > 0 ? std::sqrt(num / den) : 0.0;
}

double rmsRgb(const std::vector<double>& a) {
  double s = 0;
  size_t n = 0;
  for (size_t i = 0; i < a.size(); ++i)
    if (i % kPixelComponents != 3) {
      s += a[i] * a[i];
      ++n;
    }
  return n ? std::sqrt(s / double(n)) : 0.0;
}

size_t renderCount(const std::vector<Camera>& probes) {
  size_t n = 0;
  for (const auto& p : probes) n += p.pixelCount();
  return n;
}

double theoreticalOrder(const MarchSettings& m) {
  // March midpoint samples: h² for the smooth trilinear field, h for the
  // jumps of the box basis. Exact trilinear: T exact, the 2-node radiance rule
  // converges at least as fast; 2 is the safe claim.
  if (m.traversal == Traversal::March) return m.basis == Basis::Box ? 1.0 : 2.0;
  return 2.0;
}

// Shadow-ray samples per slot and direction, counted on a subset of slots
// along 14 directions (axes and diagonals).
double shadowSamplesPerSlotAndDirection(const Medium& medium, const MarchSettings& march) {
  const auto& g = medium.grid;
  MarchSettings shadow = march;
  shadow.stepsPerVoxel = 1.0 / march.shadowStepIndex();
  std::vector<glm::dvec3> dirs;
  for (int a = 0; a < 3; ++a)
    for (int s : {-1, 1}) {
      glm::dvec3 d(0.0);
      d[a] = s;
      dirs.push_back(d);
    }
  for (int c = 0; c < 8; ++c)
    dirs.push_back(glm::normalize(glm::dvec3(c & 1 ? 1 : -1, c & 2 ? 1 : -1, c & 4 ? 1 : -1)));
  const glm::dmat3 gridFromWorldLin(g.gridFromWorld());
  const size_t slots = g.slotCount();
  const size_t stride = std::max<size_t>(1, slots / 512);
  double samples = 0;
  size_t rays = 0;
  auto [lo, hi] = basisSupport(march.basis, g.dims());
  for (size_t s = 0; s < slots; s += stride) {
    glm::dvec3 x(g.voxelOfSlot(uint32_t(s)));
    for (const auto& w : dirs) {
      glm::dvec3 d = gridFromWorldLin * w;
      auto [t0, t1] = intersectBox(x, d, lo, hi);
      (void)t0;
      size_t n = 0;
      forEachSample(shadow, x, d, 0.0, t1, glm::length(d), [&](double, double) { ++n; });
      samples += double(n);
      ++rays;
    }
  }
  return rays ? samples / double(rays) : 0.0;
}

}  // namespace

// ----- pure parts ---------------------------------------------------------------

ErrorBudget splitErrorBudget(double accuracy, const BudgetShares& s) {
  const double sum = s.steps + s.lights + s.termination + s.precision + s.shadowSteps;
  auto part = [&](double share) { return sum > 0 ? accuracy * std::sqrt(share / sum) : 0.0; };
  return {accuracy, part(s.steps), part(s.lights), part(s.termination), part(s.precision), part(s.shadowSteps)};
}

double pixelFootprintVoxels(const Camera& view, const SparseGrid& grid) {
  // The box [0, dims] in grid space, its point nearest the camera, in world.
  const glm::dvec3 eyeGrid(grid.gridFromWorld() * glm::dvec4(view.position(), 1.0));
  const glm::dvec3 nearest = glm::clamp(eyeGrid, glm::dvec3(0.0), glm::dvec3(grid.dims()));
  const glm::dvec3 nearestWorld(grid.worldFromGrid() * glm::dvec4(nearest, 1.0));
  const double distance = glm::length(nearestWorld - view.position());
  const double pixelPerUnitDistance = 2.0 * view.tanHalfFovY() / double(view.height);
  return distance * pixelPerUnitDistance / voxelSizeWorld(grid);
}

double smallestPixelFootprintVoxels(const std::vector<Camera>& views, const SparseGrid& grid) {
  double f = std::numeric_limits<double>::infinity();
  for (const auto& v : views) f = std::min(f, pixelFootprintVoxels(v, grid));
  return views.empty() ? 1.0 : f;
}

double finestUsefulStepsPerVoxel(double footprintVoxels) {
  const double finest = footprintVoxels > 0 ? 2.0 * std::max(1.0, 1.0 / footprintVoxels) : 64.0;
  return std::min(64.0, finest);
}

std::vector<double> stepCandidates(double footprintVoxels) {
  const double finest = finestUsefulStepsPerVoxel(footprintVoxels);
  std::vector<double> c;
  for (double s = 0.5; s < finest * (1 + 1e-9); s *= 2) c.push_back(s);
  if (c.back() < finest * (1 - 1e-9)) c.push_back(finest);
  return c;
}

int solveCoarsening(double footprintVoxels, double k, int maxFactor) {
  int f = 1;
  while (f * 2 <= maxFactor && footprintVoxels >= k * double(f * 2)) f *= 2;
  return f;
}

double richardsonError(double difference, double order) { return difference / (1.0 - std::pow(2.0, -order)); }

double measuredOrder(double dCoarse, double dFine, double theoretical) {
  if (!(dCoarse > 0) || !(dFine > 0)) return theoretical;
  return std::clamp(std::log2(dCoarse / dFine), 0.5, theoretical);
}

double terminationThreshold(double budget, double rmsRadiance, double maxRadiance) {
  if (!(maxRadiance > 0) || !(rmsRadiance > 0) || !(budget > 0)) return 0.0;
  return std::min(0.1, budget * rmsRadiance / maxRadiance);
}

std::string describe(const KnobChoice& c) {
  return fmt::format("{} = {:g}{} (estimated error {}, budget {:.2g}): {}", c.knob, c.value, c.pinned ? " [given]" : "",
                     c.estimate < 0 ? std::string("not estimated") : fmt::format("{:.2g}", c.estimate), c.budget,
                     c.reason);
}

Camera probeCamera(const Camera& view, int side) {
  Camera p = view;
  const int longer = std::max(view.width, view.height);
  if (longer <= side) return p;
  const double scale = double(side) / double(longer);
  p.width = std::max(1, int(std::lround(view.width * scale)));
  p.height = std::max(1, int(std::lround(view.height * scale)));
  // Keep the vertical field of view: same rays, sampled sparser. (The aspect
  // may change by rounding; the sample stays inside the same frustum.)
  return p;
}

WorkCount countWork(const Medium& medium, const std::vector<Camera>& views, const MarchSettings& march,
                    int lightDirections, int probeSide) {
  WorkCount w;
  w.voxels = medium.grid.slotCount();
  const auto& g = medium.grid;
  auto [lo, hi] = basisSupport(march.basis, g.dims());
  for (const auto& view : views) {
    const Camera probe = probeCamera(view, probeSide);
    const glm::dmat4 gridFromCamera = g.gridFromWorld() * probe.worldFromCamera;
    double samples = 0;
    for (int py = 0; py < probe.height; ++py)
      for (int px = 0; px < probe.width; ++px) {
        const glm::dvec3 dirCam = probe.directionCamera(px, py);
        const glm::dvec3 origin(gridFromCamera[3]);
        const glm::dvec3 dir = glm::dmat3(gridFromCamera) * dirCam;
        const double worldPerT = glm::length(dirCam);
        auto [t0, t1] = intersectBox(origin, dir, lo, hi);
        t0 = std::max(t0, 0.0);
        double tau = 0;
        bool stopped = false;
        forEachSample(march, origin, dir, t0, t1, glm::length(dir), [&](double t, double dt) {
          if (stopped) return;
          samples += 1;
          tau += sigmaAt(medium, march.basis, origin + dir * t) * dt * worldPerT;
          if (std::exp(-tau) < march.minTransmittance) stopped = true;
        });
      }
    w.cameraSamplesPerPass += samples * double(view.pixelCount()) / double(probe.pixelCount());
  }
  if (lightDirections > 0)
    w.inscatterSamples = shadowSamplesPerSlotAndDirection(medium, march) * double(g.slotCount()) * lightDirections;
  return w;
}

// ----- the chooser ----------------------------------------------------------------

namespace {

// One chooser run: the scene, the sample rays and the budget shared by its
// knobs, each chosen by one member below in the order chooseSettings calls
// them (each knob is measured at the ones chosen before it).
class Chooser {
 public:
  Chooser(const vk::Context& ctx, const Medium& medium, const EnvironmentMap& env,
          const std::vector<DirectionalLight>& lights, const std::vector<Camera>& views, const AutoRequest& req)
      : ctx(ctx), medium(medium), env(env), lights(lights), req(req), budget(splitErrorBudget(req.accuracy, req.shares)),
        footprint(smallestPixelFootprintVoxels(views, medium.grid)), scene(ctx, medium, env),
        p0(theoreticalOrder(req.march)), probeLights(std::min(8, req.lightDirections)) {
    out.march = req.march;
    out.lightDirections = req.lightDirections;
    for (const auto& v : views) probes.push_back(probeCamera(v, req.probeSide));
  }

  AutoSettings out;

  // 1. Steps per voxel of the camera rays, over ONE in-scatter field (shadow
  // rays at the requested step): only the camera march differs between the
  // levels, so the field's own errors cancel, and the ladder costs one small
  // field instead of one per level.
  void cameraSteps() {
    KnobChoice c{"steps_per_voxel", req.march.stepsPerVoxel, -1, budget.steps, req.pinSteps, ""};
    MarchSettings fieldMarch = req.march;
    fieldMarch.minTransmittance = 0.0;
    // The field is the same input at every level, so its own accuracy cancels:
    // coarse shadow rays keep it cheap.
    MarchSettings coarseShadow = fieldMarch;
    coarseShadow.shadowStepsPerVoxel = 0.5;
    const std::vector<double> lscat = inscatter(probeLights, coarseShadow);
    std::map<double, std::vector<double>> renders;
    auto renderAt = [&](double s) -> const std::vector<double>& {
      auto it = renders.find(s);
      if (it != renders.end()) return it->second;
      MarchSettings m = fieldMarch;
      m.stepsPerVoxel = s;
      return renders[s] = render(m, lscat);
    };
    if (req.march.traversal == Traversal::Exact && req.march.basis == Basis::Box) {
      c.estimate = 0;
      c.reason = "exact traversal with the box basis integrates each voxel segment exactly: steps do not apply";
    } else if (req.pinSteps) {
      double p = p0;
      c.estimate = richardsonAt(renderAt, req.march.stepsPerVoxel, &p);
      c.reason = fmt::format("given in the spec (Richardson estimate, order {:.2f})", p);
    } else {
      const std::vector<double> ladder = stepCandidates(footprint);
      bool met = false;
      for (double s : ladder) {
        double p = p0;
        const double e = richardsonAt(renderAt, s, &p);
        c.value = s;
        c.estimate = e;
        if (e <= budget.steps) {
          c.reason = fmt::format(
              "cheapest of {} within budget (Richardson from {:g}/{:g}/{:g} steps on {} sample rays, measured order "
              "{:.2f}, theory {:g}); finest useful {:g} (pixel footprint {:.2f} voxels)",
              fmt::join(ladder, "/"), s, 2 * s, 4 * s, renders.begin()->second.size() / kPixelComponents, p, p0,
              ladder.back(), footprint);
          met = true;
          break;
        }
      }
      if (!met)
        c.reason = fmt::format(
            "budget not met even at the finest step the views resolve ({:g} per voxel, pixel footprint {:.2f} "
            "voxels): finer steps would resolve nothing the targets show",
            ladder.back(), footprint);
      out.march.stepsPerVoxel = c.value;
    }
    out.choices.push_back(c);
  }

  // 1b. Steps per voxel of the shadow rays (the in-scatter field), with the
  // chosen camera step: fields at σ, 2σ, 4σ from the same few directions.
  // Candidates below the camera step only; none within budget keeps the
  // camera's step (what every job did before this knob).
  void shadowSteps() {
    KnobChoice c{"shadow_steps_per_voxel", req.march.shadowStepsPerVoxel, -1, budget.shadowSteps, req.pinShadowSteps,
                 ""};
    MarchSettings cam = out.march;
    cam.minTransmittance = 0.0;
    std::map<double, std::vector<double>> renders;
    auto renderAt = [&](double sigma) -> const std::vector<double>& {
      auto it = renders.find(sigma);
      if (it != renders.end()) return it->second;
      MarchSettings m = cam;
      m.shadowStepsPerVoxel = sigma;
      return renders[sigma] = render(m, shadowFields[sigma] = inscatter(probeLights, m));
    };
    if (req.march.traversal == Traversal::Exact) {
      c.value = 0;
      c.estimate = 0;
      c.reason = "exact traversal integrates the shadow rays' optical depth exactly (one part per cell): steps do not apply";
    } else if (req.pinShadowSteps) {
      const double sigma = req.march.shadowStepsPerVoxel > 0 ? req.march.shadowStepsPerVoxel : cam.stepsPerVoxel;
      double p = p0;
      c.estimate = richardsonAt(renderAt, sigma, &p);
      c.reason = fmt::format("given (Richardson estimate, order {:.2f})", p);
    } else {
      std::vector<double> ladder;
      for (double sigma = 0.25; sigma < cam.stepsPerVoxel * (1 - 1e-9); sigma *= 2) ladder.push_back(sigma);
      c.value = 0;
      // The first candidate measures the order from σ, 2σ, 4σ; each later one
      // (σ' = 2σ) reuses the pair below it, d(σ, σ') / d(σ', 2σ'), so a rung
      // costs one new field, not two.
      for (size_t k = 0; k < ladder.size(); ++k) {
        const double sigma = ladder[k];
        double p = p0, e;
        if (k == 0) {
          e = richardsonAt(renderAt, sigma, &p);
        } else {
          const double dFine = relativeRmsRgb(renderAt(sigma), renderAt(2 * sigma));
          p = measuredOrder(relativeRmsRgb(renderAt(ladder[k - 1]), renderAt(sigma)), dFine, p0);
          e = richardsonError(dFine, p);
        }
        if (e <= budget.shadowSteps) {
          c.value = sigma;
          c.estimate = e;
          c.reason = fmt::format(
              "cheapest of {} within budget (Richardson from in-scatter fields at {:g}/{:g} shadow steps, order "
              "measured with {:g}; {} light directions, rendered on the sample rays at {:g} camera steps; measured "
              "order {:.2f}, theory {:g})",
              fmt::join(ladder, "/"), sigma, 2 * sigma, k == 0 ? 4 * sigma : ladder[k - 1], probeLights,
              cam.stepsPerVoxel, p, p0);
          break;
        }
        c.estimate = e;
      }
      if (c.value == 0) {
        c.reason = ladder.empty()
                       ? fmt::format("the camera's step ({:g} per voxel) is the coarsest candidate", cam.stepsPerVoxel)
                       : fmt::format("no step coarser than the camera's within budget (estimate {:.2g} at {:g}): shadow "
                                     "rays use the camera's step ({:g} per voxel)",
                                     c.estimate, ladder.back(), cam.stepsPerVoxel);
        c.estimate = -1;  // the camera's step: covered by the steps estimate
      }
      out.march.shadowStepsPerVoxel = c.value;
    }
    out.choices.push_back(c);
  }

  // 2. Light directions at the chosen steps. The in-scatter estimate is
  // unbiased (stratified, jittered importance sampling), so its error is its
  // spread: K fields from independent seeds at N directions give
  // e(N)² ≈ mean over pairs of d_ij² / 2, measured at each N of the ladder
  // (no assumed rate: a first version predicted from 16 directions with
  // N^-1/2 and asked 1128 directions under StinsonBeach.hdr's sun; before it,
  // the N-vs-2N difference of one seed underestimated 1.0e-2 as 5.7e-3 on
  // usd_smoke_000003). Sampling error is set by the light's angular
  // structure and the shadowing, which a 2x coarser medium keeps; measured
  // there, the ladder costs 1/16 of the same directions on the input grid.
  void lightDirections() {
    MarchSettings m = out.march;
    m.minTransmittance = 0.0;
    KnobChoice c{"light_directions", double(req.lightDirections), -1, budget.lights, req.pinLights, ""};
    const glm::ivec3 dims = medium.grid.dims();
    const int factor = std::min({dims.x, dims.y, dims.z}) >= 16 ? 2 : 1;  // keep >= 8 coarse voxels a side
    const Medium coarse = factor > 1 ? coarsenMedium(medium, factor) : Medium{};
    const Medium& lightMedium = factor > 1 ? coarse : medium;
    DeviceScene lightScene(ctx, lightMedium, env);
    const double shadowPerDirection = shadowSamplesPerSlotAndDirection(lightMedium, m) * double(lightMedium.grid.slotCount());
    constexpr int kReplicas = 4;
    auto spreadAt = [&](int n) {
      std::vector<std::vector<double>> renders;
      for (int k = 0; k < kReplicas; ++k) {
        lightScene.computeInscatter(sampleLightDirections(env, lights, n, req.lightSeed + 1000003ull * (k + 1)), m,
                                    probes);
        out.chooserInscatterSamples += shadowPerDirection * n;
        const std::vector<float> f = lightScene.downloadInscatter();
        CpuTwin twin(lightMedium, env, probes, m);
        twin.setInscatter(std::vector<double>(f.begin(), f.end()));
        out.chooserTwinSamples += countWork(lightMedium, probes, m, 0, req.probeSide).cameraSamplesPerPass;
        renders.push_back(twin.render());
      }
      double sumSq = 0;
      int pairs = 0;
      for (int i = 0; i < kReplicas; ++i)
        for (int j = i + 1; j < kReplicas; ++j, ++pairs) sumSq += std::pow(relativeRmsRgb(renders[i], renders[j]), 2);
      return std::sqrt(sumSq / pairs / 2.0);
    };
    const std::string where = factor > 1 ? fmt::format("on the medium coarsened {}x", factor) : "on the medium";
    if (req.pinLights) {
      c.estimate = spreadAt(req.lightDirections);
      c.reason = fmt::format("given in the spec (spread of {} independent fields {})", kReplicas, where);
    } else {
      constexpr int kFirst = 16, kLast = 4096;
      bool met = false;
      for (int n = kFirst; n <= kLast; n *= 2) {
        c.value = n;
        c.estimate = spreadAt(n);
        if (c.estimate <= budget.lights) {
          met = true;
          break;
        }
      }
      c.reason = met ? fmt::format("fewest of {}..{} (doubling) within budget: spread of {} independent in-scatter "
                                   "fields (device) rendered on {} sample rays (twin), {}",
                                   kFirst, kLast, kReplicas, renderCount(probes), where)
                     : fmt::format("budget not met at {} directions (the most tried)", kLast);
      out.lightDirections = int(c.value);
    }
    out.choices.push_back(c);
  }

  // A small field at the chosen steps for the termination and precision knobs
  // (the shadow ladder's when it made one at that step).
  std::vector<double> fieldAtChosenSteps() {
    auto it = shadowFields.find(out.march.shadowStepsPerVoxel);
    if (it != shadowFields.end()) return it->second;
    MarchSettings m = out.march;
    m.minTransmittance = 0.0;
    return inscatter(probeLights, m);
  }

  // 3. Early termination from the tail bound: a ray stopped at T < T_cut
  // loses at most T_cut times the largest radiance behind it, Le + ρ Lscat
  // or the background. Lscat ≤ Σ_k w_k (the unshadowed in-scatter of the
  // light samples), so the bound needs no field.
  void earlyTermination(const std::vector<double>& fieldAtChosen) {
    MarchSettings m = out.march;
    m.minTransmittance = 0.0;
    const std::vector<double>& lscat = fieldAtChosen;
    const auto full = render(m, lscat);
    glm::dvec3 unshadowed(0.0);
    for (const auto& l : sampleLightDirections(env, lights, std::max(16, out.lightDirections), req.lightSeed))
      unshadowed += l.weight;
    double qMax = 0;
    for (uint32_t s = 0; s < medium.grid.slotCount(); ++s) {
      if (!(medium.sigmaT.at(s) > 0)) continue;
      for (int ch = 0; ch < 3; ++ch)
        qMax = std::max(qMax, double(medium.emission.at(s, ch)) + double(medium.albedo.at(s, ch)) * unshadowed[ch]);
    }
    double bgMax = 0;
    if (env.isConstant()) {
      const glm::vec3 c = env.constantRadiance();
      bgMax = std::max({c.r, c.g, c.b});
    } else {
      for (const auto& p : env.pixels()) bgMax = std::max({bgMax, double(p.r), double(p.g), double(p.b)});
    }
    const double tailMax = std::max(qMax, bgMax);
    const double rms = rmsRgb(full);
    KnobChoice c{"early_termination_transmittance", req.march.minTransmittance, -1, budget.termination,
                 req.pinTermination, ""};
    if (!req.pinTermination) c.value = terminationThreshold(budget.termination, rms, tailMax);
    if (c.value > 0) {
      MarchSettings cut = m;
      cut.minTransmittance = c.value;
      c.estimate = relativeRmsRgb(render(cut, lscat), full);
    } else {
      c.estimate = 0;
    }
    c.reason = req.pinTermination
                   ? fmt::format("given in the spec (measured on the sample rays)")
                   : fmt::format("tail bound T_cut · max(Le + ρ Lscat, background) = T_cut · {:.3g} ≤ budget · render RMS "
                                 "{:.3g}; measured {:.2g} on the sample rays",
                                 tailMax, rms, c.estimate);
    out.march.minTransmittance = c.value;
    out.choices.push_back(c);
  }

  // 4. Precision: the volume fields in 16 bits where the scene allows it and
  // the rounding's effect on the sample rays (twin, the small field at the
  // chosen settings) is within the share.
  void precision(const std::vector<double>& fieldAtChosen) {
    KnobChoice c{"precision", 32, -1, budget.precision, false, ""};
    StoragePrecision candidate;
    if (req.fp16Candidate) {
      candidate = *req.fp16Candidate;
      candidate.unknown = Precision::Fp32;
    }
    if (!req.fp16Candidate) {
      c.reason = "fp32 as requested (16-bit storage not offered for this job)";
    } else if (!candidate.anyHalf()) {
      c.reason = "fp32: no field group's range allows 16-bit storage";
    } else {
      MarchSettings m = out.march;
      const std::vector<double>& lscat = fieldAtChosen;
      const auto full = render(m, lscat);
      m.storage = candidate;
      c.estimate = relativeRmsRgb(render(m, lscat), full);
      const bool half = c.estimate <= budget.precision;
      c.value = half ? 16 : 32;
      if (half) out.march.storage = candidate;  // what the job then stores (the unknowns fp32)
      c.reason = fmt::format("{} ({}): the sample-ray render with those fields rounded to half differs by {:.2g} from "
                             "fp32{}",
                             half ? "16-bit fields" : "fp32: 16-bit fields would exceed the budget",
                             describe(candidate), c.estimate, half ? "; sums stay fp32, the unknowns fp32" : "");
    }
    out.choices.push_back(c);
  }

 private:
  std::vector<double> inscatter(int n, const MarchSettings& m) {
    scene.computeInscatter(sampleLightDirections(env, lights, n, req.lightSeed), m, probes);
    out.chooserInscatterSamples += shadowSamplesPerSlotAndDirection(medium, m) * double(medium.grid.slotCount()) * n;
    const std::vector<float> f = scene.downloadInscatter();
    return std::vector<double>(f.begin(), f.end());
  }
  std::vector<double> render(const MarchSettings& m, const std::vector<double>& lscat) {
    CpuTwin twin(medium, env, probes, m);
    twin.setInscatter(lscat);
    out.chooserTwinSamples += countWork(medium, probes, m, 0, req.probeSide).cameraSamplesPerPass;
    return twin.render();
  }
  // Both step knobs estimate their error by Richardson extrapolation from
  // renders at s, 2s, 4s of the sample rays, cheapest candidate first.
  double richardsonAt(const std::function<const std::vector<double>&(double)>& renderAt, double s, double* order) {
    const double d1 = relativeRmsRgb(renderAt(s), renderAt(2 * s));
    const double d2 = relativeRmsRgb(renderAt(2 * s), renderAt(4 * s));
    *order = measuredOrder(d1, d2, p0);
    return richardsonError(d1, *order);
  }

  const vk::Context& ctx;
  const Medium& medium;
  const EnvironmentMap& env;
  const std::vector<DirectionalLight>& lights;
  const AutoRequest& req;
  const ErrorBudget budget;
  const double footprint;
  std::vector<Camera> probes;
  DeviceScene scene;
  const double p0;
  const int probeLights;  // the same directions at every level: they cancel
  // The shadow ladder's fields (probeLights directions), by shadow step; the
  // one at the chosen step serves the termination and precision knobs too.
  std::map<double, std::vector<double>> shadowFields;
};

}  // namespace

AutoSettings chooseSettings(const vk::Context& ctx, const Medium& medium, const EnvironmentMap& env,
                            const std::vector<DirectionalLight>& lights, const std::vector<Camera>& views,
                            const AutoRequest& req) {
  Chooser chooser(ctx, medium, env, lights, views, req);
  chooser.cameraSteps();
  chooser.shadowSteps();
  chooser.lightDirections();
  const std::vector<double> field = chooser.fieldAtChosenSteps();
  chooser.earlyTermination(field);
  chooser.precision(field);
  return chooser.out;
}

}  // namespace volstyle::autoset
