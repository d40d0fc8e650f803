// The acceptance check, on the device (lavapipe in CI): render a volume,
// write the render as EXR with worldToCamera / worldToNDC, read the camera back
// from the header alone, render again: the two renders agree to float rounding.
#include "../engine/device_fixture.hpp"

#include "io/image_io.hpp"
#include "scene/dcc_camera.hpp"
#include "stylize/stylize.hpp"
#include "volume/generate.hpp"

#include <filesystem>
#include <random>

namespace volstyle::test {
namespace {
namespace fs = std::filesystem;

double maxAbsDifference(const ImageRGBA& a, const ImageRGBA& b) {
  EXPECT_EQ(a.rgba.size(), b.rgba.size());
  double d = 0;
  for (size_t i = 0; i < std::min(a.rgba.size(), b.rgba.size()); ++i)
    d = std::max(d, double(std::abs(a.rgba[i] - b.rgba[i])));
  return d;
}

double maxAbsValue(const ImageRGBA& a) {
  double m = 0;
  for (float v : a.rgba) m = std::max(m, double(std::abs(v)));
  return m;
}

class ExrRoundTrip : public DeviceTest {};

TEST_F(ExrRoundTrip, CameraFromTheHeaderReproducesTheRender) {
  Medium cloud = proceduralCloud(32, 6.0, 7);
  EnvironmentMap env = EnvironmentMap::constant({0.6f, 0.7f, 1.0f});
  std::vector<DirectionalLight> sun = {{glm::normalize(glm::dvec3(0.4, 1.0, 0.3)), {3.0, 2.8, 2.5}}};
  MarchSettings march;
  // Y-up and Z-up cameras, non-square images, one looking from below.
  std::vector<Camera> cams = {Camera::lookAt({0.4, 0.5, 3.0}, {0, 0, 0}, {0, 1, 0}, 38.0, 96, 64),
                              Camera::lookAt({2.6, -1.5, 1.2}, {0.1, 0, 0}, {0, 0, 1}, 45.0, 57, 83),
                              Camera::lookAt({-0.8, -2.9, 0.9}, {0, 0.1, 0}, {0, 1, 0}, 50.0, 72, 72)};
  auto originals = renderViews(context(), cloud, env, sun, cams, march, 64, 1);

  fs::path dir = fs::temp_directory_path() / ("volstyle_test_scene_rt_" + std::to_string(std::random_device{}()));
  fs::create_directories(dir);
  std::vector<Camera> fromHeaders;
  for (size_t v = 0; v < cams.size(); ++v) {
    ImageMetadata md;
    md.colourSpace = "lin_rec709";
    addExrCameraMatrices(md, cams[v]);
    fs::path file = dir / ("view" + std::to_string(v) + ".exr");
    writeExr(file, originals[v], md);
    fromHeaders.push_back(cameraFromExr(file));
    // The pixels went through the file unchanged (float EXR, lossless zip).
    EXPECT_EQ(maxAbsDifference(readImage(file), originals[v]), 0.0);
  }
  auto rerendered = renderViews(context(), cloud, env, sun, fromHeaders, march, 64, 1);

  // A control that must fail the same bound: the camera nudged by 0.05 degrees of fov.
  std::vector<Camera> nudged = fromHeaders;
  for (auto& c : nudged) c.fovYDegrees += 0.05;
  auto control = renderViews(context(), cloud, env, sun, nudged, march, 64, 1);

  for (size_t v = 0; v < cams.size(); ++v) {
    double peak = maxAbsValue(originals[v]);
    double diff = maxAbsDifference(originals[v], rerendered[v]);
    double controlDiff = maxAbsDifference(originals[v], control[v]);
    std::cout << "view " << v << " (" << cams[v].width << "x" << cams[v].height << "): peak value " << peak
              << ", max |render - re-render from EXR camera| = " << diff << " (" << diff / peak
              << " of peak); control with fov +0.05 deg: " << controlDiff << "\n";
    // Float tolerance: the device marches in float32; the header camera differs from
    // the original by float rounding of the matrices (~1e-7 relative), which moves
    // sample positions by ~1e-7 of the grid and changes values by a few ulps of the
    // accumulated radiance.
    EXPECT_LE(diff, 1e-5 * peak);
    EXPECT_GT(controlDiff, 1e-5 * peak) << "the control must fail the same bound";
  }
  fs::remove_all(dir);
}

}  // namespace
}  // namespace volstyle::test
