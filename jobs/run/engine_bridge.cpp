#include "jobs/run/engine_bridge.hpp"

#include "core/errors.hpp"
#include "io/image_preflight.hpp"
#include "scene/dcc_camera.hpp"
#include "volume/vdb_preflight.hpp"

#include <OpenImageIO/imageio.h>
#include <fmt/format.h>
#include <openvdb/io/File.h>
#include <openvdb/openvdb.h>

#include <algorithm>
#include <cmath>
#include <memory>

namespace volstyle::jobs {
namespace fs = std::filesystem;

namespace {

glm::dmat4 toGlm(const Mat4& rowMajor) {
  glm::dmat4 g;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) g[c][r] = rowMajor[r * 4 + c];
  return g;
}

Mat4 toRowMajor(const glm::dmat4& g) {
  Mat4 m;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) m[r * 4 + c] = g[c][r];
  return m;
}

}  // namespace

volstyle::UpAxis upAxisOf(const JobSpec& spec) {
  return spec.volume.upAxis == jobs::UpAxis::Y ? volstyle::UpAxis::Y : volstyle::UpAxis::Z;
}

Camera toCamera(const CameraSpec& c) {
  if (c.form == CameraSpec::Form::FromExr) return cameraFromExr(c.exrFile);
  const glm::dmat4 worldFromCamera = toGlm(c.worldFromCamera());
  if (c.filmback)
    return Camera::fromFilmback(worldFromCamera, c.filmback->focalLength, c.filmback->horizontalAperture,
                                c.filmback->verticalAperture, c.width, c.height);
  return Camera::fromMatrix(worldFromCamera, c.fovYDeg, c.width, c.height);
}

std::string colourSpaceIn(const ColourConfig& config, const std::string& specName) {
  if (specName.empty()) return {};  // the loader decides: the file's declaration, else by sample type
  if (specName == "scene_linear") return config.sceneLinear();
  if (specName == "srgb_texture") return config.srgbTexture();
  return config.resolve(specName);
}

EnvironmentMap environmentFor(const JobSpec& spec, const ColourConfig& config, std::vector<std::string>* warnings) {
  const volstyle::UpAxis up = upAxisOf(spec);
  if (!spec.lighting.environment) {
    const auto& c = spec.lighting.constantRadiance;
    return EnvironmentMap::constant(glm::vec3(c[0], c[1], c[2]), up);
  }
  const EnvironmentSpec& e = *spec.lighting.environment;
  ImageRGBA img = loadSceneLinearImage(e.file, colourSpaceIn(config, e.colorspace), config, warnings);
  if (img.width < 2 || img.height < 1)
    throw InputError(e.file, fmt::format("environment map must be a lat-long image, got {}x{}", img.width, img.height));
  size_t negative = 0;
  EnvironmentMap map = EnvironmentMap::fromImage(img, float(e.intensity), e.rotationDeg, up, &negative);
  if (negative > 0 && warnings)
    warnings->push_back(fmt::format("environment {}: {} texels had negative components after conversion to {}; "
                                    "clamped to 0",
                                    e.file.string(), negative, config.sceneLinear()));
  return map;
}

std::vector<volstyle::DirectionalLight> lightsFor(const JobSpec& spec) {
  std::vector<volstyle::DirectionalLight> lights;
  for (const auto& l : spec.lighting.directional)
    lights.push_back({glm::dvec3(l.direction[0], l.direction[1], l.direction[2]),
                      glm::dvec3(l.irradiance[0], l.irradiance[1], l.irradiance[2])});
  return lights;
}

MarchSettings marchSettingsFor(const RenderSettings& r) {
  return {.stepsPerVoxel = r.stepsPerVoxel,
          .basis = r.basis == jobs::Basis::Box ? volstyle::Basis::Box : volstyle::Basis::Trilinear,
          .traversal = r.traversal == jobs::Traversal::Exact ? volstyle::Traversal::Exact : volstyle::Traversal::March,
          .minTransmittance = r.earlyTerminationTransmittance};
}

VdbReadOptions vdbReadOptionsFor(const JobSpec& spec) {
  VdbReadOptions o;
  o.densityGrid = spec.volume.densityGrid;
  o.densityScale = spec.volume.densityScale;
  o.albedoGrid = spec.volume.albedoGrid;
  o.emissionGrid = spec.volume.emissionGrid;
  o.refractiveIndexGrid = spec.volume.refractiveIndexGrid;
  o.anisotropyGrid = spec.volume.anisotropyGrid;
  o.defaultAlbedo = glm::vec3(spec.medium.albedo[0], spec.medium.albedo[1], spec.medium.albedo[2]);
  o.defaultEmission = glm::vec3(spec.medium.emission[0], spec.medium.emission[1], spec.medium.emission[2]);
  return o;
}

SemanticHooks engineHooks() {
  SemanticHooks h;
  h.imageSize = [](const fs::path& f) -> std::optional<std::pair<int, int>> {
    // The preflight first: OIIO's open reads the header, where OpenEXR would
    // allocate what a corrupt attribute claims (image_preflight.hpp).
    try {
      preflightImageFile(f);
    } catch (const InputError&) {
      return std::nullopt;  // reported, with what is wrong, when the job loads it
    }
    auto in = OIIO::ImageInput::open(f.string());
    if (!in) return std::nullopt;  // unreadable: reported when the job loads it
    return std::make_pair(in->spec().width, in->spec().height);
  };
  h.volumeBounds = [](const VolumeSpec& v) -> std::optional<Bounds3> {
    try {
      openvdb::initialize();
      preflightVdbFile(v.file);  // OpenVDB reads the descriptors and this grid's metadata below
      openvdb::io::File file(v.file.string());
      file.open(false);
      auto grid = file.readGridMetadata(v.densityGrid);
      auto lo = grid->metaValue<openvdb::Vec3i>("file_bbox_min");
      auto hi = grid->metaValue<openvdb::Vec3i>("file_bbox_max");
      openvdb::BBoxd world =
          grid->transform().indexToWorld(openvdb::CoordBBox(openvdb::Coord(lo), openvdb::Coord(hi)));
      return Bounds3{{world.min().x(), world.min().y(), world.min().z()}, {world.max().x(), world.max().y(), world.max().z()}};
    } catch (const std::exception&) {
      return std::nullopt;  // no such grid, no bbox metadata, corrupt: the run reports it precisely
    }
  };
  h.exrCamera = [](const fs::path& f) -> ExrCameraResult {
    try {
      const Camera cam = cameraFromExr(f);
      CameraSpec c;
      c.form = CameraSpec::Form::Matrix;
      c.cameraToWorld = toRowMajor(cam.worldFromCamera);
      c.fovYDeg = cam.fovYDegrees;
      c.width = cam.width;
      c.height = cam.height;
      return {c, ""};
    } catch (const InputError& e) {
      return {std::nullopt, e.problem()};
    }
  };
  // The names are read from the active config once, when first asked, not per image input.
  auto names = std::make_shared<std::optional<std::vector<std::string>>>();
  h.colourSpaceNames = [names]() -> std::vector<std::string> {
    if (names->has_value()) return **names;
    try {
      std::vector<std::string> accepted = ColourConfig::fromEnvironment().acceptedNames();
      for (const char* abstract : {"scene_linear", "srgb_texture"})
        if (std::find(accepted.begin(), accepted.end(), abstract) == accepted.end()) accepted.push_back(abstract);
      *names = accepted;
    } catch (const std::exception&) {
      *names = knownColorSpaces();  // a broken $OCIO is reported when the job runs
    }
    return **names;
  };
  return h;
}

}  // namespace volstyle::jobs
