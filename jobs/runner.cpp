#include "jobs/runner.hpp"

#include "core/errors.hpp"
#include "core/version.hpp"
#include "io/image_io.hpp"
#include "stylize/stylize.hpp"
#include "vk/context.hpp"
#include "volume/vdb_io.hpp"

#include <OpenImageIO/imageio.h>
#include <fmt/format.h>
#include <openvdb/io/File.h>
#include <openvdb/openvdb.h>
#include <spdlog/spdlog.h>

#include <chrono>
#include <cmath>
#include <fstream>

namespace volstyle::jobs {
namespace fs = std::filesystem;

namespace {

struct StopRequested : std::exception {
  const char* what() const noexcept override { return "stop requested"; }
};

glm::dvec3 vec3(const Vec3& v) { return {v[0], v[1], v[2]}; }

volstyle::UpAxis toUp(jobs::UpAxis u) { return u == jobs::UpAxis::Y ? volstyle::UpAxis::Y : volstyle::UpAxis::Z; }

MarchSettings toMarch(const RenderSettings& r) {
  return {.stepsPerVoxel = r.stepsPerVoxel,
          .basis = r.basis == jobs::Basis::Box ? volstyle::Basis::Box : volstyle::Basis::Trilinear,
          .minTransmittance = r.earlyTerminationTransmittance};
}

// Simple sRGB decode for 8/16-bit images (OCIO-managed conversion: issue 5).
float srgbToLinear(float v) { return v <= 0.04045f ? v / 12.92f : std::pow((v + 0.055f) / 1.055f, 2.4f); }

ImageRGBA loadTarget(const TargetSpec& t) {
  ImageRGBA img = readImage(t.file);
  std::string cs = t.colorspace;
  for (auto& ch : cs) ch = char(std::tolower(ch));
  if (cs.find("srgb") != std::string::npos)
    for (size_t i = 0; i < img.rgba.size(); ++i)
      if (i % 4 != 3) img.rgba[i] = srgbToLinear(img.rgba[i]);
  return img;
}

void writeJson(const fs::path& file, const nlohmann::json& j) {
  std::ofstream o(file);
  o << j.dump(2) << "\n";
  if (!o) throw std::runtime_error("cannot write " + file.string());
}

// A contact sheet: one row per view, original | target | result | |error| x4.
void writeContactSheet(const fs::path& file, const std::vector<ImageRGBA>& original, const std::vector<TargetView>& targets,
                       const std::vector<ImageRGBA>& result) {
  int w = 0, h = 0;
  for (const auto& t : targets) {
    w = std::max(w, t.target.width);
    h += t.target.height;
  }
  ImageRGBA sheet{4 * w, h, std::vector<float>(size_t(4 * w) * h * 4, 0.0f)};
  int y0 = 0;
  for (size_t v = 0; v < targets.size(); ++v) {
    const auto& T = targets[v].target;
    for (int y = 0; y < T.height; ++y)
      for (int x = 0; x < T.width; ++x) {
        size_t src = (size_t(y) * T.width + x) * 4;
        for (int col = 0; col < 4; ++col) {
          size_t dst = (size_t(y0 + y) * sheet.width + col * w + x) * 4;
          for (int c = 0; c < 3; ++c) {
            float value = col == 0   ? original[v].rgba[src + c]
                          : col == 1 ? T.rgba[src + c]
                          : col == 2 ? result[v].rgba[src + c]
                                     : 4.0f * std::abs(result[v].rgba[src + c] - T.rgba[src + c]);
            sheet.rgba[dst + c] = value;
          }
          sheet.rgba[dst + 3] = 1.0f;
        }
      }
    y0 += T.height;
  }
  writePngPreview(file, sheet);
}

JobOutcome execute(const JobSpec& spec, const fs::path& outDir, ProgressSink& progress, const std::atomic<bool>& stop) {
  auto started = std::chrono::steady_clock::now();
  nlohmann::json report;
  report["job_id"] = spec.jobId;
  report["software"] = softwareVersion();

  progress.update(0.0, "loading");
  VdbReadOptions vopt;
  vopt.densityGrid = spec.volume.densityGrid;
  vopt.densityScale = spec.volume.densityScale;
  vopt.albedoGrid = spec.volume.albedoGrid;
  vopt.emissionGrid = spec.volume.emissionGrid;
  vopt.defaultAlbedo = glm::vec3(spec.medium.albedo[0], spec.medium.albedo[1], spec.medium.albedo[2]);
  vopt.defaultEmission = glm::vec3(spec.medium.emission[0], spec.medium.emission[1], spec.medium.emission[2]);
  Medium medium = readVdb(spec.volume.file, vopt);
  std::vector<std::string> warnings = medium.warnings;

  const volstyle::UpAxis up = toUp(spec.volume.upAxis);
  EnvironmentMap env = environmentFor(spec);
  std::vector<volstyle::DirectionalLight> lights = lightsFor(spec);

  vk::Context ctx({.deviceSelector = spec.device == "auto" ? "" : spec.device,
                   .allowCpu = spec.allowCpuFallback,
                   .validation = vk::validationRequestedByEnvironment()});
  const std::string device = fmt::format("{} ({}, {})", ctx.selected().name, ctx.selected().type, ctx.selected().uuid);
  spdlog::info("job {}: device {} — {}", spec.jobId, device, ctx.selectionReason());
  if (ctx.selected().type == "cpu" && spec.device == "auto") spdlog::info("job {}: running on the CPU (lavapipe)", spec.jobId);
  report["device"] = {{"name", ctx.selected().name}, {"type", ctx.selected().type}, {"uuid", ctx.selected().uuid},
                      {"why", ctx.selectionReason()}};

  const MarchSettings march = toMarch(spec.render);
  std::vector<Camera> viewCams;
  for (const auto& v : spec.views) viewCams.push_back(toCamera(v.camera));

  // Novel views: a ring around the volume's box centre.
  glm::dvec3 lo(medium.grid.worldFromGrid() * glm::dvec4(0, 0, 0, 1));
  glm::dvec3 hi(medium.grid.worldFromGrid() * glm::dvec4(glm::dvec3(medium.grid.dims()), 1));
  glm::dvec3 centre = (lo + hi) * 0.5;
  double radius = glm::length(hi - lo) * 0.5;
  std::vector<Camera> novel;
  if (spec.outputs.wants(RenderKind::Novel) && spec.outputs.novelViews.count > 0) {
    const auto& nv = spec.outputs.novelViews;
    int res = viewCams.empty() ? 256 : viewCams.front().width;
    double fov = 40.0;
    novel = ringCameras(centre, radius / std::sin(glm::radians(fov * 0.5)) * nv.distanceScale, nv.elevationDeg, nv.count,
                        up == volstyle::UpAxis::Y ? glm::dvec3(0, 1, 0) : glm::dvec3(0, 0, 1), fov, res, res);
  }
  fs::create_directories(outDir / "views");
  fs::create_directories(outDir / "novel");
  const std::map<std::string, std::string> attrs = {{"volstyle:job_id", spec.jobId},
                                                    {"volstyle:software", softwareVersion()}};
  std::vector<fs::path> outputs;
  auto writeImages = [&](const std::vector<ImageRGBA>& imgs, const std::vector<std::string>& names, const fs::path& dir) {
    for (size_t i = 0; i < imgs.size(); ++i) {
      fs::path f = outDir / dir / (names[i] + ".exr");
      writeExr(f, imgs[i], ImageMetadata{.colourSpace = "lin_rec709", .strings = attrs});
      outputs.push_back(f);
    }
  };

  nlohmann::json metrics;
  if (spec.task == Task::Render) {
    progress.update(0.1, "rendering");
    auto imgs = renderViews(ctx, medium, env, lights, viewCams, march, spec.lighting.lightDirections);
    std::vector<std::string> names;
    for (const auto& v : spec.views) names.push_back(v.name);
    writeImages(imgs, names, "views");
    if (!novel.empty()) {
      progress.update(0.6, "novel views");
      auto n = renderViews(ctx, medium, env, lights, novel, march, spec.lighting.lightDirections);
      std::vector<std::string> nn;
      for (size_t i = 0; i < n.size(); ++i) nn.push_back(fmt::format("novel_{:02d}", i));
      writeImages(n, nn, "novel");
    }
  } else {
    const SolveSpec& sv = *spec.solve;
    std::vector<TargetView> targets;
    for (size_t i = 0; i < spec.views.size(); ++i) {
      const auto& v = spec.views[i];
      TargetView t{v.name, viewCams[i], loadTarget(*v.target), {}};
      if (v.weight.kind == WeightSpec::Kind::Alpha) {
        for (size_t p = 0; p < t.camera.pixelCount(); ++p) t.weight.push_back(t.target.rgba[p * 4 + 3]);
      } else if (v.weight.kind == WeightSpec::Kind::Image) {
        ImageRGBA w = readImage(v.weight.file);
        if (w.width != t.camera.width || w.height != t.camera.height)
          throw SettingError(fmt::format("view '{}': weight image {} is {}x{}, the camera renders {}x{}", v.name,
                                         v.weight.file.string(), w.width, w.height, t.camera.width, t.camera.height));
        for (size_t p = 0; p < t.camera.pixelCount(); ++p) t.weight.push_back(w.rgba[p * 4]);
      }
      targets.push_back(std::move(t));
    }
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
    ss.regularisation = {sv.regularization.laplacian, sv.regularization.magnitude, sv.regularization.prior};
    ss.priorIsOriginal = !sv.regularization.priorValue.has_value();
    ss.priorValue = float(sv.regularization.priorValue.value_or(1.0));
    ss.qo = glm::vec3(sv.qo[0], sv.qo[1], sv.qo[2]);
    ss.march = march;
    ss.lightDirections = spec.lighting.lightDirections;
    for (const auto& mk : sv.masks) {
      MaskView mv{toCamera(mk.camera), {}};
      ImageRGBA img = readImage(mk.file);
      if (img.width != mv.camera.width || img.height != mv.camera.height)
        throw SettingError(fmt::format("mask {} is {}x{}, its camera renders {}x{}", mk.file.string(), img.width,
                                       img.height, mv.camera.width, mv.camera.height));
      for (size_t p = 0; p < mv.camera.pixelCount(); ++p) mv.inside.push_back(img.rgba[p * 4]);
      ss.masks.push_back(std::move(mv));
    }
    nlohmann::json log = nlohmann::json::array();
    ss.onIteration = [&](const solve::IterationRecord& r) {
      if (stop.load()) throw StopRequested();
      spdlog::info("job {}: {}", spec.jobId, solve::describe(r));
      log.push_back({{"iteration", r.iteration},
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
      progress.update(0.1 + 0.7 * double(r.iteration) / std::max(1, sv.maxIterations), fmt::format("solve {}/{}", r.iteration, sv.maxIterations));
    };
    progress.update(0.05, "in-scatter and set-up");
    StylizeResult res = stylize(ctx, medium, env, lights, targets, ss);
    warnings.insert(warnings.end(), res.warnings.begin(), res.warnings.end());
    for (const auto& w : res.warnings) spdlog::warn("job {}: {}", spec.jobId, w);
    progress.update(0.8, "renders");

    const std::vector<ImageRGBA>& original = res.originalRenders;
    const std::vector<ImageRGBA>& result = res.resultRenders;
    if (spec.outputs.wants(RenderKind::Targets)) {
      std::vector<std::string> on, rn;
      for (const auto& v : spec.views) {
        on.push_back(v.name + "_original");
        rn.push_back(v.name + "_result");
      }
      writeImages(original, on, "views");
      writeImages(result, rn, "views");
      writeContactSheet(outDir / "contact_sheet.png", original, targets, result);
      outputs.push_back(outDir / "contact_sheet.png");
    }
    if (!novel.empty()) {
      progress.update(0.9, "novel views");
      auto n = renderViews(ctx, res.medium, env, lights, novel, march, spec.lighting.lightDirections);
      std::vector<std::string> nn;
      for (size_t i = 0; i < n.size(); ++i) nn.push_back(fmt::format("novel_{:02d}", i));
      writeImages(n, nn, "novel");
    }
    if (spec.outputs.wants(RenderKind::Volume)) {
      VdbWriteOptions wo;
      wo.metadata = {{"volstyle_job_id", spec.jobId}, {"volstyle_software", softwareVersion()},
                     {"volstyle_colorspace", "lin_rec709 (scene-linear)"},
                     {"volstyle_unknowns", std::string(toString(sv.unknowns))}};
      writeVdb(outDir / "volume.vdb", res.medium, wo);
      outputs.push_back(outDir / "volume.vdb");
    }
    metrics = {{"iterations", res.report.solution.iteration},
               {"stop_reason", res.report.stopMessage},
               {"converged", res.report.converged()},
               {"objective", res.report.solution.objective.total()},
               {"initial_relative_residual", res.initialRelativeResidual},
               {"final_relative_residual", res.finalRelativeResidual},
               {"free_unknowns", res.freeUnknowns},
               {"total_unknowns", res.totalUnknowns},
               {"masked_pixels", res.maskedPixels},
               {"qo_variation", res.qoVariation},
               {"seconds_inscatter", res.inscatterSeconds},
               {"seconds_W", res.report.seconds.applyW},
               {"seconds_Wt", res.report.seconds.applyWt},
               {"seconds_vector", res.report.seconds.vector}};
    report["solver_log"] = log;
  }
  double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
  metrics["seconds_total"] = seconds;
  report["metrics"] = metrics;
  report["warnings"] = warnings;
  writeJson(outDir / "report.json", report);
  outputs.push_back(outDir / "report.json");
  progress.update(1.0, "done");
  JobOutcome o = JobOutcome::done(
      spec.task == Task::Render ? fmt::format("rendered {} views in {:.1f} s", spec.views.size(), seconds)
                                : fmt::format("stylized in {} iterations, relative residual {:.3g} -> {:.3g}, {:.1f} s",
                                              metrics.value("iterations", 0), metrics.value("initial_relative_residual", 0.0),
                                              metrics.value("final_relative_residual", 0.0), seconds),
      metrics);
  o.outputs = outputs;
  o.device = device;
  return o;
}

}  // namespace

EnvironmentMap environmentFor(const JobSpec& spec) {
  const volstyle::UpAxis up = toUp(spec.volume.upAxis);
  if (spec.lighting.environment)
    return EnvironmentMap::load(spec.lighting.environment->file, float(spec.lighting.environment->intensity),
                                spec.lighting.environment->rotationDeg, up);
  const auto& c = spec.lighting.constantRadiance;
  return EnvironmentMap::constant(glm::vec3(c[0], c[1], c[2]), up);
}

std::vector<volstyle::DirectionalLight> lightsFor(const JobSpec& spec) {
  std::vector<volstyle::DirectionalLight> lights;
  for (const auto& l : spec.lighting.directional)
    lights.push_back({vec3(l.direction), glm::dvec3(l.irradiance[0], l.irradiance[1], l.irradiance[2])});
  return lights;
}

SemanticHooks engineHooks() {
  SemanticHooks h;
  h.imageSize = [](const fs::path& f) -> std::optional<std::pair<int, int>> {
    auto in = OIIO::ImageInput::open(f.string());
    if (!in) return std::nullopt;  // unreadable: reported when the job loads it
    return std::make_pair(in->spec().width, in->spec().height);
  };
  h.volumeBounds = [](const VolumeSpec& v) -> std::optional<Bounds3> {
    try {
      openvdb::initialize();
      openvdb::io::File file(v.file.string());
      file.open(false);
      auto grid = file.readGridMetadata(v.densityGrid);
      auto lo = grid->metaValue<openvdb::Vec3i>("file_bbox_min");
      auto hi = grid->metaValue<openvdb::Vec3i>("file_bbox_max");
      openvdb::BBoxd world = grid->transform().indexToWorld(
          openvdb::CoordBBox(openvdb::Coord(lo), openvdb::Coord(hi)));
      return Bounds3{{world.min().x(), world.min().y(), world.min().z()}, {world.max().x(), world.max().y(), world.max().z()}};
    } catch (const std::exception&) {
      return std::nullopt;  // no such grid, no bbox metadata, corrupt: the run reports it precisely
    }
  };
  return h;
}

Camera toCamera(const CameraSpec& c) {
  Mat4 m = c.worldFromCamera();  // row-major
  glm::dmat4 g;
  for (int r = 0; r < 4; ++r)
    for (int col = 0; col < 4; ++col) g[col][r] = m[r * 4 + col];
  return Camera::fromMatrix(g, c.fovYDeg, c.width, c.height);
}

JobExecutor makeEngineExecutor() {
  return [](const JobSpec& spec, const fs::path& outDir, ProgressSink& progress, const std::atomic<bool>& stop) {
    try {
      return execute(spec, outDir, progress, stop);
    } catch (const StopRequested&) {
      return JobOutcome::retry(ExitCode::Failure, "stopped at an iteration boundary on request; retry later");
    } catch (const InputError& e) {
      return JobOutcome::retry(ExitCode::MissingInput, e.what());
    } catch (const SettingError& e) {
      return JobOutcome::failed(ExitCode::InvalidSpec, e.what());
    } catch (const vk::NoUsableDevice& e) {
      return JobOutcome::retry(ExitCode::NoDevice, e.what());
    }
  };
}

}  // namespace volstyle::jobs
