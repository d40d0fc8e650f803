#include "jobs/run/auto_plan.hpp"

#include "jobs/run/engine_bridge.hpp"
#include "operators/storage_decision.hpp"
#include "stylize/stylize.hpp"
#include "volume/resample.hpp"

#include <cmath>

#include <fmt/format.h>

namespace volstyle::jobs {

autoset::KnobChoice solveCoarseningFor(const JobSpec& spec, const std::vector<Camera>& views, const SparseGrid& grid) {
  autoset::KnobChoice c{"solve_coarsening", double(spec.render.solveCoarsening), -1, 0, true, ""};
  if (spec.task != Task::Stylize) {
    c.value = 1;
    c.reason = "render job: rendered on the input grid";
    return c;
  }
  if (spec.render.solveRefinement > 1) {
    c.value = 1;
    c.reason = fmt::format("render.solve_refinement {}: the solve grid is finer than the input, not coarser",
                           spec.render.solveRefinement);
    return c;
  }
  if (!spec.render.automatic || spec.render.isPinned("/render/solve_coarsening")) {
    c.reason = spec.render.automatic ? "given in the spec" : "render.auto is off";
    return c;
  }
  const double footprint = autoset::smallestPixelFootprintVoxels(views, grid);
  c.pinned = false;
  c.value = autoset::solveCoarsening(footprint);
  c.reason = fmt::format(
      "smallest pixel footprint of the target views on the volume = {:.2f} voxels; solve grid = the largest power of 2 "
      "(≤ 4) whose voxel stays ≤ half that footprint; result upsampled onto the input grid ({})",
      footprint, spec.render.basis == jobs::Basis::Box ? "nearest coarse voxel" : "trilinear basis at the voxel centres");
  return c;
}

AutoPlan planSettings(const JobSpec& spec, const vk::Context& ctx, const Medium& solveMedium, const EnvironmentMap& env,
                      const std::vector<volstyle::DirectionalLight>& lights, const std::vector<Camera>& views,
                      const autoset::KnobChoice& coarsening) {
  AutoPlan plan;
  plan.march = marchSettingsFor(spec.render);
  plan.lightDirections = spec.lighting.lightDirections;
  plan.solveCoarsening = int(coarsening.value);
  plan.automatic = spec.render.automatic;
  plan.accuracy = spec.render.accuracy;
  if (!spec.render.automatic || views.empty()) {
    // A render job of the novel ring only has no views to size the settings for.
    if (spec.render.automatic)
      plan.choices.push_back({"all", 0, -1, spec.render.accuracy, false,
                              "no target views to choose settings for: the spec's values are used"});
    return plan;
  }
  autoset::AutoRequest req;
  req.accuracy = spec.render.accuracy;
  req.march = plan.march;
  req.lightDirections = plan.lightDirections;
  req.pinSteps = spec.render.isPinned("/render/steps_per_voxel");
  req.pinLights = spec.render.isPinned("/lighting/light_directions");
  req.pinTermination = spec.render.isPinned("/render/early_termination_transmittance");
  // 16-bit volume fields: offered unless the spec gives render.precision (then
  // its value holds), for the groups the scene's ranges allow.
  if (!spec.render.isPinned("/render/precision"))
    req.fp16Candidate = decideStoragePrecision(solveMedium, volstyle::Precision::Fp16,
                                               {.inscatterUpperBound = inscatterUpperBound(env, lights), .solves = false})
                            .storage;
  const autoset::AutoSettings a = autoset::chooseSettings(ctx, solveMedium, env, lights, views, req);
  plan.march = a.march;
  plan.lightDirections = a.lightDirections;
  plan.choices = a.choices;
  if (spec.render.isPinned("/render/precision"))
    for (auto& c : plan.choices)
      if (c.knob == "precision") {
        c.pinned = true;
        c.value = spec.render.precision == Precision::Fp16 ? 16 : 32;
        c.reason = "given in the spec";
      }
  plan.choices.push_back(coarsening);
  plan.chooserInscatterSamples = a.chooserInscatterSamples;
  plan.chooserTwinSamples = a.chooserTwinSamples;
  return plan;
}

nlohmann::json AutoPlan::toJson() const {
  nlohmann::json knobs = nlohmann::json::object();
  for (const auto& c : choices)
    knobs[c.knob] = {{"value", c.value},
                     {"estimate", c.estimate < 0 ? nlohmann::json(nullptr) : nlohmann::json(c.estimate)},
                     {"budget", c.budget},
                     {"pinned", c.pinned},
                     {"reason", c.reason}};
  return {{"auto", automatic},
          {"accuracy", accuracy},
          {"steps_per_voxel", march.stepsPerVoxel},
          // 0: the shadow rays march at the camera rays' step
          {"shadow_steps_per_voxel", march.shadowStepsPerVoxel},
          {"light_directions", lightDirections},
          {"early_termination_transmittance", march.minTransmittance},
          {"solve_coarsening", solveCoarsening},
          {"fp16_fields", march.storage.anyHalf()},
          {"knobs", knobs},
          {"chooser_work", {{"inscatter_samples", chooserInscatterSamples}, {"twin_samples", chooserTwinSamples}}}};
}

void moveResultOntoInputGrid(StylizeResult& result, const Medium& input, int factor, volstyle::Basis basis,
                             Linearisation unknowns, const vk::Context& ctx, const EnvironmentMap& env,
                             const std::vector<volstyle::DirectionalLight>& lights,
                             const std::vector<TargetView>& targets, const MarchSettings& march, int lightDirections,
                             const std::optional<ScatteringOrderSettings>& multiple) {
  const Medium& coarse = result.medium;
  Medium fine = input;
  if (unknowns == Linearisation::Emission || unknowns == Linearisation::Joint)
    fine.emission = upsampleField(coarse.grid, coarse.emission, fine.grid, factor, basis);
  if (unknowns == Linearisation::Albedo || unknowns == Linearisation::Joint)
    fine.albedo = upsampleField(coarse.grid, coarse.albedo, fine.grid, factor, basis);
  if (unknowns == Linearisation::Extinction)
    fine.sigmaT = upsampleField(coarse.grid, coarse.sigmaT, fine.grid, factor, basis);
  std::vector<Camera> cams;
  for (const auto& t : targets) cams.push_back(t.camera);
  // Same weighted relative RMS as stylize() (RGB, weights D², alpha ignored).
  auto targetResidual = [&](const std::vector<ImageRGBA>& imgs) {
    double num = 0, den = 0;
    for (size_t v = 0; v < targets.size(); ++v)
      for (size_t p = 0; p < cams[v].pixelCount(); ++p) {
        const double w = targets[v].weight.empty() ? 1.0 : targets[v].weight[p];
        if (!std::isfinite(w)) continue;
        for (int c = 0; c < 3; ++c) {
          const double t = targets[v].target.rgba[p * 4 + c];
          if (!std::isfinite(t)) continue;
          const double d = imgs[v].rgba[p * 4 + c] - t;
          num += w * d * d;
          den += w * t * t;
        }
      }
    return std::sqrt(num / std::max(den, 1e-300));
  };
  result.originalRenders = renderViews(ctx, input, env, lights, cams, march, lightDirections, kJobLightSeed, multiple);
  result.resultRenders = renderViews(ctx, fine, env, lights, cams, march, lightDirections, kJobLightSeed, multiple);
  result.initialTargetResidual = targetResidual(result.originalRenders);
  result.finalTargetResidual = targetResidual(result.resultRenders);
  result.medium = std::move(fine);
}

}  // namespace volstyle::jobs
