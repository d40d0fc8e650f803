// render.auto in a job: the resolution choice, the chooser
// (engine/stylize/auto_settings.hpp) with the spec's pinned fields kept, and
// what goes into the logs and result.json's `settings` block.
#pragma once

#include "jobs/spec/spec.hpp"
#include "operators/multiple_scattering.hpp"
#include "stylize/auto_settings.hpp"

#include <nlohmann/json.hpp>

#include <optional>
#include <vector>

namespace volstyle::jobs {

struct AutoPlan {
  MarchSettings march;  // .storage: 16-bit volume fields where render.auto chose them (the runner decides the rest)
  int lightDirections = 256;
  int solveCoarsening = 1;  // solve on a grid this many times coarser (stylize only)
  std::vector<autoset::KnobChoice> choices;  // empty when render.auto is off
  double chooserInscatterSamples = 0, chooserTwinSamples = 0;
  // {"auto": bool, "accuracy", "knobs": {name: {value, estimate, budget, pinned, reason}}, "chooser_work": {...}}
  nlohmann::json toJson() const;
  bool automatic = false;
  double accuracy = 0;
};

// The resolution rule on the target views (stylize only; 1 for render jobs
// and when solve_coarsening is given or auto is off: then the spec's value).
autoset::KnobChoice solveCoarseningFor(const JobSpec& spec, const std::vector<Camera>& views, const SparseGrid& grid);

// The settings a job runs with. With render.auto off: the spec's, unchanged.
// `solveMedium` is the medium the solve (or the render) works on.
AutoPlan planSettings(const JobSpec& spec, const vk::Context& ctx, const Medium& solveMedium, const EnvironmentMap& env,
                      const std::vector<volstyle::DirectionalLight>& lights, const std::vector<Camera>& views,
                      const autoset::KnobChoice& coarsening);

}  // namespace volstyle::jobs

namespace volstyle {
struct StylizeResult;
struct TargetView;
}  // namespace volstyle

namespace volstyle::jobs {

// After a solve on a coarsened grid: the solved field(s) upsampled onto the
// input grid (volume/resample.hpp), the rest of the input kept as it was; the
// original and result renders and the target residuals recomputed on it, so
// everything written describes the input-grid volume (with the orders of
// scattering on the input grid when `multiple` is given).
void moveResultOntoInputGrid(StylizeResult& result, const Medium& input, int factor, volstyle::Basis basis,
                             Linearisation unknowns, const vk::Context& ctx, const EnvironmentMap& env,
                             const std::vector<volstyle::DirectionalLight>& lights,
                             const std::vector<TargetView>& targets, const MarchSettings& march, int lightDirections,
                             const std::optional<ScatteringOrderSettings>& multiple = std::nullopt);

}  // namespace volstyle::jobs
