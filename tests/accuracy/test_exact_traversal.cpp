// Exact traversal (Amanatides-Woo, issue 7 item 1) on the device and in the twin:
//  - Wᵀ is the exact transpose of W (dot-product test) for every linearisation and
//    both bases, fast and naive device paths;
//  - the device render and in-scatter match the double-precision twin. With exact
//    traversal the box basis has no sample near a voxel face (one sample per voxel
//    segment, at its midpoint), so unlike the march (tests/engine/
//    test_forward_vs_twin.cpp) it is held to the same 1e-4 relative RMS as trilinear.
#include "device_fixture.hpp"
#include "dot_product_check.hpp"

#include "operators/cpu_twin.hpp"
#include "operators/device_scene.hpp"
#include "operators/ray_operator.hpp"
#include "volume/generate.hpp"
#include "volume/vdb_io.hpp"

#include <cmath>
#include <iostream>

namespace volstyle::test {
namespace {

std::vector<double> toDouble(std::span<const float> v) { return {v.begin(), v.end()}; }

struct ExactCase {
  Linearisation lin;
  Basis basis;
  bool naive;
};

class ExactDotProduct : public DeviceTest, public ::testing::WithParamInterface<ExactCase> {};

TEST_P(ExactDotProduct, AdjointIsExactTranspose) {
  const auto [lin, basis, naive] = GetParam();
  const MarchSettings settings{.stepsPerVoxel = 1.5, .basis = basis, .traversal = Traversal::Exact, .naive = naive};
  const DotProductErrors e = checkDotProduct(standardDotProductScene(), settings, lin);
  EXPECT_GT(e.scale, 0.0);
  EXPECT_LE(e.twin, 1e-12);
  EXPECT_LE(e.device, 1e-5);
  EXPECT_LE(e.wDeviceVsTwin, 1e-4);
}

std::vector<ExactCase> exactCases() {
  std::vector<ExactCase> c;
  for (auto l : {Linearisation::Emission, Linearisation::Albedo, Linearisation::Joint, Linearisation::Extinction})
    for (auto b : {Basis::Trilinear, Basis::Box}) c.push_back({l, b, false});
  c.push_back({Linearisation::Joint, Basis::Trilinear, true});
  c.push_back({Linearisation::Joint, Basis::Box, true});
  return c;
}

INSTANTIATE_TEST_SUITE_P(Exact, ExactDotProduct, ::testing::ValuesIn(exactCases()), [](const auto& info) {
  return caseName(info.param.lin, info.param.basis) + (info.param.naive ? "_naive" : "");
});

std::vector<Camera> framingCameras(const Medium& m, int count, int res) {
  glm::dvec3 lo(m.grid.worldFromGrid() * glm::dvec4(0, 0, 0, 1));
  glm::dvec3 hi(m.grid.worldFromGrid() * glm::dvec4(glm::dvec3(m.grid.dims()), 1));
  double r = glm::length(hi - lo) * 0.5;
  return ringCameras((lo + hi) * 0.5, r * 2.2, 20.0, count, {0, 1, 0}, 45.0, res, res, 10.0);
}

// Device render and in-scatter with exact traversal against the twin.
// checkInscatter = false skips the twin's in-scatter (the slow part on a real volume).
void compareExact(const Medium& m, const EnvironmentMap& env, const std::vector<Camera>& views, Basis basis,
                  bool checkInscatter = true) {
  MarchSettings settings{.stepsPerVoxel = 1.0, .basis = basis, .traversal = Traversal::Exact};
  auto dirs = sampleLightDirections(env, {{{1, 1, 0}, {2, 2, 2}}}, 24, 5);
  DeviceScene scene(context(), m, env);
  scene.computeInscatter(dirs, settings);
  CpuTwin twin(m, env, views, settings);
  double lsErr = checkInscatter ? relativeRms(twin.computeInscatter(dirs), toDouble(scene.downloadInscatter())) : 0.0;

  RayOperator op(scene, views, settings);
  vk::DeviceBuffer pixels(context(), op.residualSize() * 4, "pixels");
  op.render(pixels);
  twin.setInscatter(toDouble(scene.downloadInscatter()));  // the march alone
  double err = relativeRms(twin.render(), toDouble(pixels.view<const float>()));
  std::cout << (basis == Basis::Box ? "box" : "trilinear") << " exact: in-scatter device vs twin " << lsErr
            << ", render device vs twin " << err << "\n";
  EXPECT_LE(lsErr, 1e-5);
  EXPECT_LE(err, 1e-4);
}

TEST_F(DeviceTest, ExactTraversalMatchesTwinOnGeneratedCloud) {
  Medium m = proceduralCloud(32, 6.0);
  m.setConstantEmission({0.05f, 0.02f, 0.0f});
  EnvironmentMap env = EnvironmentMap::constant({0.6f, 0.7f, 1.0f});
  auto views = framingCameras(m, 3, 40);
  compareExact(m, env, views, Basis::Trilinear);
  compareExact(m, env, views, Basis::Box);
}

TEST_F(DeviceTest, ExactTraversalMatchesTwinOnRealSmoke) {
  VOLSTYLE_REQUIRE_TEST_DATA(vdb, "usd_smoke_000003.vdb");
  VOLSTYLE_REQUIRE_TEST_DATA(hdr, "rooftop_small.hdr");
  Medium m = readVdb(vdb, {.densityScale = 4.0});
  EnvironmentMap env = EnvironmentMap::load(hdr, 1.0f, 30.0, UpAxis::Z);
  auto views = framingCameras(m, 2, 32);
  compareExact(m, env, views, Basis::Trilinear, false);
  compareExact(m, env, views, Basis::Box, false);
}

}  // namespace
}  // namespace volstyle::test
