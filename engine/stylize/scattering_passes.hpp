// The outer loop of a solve with multiple scattering: stylize() holds the
// orders of scattering of its start fixed (they depend on the albedo and
// emission it solves for), so the solve is repeated from its result, each
// pass with the orders of the previous answer, until rendering the answer with
// its own orders moves the target residual by no more than `tolerance` of it.
#pragma once

#include "stylize/stylize.hpp"

#include <vector>

namespace volstyle {

struct ScatteringPass {
  double heldResidual = 0.0;  // relative target residual with the orders the solve held (its start's)
  double ownResidual = 0.0;   // the same answer rendered with its own orders
  int iterations = 0;
  double seconds = 0.0;
};

struct ScatteringPassSettings {
  int maxPasses = 3;
  double tolerance = 0.05;  // |own - held| <= tolerance * held: the held orders no longer move the answer
};

// stylize() until converged or maxPasses; the result is the last pass's, with
// the first pass's initial residual and original renders (the input as given).
// `passes` (optional) receives one entry per pass.
StylizeResult stylizeWithMultipleScattering(const vk::Context& ctx, const Medium& medium, const EnvironmentMap& env,
                                            const std::vector<DirectionalLight>& lights,
                                            const std::vector<TargetView>& targets, const StylizeSettings& settings,
                                            const ScatteringPassSettings& passSettings,
                                            std::vector<ScatteringPass>* passes = nullptr);

}  // namespace volstyle
