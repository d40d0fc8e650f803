#include "commands_engine.hpp"

#include "core/errors.hpp"
#include "colour/colour_config.hpp"
#include "io/image_io.hpp"
#include "scene/dcc_camera.hpp"
#include "core/version.hpp"
#include "stylize/stylize.hpp"
#include "scene/camera.hpp"
#include "scene/lighting.hpp"
#include "vk/context.hpp"
#include "vk/device_selection.hpp"
#include "volume/vdb_io.hpp"

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <iostream>

namespace volstyle::cli {

namespace {

struct DevicesArgs {
  bool json = false;
  std::string device = "auto";
  bool allowCpu = false, noCpuFallback = false;
};

// Lists every device, then what a job on this node would run on and why: the
// same policy (vk/device_selection.hpp) over the same list and environment.
void runDevices(const DevicesArgs& a) {
  auto devices = vk::Context::listDevices();
  if (devices.empty())
    std::cout << "no Vulkan devices found (install mesa-vulkan-drivers for lavapipe, or a GPU driver)\n";
  for (const auto& d : devices) {
    std::cout << fmt::format("[{}] {}\n    type: {}  uuid: {}  vendor: 0x{:04x}{}  pci: {}\n    driver: {}  api: {}\n"
                             "    maxStorageBufferRange: {} MiB  maxMemoryAllocationSize: {} MiB  subgroupSize: {}\n"
                             "    usable: {}\n",
                             d.index, d.name, d.type, d.uuid, d.vendorId, d.vendorId == vk::kVendorNvidia ? " (NVIDIA)" : "",
                             d.pciBusId.empty() ? "-" : d.pciBusId, d.driver, d.apiVersion, d.maxStorageBufferRange >> 20,
                             d.maxMemoryAllocationSize >> 20, d.subgroupSize, d.usable ? "yes" : "no");
    for (const auto& r : d.rejectReasons) std::cout << "    rejected: " << r << "\n";
  }
  vk::SelectionRequest req;
  req.selector = a.device;
  req.selectorOrigin = "--device";
  req.allowCpu = !a.noCpuFallback;  // as a job with the default allow_cpu_fallback (true)
  req.farm = vk::FarmEnvironment::fromProcess();
  const auto env = req.farm.describe();
  std::cout << "farm GPU assignment: " << (env.empty() ? std::string("none (no CUDA_VISIBLE_DEVICES, SLURM_STEP_GPUS, "
                                                                     "SLURM_JOB_GPUS or _CONDOR_AssignedGPUs)")
                                                       : fmt::format("{}", fmt::join(env, "  ")))
            << "\n";
  const vk::DeviceChoice c = vk::chooseDevice(devices, req);
  for (const auto& n : c.notes) std::cout << "note: " << n << "\n";
  if (c.ok())
    std::cout << fmt::format("a job with device \"{}\"{} runs on [{}] {}: {}\n", a.device,
                             a.noCpuFallback ? " and no CPU fallback" : "", *c.index, devices[*c.index].name, c.reason);
  else
    std::cout << fmt::format("a job with device \"{}\"{} cannot run here (exit 4): {}\n", a.device,
                             a.noCpuFallback ? " and no CPU fallback" : "", c.failure);
}

struct RenderArgs {
  std::string volume, grid = "density", env, envColourSpace, out = "render.exr", device, up = "y", basis = "trilinear";
  std::string cameraFromExr;
  double densityScale = 1.0, envIntensity = 1.0, envRotation = 0.0, fov = 40.0, stepsPerVoxel = 2.0;
  std::vector<double> position, lookAt{0, 0, 0}, upVec;
  std::vector<int> resolution{512, 512};
  std::vector<float> albedo{0.8f, 0.8f, 0.8f};
  std::vector<float> background{1, 1, 1};
  int lights = 256;
};

void runRender(const RenderArgs& a) {
  Medium medium = readVdb(a.volume, {.densityGrid = a.grid, .densityScale = a.densityScale,
                                     .defaultAlbedo = glm::vec3(a.albedo[0], a.albedo[1], a.albedo[2])});
  for (const auto& w : medium.warnings) spdlog::warn("{}", w);
  UpAxis up = parseUpAxis(a.up);
  const ColourConfig colour = ColourConfig::fromEnvironment();
  if (!colour.notice().empty()) spdlog::warn("{}", colour.notice());
  EnvironmentMap env = EnvironmentMap::constant(glm::vec3(a.background[0], a.background[1], a.background[2]), up);
  if (!a.env.empty()) {
    std::vector<std::string> warnings;
    ImageRGBA map = loadSceneLinearImage(a.env, a.envColourSpace, colour, &warnings);
    for (const auto& w : warnings) spdlog::warn("{}", w);
    env = EnvironmentMap::fromImage(map, float(a.envIntensity), a.envRotation, up);
  }
  glm::dvec3 upVec = a.upVec.size() == 3 ? glm::dvec3(a.upVec[0], a.upVec[1], a.upVec[2])
                                         : (up == UpAxis::Y ? glm::dvec3(0, 1, 0) : glm::dvec3(0, 0, 1));
  glm::dvec3 target(a.lookAt[0], a.lookAt[1], a.lookAt[2]);
  glm::dvec3 eye;
  if (a.position.size() == 3) {
    eye = glm::dvec3(a.position[0], a.position[1], a.position[2]);
  } else {
    // Default: frame the volume's bounding sphere from the front.
    glm::dvec3 lo(medium.grid.worldFromGrid() * glm::dvec4(0, 0, 0, 1));
    glm::dvec3 hi(medium.grid.worldFromGrid() * glm::dvec4(glm::dvec3(medium.grid.dims()), 1));
    target = (lo + hi) * 0.5;
    double radius = glm::length(hi - lo) * 0.5;
    glm::dvec3 front = up == UpAxis::Y ? glm::dvec3(0, 0, 1) : glm::dvec3(0, -1, 0);
    eye = target + front * (radius / std::sin(glm::radians(a.fov * 0.5)));
  }
  Camera cam = a.cameraFromExr.empty() ? Camera::lookAt(eye, target, upVec, a.fov, a.resolution[0], a.resolution[1])
                                       : cameraFromExr(a.cameraFromExr);
  MarchSettings settings{.stepsPerVoxel = a.stepsPerVoxel, .basis = parseBasis(a.basis)};

  vk::Context ctx({.deviceSelector = a.device, .validation = vk::validationRequestedByEnvironment()});
  spdlog::info("device [{}] {} ({})", ctx.selected().index, ctx.selected().name, ctx.selectionReason());
  spdlog::info("in-scatter: {} light directions over {} voxel slots", a.lights, medium.grid.slotCount());
  std::cout << "ALF_PROGRESS 0%" << std::endl;
  ImageRGBA img = renderViews(ctx, medium, env, {}, {cam}, settings, a.lights).front();  // alpha = 1 - T
  std::cout << "ALF_PROGRESS 100%" << std::endl;
  ImageMetadata meta =
      colour.exrMetadataFor(colour.sceneLinear(), {{"volstyle:software", softwareVersion()}, {"volstyle:volume", a.volume}});
  addExrCameraMatrices(meta, cam);  // the render carries its camera (worldToCamera / worldToNDC)
  writeExr(a.out, img, meta);
  spdlog::info("wrote {}", a.out);
}

}  // namespace

void addEngineCommands(CLI::App& app) {
  auto devArgs = std::make_shared<DevicesArgs>();
  auto* dev = app.add_subcommand("devices", "List Vulkan devices, their UUIDs, limits, and whether volstyle can use each")
                  ->fallthrough();
  dev->add_option("--device", devArgs->device,
                  "Show what a job with this device selector would use: auto, an index, a UUID (GPU-...) or a name "
                  "substring")
      ->capture_default_str();
  dev->add_flag("--no-cpu-fallback", devArgs->noCpuFallback, "Show the choice without CPU fallback");
  dev->footer("A device is usable when it offers Vulkan 1.2, shaderInt64, bufferDeviceAddress and\n"
              "shaderBufferFloat32AtomicAdd. Selection: an explicit --device / job \"device\" (index as listed here,\n"
              "UUID or GPU-UUID as nvidia-smi prints it, or a name substring), else the farm's assignment\n"
              "(CUDA_VISIBLE_DEVICES, SLURM_STEP_GPUS, SLURM_JOB_GPUS, _CONDOR_AssignedGPUs; CUDA indices count\n"
              "NVIDIA devices in PCI bus order), else auto (discrete, integrated, then CPU). A CPU device\n"
              "(lavapipe) is used as a fallback only when allowed. The last line says which device and why.");
  dev->callback([devArgs] { runDevices(*devArgs); });

  auto a = std::make_shared<RenderArgs>();
  auto* r = app.add_subcommand("render", "Render a VDB fog volume under an environment map to a linear float EXR");
  r->add_option("volume", a->volume, "OpenVDB file")->required();
  r->add_option("-o,--out", a->out,
                "output EXR (RGBA in the OCIO config's scene_linear, alpha = 1 - transmittance, with its camera as "
                "worldToCamera/worldToNDC)");
  r->add_option("--grid", a->grid, "density grid name")->capture_default_str();
  r->add_option("--density-scale", a->densityScale, "sigma_t = density * scale (world units^-1)")->capture_default_str();
  r->add_option("--albedo", a->albedo, "constant single-scattering albedo R G B")->expected(3)->capture_default_str();
  r->add_option("--env", a->env, "lat-long HDR/EXR environment map (default: constant --background)");
  r->add_option("--env-colorspace", a->envColourSpace,
                "colour space of the map in the OCIO config (default: the file's declaration, else by sample type)");
  r->add_option("--background", a->background, "constant environment radiance R G B")->expected(3);
  r->add_option("--env-intensity", a->envIntensity, "environment multiplier")->capture_default_str();
  r->add_option("--env-rotation", a->envRotation, "environment rotation about the up axis, degrees")->capture_default_str();
  r->add_option("--up", a->up, "world up axis: y (Houdini, USD) or z (Blender)")->check(CLI::IsMember({"y", "z"}))->capture_default_str();
  r->add_option("--position", a->position, "camera position X Y Z (default: frame the volume)")->expected(3);
  r->add_option("--look-at", a->lookAt, "camera target X Y Z")->expected(3);
  r->add_option("--camera-up", a->upVec, "camera up vector X Y Z (default: the world up axis)")->expected(3);
  r->add_option("--camera-from-exr", a->cameraFromExr,
                "take camera, lens and resolution from an EXR's worldToCamera/worldToNDC (overrides the others)");
  r->add_option("--fov", a->fov, "vertical field of view, degrees")->capture_default_str();
  r->add_option("--resolution", a->resolution, "W H")->expected(2)->capture_default_str();
  r->add_option("--steps-per-voxel", a->stepsPerVoxel, "ray-march samples per voxel length")->capture_default_str();
  r->add_option("--basis", a->basis, "trilinear or box")->check(CLI::IsMember({"trilinear", "box"}))->capture_default_str();
  r->add_option("--lights", a->lights, "light directions for the in-scatter field")->capture_default_str();
  r->add_option("--device", a->device, "Vulkan device: index, UUID or name substring (default auto)");
  r->footer("Single scattering, isotropic phase. Camera looks down -Z with +Y up; one ray per pixel centre.\n"
            "Colour: $OCIO when set, else volstyle's built-in config (volstyle colour --print-config prints it).\n"
            "Progress: ALF_PROGRESS n% lines on stdout; logs on stderr.");
  r->callback([a] { runRender(*a); });
}

}  // namespace volstyle::cli
