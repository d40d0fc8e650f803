// Automatic settings (render.auto): the cheapest ray-march settings that meet a
// requested accuracy, chosen per job before the solve, and the reasons.
//
// The accuracy ε is the relative RMS error of the forward render (RGB over the
// target views) against the converged model. The knobs' errors are treated as
// independent, so their squares add: ε² = Σ ε_k². The budget is split
// explicitly (splitErrorBudget) and each knob is one small unit that takes its
// share, measures or bounds its error and picks the cheapest value inside it:
//
//  * steps per voxel (camera rays): a ladder from 0.5 up to the finest step
//    the views resolve (half the smaller of a voxel and the pixel footprint at
//    the volume); the error of step s is the Richardson estimate from renders
//    at s, 2s, 4s on a sample of rays (the CPU twin, double precision) over one
//    in-scatter field (so only the camera march differs), with the convergence
//    order measured from the three levels and capped at the theoretical one
//    (2 trilinear, 1 box);
//  * shadow steps per voxel (the rays that build the in-scatter field, most
//    of a job's samples): a ladder from 0.25 up to the camera step, the same
//    Richardson estimate on fields at σ, 2σ, 4σ rendered with the chosen
//    camera step;
//  * light directions: the in-scatter estimate is unbiased, so its error is
//    its spread: at N = 16, 32, ... 4 fields from independent seeds (device,
//    on the medium coarsened 2x: 1/16 of the cost), sample-ray renders
//    (twin), e(N)² ≈ mean pairwise difference² / 2; the first N within budget;
//  * early termination: a ray stopped at T < T_cut loses at most
//    T_cut · max(medium radiance Le + ρ Lscat, background), with Lscat
//    bounded by the unshadowed in-scatter; relative to the render's RMS that
//    is the error bound, so T_cut = budget · RMS / max;
//  * precision: 16-bit storage of the volume fields (σt, emission, albedo,
//    in-scatter) when the caller offers a candidate (the groups the scene's
//    ranges allow, storage_decision.hpp) and the sample-ray render with those
//    fields rounded to half (the twin rounds as the device stores) differs
//    from the fp32 one by no more than the precision share.
//
// The resolution choice (solveCoarsening) is a rule on the pixel footprint:
// no point solving for detail no target view can resolve.
#pragma once

#include "operators/march_settings.hpp"
#include "scene/camera.hpp"
#include "scene/lighting.hpp"
#include "vk/context.hpp"
#include "volume/medium.hpp"

#include <functional>
#include <optional>
#include <string>
#include <vector>

namespace volstyle::autoset {

// ----- pure parts (no device) -------------------------------------------------

// Shares of ε² per knob. Precision keeps its share even before there is an
// fp16 path, so adding it later does not change the others' budgets.
struct BudgetShares {
  // Lights and shadow steps get the larger shares: the in-scatter field is
  // most of a job's counted samples (slots x directions x shadow samples).
  double steps = 0.2, lights = 0.4, termination = 0.1, precision = 0.1, shadowSteps = 0.2;
};
struct ErrorBudget {
  double total = 0, steps = 0, lights = 0, termination = 0, precision = 0, shadowSteps = 0;  // relative RMS each
};
// ε_k = ε sqrt(share_k / Σ shares): the squares add up to ε².
ErrorBudget splitErrorBudget(double accuracy, const BudgetShares& shares = {});

// The world length one pixel covers at distance d along the view axis, in
// voxels of `grid`, at the point of the volume's box nearest the camera (the
// finest footprint the view has anywhere on the volume). 0 when the camera is
// inside the box.
double pixelFootprintVoxels(const Camera& view, const SparseGrid& grid);
double smallestPixelFootprintVoxels(const std::vector<Camera>& views, const SparseGrid& grid);

// Steps per voxel past which sampling along the ray is finer than any view
// resolves: a step of half the smaller of a voxel and the pixel footprint,
// i.e. 2 · max(1, 1 / footprint), at most 64 (the spec's limit).
double finestUsefulStepsPerVoxel(double footprintVoxels);
// The ladder tried, cheapest first: 0.5, 1, 2, 4, ... up to the finest useful.
std::vector<double> stepCandidates(double footprintVoxels);

// Resolution rule: the largest power of two f ≤ maxFactor with
// footprint ≥ k · f voxels, i.e. a coarse voxel stays at most 1/k of the
// smallest pixel footprint (k = 2: the views' Nyquist rate). 1 = no coarsening.
int solveCoarsening(double footprintVoxels, double k = 2.0, int maxFactor = 4);

// Richardson: the error of the coarser of two results at h and h/2 whose
// difference is d, for convergence order p: d / (1 − 2^−p).
double richardsonError(double difference, double order);
// Order measured from three levels (differences d(h, h/2), d(h/2, h/4)),
// clamped to [0.5, theoretical]; the theoretical order when undetermined.
double measuredOrder(double dCoarse, double dFine, double theoretical);

// T_cut = budget · rmsRadiance / maxRadiance, at most 0.1 (beyond it the
// saving is small and the bound loose); 0 (off) when nothing bounds the tail.
double terminationThreshold(double budget, double rmsRadiance, double maxRadiance);

// ----- the chooser ----------------------------------------------------------------

// What was chosen for one knob and why (one log line each, and result.json's
// `settings` block).
struct KnobChoice {
  std::string knob;     // "steps_per_voxel", "shadow_steps_per_voxel", "light_directions",
                        // "early_termination_transmittance", "precision", "solve_coarsening"
  double value = 0;     // the value used (precision: 16 or 32 bits)
  double estimate = 0;  // its estimated relative RMS error (-1: not estimated)
  double budget = 0;    // the share of the accuracy it was given
  bool pinned = false;  // given by the spec: kept as given, only estimated
  std::string reason;
};

struct AutoRequest {
  double accuracy = 0.01;
  BudgetShares shares;
  MarchSettings march;  // basis and traversal are kept; the rest is the pinned value where pinned
  int lightDirections = 256;
  bool pinSteps = false, pinLights = false, pinTermination = false;
  bool pinShadowSteps = false;  // keep march.shadowStepsPerVoxel as given (0: the camera's step)
  // The 16-bit candidate: the field groups the scene's ranges allow in fp16
  // (decideStoragePrecision; its `unknown` is ignored: the chooser stores only
  // the volume fields in 16 bits). Unset: precision stays as requested (fp32).
  std::optional<StoragePrecision> fp16Candidate;
  int probeSide = 32;  // sample rays: each view at this many pixels on its longer side
  uint64_t lightSeed = 1;
};

// Counted work (samples, light directions, voxels): what the test compares,
// never wall time.
struct WorkCount {
  double cameraSamplesPerPass = 0;  // samples one render / W / Wᵀ pass marches over all target pixels
  double inscatterSamples = 0;      // shadow-ray samples of one in-scatter computation
  size_t voxels = 0;                // stored slots of the grid solved on
};

struct AutoSettings {
  MarchSettings march;
  int lightDirections = 256;
  std::vector<KnobChoice> choices;
  double chooserInscatterSamples = 0;  // the work the chooser itself spent
  double chooserTwinSamples = 0;
};

AutoSettings chooseSettings(const vk::Context& ctx, const Medium& medium, const EnvironmentMap& env,
                            const std::vector<DirectionalLight>& lights, const std::vector<Camera>& views,
                            const AutoRequest& request);

// Counted work of one pass / one in-scatter with these settings: camera samples
// counted on sample rays of each view (honouring early termination) and scaled
// to the full pixel count; shadow samples counted on a subset of slots and 14
// directions and scaled to all slots and `lightDirections`.
WorkCount countWork(const Medium& medium, const std::vector<Camera>& views, const MarchSettings& march,
                    int lightDirections, int probeSide = 32);

// One line per knob: "steps_per_voxel = 1 (estimate 2.1e-3, budget 6.3e-3): ...".
std::string describe(const KnobChoice& c);

// The view with the same pose and lens at a lower resolution (≤ side pixels on
// its longer side): a sample of its rays.
Camera probeCamera(const Camera& view, int side);

}  // namespace volstyle::autoset
