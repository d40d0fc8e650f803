// Analytic answers: transmittance of a homogeneous box, an emissive slab, a
// constant environment, the environment-map orientation, in-scatter convergence.
#include "device_fixture.hpp"

#include "operators/cpu_twin.hpp"
#include "operators/device_scene.hpp"
#include "operators/ray_operator.hpp"
#include "volume/generate.hpp"

#include <cmath>
#include <numbers>

namespace volstyle::test {
namespace {

// One pixel whose centre ray looks from `eye` through `target` exactly.
Camera pinpoint(glm::dvec3 eye, glm::dvec3 target, glm::dvec3 up = {0, 1, 0}) {
  return Camera::lookAt(eye, target, up, 1.0, 1, 1);
}

std::vector<double> deviceRender(const Medium& m, const EnvironmentMap& env, const std::vector<Camera>& views,
                                 MarchSettings s, int lights = 0) {
  DeviceScene scene(context(), m, env);
  if (lights > 0) scene.computeInscatter(sampleLightDirections(env, {}, lights, 1), s);
  RayOperator op(scene, views, s);
  vk::DeviceBuffer px(context(), op.residualSize() * 4, "px");
  op.render(px);
  auto v = px.view<const float>();
  return {v.begin(), v.end()};
}

TEST_F(DeviceTest, HomogeneousBoxTransmittance) {
  const int n = 16;
  const double voxel = 0.05, sigma = 1.25;  // optical depth sigma * n * voxel = 1
  Medium m = homogeneousBox(n, sigma, voxel);
  m.setConstantAlbedo(glm::vec3(0.0f));
  EnvironmentMap env = EnvironmentMap::constant(glm::vec3(1.0f));
  std::vector<Camera> cams = {pinpoint({0, 0, 3}, {0, 0, 0})};
  const double expected = std::exp(-sigma * n * voxel);
  for (double spv : {4.0, 16.0, 64.0}) {
    MarchSettings s{.stepsPerVoxel = spv};
    CpuTwin twin(m, env, cams, s);
    double tTwin = twin.render()[3];
    double tDev = deviceRender(m, env, cams, s)[3];
    std::cout << "steps/voxel " << spv << ": T twin " << tTwin << " device " << tDev << " exact " << expected
              << " rel.err twin " << std::abs(tTwin - expected) / expected << " device "
              << std::abs(tDev - expected) / expected << "\n";
    if (spv == 64.0) {
      EXPECT_LE(std::abs(tTwin - expected) / expected, 1e-5);
      EXPECT_LE(std::abs(tDev - expected) / expected, 1e-5);
    }
  }
}

TEST_F(DeviceTest, EmissiveSlab) {
  const int n = 12;
  const double voxel = 0.1, sigma = 0.9;
  Medium m = homogeneousBox(n, sigma, voxel);
  m.setConstantAlbedo(glm::vec3(0.0f));
  const glm::vec3 le(2.0f, 1.0f, 0.5f);
  m.setConstantEmission(le);
  EnvironmentMap env = EnvironmentMap::constant(glm::vec3(0.0f));
  std::vector<Camera> cams = {pinpoint({0, 0, 4}, {0, 0, 0})};
  MarchSettings s{.stepsPerVoxel = 64.0};
  const double T = std::exp(-sigma * n * voxel);
  CpuTwin twin(m, env, cams, s);
  auto rt = twin.render();
  auto rd = deviceRender(m, env, cams, s);
  for (int c = 0; c < 3; ++c) {
    double expected = le[c] * (1.0 - T);
    EXPECT_LE(std::abs(rt[c] - expected) / expected, 1e-5) << "channel " << c;
    EXPECT_LE(std::abs(rd[c] - expected) / expected, 1e-5) << "channel " << c;
  }
}

TEST_F(DeviceTest, ConstantEnvironmentWithoutVolume) {
  Medium m = homogeneousBox(8, 0.0, 0.1);  // stored voxels, no extinction
  const glm::vec3 c(0.3f, 0.6f, 0.9f);
  EnvironmentMap env = EnvironmentMap::constant(c);
  auto cams = ringCameras({0, 0, 0}, 2.0, 30.0, 3, {0, 1, 0}, 50.0, 8, 6);
  auto rd = deviceRender(m, env, cams, {}, 8);
  auto rt = CpuTwin(m, env, cams, {}).render();
  for (size_t i = 0; i < rd.size(); i += 4)
    for (int k = 0; k < 3; ++k) {
      EXPECT_FLOAT_EQ(float(rd[i + k]), c[k]);
      EXPECT_DOUBLE_EQ(rt[i + k], double(c[k]));
    }
}

// The documented convention: map frame Z up, image centre = +X,
// s = 0.5 - atan2(y, x) / 2pi, t = acos(z) / pi.
TEST_F(DeviceTest, EnvironmentOrientationAtSixAxes) {
  const int w = 256, h = 128;
  const double pi = std::numbers::pi;
  std::vector<glm::vec3> px(size_t(w) * h);
  // A colour code continuous across the horizontal wrap: (cos 2pi s, t, sin 2pi s).
  auto code = [&](double s, double t) {
    return glm::dvec3(0.5 + 0.5 * std::cos(2 * pi * s), t, 0.5 + 0.5 * std::sin(2 * pi * s));
  };
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) px[size_t(y) * w + x] = glm::vec3(code((x + 0.5) / w, (y + 0.5) / h));
  Medium m = homogeneousBox(8, 0.0, 0.01);
  struct Axis {
    glm::dvec3 world;
    double s, t;  // expected map coordinates
  };
  for (UpAxis up : {UpAxis::Z, UpAxis::Y}) {
    EnvironmentMap env = EnvironmentMap::fromPixels(w, h, px, 1.0f, 0.0, up);
    // Z-up: world = map frame. Y-up: map = (x, -z, y).
    std::vector<Axis> axes = up == UpAxis::Z
                                 ? std::vector<Axis>{{{1, 0, 0}, 0.5, 0.5},  {{-1, 0, 0}, 0.0, 0.5}, {{0, 1, 0}, 0.25, 0.5},
                                                     {{0, -1, 0}, 0.75, 0.5}, {{0, 0, 1}, 0.5, 0.0}, {{0, 0, -1}, 0.5, 1.0}}
                                 : std::vector<Axis>{{{1, 0, 0}, 0.5, 0.5},   {{-1, 0, 0}, 0.0, 0.5}, {{0, 0, -1}, 0.25, 0.5},
                                                     {{0, 0, 1}, 0.75, 0.5},  {{0, 1, 0}, 0.5, 0.0},  {{0, -1, 0}, 0.5, 1.0}};
    for (const auto& a : axes) {
      glm::dvec3 upHint = std::abs(a.world.y) > 0.5 ? glm::dvec3(0, 0, 1) : glm::dvec3(0, 1, 0);
      // Camera outside the (transparent) volume's box, looking along the axis.
      Camera cam = pinpoint(a.world * 5.0, a.world * 6.0, upHint);
      glm::dvec3 expected = code(a.s, a.t);
      if (a.t == 0.0 || a.t == 1.0) expected = glm::dvec3(0.5, a.t == 0.0 ? 0.5 / h : 1.0 - 0.5 / h, 0.5);  // pole: azimuth-averaged row
      glm::dvec3 twin = env.radiance(a.world);
      auto dev = deviceRender(m, env, {cam}, {});
      for (int c = 0; c < 3; ++c) {
        if ((a.t == 0.0 || a.t == 1.0) && c != 1) continue;  // the pole has no azimuth
        EXPECT_NEAR(twin[c], expected[c], 2e-3) << "twin axis " << a.world.x << a.world.y << a.world.z << " c" << c;
        EXPECT_NEAR(dev[c], expected[c], 2e-3) << "device axis " << a.world.x << a.world.y << a.world.z << " c" << c;
      }
    }
  }
}

TEST_F(DeviceTest, InscatterConvergesWithLightDirections) {
  Medium m = proceduralCloud(16, 5.0, 4);
  std::vector<glm::vec3> px(64 * 32);
  for (int y = 0; y < 32; ++y)
    for (int x = 0; x < 64; ++x)
      px[y * 64 + x] = glm::vec3(0.2f) + (y < 12 ? glm::vec3(1.0f, 0.9f, 0.7f) * float(1 + 4 * (x > 40 && x < 48)) : glm::vec3(0.1f));
  EnvironmentMap env = EnvironmentMap::fromPixels(64, 32, px, 1.0f, 0.0, UpAxis::Y);
  MarchSettings s;
  DeviceScene scene(context(), m, env);
  scene.computeInscatter(sampleLightDirections(env, {}, 8192, 99), s);
  auto ref = scene.downloadInscatter();
  std::vector<double> refD(ref.begin(), ref.end());
  std::vector<double> errs;
  std::cout << "in-scatter convergence (relative RMS vs 8192 directions):\n";
  for (int n : {4, 16, 64, 256, 1024}) {
    scene.computeInscatter(sampleLightDirections(env, {}, n, 1234 + n), s);
    auto ls = scene.downloadInscatter();
    double e = relativeRms(refD, std::vector<double>(ls.begin(), ls.end()));
    errs.push_back(e);
    std::cout << "  directions " << n << "  error " << e << "\n";
  }
  for (size_t i = 1; i < errs.size(); ++i) EXPECT_LT(errs[i], errs[i - 1]) << "error must fall as directions grow";
  // At least the Monte Carlo rate N^-1/2 over the sweep (256x more directions).
  EXPECT_LT(errs.back(), errs.front() / 16.0 * 1.5);
}

}  // namespace
}  // namespace volstyle::test
