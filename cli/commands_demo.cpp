#include "commands_demo.hpp"

#include "colour/colour_config.hpp"
#include "io/image_io.hpp"
#include "scene/dcc_camera.hpp"
#include "jobs/farm/frame_jobs.hpp"
#include "jobs/farm/frames.hpp"
#include "jobs/run/runner.hpp"
#include "jobs/spec/spec.hpp"
#include "stylize/stylize.hpp"
#include "vk/context.hpp"
#include "volume/generate.hpp"
#include "volume/vdb_io.hpp"

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <cmath>
#include <optional>
#include <random>
#include <iostream>

namespace volstyle::cli {
namespace fs = std::filesystem;

namespace {

struct DemoArgs {
  std::string job = "jobs/examples/stylize_cloud.json";
  std::string base;
  int resolution = 0;  // 0: 64 for a single volume, 28 per frame of a sequence
};

// The "logo" painted into a view: a ring with a bar through it, in normalised
// image coordinates (0..1).
float logoCoverage(double u, double v, int viewIndex) {
  double x = u - 0.5, y = v - 0.52;
  double r = std::sqrt(x * x + y * y);
  double ring = std::abs(r - 0.16) < 0.035 ? 1.0 : 0.0;
  double bar = (std::abs(y) < 0.03 && std::abs(x) < 0.2) ? 1.0 : 0.0;
  if (viewIndex % 2 == 1) bar = (std::abs(x) < 0.03 && std::abs(y) < 0.2) ? 1.0 : 0.0;
  return float(std::max(ring, bar));
}

// A drifting, breathing smoke plume for frame sequences: puffs rise and drift
// with the frame number and their radii pulse, so consecutive frames differ
// smoothly (what a sim cache looks like to volstyle). n^3 voxels over [-1, 1]^3.
Medium evolvingSmoke(int n, double sigmaMax, int frame) {
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  struct Puff {
    glm::dvec3 c, v;
    double r, phase;
  };
  std::vector<Puff> puffs;
  for (int i = 0; i < 9; ++i) {
    // The draws are sequenced z, y, x: the order GCC evaluates a constructor's
    // arguments in (C++ leaves it unspecified; clang goes x, y, z, so clang builds
    // generated a different volume and gcc-tuned tests failed under the sanitizers).
    const double cz = u(rng), cy = u(rng), cx = u(rng);
    const double vz = u(rng), vy = u(rng), vx = u(rng);
    const glm::dvec3 c(0.35 * cx, -0.45 + 0.5 * (cy * 0.5 + 0.5), 0.3 * cz);
    const glm::dvec3 v(0.012 * vx, 0.02 + 0.01 * (vy * 0.5 + 0.5), 0.008 * vz);
    puffs.push_back({c, v, 0.2 + 0.1 * (u(rng) * 0.5 + 0.5), 3.0 * u(rng)});
  }
  const double voxel = 2.0 / n;
  glm::dmat4 worldFromIndex(voxel);
  worldFromIndex[3] = glm::dvec4(glm::dvec3(-1.0 + 0.5 * voxel), 1.0);
  std::vector<glm::ivec3> active;
  std::vector<float> values;
  for (int z = 0; z < n; ++z)
    for (int y = 0; y < n; ++y)
      for (int x = 0; x < n; ++x) {
        const glm::dvec3 p = glm::dvec3(x, y, z) * voxel - 1.0 + 0.5 * voxel;
        double d = 0.0;
        for (const auto& f : puffs) {
          const glm::dvec3 c = f.c + double(frame) * f.v;
          const double r = f.r * (1.0 + 0.15 * std::sin(0.4 * frame + f.phase));
          d = std::max(d, 1.0 - glm::length(p - c) / r);
        }
        const double noise = 0.6 + 0.4 * std::sin(9.0 * p.x + 0.3 * frame) * std::cos(7.0 * p.z + 5.0 * p.y);
        const double s = std::clamp(d * 3.0, 0.0, 1.0) * noise;
        if (s > 0.02) {
          active.emplace_back(x + 1, y + 1, z + 1);  // grid space has a one-voxel margin
          values.push_back(float(s * sigmaMax));
        }
      }
  SparseGrid grid = SparseGrid::fromActiveVoxels(glm::ivec3(-1), glm::ivec3(n + 2), worldFromIndex, active);
  VoxelField sigma(grid, 1);
  for (size_t i = 0; i < active.size(); ++i) sigma.at(grid.slot(active[i])) = values[i];
  return Medium::withConstants(std::move(grid), std::move(sigma), glm::vec3(0.8f), glm::vec3(0.0f));
}

// Render each view of `spec` as it is, then "paint" it: a red colour cast with
// more contrast, plus a glowing logo (the paper's Fig. 1 in miniature).
// `onlyViews`: the views whose targets to write (all when empty).
void paintTargets(const jobs::JobSpec& spec, const Medium& cloud, vk::Context& ctx, const std::vector<size_t>& onlyViews) {
  std::vector<Camera> cams;
  for (const auto& v : spec.views) cams.push_back(jobs::toCamera(v.camera));
  std::vector<volstyle::DirectionalLight> lights = jobs::lightsFor(spec);
  const ColourConfig colour = ColourConfig::fromEnvironment();
  EnvironmentMap env = jobs::environmentFor(spec, colour);
  MarchSettings march{.stepsPerVoxel = spec.render.stepsPerVoxel};
  auto renders = renderViews(ctx, cloud, env, lights, cams, march, spec.lighting.lightDirections);
  Medium dark = cloud;  // same extinction, no scattering or emission: renders T * L_bg
  dark.setConstantAlbedo(glm::vec3(0.0f));
  auto background = renderViews(ctx, dark, env, lights, cams, march, spec.lighting.lightDirections);
  for (size_t i = 0; i < spec.views.size(); ++i) {
    if (!onlyViews.empty() && std::find(onlyViews.begin(), onlyViews.end(), i) == onlyViews.end()) continue;
    ImageRGBA img = renders[i];
    for (int y = 0; y < img.height; ++y)
      for (int x = 0; x < img.width; ++x) {
        float* p = &img.rgba[(size_t(y) * img.width + x) * 4];
        float cover = p[3];  // 1 - transmittance
        const float* b = &background[i].rgba[(size_t(y) * img.width + x) * 4];
        glm::vec3 bg(b[0], b[1], b[2]);  // environment seen through the volume: T * L_bg
        glm::vec3 col(p[0], p[1], p[2]);
        glm::vec3 medium = col - bg;  // the volume's own contribution
        glm::vec3 graded = medium * glm::vec3(1.35f, 0.8f, 0.7f);
        float logo = logoCoverage((x + 0.5) / img.width, (y + 0.5) / img.height, int(i)) * cover;
        graded += logo * glm::vec3(1.2f, 0.55f, 0.1f);
        glm::vec3 out = graded + bg;
        p[0] = out.r;
        p[1] = out.g;
        p[2] = out.b;
        p[3] = 1.0f;  // weight: every pixel counts
      }
    const fs::path& f = spec.views[i].target->file;
    fs::create_directories(f.parent_path());
    // Like a paint-over of a DCC render, the target carries its colour space and camera.
    ImageMetadata meta = colour.exrMetadataFor(colour.sceneLinear(), {{"volstyle:demo", "painted target"}});
    addExrCameraMatrices(meta, cams[i]);
    writeExr(f, img, meta);
    writePng(fs::path(f).replace_extension(".png"), colour.toDisplay(img));
    std::cout << "wrote " << f.string() << " (painted target for view '" << spec.views[i].name << "'"
              << (spec.frame ? fmt::format(", frame {}", *spec.frame) : std::string()) << ")\n";
  }
}

void runSingle(const DemoArgs& a, const jobs::JobSpec& spec) {
  const int n = a.resolution > 0 ? a.resolution : 64;
  Medium cloud = proceduralCloud(n, 9.0, 7);
  cloud.setConstantAlbedo(glm::vec3(spec.medium.albedo[0], spec.medium.albedo[1], spec.medium.albedo[2]));
  fs::create_directories(spec.volume.file.parent_path());
  writeVdb(spec.volume.file, cloud, {.metadata = {{"volstyle_generator", "proceduralCloud"}}});
  std::cout << "wrote " << spec.volume.file.string() << " (" << n << "^3 procedural cloud)\n";
  if (spec.task != jobs::Task::Stylize) return;
  vk::Context ctx(vk::ContextOptions{.deviceSelector = spec.device == "auto" ? "" : spec.device});
  paintTargets(spec, cloud, ctx, {});
}

// A frame job: every frame's VDB; targets with a frame pattern are painted per
// frame, shared ones (a painted look for every frame) once, from the first frame.
void runSequence(const DemoArgs& a, const jobs::JobSpec& spec) {
  const int n = a.resolution > 0 ? a.resolution : 28;
  const std::vector<int> frames = jobs::framesOf(spec);
  std::vector<size_t> perFrame, shared;
  for (size_t i = 0; i < spec.views.size(); ++i)
    if (spec.views[i].target) (jobs::hasFramePattern(spec.views[i].target->file.string()) ? perFrame : shared).push_back(i);
  std::optional<vk::Context> ctx;
  if (spec.task == jobs::Task::Stylize)
    ctx.emplace(vk::ContextOptions{.deviceSelector = spec.device == "auto" ? "" : spec.device});
  for (size_t k = 0; k < frames.size(); ++k) {
    const jobs::JobSpec one = jobs::specForFrame(spec, frames[k]);
    Medium smoke = evolvingSmoke(n, 9.0, frames[k]);
    smoke.setConstantAlbedo(glm::vec3(spec.medium.albedo[0], spec.medium.albedo[1], spec.medium.albedo[2]));
    fs::create_directories(one.volume.file.parent_path());
    writeVdb(one.volume.file, smoke,
             {.metadata = {{"volstyle_generator", "evolvingSmoke"}, {"volstyle_frame", std::to_string(frames[k])}}});
    std::cout << "wrote " << one.volume.file.string() << " (" << n << "^3 smoke, frame " << frames[k] << ")\n";
    if (!ctx) continue;
    if (!perFrame.empty()) paintTargets(one, smoke, *ctx, perFrame);
    if (k == 0 && !shared.empty()) paintTargets(one, smoke, *ctx, shared);
  }
}

void runDemo(const DemoArgs& a) {
  jobs::ParseOptions po;
  po.base = a.base.empty() ? fs::current_path() : fs::path(a.base);
  po.checkFiles = false;  // the files are what we are about to generate
  auto parsed = jobs::parseJobFile(a.job, po);
  if (!parsed.spec) throw std::runtime_error(parsed.report.format());
  if (parsed.spec->frames) runSequence(a, *parsed.spec);
  else runSingle(a, *parsed.spec);
}

}  // namespace

void addDemoCommand(CLI::App& app) {
  auto a = std::make_shared<DemoArgs>();
  auto* d = app.add_subcommand("demo", "Generate the bundled example's data: a procedural cloud and painted targets");
  d->add_option("--job", a->job, "example job whose inputs to generate")->capture_default_str();
  d->add_option("--base", a->base, "base directory for the job's relative paths (default: current directory)");
  d->add_option("--resolution", a->resolution,
                 "voxels per side of the cloud (default 64; 28 per frame of a frame job)");
  d->footer("Then run it:  volstyle run jobs/examples/stylize_cloud.json\n"
            "A frame job (jobs/examples/stylize_smoke_sequence.json) gets a drifting smoke plume, one VDB per\n"
            "frame, and its painted targets: per frame where the target path has a frame pattern, else once.\n"
            "The painted targets add a red cast and a glowing ring logo to two renders of the cloud.");
  d->callback([a] { runDemo(*a); });
}

}  // namespace volstyle::cli
