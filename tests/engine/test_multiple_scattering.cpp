// Multiple scattering by orders of scattering (operators/multiple_scattering.hpp):
// the conservation case where the method is hardest (no absorption, thick:
// the orders fall off slowest), the device against the CPU twin, and the
// fall-off with absorption.
#include "device_fixture.hpp"
#include "dot_product_check.hpp"

#include "operators/cpu_twin.hpp"
#include "operators/device_scene.hpp"
#include "operators/multiple_scattering.hpp"
#include "operators/ray_operator.hpp"
#include "volume/generate.hpp"

#include <cmath>

namespace volstyle::test {
namespace {

std::vector<double> toDouble(const std::vector<float>& v) { return {v.begin(), v.end()}; }

ScatteringOrders twinOrders(const Medium& m, const EnvironmentMap& env, const std::vector<LightDirection>& lights,
                            const MarchSettings& march, const ScatteringOrderSettings& s) {
  CpuTwin twin(m, env, {}, march);
  const std::vector<double> single = twin.computeInscatter(lights);
  return ordersOfScattering(m, single, s, [&](const std::vector<LightDirection>& dirs, const std::vector<double>& src) {
    return twin.gatherScattered(dirs, src);
  });
}

// A non-absorbing medium (albedo 1) in uniform light L: every order together
// must give back L at every voxel (what is scattered in equals what is
// scattered out), and every pixel renders L. Exact for the discrete operator
// when the light samples are the orders' own directions (then L is its fixed
// point: Σ_n w_n [T_n L + Σ_j T_j α_j L] = L Σ_n w_n [T_n + 1 − T_n]); the
// orders are cut where the estimated tail falls below the tolerance.
TEST_F(DeviceTest, NonAbsorbingMediumInUniformLightKeepsItsLight) {
  Medium m = homogeneousBox(12, 4.0, 0.1);  // optical depth 4.8 across: ~15 orders per e-fold
  m.setConstantAlbedo(glm::vec3(1.0f));
  const glm::dvec3 L(1.0, 0.8, 0.6);
  const EnvironmentMap env = EnvironmentMap::constant(glm::vec3(L));
  ScatteringOrderSettings s;
  s.directions = 48;
  s.tolerance = 1e-4;
  s.maxOrders = 400;
  std::vector<LightDirection> lights = sphereDirections(s.directions, s.seed);
  for (auto& l : lights) l.weight *= L;
  const MarchSettings march{.stepsPerVoxel = 2.0};
  const ScatteringOrders orders = multipleScattering(context(), m, env, lights, march, s);

  DeviceScene scene(context(), m, env);
  scene.computeInscatter(lights, march);
  const std::vector<double> single = toDouble(scene.downloadInscatter());
  double worst = 0.0, worstSingle = 0.0;
  for (uint32_t i = 0; i < m.grid.slotCount(); ++i) {
    if (m.sigmaT.at(i) <= 0.0f) continue;
    for (int c = 0; c < 3; ++c) {
      const double total = single[i * 3 + c] + orders.beyondSingle[i * 3 + c];
      worst = std::max(worst, std::abs(total / L[c] - 1.0));
      worstSingle = std::max(worstSingle, std::abs(single[i * 3 + c] / L[c] - 1.0));
    }
  }
  std::cout << describe(orders) << "\n  largest |Lscat / L - 1| over the medium: single scattering " << worstSingle
            << ", all orders " << worst << "\n";
  EXPECT_TRUE(orders.converged);
  EXPECT_GT(worstSingle, 0.5);  // the case needs the orders
  EXPECT_LE(worst, 3 * orders.tailEstimate + 1e-4);

  // Rendered: (1 − T) L from the medium plus T L from behind it.
  scene.setMultipleScattering(orders.beyondSingle);
  const std::vector<Camera> cam = {Camera::lookAt({0.3, 0.2, 3.0}, {0, 0, 0}, {0, 1, 0}, 30.0, 16, 16)};
  RayOperator op(scene, cam, march);
  vk::DeviceBuffer px(context(), op.residualSize() * 4, "px");
  op.render(px);
  double worstPixel = 0.0;
  const auto v = px.view<const float>();
  for (size_t p = 0; p < cam[0].pixelCount(); ++p)
    for (int c = 0; c < 3; ++c) worstPixel = std::max(worstPixel, std::abs(v[p * 4 + c] / L[c] - 1.0));
  std::cout << "  rendered: largest |pixel / L - 1| " << worstPixel << "\n";
  EXPECT_LE(worstPixel, 3 * orders.tailEstimate + 1e-4);
}

// The device's orders against the twin's, on a cloud lit by a sky and a sun,
// with emission (a fire lighting its smoke): the same orders, the same field.
TEST_F(DeviceTest, OrdersOfScatteringMatchTheTwin) {
  Medium m = proceduralCloud(20, 5.0, 5);
  m.setConstantAlbedo(glm::vec3(0.9f, 0.85f, 0.8f));
  m.setConstantEmission(glm::vec3(0.2f, 0.08f, 0.02f));
  const EnvironmentMap env = EnvironmentMap::constant(glm::vec3(0.3f, 0.4f, 0.6f));
  const auto lights = sampleLightDirections(env, {{{0.4, 1.0, 0.3}, {4.0, 3.8, 3.5}}}, 24, 3);
  const MarchSettings march{.stepsPerVoxel = 1.5};
  ScatteringOrderSettings s;
  s.directions = 16;
  s.tolerance = 1e-3;
  const ScatteringOrders dev = multipleScattering(context(), m, env, lights, march, s);
  const ScatteringOrders twin = twinOrders(m, env, lights, march, s);
  const double err = relativeRms(twin.beyondSingle, dev.beyondSingle);
  std::cout << "device: " << describe(dev) << "\ntwin:   " << describe(twin) << "\n  relative RMS device vs twin " << err
            << "\n";
  EXPECT_EQ(dev.orders, twin.orders);
  EXPECT_LE(err, 1e-5);
  EXPECT_GT(dev.multipleShare, 0.05);
}

// The extrapolated tail against the long sum (the known answer): a bright
// thick cloud where the orders fall off slowly. With the tail extrapolated the
// series stops at far fewer orders, and the field is the long sum's within
// what the stop rule claims (its estimated error) and the tolerance.
TEST_F(DeviceTest, ExtrapolatedTailMatchesTheLongSum) {
  Medium m = proceduralCloud(20, 10.0, 4);
  m.setConstantAlbedo(glm::vec3(0.97f, 0.95f, 0.93f));
  const EnvironmentMap env = EnvironmentMap::constant(glm::vec3(0.3f, 0.4f, 0.6f));
  const auto lights = sampleLightDirections(env, {{{0.4, 1.0, 0.3}, {4.0, 3.8, 3.5}}}, 16, 3);
  const MarchSettings march{.stepsPerVoxel = 1.5};
  ScatteringOrderSettings s;
  s.directions = 16;
  s.tolerance = 2.5e-3;  // render.accuracy 1 % / 4, the job's default
  ScatteringOrderSettings longSum = s;
  longSum.extrapolate = false;
  longSum.tolerance = 1e-6;
  longSum.maxOrders = 400;
  const ScatteringOrders fast = multipleScattering(context(), m, env, lights, march, s);
  const ScatteringOrders reference = multipleScattering(context(), m, env, lights, march, longSum);
  s.extrapolate = false;
  const ScatteringOrders plain = multipleScattering(context(), m, env, lights, march, s);
  // What a render sees: Σ σt ρ L, relative to the long sum's, and the field's relative RMS.
  auto seen = [&](const std::vector<double>& f) {
    double t = 0.0;
    for (uint32_t i = 0; i < m.grid.slotCount(); ++i)
      for (int c = 0; c < 3; ++c) t += double(m.sigmaT.at(i)) * m.albedo.at(i, c) * f[size_t(i) * 3 + c];
    return t;
  };
  const double total = seen(reference.beyondSingle);
  // Per voxel, against all the light there (single scattering and the orders):
  // what each pixel's in-scatter is off by.
  DeviceScene scene(context(), m, env);
  scene.computeInscatter(lights, march);
  const std::vector<double> single = toDouble(scene.downloadInscatter());
  auto offPerVoxel = [&](const std::vector<double>& f) {
    double d2 = 0.0, n2 = 0.0;
    for (size_t i = 0; i < f.size(); ++i) {
      d2 += (f[i] - reference.beyondSingle[i]) * (f[i] - reference.beyondSingle[i]);
      n2 += (single[i] + reference.beyondSingle[i]) * (single[i] + reference.beyondSingle[i]);
    }
    return std::sqrt(d2 / n2);
  };
  const double errFast = std::abs(seen(fast.beyondSingle) - total) / total;
  const double errPlain = std::abs(seen(plain.beyondSingle) - total) / total;
  std::cout << "extrapolated: " << describe(fast) << "\nplain:        " << describe(plain)
            << "\nlong sum:     " << describe(reference) << "\n  error of what a render sees, against the long sum: "
            << "extrapolated " << errFast << ", plain " << errPlain << "; field relative RMS extrapolated "
            << relativeRms(reference.beyondSingle, fast.beyondSingle) << ", plain "
            << relativeRms(reference.beyondSingle, plain.beyondSingle) << "; per voxel against all the light there "
            << "extrapolated " << offPerVoxel(fast.beyondSingle) << ", plain " << offPerVoxel(plain.beyondSingle)
            << "\n";
  ASSERT_TRUE(reference.converged);
  EXPECT_TRUE(fast.converged);
  EXPECT_GT(fast.extrapolatedShare, 0.0);
  EXPECT_LE(fast.orders * 3, plain.orders * 2);  // at least a third fewer orders
  // Relative to all the medium sends out (the tolerance's measure) the error is
  // smaller still; against the orders ≥ 2 alone it must stay within it.
  EXPECT_LE(errFast, std::max(2.0 * fast.tailEstimate, s.tolerance));
  EXPECT_LE(errFast, errPlain);
  EXPECT_LE(offPerVoxel(fast.beyondSingle), s.tolerance);
}

// Absorption shortens the series: albedo 0.5 needs fewer orders than 0.95, and
// the orders' shares fall.
TEST_F(DeviceTest, AbsorptionShortensTheOrdersOfScattering) {
  const EnvironmentMap env = EnvironmentMap::constant(glm::vec3(0.5f));
  const auto lights = sampleLightDirections(env, {}, 16, 3);
  const MarchSettings march{.stepsPerVoxel = 1.5};
  ScatteringOrderSettings s;
  s.directions = 16;
  s.tolerance = 1e-3;
  int orders[2] = {};
  double share[2] = {};
  const float albedo[2] = {0.5f, 0.95f};
  for (int k = 0; k < 2; ++k) {
    Medium m = proceduralCloud(16, 8.0, 2);
    m.setConstantAlbedo(glm::vec3(albedo[k]));
    const ScatteringOrders o = multipleScattering(context(), m, env, lights, march, s);
    orders[k] = o.orders;
    share[k] = o.multipleShare;
    std::cout << "albedo " << albedo[k] << ": " << describe(o) << "\n";
    for (size_t i = 2; i < o.orderShares.size(); ++i) EXPECT_LT(o.orderShares[i], o.orderShares[i - 1]);
  }
  EXPECT_LT(orders[0], orders[1]);
  EXPECT_LT(share[0], share[1]);
}

// W and Wᵀ with the orders of scattering in the in-scatter field (fixed):
// exact transposes on the twin and the device, the device's those of the twin.
TEST_F(DeviceTest, AdjointStaysExactTransposeWithMultipleScattering) {
  DotProductScene s = standardDotProductScene();
  ScatteringOrderSettings os;
  os.directions = 16;
  const ScatteringOrders o =
      multipleScattering(context(), s.medium, s.environment,
                         sampleLightDirections(s.environment, {}, s.lightDirections, 2), {.stepsPerVoxel = 1.5}, os);
  s.multipleScattering = o.beyondSingle;
  std::cout << describe(o) << "\n";
  ASSERT_GT(o.multipleShare, 0.05);
  for (Linearisation lin : {Linearisation::Albedo, Linearisation::Joint}) {
    const DotProductErrors e = checkDotProduct(s, {.stepsPerVoxel = 1.5}, lin);
    EXPECT_LE(e.twin, 1e-12);
    EXPECT_LE(e.device, 1e-5);
    EXPECT_LE(e.wDeviceVsTwin, 1e-4);
    EXPECT_LE(e.wtDeviceVsTwin, 1e-4);
  }
}

}  // namespace
}  // namespace volstyle::test
