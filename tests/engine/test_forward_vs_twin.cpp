// Device forward operator and in-scatter field against the double-precision twin.
#include "device_fixture.hpp"

#include "operators/cpu_twin.hpp"
#include "operators/device_scene.hpp"
#include "operators/ray_operator.hpp"
#include "volume/generate.hpp"
#include "volume/vdb_io.hpp"

namespace volstyle::test {
namespace {

std::vector<double> toDouble(std::span<const float> v) { return {v.begin(), v.end()}; }

struct SceneSetup {
  Medium medium;
  EnvironmentMap env;
  std::vector<Camera> views;
};

std::vector<Camera> framingCameras(const Medium& m, int count, int res) {
  glm::dvec3 lo(m.grid.worldFromGrid() * glm::dvec4(0, 0, 0, 1));
  glm::dvec3 hi(m.grid.worldFromGrid() * glm::dvec4(glm::dvec3(m.grid.dims()), 1));
  glm::dvec3 c = (lo + hi) * 0.5;
  double r = glm::length(hi - lo) * 0.5;
  return ringCameras(c, r * 2.2, 20.0, count, {0, 1, 0}, 45.0, res, res, 10.0);
}

// Device vs twin agreement of a full render.
//  - Trilinear basis (the default): relative RMS <= 1e-4, as the issue requires.
//  - Box basis: the nearest-voxel lookup is discontinuous, so a float-vs-double
//    difference of ~1e-6 voxel in a sample position flips the voxel it reads
//    whenever the sample sits that close to a voxel boundary. Those flips are rare
//    but large, so the RMS says little; instead: no more than 3% of values may
//    differ by > 1e-3 relative (measured: 1.9% on the real smoke, 0.8% on the
//    generated cloud) and the median relative error must stay at float round-off
//    level, <= 2e-5 (measured: 9e-6 on the real smoke after ~300 float steps).
//    Exact traversal (issue 7) removes the discontinuity.
void compareRender(SceneSetup& s, MarchSettings settings, int lights) {
  DeviceScene scene(context(), s.medium, s.env);
  auto dirs = sampleLightDirections(s.env, {}, lights, 11);
  scene.computeInscatter(dirs, settings);
  RayOperator op(scene, s.views, settings);
  vk::DeviceBuffer pixels(context(), op.residualSize() * 4, "pixels");
  op.render(pixels);

  CpuTwin twin(s.medium, s.env, s.views, settings);
  auto lsDevice = scene.downloadInscatter();
  twin.setInscatter(toDouble(lsDevice));  // compare the march alone here; in-scatter separately
  auto ref = twin.render();
  double err = relativeRms(ref, toDouble(pixels.view<const float>()));
  auto dev = toDouble(pixels.view<const float>());
  size_t big = 0;
  double maxAbs = 0;
  for (size_t i = 0; i < ref.size(); ++i) {
    double d = std::abs(dev[i] - ref[i]);
    if (d > 1e-3 * std::abs(ref[i]) + 1e-6) ++big;
    maxAbs = std::max(maxAbs, d);
  }
  std::cout << "forward render: relative RMS device vs twin = " << err << " (" << big << " of " << ref.size()
            << " values off by > 1e-3 relative, max abs " << maxAbs << ")\n";
  if (settings.basis == Basis::Trilinear) {
    EXPECT_LE(err, 1e-4);
  } else {
    std::vector<double> rel;
    for (size_t i = 0; i < ref.size(); ++i) rel.push_back(std::abs(dev[i] - ref[i]) / (std::abs(ref[i]) + 1e-6));
    std::nth_element(rel.begin(), rel.begin() + rel.size() / 2, rel.end());
    std::cout << "  box basis: fraction off " << double(big) / ref.size() << ", median relative error "
              << rel[rel.size() / 2] << "\n";
    EXPECT_LE(double(big) / ref.size(), 0.03);
    EXPECT_LE(rel[rel.size() / 2], 2e-5);
  }
}

TEST_F(DeviceTest, ForwardMatchesTwinOnRealSmoke) {
  VOLSTYLE_REQUIRE_TEST_DATA(vdb, "usd_smoke_000003.vdb");
  VOLSTYLE_REQUIRE_TEST_DATA(hdr, "rooftop_small.hdr");
  SceneSetup s{readVdb(vdb, {.densityScale = 4.0}), EnvironmentMap::load(hdr, 1.0f, 30.0, UpAxis::Z), {}};
  s.views = framingCameras(s.medium, 2, 48);
  compareRender(s, {}, 64);
  compareRender(s, {.stepsPerVoxel = 1.0, .basis = Basis::Box}, 64);
}

TEST_F(DeviceTest, ForwardMatchesTwinOnGeneratedCloud) {
  SceneSetup s{proceduralCloud(32, 6.0), EnvironmentMap::constant({0.6f, 0.7f, 1.0f}), {}};
  s.medium.setConstantEmission({0.05f, 0.02f, 0.0f});
  s.views = framingCameras(s.medium, 3, 40);
  compareRender(s, {}, 32);
  compareRender(s, {.stepsPerVoxel = 1.0, .basis = Basis::Box}, 32);
}

TEST_F(DeviceTest, InscatterMatchesTwin) {
  Medium m = proceduralCloud(24, 5.0);
  std::vector<glm::vec3> px(32 * 16);
  for (size_t i = 0; i < px.size(); ++i) px[i] = glm::vec3(0.2f + 0.01f * (i % 32), 0.5f, 1.0f - 0.03f * (i / 32));
  EnvironmentMap env = EnvironmentMap::fromPixels(32, 16, px, 1.5f, 0.0, UpAxis::Y);
  auto dirs = sampleLightDirections(env, {{{1, 1, 0}, {2, 2, 2}}}, 24, 5);
  MarchSettings settings;
  DeviceScene scene(context(), m, env);
  scene.computeInscatter(dirs, settings);
  CpuTwin twin(m, env, {}, settings);
  auto ref = twin.computeInscatter(dirs);
  double err = relativeRms(ref, toDouble(scene.downloadInscatter()));
  std::cout << "in-scatter: relative RMS device vs twin = " << err << "\n";
  EXPECT_LE(err, 1e-5);
}

// Shadow rays on their own, coarser step (MarchSettings::shadowStepsPerVoxel,
// chosen by render.auto): the device field still matches the twin's at that
// step, and the step is really used (the field differs from the camera-step one
// by more than the device/twin gap).
TEST_F(DeviceTest, InscatterWithCoarserShadowStepsMatchesTwin) {
  Medium m = proceduralCloud(24, 5.0);
  const EnvironmentMap env = EnvironmentMap::constant({0.6f, 0.7f, 1.0f});
  auto dirs = sampleLightDirections(env, {{{1, 1, 0}, {2, 2, 2}}}, 24, 5);
  MarchSettings settings;  // camera rays: 2 steps per voxel
  settings.shadowStepsPerVoxel = 0.5;
  DeviceScene scene(context(), m, env);
  scene.computeInscatter(dirs, settings);
  CpuTwin twin(m, env, {}, settings);
  const auto ref = twin.computeInscatter(dirs);
  const double err = relativeRms(ref, toDouble(scene.downloadInscatter()));
  CpuTwin atCameraStep(m, env, {}, MarchSettings{});
  const double stepEffect = relativeRms(atCameraStep.computeInscatter(dirs), ref);
  std::cout << "in-scatter, shadow rays at 0.5 steps per voxel: relative RMS device vs twin = " << err
            << "; vs the field at the camera's 2 steps per voxel: " << stepEffect << "\n";
  EXPECT_LE(err, 1e-5);
  EXPECT_GT(stepEffect, 10 * err);
}

}  // namespace
}  // namespace volstyle::test
