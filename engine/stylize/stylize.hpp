// Stylization: given a medium, its lighting and painted target views, solve
// for emission, albedo (or both) or extinction so that single-scattering
// renders match the targets in the weighted, regularised least-squares sense
// (DESIGN.md "The model"), with bounds, on the device.
#pragma once

#include "core/phase_timer.hpp"
#include "io/image_io.hpp"
#include "operators/march_settings.hpp"
#include "operators/multiple_scattering.hpp"
#include "scene/camera.hpp"
#include "scene/lighting.hpp"
#include "solve/bounded_lsq.hpp"
#include "stylize/failure_checks.hpp"
#include "stylize/residual_causes.hpp"
#include "stylize/scattering_passes.hpp"
#include "vk/context.hpp"
#include "volume/medium.hpp"

#include <functional>
#include <optional>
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
  // The weights as given; how they are read is regularisationScale.
  solve::Regularisation regularisation{0.001953125, 0.0, 0.001953125};  // 2^-9, as in the paper
  // Data: each weight is relative to the data term's curvature, so that one
  // number means the same on any scene, resolution, exposure and view count:
  //   λ_0,eff = λ_0 s, λ_p,eff = λ_p s, λ_L,eff = λ_L s / 42,
  // s = the mean, over the free unknowns some view sees, of the row sums of
  // Wᵀ D² W (the preconditioner's M without the λ terms), 42 = the diagonal of
  // L L for the 6-neighbour stencil. λ = 1 then weighs a unit change of an
  // unknown like the data term weighs an average one. Absolute: the weights
  // as given, multiplying the sums of squares directly (the paper's form: its
  // 2^-9 assumed its own normalisation of pixels and radiance).
  // Jobs use Data (solve.regularization.scale, jobs/run/runner.cpp); the engine's
  // default stays Absolute so that a caller's weights keep their meaning.
  enum class RegularisationScale { Data, Absolute };
  RegularisationScale regularisationScale = RegularisationScale::Absolute;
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
  // The forward model's own error relative to the whole render (render.auto's
  // accuracy: RGB over the target views; 0 = not known). The solve stops once
  // ‖D(W a − o)‖ <= modelError · ‖D R‖, R the start's render: below that the
  // residual is the model's error, and iterating on would move a correct
  // volume to fit it. Targets already within it leave the volume as it is.
  // Emission and albedo only (the log-domain residual of extinction has no
  // such bound).
  double modelError = 0.0;
  // Measure why the residual is what it is (residual_causes.hpp): Auto when
  // the painting is not reached (the relative target residual stays above
  // kNotReachedRelative and no noise or model-error level stopped the solve),
  // Always, or Never. It costs about explainIterations × (views + 2) solver
  // steps; the volume written is the solve's answer either way. Jobs use
  // Auto (solve.explain_residual); the engine's default is Never, so that a
  // caller pays for it only when asked.
  enum class ExplainResidual { Auto, Always, Never };
  ExplainResidual explainResidual = ExplainResidual::Never;
  // K, the steps of each continuation. On the demo the shares moved by a few
  // points between K = 5, 10, 20 and 60 (more iterations grows with K: it is
  // what K more steps remove); the table of shares and seconds per K, from the
  // job's own log line, is in docs/ACCURACY.md.
  int explainIterations = 10;
  // More cameras to render the result from (a job's novel views), in the
  // solve's own scene: the in-scatter field depends on extinction only, so
  // an emission or albedo result needs no second one (StylizeResult::alsoRendered).
  std::vector<Camera> alsoRender;
  // Multiple scattering (operators/multiple_scattering.hpp): the orders beyond
  // single scattering of each pass's start, added to the in-scatter field and
  // held fixed through that pass's solve. They depend on the albedo and
  // emission being solved, so the solve is repeated from a damped start until
  // the answer's own orders no longer move its residual (scattering_passes.hpp).
  // Not with extinction (the orders depend on σt).
  std::optional<ScatteringOrderSettings> multipleScattering;
  ScatteringPassSettings scatteringPasses;
  std::function<void(const ScatteringPass&)> onScatteringPass;  // after each pass, as it ends
  MarchSettings march;
  int lightDirections = 256;
  uint64_t lightSeed = kJobLightSeed;
  std::function<void(const solve::IterationRecord&)> onIteration;  // may throw to stop at an iteration boundary
};

// Why the final residual is what it is, as far as the bounds decide it
// (emission, albedo, joint; not extinction). Each weighted pixel channel's
// reachable interval is [lo, hi] with lo = the render without the free
// unknowns' contribution (emission 0, albedo 0; the rest as it is) and hi =
// lo + W·1 over the albedo unknowns (albedo 1), or +∞ where some emission
// unknown shows in the pixel. A target outside its interval leaves at least
// its distance squared in the residual whatever the solve does.
struct ReachReport {
  bool measured = false;
  double finalSquared = 0.0;           // Σ D² (result − target)²
  double darkerThanReachable = 0.0;    // Σ D² dist², target below lo: needs less light than the unknowns allow
  double brighterWithoutDensity = 0.0; // target above hi where no free unknown shows: paint over empty space
  double brighterThanAlbedoOne = 0.0;  // target above hi where albedo unknowns show: needs albedo > 1
  size_t darkerChannels = 0, emptyChannels = 0, albedoChannels = 0;
  double share(double part) const { return finalSquared > 0.0 ? part / finalSquared : 0.0; }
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
  // The same per target view (weighted, relative to that view's target).
  std::vector<double> initialViewResiduals, finalViewResiduals;
  // The renders those residuals were measured on, per target view (RGBA, alpha =
  // 1 - T): callers write these instead of rendering the same views again.
  std::vector<ImageRGBA> originalRenders, resultRenders;
  // The result from StylizeSettings::alsoRender's cameras (RGBA, alpha = 1 - T).
  std::vector<ImageRGBA> alsoRendered;
  size_t freeUnknowns = 0, totalUnknowns = 0;
  size_t maskedPixels = 0;       // pixels given weight 0 (non-finite or invalid log-domain values)
  double qoVariation = 0.0;      // extinction: (max - min) / mean of the medium's radiance
  double qoMeanLuminance = 0.0;  // extinction: mean luminance of the medium's radiance (what solve.qo should be)
  // Extinction: per target view, the pixel channels the log-domain solve could
  // not use (given weight 0, also counted in maskedPixels), by cause.
  std::vector<LogDomainCounts> logDomainRejected;
  // How many target views see each voxel the solve could change (failure_checks.hpp).
  CoverageSummary coverage;
  ReachReport reach;
  // Why the residual is not zero, by cause (measured only when asked for or
  // when the painting is not reached; StylizeSettings::explainResidual).
  ResidualCauses causes;
  // Voxels seen by no view that were held at their start values (all of them
  // when the Laplacian weight is 0: nothing couples them to the data; none
  // otherwise: the Laplacian fills them from their seen neighbours).
  size_t unseenVoxelsHeld = 0;
  // Per target view: the noise σ estimated from the painting (Immerkær; an
  // upper bound, image edges add to it), scene-linear luminance.
  std::vector<double> targetNoiseEstimate;
  double discrepancyLevel = 0.0;  // the residual norm the solve stopped at or below (0 = not used)
  double modelErrorLevel = 0.0;     // modelError · ‖D R‖, the residual norm of the model's own error (0 = not used)
  double modelErrorRelative = 0.0;  // that relative to ‖D o‖, the part the unknowns must produce
  // The solve stopped at the model's error (before its first step: the
  // targets already matched the volume within it).
  bool stoppedAtModelError = false, matchedWithinModelError = false;
  // The data term's mean curvature per seen free unknown (s above) and the
  // weights the solve used (settings' weights times s, or as given).
  double dataCurvature = 0.0;
  solve::Regularisation effectiveRegularisation;
  // The solver's iterate was not finite (never expected: the solver returns
  // its last finite iterate): the volume is returned unchanged.
  bool solutionDiscarded = false;
  std::vector<std::string> warnings;
  double inscatterSeconds = 0.0;
  // The orders of scattering of the answer, which its renders and residuals
  // include (StylizeSettings::multipleScattering; beyondSingle emptied),
  // absent with single scattering; and the passes the solve took.
  std::optional<ScatteringOrders> scattering;
  std::vector<ScatteringPass> scatteringPasses;
  // Solver steps taken, every pass's with multiple scattering (the last
  // pass's solve is `report`).
  int iterations() const {
    if (scatteringPasses.empty()) return report.solution.iteration;
    int n = 0;
    for (const ScatteringPass& p : scatteringPasses) n += p.iterations;
    return n;
  }
  // The fast Wᵀ's set-up (RayOperator::prepareAdjoint: every camera sample's
  // weight, once per extinction field); 0 where Wᵀ scatters.
  double adjointSetupSeconds = 0.0;
  std::vector<PhaseTime> phases;  // wall time of stylize's phases, in order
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
// Full renders of `medium` from `cameras` (RGBA, alpha = 1 - T): single
// scattering, plus the orders of scattering beyond it when `multiple` is given.
std::vector<ImageRGBA> renderViews(const vk::Context& ctx, const Medium& medium, const EnvironmentMap& env,
                                   const std::vector<DirectionalLight>& lights, const std::vector<Camera>& cameras,
                                   const MarchSettings& march, int lightDirections, uint64_t lightSeed = kJobLightSeed,
                                   const std::optional<ScatteringOrderSettings>& multiple = std::nullopt);

}  // namespace volstyle
