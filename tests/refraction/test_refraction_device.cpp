// Curved rays on the device (issue 7 item 4):
//  - Wᵀ is the exact transpose of W on the curved paths (dot-product test), every
//    linearisation, both bases, fast and naive paths;
//  - the device W and render (with an environment seen through the medium, looked
//    up in the exit direction) match the double-precision twin;
//  - a constant index gives the straight device operators to float rounding;
//  - the fast path's per-sample empty-space skipping equals the naive march.
#include "device_fixture.hpp"
#include "dot_product_check.hpp"

#include "operators/cpu_twin.hpp"
#include "operators/device_scene.hpp"
#include "operators/ray_operator.hpp"
#include "volume/generate.hpp"

#include <algorithm>
#include <cmath>
#include <iostream>

namespace volstyle::test {
namespace {

std::vector<double> toDouble(std::span<const float> v) { return {v.begin(), v.end()}; }

// A lens-like field: a smooth bump of +0.25 around the cloud's centre on top of
// a vertical gradient, so rays bend in every direction and by several voxels.
Medium refractiveCloud() {
  Medium m = proceduralCloud(20, 4.0, 3);
  m.setConstantEmission({0.3f, 0.15f, 0.05f});
  const glm::dvec3 c = glm::dvec3(m.grid.dims()) * 0.5;
  m.refractiveIndex = refractiveIndexFrom(m.grid.dims(), [&](glm::dvec3 p) {
    const double r2 = glm::dot(p - c, p - c) / (6.0 * 6.0);
    return 1.1 + 0.01 * p.y + 0.25 * std::exp(-r2);
  });
  return m;
}

// A lat-long environment with structure in every direction (bent rays see other texels).
EnvironmentMap stripedEnvironment() {
  const int w = 64, h = 32;
  std::vector<glm::vec3> px;
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      px.push_back({0.5f + 0.5f * std::sin(0.4f * x), 0.5f + 0.5f * std::cos(0.3f * y), 0.2f + 0.02f * float(y)});
  return EnvironmentMap::fromPixels(w, h, px, 1.0f, 0.0, UpAxis::Y);
}

std::vector<Camera> views() { return ringCameras({0, 0, 0}, 3.5, 25.0, 2, {0, 1, 0}, 40.0, 24, 20, 17.0); }

struct Case {
  Linearisation lin;
  Basis basis;
  bool naive;
};

class RefractionDotProduct : public DeviceTest, public ::testing::WithParamInterface<Case> {};

TEST_P(RefractionDotProduct, AdjointIsExactTransposeOnCurvedRays) {
  const auto [lin, basis, naive] = GetParam();
  const DotProductScene curved{refractiveCloud(), EnvironmentMap::constant({1.0f, 0.9f, 0.8f}), views()};
  const DotProductErrors e = checkDotProduct(curved, {.stepsPerVoxel = 1.5, .basis = basis, .naive = naive}, lin);
  EXPECT_GT(e.scale, 0.0);
  EXPECT_LE(e.twin, 1e-12);
  EXPECT_LE(e.device, 1e-5);
  // Box too: curved rays do not sit on voxel faces the way straight rays through
  // two parallel faces do (tests/engine/test_forward_vs_twin.cpp), measured <= 2e-6.
  EXPECT_LE(e.wDeviceVsTwin, 1e-4);
  EXPECT_LE(e.wtDeviceVsTwin, 1e-4);
}

std::vector<Case> cases() {
  std::vector<Case> c;
  for (auto l : {Linearisation::Emission, Linearisation::Albedo, Linearisation::Joint, Linearisation::Extinction})
    for (auto b : {Basis::Trilinear, Basis::Box}) c.push_back({l, b, false});
  c.push_back({Linearisation::Joint, Basis::Trilinear, true});
  c.push_back({Linearisation::Joint, Basis::Box, true});
  return c;
}

INSTANTIATE_TEST_SUITE_P(Refraction, RefractionDotProduct, ::testing::ValuesIn(cases()), [](const auto& info) {
  return caseName(info.param.lin, info.param.basis) + (info.param.naive ? "_naive" : "");
});

std::vector<double> deviceRender(const Medium& m, const EnvironmentMap& env, MarchSettings s, std::vector<float>* lscat = nullptr) {
  DeviceScene scene(context(), m, env);
  scene.computeInscatter(sampleLightDirections(env, {{{1, 1, 0}, {2, 2, 2}}}, 16, 5), s);
  if (lscat) *lscat = scene.downloadInscatter();
  RayOperator op(scene, views(), s);
  vk::DeviceBuffer pixels(context(), op.residualSize() * 4, "pixels");
  op.render(pixels);
  return toDouble(pixels.view<const float>());
}

TEST_F(DeviceTest, RefractedRenderMatchesTwin) {
  Medium m = refractiveCloud();
  EnvironmentMap env = stripedEnvironment();
  MarchSettings s{.stepsPerVoxel = 2.0};
  std::vector<float> lscat;
  auto dev = deviceRender(m, env, s, &lscat);
  CpuTwin twin(m, env, views(), s);
  twin.setInscatter(toDouble(lscat));
  const double err = relativeRms(twin.render(), dev);
  Medium straight = m;
  straight.refractiveIndex = {};
  const double bend = relativeRms(deviceRender(straight, env, s), dev);
  std::cout << "refracted render (striped environment): device vs twin " << err << "; refracted vs straight " << bend << "\n";
  EXPECT_LE(err, 1e-4);
  EXPECT_GE(bend, 0.02) << "the index field must visibly bend the view (else this test proves nothing)";
}

TEST_F(DeviceTest, ConstantIndexGivesStraightDeviceOperators) {
  Medium straight = proceduralCloud(20, 4.0, 3);
  straight.setConstantEmission({0.3f, 0.15f, 0.05f});
  Medium bent = straight;
  bent.refractiveIndex = refractiveIndexFrom(bent.grid.dims(), [](glm::dvec3) { return 1.33; });
  EnvironmentMap env = stripedEnvironment();
  MarchSettings s{.stepsPerVoxel = 1.5};
  const double eRender = relativeRms(deviceRender(straight, env, s), deviceRender(bent, env, s));
  // W (joint) with the same x on both.
  auto applyW = [&](const Medium& m) {
    DeviceScene scene(context(), m, env);
    scene.computeInscatter(sampleLightDirections(env, {}, 16, 2), s);
    RayOperator op(scene, views(), s);
    std::vector<float> x(op.unknownSize(Linearisation::Joint));
    for (size_t i = 0; i < x.size(); ++i) x[i] = float(std::cos(0.37 * double(i)));
    vk::DeviceBuffer xb(context(), x.size() * 4, "x"), yb(context(), op.residualSize() * 4, "y");
    xb.upload(x.data(), x.size() * 4);
    op.applyW(Linearisation::Joint, xb, yb);
    return toDouble(yb.view<const float>());
  };
  const std::vector<double> wStraight = applyW(straight);
  const std::vector<double> wBent = applyW(bent);
  const double eW = relativeRms(wStraight, wBent);
  // Yardstick: the straight device W against the double twin, i.e. what float
  // sample positions (~1e-6 voxel) alone do to this x, which jumps between voxels.
  CpuTwin twin(straight, env, views(), s);
  std::vector<double> x(twin.unknownSize(Linearisation::Joint));
  for (size_t i = 0; i < x.size(); ++i) x[i] = double(float(std::cos(0.37 * double(i))));
  {
    DeviceScene scene(context(), straight, env);
    scene.computeInscatter(sampleLightDirections(env, {}, 16, 2), s);
    twin.setInscatter(toDouble(scene.downloadInscatter()));
  }
  const double yardstick = relativeRms(twin.applyW(Linearisation::Joint, x), wStraight);
  std::cout << "device, constant n = 1.33 vs straight (trilinear): render " << eRender << ", W (joint) " << eW
            << "; float rounding yardstick (straight device W vs twin) " << yardstick << "\n";
  // Float rounding, held to the project's device-vs-twin bound (straight and
  // curved positions are computed differently: o + d t vs a running sum).
  EXPECT_LE(eRender, 1e-5);
  EXPECT_LE(eW, 1e-4);
}

TEST_F(DeviceTest, RefractedFastPathEqualsNaiveMarch) {
  Medium m = refractiveCloud();
  EnvironmentMap env = EnvironmentMap::constant({1.0f, 0.9f, 0.8f});
  for (Linearisation lin : {Linearisation::Joint, Linearisation::Extinction}) {
    std::vector<double> out[2];
    for (int naive = 0; naive < 2; ++naive) {
      MarchSettings s{.stepsPerVoxel = 1.5, .naive = naive == 1};
      DeviceScene scene(context(), m, env);
      scene.computeInscatter(sampleLightDirections(env, {}, 8, 2), s);
      RayOperator op(scene, views(), s);
      std::vector<float> x(op.unknownSize(lin));
      for (size_t i = 0; i < x.size(); ++i) x[i] = float(0.5 + 0.5 * std::sin(0.11 * double(i)));
      vk::DeviceBuffer xb(context(), x.size() * 4, "x"), yb(context(), op.residualSize() * 4, "y");
      xb.upload(x.data(), x.size() * 4);
      op.applyW(lin, xb, yb);
      out[naive] = toDouble(yb.view<const float>());
    }
    const double e = relativeRms(out[1], out[0]);
    std::cout << name(lin) << ": refracted W, fast (per-sample skipping) vs naive " << e << "\n";
    EXPECT_LE(e, 1e-6);
  }
}

}  // namespace
}  // namespace volstyle::test
