#include "commands_demo.hpp"

#include "colour/colour_config.hpp"
#include "io/image_io.hpp"
#include "scene/dcc_camera.hpp"
#include "jobs/runner.hpp"
#include "jobs/spec.hpp"
#include "stylize/stylize.hpp"
#include "vk/context.hpp"
#include "volume/generate.hpp"
#include "volume/vdb_io.hpp"

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <cmath>
#include <iostream>

namespace volstyle::cli {
namespace fs = std::filesystem;

namespace {

struct DemoArgs {
  std::string job = "jobs/examples/stylize_cloud.json";
  std::string base;
  int resolution = 64;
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

void runDemo(const DemoArgs& a) {
  jobs::ParseOptions po;
  po.base = a.base.empty() ? fs::current_path() : fs::path(a.base);
  po.checkFiles = false;  // the files are what we are about to generate
  auto parsed = jobs::parseJobFile(a.job, po);
  if (!parsed.spec) throw std::runtime_error(parsed.report.format());
  const jobs::JobSpec& spec = *parsed.spec;

  Medium cloud = proceduralCloud(a.resolution, 9.0, 7);
  cloud.setConstantAlbedo(glm::vec3(spec.medium.albedo[0], spec.medium.albedo[1], spec.medium.albedo[2]));
  fs::create_directories(spec.volume.file.parent_path());
  writeVdb(spec.volume.file, cloud, {.metadata = {{"volstyle_generator", "proceduralCloud"}}});
  std::cout << "wrote " << spec.volume.file.string() << " (" << a.resolution << "^3 procedural cloud)\n";
  if (spec.task != jobs::Task::Stylize) return;

  // Render each view as it is, then "paint" it: a red colour cast with more
  // contrast, plus a glowing logo (the paper's Fig. 1 in miniature).
  std::vector<Camera> cams;
  for (const auto& v : spec.views) cams.push_back(jobs::toCamera(v.camera));
  vk::Context ctx(vk::ContextOptions{.deviceSelector = spec.device == "auto" ? "" : spec.device});
  std::vector<volstyle::DirectionalLight> lights = jobs::lightsFor(spec);
  const ColourConfig colour = ColourConfig::fromEnvironment();
  EnvironmentMap env = jobs::environmentFor(spec, colour);
  MarchSettings march{.stepsPerVoxel = spec.render.stepsPerVoxel};
  auto renders = renderViews(ctx, cloud, env, lights, cams, march, spec.lighting.lightDirections);
  Medium dark = cloud;  // same extinction, no scattering or emission: renders T * L_bg
  dark.setConstantAlbedo(glm::vec3(0.0f));
  auto background = renderViews(ctx, dark, env, lights, cams, march, spec.lighting.lightDirections);
  for (size_t i = 0; i < spec.views.size(); ++i) {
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
    std::cout << "wrote " << f.string() << " (painted target for view '" << spec.views[i].name << "')\n";
  }
}

}  // namespace

void addDemoCommand(CLI::App& app) {
  auto a = std::make_shared<DemoArgs>();
  auto* d = app.add_subcommand("demo", "Generate the bundled example's data: a procedural cloud and painted targets");
  d->add_option("--job", a->job, "example job whose inputs to generate")->capture_default_str();
  d->add_option("--base", a->base, "base directory for the job's relative paths (default: current directory)");
  d->add_option("--resolution", a->resolution, "voxels per side of the cloud")->capture_default_str();
  d->footer("Then run it:  volstyle run jobs/examples/stylize_cloud.json\n"
            "The painted targets add a red cast and a glowing ring logo to two renders of the cloud.");
  d->callback([a] { runDemo(*a); });
}

}  // namespace volstyle::cli
