#include "stylize/scattering_passes.hpp"

#include <chrono>
#include <cmath>

namespace volstyle {

StylizeResult stylizeWithMultipleScattering(const vk::Context& ctx, const Medium& medium, const EnvironmentMap& env,
                                            const std::vector<DirectionalLight>& lights,
                                            const std::vector<TargetView>& targets, const StylizeSettings& settings,
                                            const ScatteringPassSettings& passSettings,
                                            std::vector<ScatteringPass>* passes) {
  if (!settings.multipleScattering) return stylize(ctx, medium, env, lights, targets, settings);
  // The answer rendered with its own orders: a solve of no steps from it (its
  // initial residual and renders), without the explanation a job may ask for.
  StylizeSettings measure = settings;
  measure.maxIterations = 0;
  measure.explainResidual = StylizeSettings::ExplainResidual::Never;
  measure.onIteration = nullptr;

  auto t0 = std::chrono::steady_clock::now();
  const StylizeResult first = stylize(ctx, medium, env, lights, targets, settings);
  StylizeResult res = first;
  Medium start = medium;  // the medium the current pass started from (its orders held)
  for (int pass = 1;; ++pass) {
    StylizeResult own = stylize(ctx, res.medium, env, lights, targets, measure);
    const double held = res.finalTargetResidual;
    const auto t1 = std::chrono::steady_clock::now();
    if (passes)
      passes->push_back({held, own.initialTargetResidual, res.report.solution.iteration,
                         std::chrono::duration<double>(t1 - t0).count()});
    t0 = t1;
    if (std::abs(own.initialTargetResidual - held) <= passSettings.tolerance * held || pass >= passSettings.maxPasses) {
      // What is written and reported is the answer with its own orders.
      res.finalTargetResidual = own.initialTargetResidual;
      res.finalViewResiduals = own.initialViewResiduals;
      res.resultRenders = std::move(own.originalRenders);
      res.alsoRendered = std::move(own.alsoRendered);
      res.scattering = std::move(own.scattering);
      break;
    }
    // The next pass starts between this pass's start and its answer. A pass
    // solves with the orders of its start held, so the answer overshoots: in a
    // one-voxel model r = ρ (L1 + S(ρ)), S ∝ ρ, the map start -> answer has
    // slope −k at the fixed point, k = S / (L1 + S), and the step ω = 1/(1 + k)
    // from the start toward the answer cancels it (a Newton step of that
    // model). k is the orders' share of what the medium sends out.
    const double k = res.scattering ? res.scattering->multipleShare : 0.0;
    const double omega = 1.0 / (1.0 + k);
    Medium next = res.medium;
    for (size_t i = 0; i < next.albedo.values.size(); ++i)
      next.albedo.values[i] = float((1.0 - omega) * start.albedo.values[i] + omega * res.medium.albedo.values[i]);
    for (size_t i = 0; i < next.emission.values.size(); ++i)
      next.emission.values[i] =
          float((1.0 - omega) * start.emission.values[i] + omega * res.medium.emission.values[i]);
    start = std::move(next);
    res = stylize(ctx, start, env, lights, targets, settings);
  }
  res.initialTargetResidual = first.initialTargetResidual;
  res.initialViewResiduals = first.initialViewResiduals;
  res.originalRenders = first.originalRenders;
  return res;
}

}  // namespace volstyle
