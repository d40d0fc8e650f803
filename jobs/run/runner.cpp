#include "jobs/run/runner.hpp"

#include "core/errors.hpp"
#include "core/version.hpp"
#include "io/target_image.hpp"
#include "jobs/run/auto_plan.hpp"
#include "jobs/run/engine_bridge.hpp"
#include "jobs/run/job_outputs.hpp"
#include "operators/device_scene.hpp"
#include "operators/storage_decision.hpp"
#include "stylize/stylize.hpp"
#include "vk/buffer.hpp"
#include "vk/context.hpp"
#include "vk/device_faults.hpp"
#include "volume/resample.hpp"
#include "volume/vdb_io.hpp"

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <chrono>
#include <cmath>

namespace volstyle::jobs {
namespace fs = std::filesystem;

namespace {

struct StopRequested : std::exception {
  const char* what() const noexcept override { return "stop requested"; }
};

using Clock = std::chrono::steady_clock;
double secondsSince(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

// The novel-view ring around the volume's box centre, and each camera's azimuth.
// Storage precision: the job asks (render.precision), the scene decides per field
// group (operators/storage_decision.hpp). Fallbacks to fp32 are logged, reported as
// warnings and listed in report.json's "storage_precision".
StoragePrecision storageFor(const JobSpec& spec, const AutoPlan& plan, const Medium& medium, const EnvironmentMap& env,
                            const std::vector<volstyle::DirectionalLight>& lights, const StorageScene& partial,
                            std::vector<std::string>& warnings, nlohmann::json& report) {
  StorageScene scene = partial;
  scene.inscatterUpperBound = inscatterUpperBound(env, lights);
  // render.auto may choose 16-bit volume fields (plan.march.storage: measured
  // within its precision share); the unknowns then stay fp32, which only the
  // spec's own "fp16" request changes.
  const bool askedFp16 = spec.render.precision == jobs::Precision::Fp16;
  const bool autoFp16 = plan.march.storage.anyHalf() && !askedFp16;
  const volstyle::Precision requested = askedFp16 || autoFp16 ? volstyle::Precision::Fp16 : volstyle::Precision::Fp32;
  StorageDecision d = decideStoragePrecision(medium, requested, scene);
  if (autoFp16) d.storage.unknown = volstyle::Precision::Fp32;
  for (const auto& f : d.fallbacks) {
    if (autoFp16) {  // render.auto's own choice, not the TD's request: no warning
      spdlog::info("job {}: auto: {}", spec.jobId, f);
      continue;
    }
    spdlog::warn("job {}: {}", spec.jobId, f);
    warnings.push_back(f);
  }
  if (requested == volstyle::Precision::Fp16) spdlog::info("job {}: storage precision: {}", spec.jobId, describe(d.storage));
  auto nm = [](volstyle::Precision p) { return std::string(volstyle::name(p)); };
  report["storage_precision"] = {{"requested", autoFp16 ? "fp16 (render.auto, volume fields)" : nm(requested)},
                                 {"sigma_t", nm(d.storage.sigmaT)},
                                 {"emission", nm(d.storage.emission)},
                                 {"albedo", nm(d.storage.albedo)},
                                 {"inscatter", nm(d.storage.lscat)},
                                 {"unknowns", scene.solves ? nm(d.storage.unknown) : "none (render job)"},
                                 {"fallbacks", d.fallbacks}};
  return d.storage;
}

struct NovelRing {
  std::vector<Camera> cameras;
  std::vector<double> azimuthsDeg;
};

NovelRing novelRingFor(const JobSpec& spec, const Medium& medium, const std::vector<Camera>& viewCams) {
  NovelRing ring;
  if (!spec.outputs.wants(RenderKind::Novel) || spec.outputs.novelViews.count <= 0) return ring;
  const glm::dvec3 lo(medium.grid.worldFromGrid() * glm::dvec4(0, 0, 0, 1));
  const glm::dvec3 hi(medium.grid.worldFromGrid() * glm::dvec4(glm::dvec3(medium.grid.dims()), 1));
  const glm::dvec3 centre = (lo + hi) * 0.5;
  const double radius = glm::length(hi - lo) * 0.5;
  const auto& nv = spec.outputs.novelViews;
  const int res = viewCams.empty() ? 256 : viewCams.front().width;
  const double fov = 40.0;
  const glm::dvec3 up = upAxisOf(spec) == volstyle::UpAxis::Y ? glm::dvec3(0, 1, 0) : glm::dvec3(0, 0, 1);
  ring.cameras = ringCameras(centre, radius / std::sin(glm::radians(fov * 0.5)) * nv.distanceScale, nv.elevationDeg,
                             nv.count, up, fov, res, res);
  for (int i = 0; i < nv.count; ++i) ring.azimuthsDeg.push_back(360.0 * i / nv.count);
  return ring;
}

// Painted targets, in the working space, with their weights; warnings appended.
std::vector<TargetView> loadTargets(const JobSpec& spec, const std::vector<Camera>& viewCams, const ColourConfig& colour,
                                    std::vector<std::string>& warnings) {
  std::vector<TargetView> targets;
  for (size_t i = 0; i < spec.views.size(); ++i) {
    const ViewSpec& v = spec.views[i];
    TargetImageRequest req;
    req.file = v.target->file;
    req.colourSpace = colourSpaceIn(colour, v.target->colorspace);
    req.cameraWidth = viewCams[i].width;
    req.cameraHeight = viewCams[i].height;
    req.weight = v.weight.kind == WeightSpec::Kind::Alpha  ? TargetWeightSource::Alpha
                 : v.weight.kind == WeightSpec::Kind::None ? TargetWeightSource::None
                                                           : TargetWeightSource::Mask;
    req.maskFile = v.weight.file;
    TargetImage t = loadTargetImage(req, colour);
    warnings.insert(warnings.end(), t.warnings.begin(), t.warnings.end());
    targets.push_back({v.name, viewCams[i], std::move(t.colour), std::move(t.weight)});
  }
  return targets;
}

std::vector<MaskView> loadMasks(const SolveSpec& sv) {
  std::vector<MaskView> masks;
  for (const auto& mk : sv.masks) {
    MaskView mv{toCamera(mk.camera), {}};
    ImageRGBA img = readImage(mk.file);  // data: no colour conversion
    if (img.width != mv.camera.width || img.height != mv.camera.height)
      throw SettingError(fmt::format("mask {} is {}x{}, its camera renders {}x{}", mk.file.string(), img.width,
                                     img.height, mv.camera.width, mv.camera.height));
    for (size_t p = 0; p < mv.camera.pixelCount(); ++p) {
      const float v = img.rgba[p * 4];
      mv.inside.push_back(std::isfinite(v) ? v : 0.0f);  // NaN/Inf: outside
    }
    masks.push_back(std::move(mv));
  }
  return masks;
}

// metrics.residual_causes: shares of the final squared residual by cause, per
// view, and what measuring them cost; null when not measured.
nlohmann::json residualCausesJson(const ResidualCauses& c, const std::vector<std::string>& viewNames) {
  if (!c.measured) return nullptr;
  nlohmann::json views = nlohmann::json::array();
  for (size_t v = 0; v < c.viewFinal.size() && v < viewNames.size(); ++v)
    views.push_back({{"view", viewNames[v]},
                     {"share", c.share(c.viewFinal[v])},
                     {"conflict_share", c.share(c.viewConflict[v])}});
  return {{"more_iterations", c.share(c.moreIterations)},
          {"regularization", c.share(c.regularisation)},
          {"conflicting_views", c.share(c.conflictingViews)},
          {"beyond_reach", c.share(c.beyondReach)},
          {"finer_than_grid", c.share(c.finerThanGrid)},
          {"views", views},
          {"stage_iterations", c.stageIterations},
          {"stages_converged", c.stagesConverged},
          {"steps", c.stepsTaken},
          {"seconds", c.seconds}};
}

// One line: the causes' shares, as the log and the contact sheet show them.
std::string residualCausesLine(const ResidualCauses& c) {
  return fmt::format("residual by cause: more iterations {:.0f}%, regularisation {:.0f}%, conflicting views {:.0f}%, "
                     "beyond reach {:.0f}%, finer than the grid {:.0f}% ({} measuring steps, {:.1f} s)",
                     100 * c.share(c.moreIterations), 100 * c.share(c.regularisation),
                     100 * c.share(c.conflictingViews), 100 * c.share(c.beyondReach),
                     100 * c.share(c.finerThanGrid), c.stepsTaken, c.seconds);
}

// render.scattering: the orders of scattering the job models (none: single
// scattering). "auto" (the default) keeps single scattering for extinction
// solves and where multipleScatteringBound is within render.accuracy;
// otherwise it estimates the orders on a grid 4x coarser (2x below 64 voxels
// a side) with 16 directions and a loose tail, renders the job's cameras (at
// most 64 pixels a side) with and without them, and models them when the
// renders differ by more than render.accuracy (relative RMS, the budget the
// render's other settings meet). Logged and in report.json.
std::optional<ScatteringOrderSettings> scatteringFor(const JobSpec& spec, const vk::Context& ctx, const Medium& medium,
                                                     const EnvironmentMap& env,
                                                     const std::vector<volstyle::DirectionalLight>& lights,
                                                     const MarchSettings& march, int lightDirections,
                                                     const std::vector<Camera>& cameras, nlohmann::json& report) {
  const glm::ivec3 dims = medium.grid.dims();
  const int side = std::min({dims.x, dims.y, dims.z});
  ScatteringOrderSettings settings;
  settings.tolerance = spec.render.accuracy / 4;  // a quarter of the render's error budget left in the tail
  // The input grid: on a coarser one the orders miss the light a cloud's thin
  // edges scatter (2x: Cycles with bounces 5.7 % brighter in red and 7.6 %
  // systematic RMS on the stylized demo cloud; input grid: within Cycles'
  // noise; jobs/recipes/check_blender_scattering.py). Directions: 32 met it too.
  settings.coarsening = 1;
  nlohmann::json r = {{"mode", toString(spec.render.scattering)}};
  bool multiple = spec.render.scattering == Scattering::Multiple;
  const bool extinctionSolve = spec.task == Task::Stylize && spec.solve && spec.solve->unknowns == Unknowns::Extinction;
  const double bound = multipleScatteringBound(medium);
  auto chooseSingle = [&](const std::string& why) {
    spdlog::info("job {}: auto: scattering = single: {}", spec.jobId, why);
    r["reason"] = why;
  };
  if (spec.render.scattering == Scattering::Auto && extinctionSolve) {
    chooseSingle("an extinction solve models single scattering (the orders depend on the extinction it solves for)");
  } else if (spec.render.scattering == Scattering::Auto && bound <= spec.render.accuracy) {
    r["estimate"] = {{"bound", bound}};
    chooseSingle(fmt::format(
        "the orders beyond single scattering add at most {:.2g}% of the light the medium emits and scatters once "
        "(max albedo x (1 - exp(-max extinction x the box diagonal)) = q, bound q / (1 - q)), within render.accuracy "
        "{:.2g}%",
        100.0 * bound, 100.0 * spec.render.accuracy));
  } else if (spec.render.scattering == Scattering::Auto) {
    ScatteringOrderSettings estimate = settings;
    estimate.directions = 16;
    estimate.tolerance = 0.05;
    estimate.coarsening = side >= 64 ? 4 : side >= 32 ? 2 : 1;
    const ScatteringEstimate e = estimateMultipleScattering(
        ctx, medium, env, sampleLightDirections(env, lights, std::min(lightDirections, 64), kJobLightSeed), march,
        estimate, cameras);
    const ScatteringOrders& o = e.orders;
    multiple = e.renderChange > spec.render.accuracy;
    const std::string why = fmt::format(
        "leaving multiple scattering out would change the views' renders by an estimated {:.2g}% (relative RMS; it is "
        "{:.2g}% of the light the medium sends out; {} orders {}, {:.1f} s), {} render.accuracy {:.2g}%",
        100.0 * e.renderChange, 100.0 * o.multipleShare, o.orders,
        estimate.coarsening > 1 ? fmt::format("on a grid {}x coarser", estimate.coarsening) : "on the input grid",
        o.seconds,
        multiple ? "above" : "within", 100.0 * spec.render.accuracy);
    spdlog::info("job {}: auto: scattering = {}: {}", spec.jobId, multiple ? "multiple" : "single", why);
    r["estimate"] = {{"bound", bound},
                     {"render_change", e.renderChange},
                     {"multiple_share", o.multipleShare},
                     {"orders", o.orders},
                     {"seconds", o.seconds}};
    r["reason"] = why;
  }
  r["chosen"] = multiple ? "multiple" : "single";
  report["scattering"] = r;
  if (!multiple) return std::nullopt;
  return settings;
}

// What the job's log and report say about the orders a render or solve used.
void reportOrders(const JobSpec& spec, const ScatteringOrders& o, nlohmann::json& report) {
  spdlog::info("job {}: {}", spec.jobId, describe(o));
  report["scattering"]["orders"] = o.orders;
  report["scattering"]["converged"] = o.converged;
  report["scattering"]["tail_estimate"] = o.tailEstimate;
  report["scattering"]["extrapolated_share"] = o.extrapolatedShare;
  report["scattering"]["multiple_share"] = o.multipleShare;
  report["scattering"]["order_shares"] = o.orderShares;
  report["scattering"]["seconds"] = o.seconds;
}

StylizeSettings stylizeSettingsFor(const JobSpec& spec) {
  const SolveSpec& sv = *spec.solve;
  StylizeSettings ss;
  ss.unknowns = sv.unknowns == Unknowns::Emission         ? Linearisation::Emission
                : sv.unknowns == Unknowns::Albedo         ? Linearisation::Albedo
                : sv.unknowns == Unknowns::EmissionAlbedo ? Linearisation::Joint
                                                          : Linearisation::Extinction;
  ss.method = sv.method == jobs::SolveMethod::Bounded ? volstyle::SolveMethod::Bounded
              : sv.method == jobs::SolveMethod::Cgls  ? volstyle::SolveMethod::Cgls
                                                      : volstyle::SolveMethod::CglsClamp;
  ss.maxIterations = sv.maxIterations;
  ss.tolerance = sv.tolerance;
  ss.targetNoise = sv.targetNoise;
  ss.explainResidual = sv.explainResidual == jobs::ExplainResidual::Always  ? StylizeSettings::ExplainResidual::Always
                       : sv.explainResidual == jobs::ExplainResidual::Never ? StylizeSettings::ExplainResidual::Never
                                                                            : StylizeSettings::ExplainResidual::Auto;
  ss.regularisation = {sv.regularization.laplacian, sv.regularization.magnitude, sv.regularization.prior};
  ss.regularisationScale = sv.regularization.scale == RegularizationScale::Data
                               ? StylizeSettings::RegularisationScale::Data
                               : StylizeSettings::RegularisationScale::Absolute;
  ss.priorIsOriginal = !sv.regularization.priorValue.has_value();
  ss.priorValue = float(sv.regularization.priorValue.value_or(1.0));
  ss.qo = glm::vec3(sv.qo[0], sv.qo[1], sv.qo[2]);
  ss.march = marchSettingsFor(spec.render);
  ss.lightDirections = spec.lighting.lightDirections;
  ss.masks = loadMasks(sv);
  return ss;
}

// What a job's phases share: the spec, the report as it grows, the warnings
// and metrics, and where it may stop. execute() below runs the phases in
// order, the same phases its progress lines name: loading, device, choosing
// settings, in-scatter and the render or the solve, writing, done.
struct JobRun {
  const JobSpec& spec;
  ProgressSink& progress;
  const std::atomic<bool>& stop;
  Clock::time_point started = Clock::now();
  PhaseTimer phases;  // report.json "phases" and the log's phase line
  nlohmann::json report, metrics;
  std::vector<std::string> warnings;
  // A stop (SIGTERM, the wall-clock limit) is honoured at every solver
  // iteration and before each expensive phase (the settings chooser, the
  // in-scatter and set-up, each rendered camera of a render job), so that a
  // render job does not run on until the hard exit. Work already finished
  // (a completed solve, the last render) is written out, not discarded.
  void stopPoint() const {
    if (stop.load()) throw StopRequested();
  }
};

// Phase "loading": the colour config, the volume and its lighting.
struct LoadedScene {
  ColourConfig colour;
  Medium medium;
  EnvironmentMap env;
  std::vector<volstyle::DirectionalLight> lights;
};

LoadedScene loadScene(JobRun& run) {
  const JobSpec& spec = run.spec;
  auto& warnings = run.warnings;
  auto& report = run.report;
  auto& progress = run.progress;
  progress.update(0.0, "loading");
  ColourConfig colour = ColourConfig::fromEnvironment();
  if (!colour.notice().empty()) {
    spdlog::warn("job {}: {}", spec.jobId, colour.notice());
    warnings.push_back(colour.notice());
  }
  report["colour"] = {{"config", colour.source()},
                      {"scene_linear", colour.sceneLinear()},
                      {"display", colour.defaultDisplay()},
                      {"view", colour.defaultView()}};
  Medium medium = readVdb(spec.volume.file, vdbReadOptionsFor(spec));
  medium.anisotropy = spec.medium.anisotropy;
  // What the light transport models, in the report whatever it is.
  report["phase"] = {{"function", medium.anisotropic() ? "henyey-greenstein" : "isotropic"},
                     {"anisotropy", medium.anisotropy}};
  if (spec.volume.anisotropyGrid) {
    float lo = 1.0f, hi = -1.0f;  // over the voxels with extinction (the rest scatters nothing)
    for (uint32_t s = 0; s < medium.grid.slotCount(); ++s)
      if (medium.sigmaT.at(s) > 0.0f) {
        lo = std::min(lo, medium.anisotropyField.at(s));
        hi = std::max(hi, medium.anisotropyField.at(s));
      }
    report["phase"]["anisotropy_grid"] = *spec.volume.anisotropyGrid;
    report["phase"]["anisotropy_range"] = {lo, hi};
    spdlog::info("job {}: phase Henyey-Greenstein, g per voxel from grid '{}' ({} .. {} where there is extinction; "
                 "it replaces medium.anisotropy): each rendered camera gets its own in-scatter field",
                 spec.jobId, *spec.volume.anisotropyGrid, lo, hi);
  } else if (medium.anisotropy != 0.0)
    spdlog::info("job {}: phase Henyey-Greenstein g = {}: the in-scattered light depends on the camera, so each "
                 "rendered camera gets its own in-scatter field",
                 spec.jobId, medium.anisotropy);
  warnings.insert(warnings.end(), medium.warnings.begin(), medium.warnings.end());
  EnvironmentMap env = environmentFor(spec, colour, &warnings);
  std::vector<volstyle::DirectionalLight> lights = lightsFor(spec);
  return {std::move(colour), std::move(medium), std::move(env), std::move(lights)};
}

// Phase "choosing settings": the target views, the solve grid and render.auto
// (jobs/run/auto_plan.hpp: the cheapest settings meeting render.accuracy on
// that grid; given fields are kept; logged per knob and recorded in
// report.json and result.json's metrics.settings), and the novel-view ring.
struct JobPlan {
  std::vector<Camera> viewCams;
  std::vector<std::string> viewNames;
  int solveFactor = 1;  // the solve grid is this many times coarser than the input
  Medium coarseMedium;  // that grid, when solveFactor > 1
  int refinement = 1;   // or this many times finer (render.solve_refinement)
  Medium fineMedium;    // that grid, when refinement > 1: the solve's and the result's
  AutoPlan settings;
  NovelRing ring;
  const Medium& solveMedium(const Medium& input) const {
    return solveFactor > 1 ? coarseMedium : refinement > 1 ? fineMedium : input;
  }
};

JobPlan planJob(JobRun& run, const LoadedScene& scene, const vk::Context& ctx) {
  const JobSpec& spec = run.spec;
  JobPlan plan;
  for (const auto& v : spec.views) {
    plan.viewCams.push_back(toCamera(v.camera));
    plan.viewNames.push_back(v.name);
  }
  run.stopPoint();
  run.progress.update(0.02, "choosing settings");
  const autoset::KnobChoice coarsening = solveCoarseningFor(spec, plan.viewCams, scene.medium.grid);
  plan.solveFactor = int(coarsening.value);
  if (plan.solveFactor > 1) plan.coarseMedium = coarsenMedium(scene.medium, plan.solveFactor);
  plan.refinement = spec.task == Task::Stylize ? spec.render.solveRefinement : 1;
  if (plan.refinement > 1) {
    plan.fineMedium = refineMedium(scene.medium, plan.refinement);
    spdlog::info("job {}: solving on a grid {}x finer per axis (render.solve_refinement): {} stored voxels, {} in the "
                 "input", spec.jobId, plan.refinement, plan.fineMedium.grid.slotCount(), scene.medium.grid.slotCount());
  }
  plan.settings = planSettings(spec, ctx, plan.solveMedium(scene.medium), scene.env, scene.lights, plan.viewCams,
                               coarsening);
  for (const auto& c : plan.settings.choices) spdlog::info("job {}: auto: {}", spec.jobId, autoset::describe(c));
  if (!plan.settings.automatic)
    spdlog::info("job {}: render.auto is off: the spec's settings are used as given", spec.jobId);
  run.report["settings"] = plan.settings.toJson();
  run.stopPoint();
  plan.ring = novelRingFor(spec, scene.medium, plan.viewCams);
  return plan;
}

// cameras.json: the target views, then the novel ring.
void writeCameras(JobOutputs& out, const JobPlan& plan) {
  std::vector<std::string> names = plan.viewNames;
  std::vector<Camera> cams = plan.viewCams;
  for (size_t i = 0; i < plan.ring.cameras.size(); ++i) {
    names.push_back(fmt::format("novel_{:02d}", i));
    cams.push_back(plan.ring.cameras[i]);
  }
  out.writeCameras(names, cams);
}

// A render job: "in-scatter", then each view and the novel ring.
void renderPhase(JobRun& run, const LoadedScene& loaded, const JobPlan& jobPlan, vk::Context& ctx, JobOutputs& out) {
  const JobSpec& spec = run.spec;
  auto& warnings = run.warnings;
  auto& report = run.report;
  auto& progress = run.progress;
  auto stopPoint = [&] { run.stopPoint(); };
  const Medium& medium = loaded.medium;
  const EnvironmentMap& env = loaded.env;
  const auto& lights = loaded.lights;
  const AutoPlan& plan = jobPlan.settings;
  MarchSettings march = plan.march;  // .storage: decided here
  const int lightDirections = plan.lightDirections;
  const auto& viewCams = jobPlan.viewCams;
  const auto& viewNames = jobPlan.viewNames;
  const NovelRing& ring = jobPlan.ring;
  march.storage = storageFor(spec, plan, medium, env, lights, {.solves = false}, warnings, report);
  progress.update(0.05, "in-scatter");
  // One in-scatter field for the views and the novel ring (per camera group with
  // an anisotropic phase: renderViews computes the ring's); the cameras one
  // at a time, so that a stop (the wall-clock limit) is honoured between them.
  DeviceScene scene(ctx, medium, env, march.storage);
  const std::vector<LightDirection> lightSamples = sampleLightDirections(env, lights, lightDirections, kJobLightSeed);
  scene.computeInscatter(lightSamples, march, viewCams);
  run.phases.mark("in-scatter");
  if (const auto orderSettings =
          scatteringFor(spec, ctx, medium, env, lights, march, lightDirections, viewCams, report)) {
    progress.update(0.08, "multiple scattering");
    ScatteringOrders orders = multipleScattering(ctx, medium, env, lightSamples, march, *orderSettings, &scene);
    reportOrders(spec, orders, report);
    scene.setMultipleScattering(orders.beyondSingle, orders.beyondSingleMoment);
    run.phases.mark("multiple scattering");
  }
  auto renderEach = [&](const std::vector<Camera>& cams, double from, double to, const std::string& what) {
    return renderViews(scene, cams, march, [&](size_t i) {
      stopPoint();
      progress.update(from + (to - from) * double(i) / double(cams.size()), fmt::format("{} {}/{}", what, i + 1, cams.size()));
    });
  };
  const auto imgs = renderEach(viewCams, 0.1, 0.5, "rendering view");
  for (size_t i = 0; i < imgs.size(); ++i) {
    out.writeRender("views", viewNames[i], imgs[i], viewCams[i]);
    out.writePreview("views", viewNames[i], imgs[i]);
  }
  run.phases.mark("views");
  if (!ring.cameras.empty()) {
    out.writeNovelViews(renderEach(ring.cameras, 0.5, 0.9, "novel view"), ring.cameras, ring.azimuthsDeg,
                        "input volume");
    run.phases.mark("novel views and turntable");
  }
}

// A stylize job: the targets, "in-scatter and set-up", the solve, then
// "writing renders and reports" and the novel views of the result.
void stylizePhase(JobRun& run, const LoadedScene& loaded, const JobPlan& jobPlan, vk::Context& ctx, JobOutputs& out) {
  const JobSpec& spec = run.spec;
  auto& warnings = run.warnings;
  auto& report = run.report;
  auto& metrics = run.metrics;
  auto& progress = run.progress;
  const std::atomic<bool>& stop = run.stop;
  auto stopPoint = [&] { run.stopPoint(); };
  const ColourConfig& colour = loaded.colour;
  const Medium& medium = loaded.medium;
  const EnvironmentMap& env = loaded.env;
  const auto& lights = loaded.lights;
  const AutoPlan& plan = jobPlan.settings;
  MarchSettings march = plan.march;  // .storage: decided below, once the targets are known
  const int lightDirections = plan.lightDirections;
  const auto& viewCams = jobPlan.viewCams;
  const auto& viewNames = jobPlan.viewNames;
  const NovelRing& ring = jobPlan.ring;
  const int solveFactor = jobPlan.solveFactor;
  const Medium& solveMedium = jobPlan.solveMedium(medium);
  const SolveSpec& sv = *spec.solve;
  const std::vector<TargetView> targets = loadTargets(spec, viewCams, colour, warnings);
  StylizeSettings ss = stylizeSettingsFor(spec);
  {
    double targetMax = 0.0;
    for (const auto& t : targets)
      for (size_t i = 0; i < t.target.rgba.size(); ++i)
        if (i % 4 != 3 && std::isfinite(t.target.rgba[i])) targetMax = std::max(targetMax, std::fabs(double(t.target.rgba[i])));
    march.storage = storageFor(spec, plan, solveMedium, env, lights, {.targetMax = targetMax, .unknowns = ss.unknowns},
                               warnings,
                               report);
    ss.march.storage = march.storage;
  }
  nlohmann::json log = nlohmann::json::array();
  std::vector<report::ConvergencePoint> convergence;
  Clock::time_point solveStarted{};
  // Multiple scattering solves in passes (StylizeSettings::scatteringPasses):
  // the log, the plot and the progress count iterations across them.
  int passesDone = 0, iterationsBefore = 0;
  ss.onIteration = [&](const solve::IterationRecord& r) {
    if (stop.load()) throw StopRequested();
    if (r.iteration == 0 && passesDone == 0) solveStarted = Clock::now();
    const double elapsed = r.iteration == 0 && passesDone == 0 ? 0.0 : secondsSince(solveStarted);
    spdlog::info("job {}: {}", spec.jobId, solve::describe(r));
    const int iteration = iterationsBefore + r.iteration;
    convergence.push_back({iteration, elapsed, r.objective.total(), r.residualNorm, r.projectedGradientNorm});
    log.push_back({{"iteration", iteration},
                   {"pass", passesDone + 1},
                   {"seconds_elapsed", elapsed},
                   {"objective", r.objective.total()},
                   {"data", r.objective.data},
                   {"laplacian", r.objective.laplacian},
                   {"magnitude", r.objective.magnitude},
                   {"prior", r.objective.prior},
                   {"residual_norm", r.residualNorm},
                   {"projected_gradient_norm", r.projectedGradientNorm},
                   {"seconds_W", r.seconds.applyW},
                   {"seconds_Wt", r.seconds.applyWt},
                   {"seconds_laplacian", r.seconds.applyLaplacian},
                   {"seconds_vector", r.seconds.vector}});
    const int passes = ss.multipleScattering ? ss.scatteringPasses.maxPasses : 1;
    const double done = (passesDone + double(r.iteration) / std::max(1, sv.maxIterations)) / passes;
    progress.update(0.1 + 0.7 * done,
                    passes > 1 ? fmt::format("solve {}/{} (multiple scattering pass {}, at most {})", r.iteration,
                                             sv.maxIterations, passesDone + 1, passes)
                               : fmt::format("solve {}/{}", r.iteration, sv.maxIterations));
  };
  ss.onScatteringPass = [&](const ScatteringPass& p) {
    ++passesDone;
    iterationsBefore += p.iterations + 1;  // each pass logs its iteration 0
    spdlog::info("job {}: multiple scattering pass {}: target residual {:.4g} with the orders the solve held, {:.4g} "
                 "with the answer's own ({} iterations, {:.1f} s){}",
                 spec.jobId, passesDone, p.heldResidual, p.ownResidual, p.iterations, p.seconds,
                 ss.scatteringPasses.converged(p) ? ": the orders no longer move the answer" : "");
  };
  stopPoint();
  progress.update(0.05, "in-scatter and set-up");
  ss.march = march;
  ss.lightDirections = lightDirections;
  // render.auto chose settings whose render is within render.accuracy of the
  // converged model: the solve stops at that error instead of fitting it.
  if (plan.automatic) ss.modelError = plan.accuracy;  // a stylize job always has views, so the chooser ran
  run.phases.mark("targets and storage precision");
  // The novel views from the solve's own scene when it is the input's grid
  // (one in-scatter field fewer); a coarser solve grid renders them on the
  // input grid after moving the result there.
  if (solveFactor == 1) ss.alsoRender = ring.cameras;
  ss.multipleScattering = scatteringFor(spec, ctx, solveMedium, env, lights, march, lightDirections, viewCams, report);
  StylizeResult res = stylize(ctx, solveMedium, env, lights, targets, ss);
  run.phases.nest("stylize", res.phases);
  if (res.scattering) {
    reportOrders(spec, *res.scattering, report);
    nlohmann::json pj = nlohmann::json::array();
    const std::vector<ScatteringPass>& passes = res.scatteringPasses;
    for (size_t p = 0; p < passes.size(); ++p) {
      pj.push_back({{"held_residual", passes[p].heldResidual},
                    {"own_residual", passes[p].ownResidual},
                    {"iterations", passes[p].iterations},
                    {"seconds", passes[p].seconds}});
    }
    report["scattering"]["passes"] = pj;
  }
  if (res.matchedWithinModelError)
    spdlog::info("job {}: the targets already match the volume within the model's own error (render.accuracy {:.3g} "
                 "of the render, {:.3g} of what the unknowns change): the volume is returned unchanged; lower "
                 "render.accuracy to fit finer paint",
                 spec.jobId, ss.modelError, res.modelErrorRelative);
  else if (res.stoppedAtModelError)
    spdlog::info("job {}: the solve stopped at the model's own error (render.accuracy {:.3g} of the render, {:.3g} of "
                 "what the unknowns change); lower render.accuracy to fit finer paint",
                 spec.jobId, ss.modelError, res.modelErrorRelative);
  if (res.causes.measured) spdlog::info("job {}: {}", spec.jobId, residualCausesLine(res.causes));
  if (solveFactor > 1)
    moveResultOntoInputGrid(res, medium, solveFactor, march.basis, ss.unknowns, ctx, env, lights, targets, march,
                            lightDirections, ss.multipleScattering);
  warnings.insert(warnings.end(), res.warnings.begin(), res.warnings.end());
  for (const auto& w : res.warnings) spdlog::warn("job {}: {}", spec.jobId, w);
  run.phases.mark("stylize");
  progress.update(0.8, "writing renders and reports");

  const std::string unknowns(toString(sv.unknowns));
  nlohmann::json perView = nlohmann::json::array();
  if (spec.outputs.wants(RenderKind::Targets)) {
    std::vector<report::ContactSheetRow> rows;
    for (size_t i = 0; i < targets.size(); ++i) {
      out.writeRender("views", viewNames[i] + "_original", res.originalRenders[i], viewCams[i]);
      out.writeRender("views", viewNames[i] + "_result", res.resultRenders[i], viewCams[i]);
      out.writePreview("views", viewNames[i] + "_result", res.resultRenders[i]);
      report::ContactSheetRow row;
      row.viewName = viewNames[i];
      row.originalDisplay = out.display(res.originalRenders[i]);
      row.targetDisplay = out.display(targets[i].target);
      row.resultDisplay = out.display(res.resultRenders[i]);
      row.targetLinear = targets[i].target;
      row.resultLinear = res.resultRenders[i];
      row.originalLinear = res.originalRenders[i];
      row.weight = targets[i].weight;
      if (res.causes.measured && i < res.causes.pixelCause.size())
        for (ResidualCause c : res.causes.pixelCause[i]) row.cause.push_back(uint8_t(c));
      rows.push_back(std::move(row));
    }
    report::ContactSheetOptions opt;
    opt.unknowns = unknowns;
    opt.iterations = std::to_string(res.report.solution.iteration);
    opt.notes.push_back(fmt::format("solver {}: stopped on {}{}", toString(sv.method), res.report.stopMessage,
                                    res.report.converged() ? " (converged)" : " (tolerance not reached)"));
    if (res.causes.measured) {
      opt.notes.push_back(residualCausesLine(res.causes));
      // In ResidualCause's order (1 = more iterations ... 5 = finer than the grid).
      opt.causeNames = {"more iterations", "regularisation", "conflicting views", "beyond reach",
                        "finer than the grid"};
    }
    opt.residualBefore = fmt::format("{:.4g}", res.initialTargetResidual);
    opt.residualAfter = fmt::format("{:.4g}", res.finalTargetResidual);
    for (const auto& s : out.writeContactSheet(rows, opt))
      perView.push_back({{"view", s.viewName},
                         {"weighted_relative_rms", s.weightedRelativeRms},
                         {"original_weighted_relative_rms", s.originalWeightedRelativeRms},
                         {"max_pixel_error", s.maxPixelError},
                         {"masked_fraction", s.maskedFraction}});
  }
  out.writeConvergencePlot(convergence, fmt::format("job {} · {} · {} · {}", spec.jobId, unknowns,
                                                    toString(sv.method), res.report.stopMessage));
  run.phases.mark("target views, contact sheet, convergence plot");
  if (!ring.cameras.empty()) {
    progress.update(0.9, "novel views");
    out.writeNovelViews(res.alsoRendered.size() == ring.cameras.size()
                            ? res.alsoRendered
                            : renderViews(ctx, res.medium, env, lights, ring.cameras, march, lightDirections,
                                          kJobLightSeed, ss.multipleScattering),
                        ring.cameras, ring.azimuthsDeg, "result");
    run.phases.mark("novel views and turntable");
  }
  if (spec.outputs.wants(RenderKind::Volume)) out.writeVolume(res.medium, unknowns);
  run.phases.mark("volume");
  const int iterations = res.iterations();  // every pass's, with multiple scattering
  metrics = {{"iterations", iterations},
             {"stop_reason", res.report.stopMessage},
             {"converged", res.report.converged()},
             {"objective", res.report.solution.objective.total()},
             {"initial_relative_residual", res.initialRelativeResidual},
             {"final_relative_residual", res.finalRelativeResidual},
             {"initial_target_residual", res.initialTargetResidual},
             {"final_target_residual", res.finalTargetResidual},
             {"free_unknowns", res.freeUnknowns},
             {"total_unknowns", res.totalUnknowns},
             {"masked_pixels", res.maskedPixels},
             {"qo_variation", res.qoVariation},
             // The weights as given, how they were read, and what the solve used (DESIGN: scale-free weights).
             {"regularization",
              {{"scale", toString(sv.regularization.scale)},
               {"given", {{"laplacian", sv.regularization.laplacian},
                          {"magnitude", sv.regularization.magnitude},
                          {"prior", sv.regularization.prior}}},
               {"data_curvature", res.dataCurvature},
               {"effective", {{"laplacian", res.effectiveRegularisation.laplacian},
                              {"magnitude", res.effectiveRegularisation.magnitude},
                              {"prior", res.effectiveRegularisation.prior}}}}},
             // Shares of the final squared residual that the unknowns' bounds make unreachable, by cause.
             {"unreachable",
              res.reach.measured
                  ? nlohmann::json{{"darker_than_reachable", res.reach.share(res.reach.darkerThanReachable)},
                                   {"brighter_without_density", res.reach.share(res.reach.brighterWithoutDensity)},
                                   {"brighter_than_albedo_1", res.reach.share(res.reach.brighterThanAlbedoOne)},
                                   {"channels", {{"darker", res.reach.darkerChannels},
                                                 {"without_density", res.reach.emptyChannels},
                                                 {"albedo_1", res.reach.albedoChannels}}}}
                  : nlohmann::json(nullptr)},
             // Why the residual is not zero, each cause measured by solving again without it (residual_causes.hpp).
             {"residual_causes", residualCausesJson(res.causes, viewNames)},
             {"seconds_inscatter", res.inscatterSeconds},
             {"seconds_W", res.report.seconds.applyW},
             {"seconds_Wt", res.report.seconds.applyWt},
             {"seconds_vector", res.report.seconds.vector}};
  {
    const CoverageSummary& c = res.coverage;
    nlohmann::json only = nlohmann::json::object();
    for (size_t v = 0; v < c.seenOnlyBy.size() && v < viewNames.size(); ++v) only[viewNames[v]] = c.seenOnlyBy[v];
    metrics["coverage"] = {{"voxels", c.voxels},
                           {"seen_by_none", c.seenByNone},
                           {"seen_by_one", c.seenByOne},
                           {"seen_by_two_or_more", c.seenByTwoOrMore},
                           {"hidden_by_optical_depth", c.hiddenByOpticalDepth},
                           {"seen_only_by", only},
                           {"unseen_held", res.unseenVoxelsHeld},
                           {"seconds", res.coverageSeconds}};
    if (sv.unknowns == Unknowns::Extinction) {
      nlohmann::json rejected = nlohmann::json::array();
      for (size_t v = 0; v < res.logDomainRejected.size() && v < viewNames.size(); ++v)
        rejected.push_back({{"view", viewNames[v]},
                            {"at_or_beyond_qo", res.logDomainRejected[v].atOrBeyondQo},
                            {"beyond_background", res.logDomainRejected[v].beyondBackground},
                            {"background_at_qo", res.logDomainRejected[v].backgroundAtQo}});
      metrics["log_domain_rejected"] = rejected;
      metrics["qo_mean_luminance"] = res.qoMeanLuminance;
    }
    nlohmann::json noise = nlohmann::json::array();
    for (size_t v = 0; v < res.targetNoiseEstimate.size() && v < viewNames.size(); ++v)
      noise.push_back({{"view", viewNames[v]}, {"sigma", res.targetNoiseEstimate[v]}});
    metrics["target_noise_estimate"] = noise;
    metrics["discrepancy_level"] = res.discrepancyLevel;
    metrics["model_error_level"] = res.modelErrorLevel;
    metrics["model_error_relative"] = res.modelErrorRelative;
    metrics["stopped_at_model_error"] = res.stoppedAtModelError;
    metrics["matched_within_model_error"] = res.matchedWithinModelError;
    metrics["solution_discarded"] = res.solutionDiscarded;
    metrics["stop_reason_code"] = std::string(solve::name(res.report.stopReason));
  }
  report["views"] = perView;
  report["solver_log"] = log;
}

// "done": report.json and the outcome the spool publishes.
JobOutcome finishJob(JobRun& run, JobOutputs& out, const std::string& device) {
  const JobSpec& spec = run.spec;
  auto& warnings = run.warnings;
  auto& report = run.report;
  auto& metrics = run.metrics;
  auto& progress = run.progress;
  const auto started = run.started;
  const double seconds = secondsSince(started);
  metrics["seconds_total"] = seconds;
  metrics["settings"] = report["settings"];
  // Measured peak of Vulkan buffers, beside the estimate (jobs/guards/resource_limits.hpp).
  metrics["memory_measured"]["device_peak_bytes"] = vk::DeviceBuffer::peakBytes();
  // Where the time went: the job's phases in order (their sum is seconds_total
  // up to writing this report), and stylize's own phases inside "stylize".
  nlohmann::json phaseTable = nlohmann::json::array(), inner = nlohmann::json::array();
  std::string line;
  for (const PhaseTime& p : run.phases.phases()) {
    phaseTable.push_back({{"phase", p.phase}, {"seconds", p.seconds}});
    line += fmt::format("{}{} {:.2f}", line.empty() ? "" : ", ", p.phase, p.seconds);
  }
  for (const PhaseTime& p : run.phases.nested()) inner.push_back({{"phase", p.phase}, {"seconds", p.seconds}});
  report["phases"] = {{"job", phaseTable}, {"within", inner}};
  spdlog::info("job {}: phases [s]: {}; total {:.2f}", spec.jobId, line, seconds);
  report["metrics"] = metrics;
  report["warnings"] = warnings;
  out.writeJson("report.json", report);
  progress.update(1.0, "done");
  JobOutcome o = JobOutcome::done(
      spec.task == Task::Render ? fmt::format("rendered {} views in {:.1f} s", spec.views.size(), seconds)
                                : fmt::format("stylized in {} iterations, target residual {:.3g} -> {:.3g}, {:.1f} s",
                                              metrics.value("iterations", 0), metrics.value("initial_target_residual", 0.0),
                                              metrics.value("final_target_residual", 0.0), seconds),
      metrics);
  o.outputs = out.written();
  o.device = device;
  return o;
}

JobOutcome execute(const JobSpec& spec, const fs::path& outDir, ProgressSink& progress, const std::atomic<bool>& stop) {
  JobRun run{spec, progress, stop};
  run.report["job_id"] = spec.jobId;
  if (spec.frame) run.report["frame"] = *spec.frame;  // one frame of a frame job (jobs/farm/frame_jobs.hpp)
  run.report["software"] = softwareVersion();
  const LoadedScene scene = loadScene(run);
  run.phases.mark("read volume, lighting, colour config");
  vk::Context ctx({.deviceSelector = spec.device == "auto" ? "" : spec.device,
                   .allowCpu = spec.allowCpuFallback,
                   .validation = vk::validationRequestedByEnvironment()});
  ctx.setStopFlag(&stop);  // long device phases stop between their submissions (core/errors.hpp Interrupted)
  const std::string device = fmt::format("{} ({}, {})", ctx.selected().name, ctx.selected().type, ctx.selected().uuid);
  spdlog::info("job {}: device {} — {}", spec.jobId, device, ctx.selectionReason());
  if (ctx.selected().type == "cpu" && spec.device == "auto") spdlog::info("job {}: running on the CPU (lavapipe)", spec.jobId);
  run.report["device"] = {{"name", ctx.selected().name}, {"type", ctx.selected().type}, {"uuid", ctx.selected().uuid},
                      {"why", ctx.selectionReason()}};
  run.phases.mark("device start");
  const JobPlan plan = planJob(run, scene, ctx);
  JobOutputs out(spec, outDir, scene.colour);
  writeCameras(out, plan);
  run.phases.mark("settings (render.auto) and cameras");
  if (spec.task == Task::Render)
    renderPhase(run, scene, plan, ctx, out);
  else
    stylizePhase(run, scene, plan, ctx, out);
  return finishJob(run, out, device);
}

}  // namespace

JobExecutor makeEngineExecutor() {
  return [](const JobSpec& spec, const fs::path& outDir, ProgressSink& progress, const std::atomic<bool>& stop) {
    try {
      return execute(spec, outDir, progress, stop);
    } catch (const StopRequested&) {
      return JobOutcome::retry(ExitCode::Failure, "stopped at a phase or solver-iteration boundary on request; retry later");
    } catch (const Interrupted&) {
      return JobOutcome::retry(ExitCode::Failure, "stopped between device submissions on request; retry later");
    } catch (const InputError& e) {
      return JobOutcome::retry(ExitCode::MissingInput, e.what());
    } catch (const OutputError& e) {
      // Disk full, quota, permissions: nothing is published (the staging
      // directory is discarded); another attempt, maybe on another node, may work.
      return JobOutcome::retry(ExitCode::Failure, std::string("cannot write the job's outputs: ") + e.what());
    } catch (const SettingError& e) {
      return JobOutcome::failed(ExitCode::InvalidSpec, e.what());
    } catch (const vk::NoUsableDevice& e) {
      return JobOutcome::retry(ExitCode::NoDevice, e.what());
    } catch (const vk::DeviceFault& e) {
      // Device lost or out of device memory: the device failed this job, not the
      // spec; retry (exit 4: preferably on another node). The attempt limit
      // bounds a job that exhausts every device it meets.
      return JobOutcome::retry(ExitCode::NoDevice, std::string("device fault, retry on another device: ") + e.what());
    } catch (const ::vk::DeviceLostError& e) {  // raised where the engine does not translate it
      return JobOutcome::retry(ExitCode::NoDevice, std::string("device fault, retry on another device: Vulkan device lost: ") + e.what());
    } catch (const ::vk::OutOfDeviceMemoryError& e) {
      return JobOutcome::retry(ExitCode::NoDevice, std::string("device fault, retry on another device: out of device memory: ") + e.what());
    }
  };
}

}  // namespace volstyle::jobs
