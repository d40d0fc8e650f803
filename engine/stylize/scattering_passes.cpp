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
    res = stylize(ctx, res.medium, env, lights, targets, settings);
  }
  res.initialTargetResidual = first.initialTargetResidual;
  res.initialViewResiduals = first.initialViewResiduals;
  res.originalRenders = first.originalRenders;
  return res;
}

}  // namespace volstyle
