// Stylization: given a medium, its lighting and painted target views, solve
// for emission, albedo (or both) or extinction so that single-scattering
// renders match the targets in the weighted, regularised least-squares sense
// (DESIGN.md "The model"), with bounds, on the device.
#pragma once

#include "io/image_io.hpp"
#include "operators/march_settings.hpp"
#include "scene/camera.hpp"
#include "scene/lighting.hpp"
#include "solve/bounded_lsq.hpp"
#include "stylize/failure_checks.hpp"
#include "vk/context.hpp"
#include "volume/medium.hpp"

#include <functional>
#include <string>
#include <vector>

namespace volstyle {

class DeviceScene;

struct TargetView {
  std::string name;
  Camera camera;
  ImageRGBA target;            // scene-linear RGB; alpha is ignored here (see weight)
  std::vector<float> weight;   // per pixel D² (e.g. the painting's alpha); empty = 1 everywhere
};

// A user mask: the projection of the region that may change, seen from `camera`
// (need not be a target view). Voxels whose centre projects to a pixel with
// inside < 0.5 are held fixed; voxels outside the mask's image are not affected.
struct MaskView {
  Camera camera;
  std::vector<float> inside;  // per pixel, row-major, top row first
};

enum class SolveMethod { Bounded, Cgls, CglsClamp };
SolveMethod parseSolveMethod(const std::string& s);  // "bounded" | "cgls" | "cgls_clamp"
const char* name(SolveMethod m);

// The light-direction sample seed of a job's in-scatter field (stylize, renders
// and a render job's views): the same everywhere, so renders of one job match.
inline constexpr uint64_t kJobLightSeed = 1;

struct StylizeSettings {
  Linearisation unknowns = Linearisation::Joint;
  SolveMethod method = SolveMethod::Bounded;
  int maxIterations = 20;
  double tolerance = 1e-3;  // relative projected-gradient tolerance
  solve::Regularisation regularisation{0.001953125, 0.0, 0.001953125};  // 2^-9, as in the paper
  bool priorIsOriginal = true;  // prior = the original field; else priorValue everywhere
  float priorValue = 1.0f;
  glm::vec3 qo{0.0f};           // extinction: the constant medium radiance assumed
  std::vector<MaskView> masks;  // visual hull: intersection of the masks' projections
  // Jacobi preconditioning with the row-sum bound of the Hessian diagonal,
  // M = Wᵀ D² W 1 + λ_0 + λ_p + 42 λ_L (W is nonnegative for every linearisation);
  // costs one W and one Wᵀ per solve. Column norms of W scale with the local
  // extinction over decades, which is what makes plain CG slow here.
  bool precondition = true;
  // Recompute the residual from scratch every k iterations (one extra W each):
  // float rounding in the updated residual otherwise floors the attainable
  // projected gradient near 1e-4 of its start (measured on the optimality test).
  int residualRefreshInterval = 8;
  // Standard deviation of the noise in the painted targets, per pixel channel,
  // scene-linear (0 = not known). When given, the solve stops once the weighted
  // residual reaches the noise level, discrepancyFactor · σ · sqrt(Σ D²)
  // (Morozov's discrepancy principle): an unregularised solve on noisy targets
  // otherwise improves and then fits the noise (semi-convergence).
  double targetNoise = 0.0;
  double discrepancyFactor = 1.1;
  MarchSettings march;
  int lightDirections = 256;
  uint64_t lightSeed = kJobLightSeed;
  std::function<void(const solve::IterationRecord&)> onIteration;  // may throw to stop at an iteration boundary
};

struct StylizeResult {
  Medium medium;                 // the input with the solved field(s) replaced
  solve::SolveReport report;
  double initialRelativeResidual = 0.0;  // ‖D(W a0 − o)‖ / ‖D o‖: relative to the part being solved
  double finalRelativeResidual = 0.0;
  // Relative RMS target-view residual of the final render: ‖D(render − target)‖ / ‖D target‖
  // (RGB, the render of the returned volume, exactly as it will be written).
  double initialTargetResidual = 0.0;
  double finalTargetResidual = 0.0;
  // The renders those residuals were measured on, per target view (RGBA, alpha =
  // 1 - T): callers write these instead of rendering the same views again.
  std::vector<ImageRGBA> originalRenders, resultRenders;
  size_t freeUnknowns = 0, totalUnknowns = 0;
  size_t maskedPixels = 0;       // pixels given weight 0 (non-finite or invalid log-domain values)
  double qoVariation = 0.0;      // extinction: (max - min) / mean of the medium's radiance
  double qoMeanLuminance = 0.0;  // extinction: mean luminance of the medium's radiance (what solve.qo should be)
  // Extinction: per target view, the pixel channels the log-domain solve could
  // not use (given weight 0, also counted in maskedPixels), by cause.
  std::vector<LogDomainCounts> logDomainRejected;
  // How many target views see each voxel the solve could change (failure_checks.hpp).
  CoverageSummary coverage;
  // Voxels seen by no view that were held at their start values (all of them
  // when the Laplacian weight is 0: nothing couples them to the data; none
  // otherwise: the Laplacian fills them from their seen neighbours).
  size_t unseenVoxelsHeld = 0;
  // Per target view: the noise σ estimated from the painting (Immerkær; an
  // upper bound, image edges add to it), scene-linear luminance.
  std::vector<double> targetNoiseEstimate;
  double discrepancyLevel = 0.0;  // the residual norm the solve stopped at or below (0 = not used)
  // The solver's iterate was not finite (never expected: the solver returns
  // its last finite iterate): the volume is returned unchanged.
  bool solutionDiscarded = false;
  std::vector<std::string> warnings;
  double inscatterSeconds = 0.0;
  // The fast Wᵀ's set-up (RayOperator::prepareAdjoint: every camera sample's
  // weight, once per extinction field); 0 where Wᵀ scatters.
  double adjointSetupSeconds = 0.0;
  double coverageSeconds = 0.0;  // the coverage measurement: 2 ceil(views / 3) Wᵀ (half for extinction)
};

// Voxels whose basis function overlaps extinction (1) — the only ones whose
// emission or albedo changes any render; per slot of medium.grid.
std::vector<uint8_t> voxelsThatMatter(const Medium& medium, Basis basis);

StylizeResult stylize(const vk::Context& ctx, const Medium& medium, const EnvironmentMap& env,
                      const std::vector<DirectionalLight>& lights, const std::vector<TargetView>& targets,
                      const StylizeSettings& settings);

// Full single-scattering renders of a scene whose fields and in-scatter are on
// the device (RGBA, alpha = 1 - T).
std::vector<ImageRGBA> renderViews(DeviceScene& scene, const std::vector<Camera>& cameras,
                                   const MarchSettings& march);
// The same one camera at a time (one pipeline for all), calling
// `beforeEach(i)` before camera i: a job's stop points and progress (throwing
// from it abandons the rest).
std::vector<ImageRGBA> renderViews(DeviceScene& scene, const std::vector<Camera>& cameras, const MarchSettings& march,
                                   const std::function<void(size_t)>& beforeEach);
// Full single-scattering renders of `medium` from `cameras` (RGBA, alpha = 1 - T).
std::vector<ImageRGBA> renderViews(const vk::Context& ctx, const Medium& medium, const EnvironmentMap& env,
                                   const std::vector<DirectionalLight>& lights, const std::vector<Camera>& cameras,
                                   const MarchSettings& march, int lightDirections, uint64_t lightSeed = kJobLightSeed);

}  // namespace volstyle
