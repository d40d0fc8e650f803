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

Medium isotropic(Medium m) {
  m.anisotropy = 0.0;
  m.anisotropyField = {};
  return m;
}

// As multipleScattering: the transport in an isotropic scene, the phase in the orders' lobes.
ScatteringOrders twinOrders(const Medium& m, const EnvironmentMap& env, const std::vector<LightDirection>& lights,
                            const MarchSettings& march, const ScatteringOrderSettings& s) {
  const Medium iso = isotropic(m);  // CpuTwin holds a reference
  CpuTwin twin(iso, env, {}, march);
  const std::vector<double> single = twin.computeInscatter(lights);
  const std::vector<double> moment = m.anisotropic() ? twin.inscatterMoment() : std::vector<double>{};
  return ordersOfScattering(m, single, moment, s,
                            [&](const std::vector<LightDirection>& dirs, const std::vector<double>& src,
                                const std::vector<double>& lobe) { return twin.gatherScattered(dirs, src, lobe); });
}

// A non-absorbing medium (albedo 1) in uniform light L: every order together
// must give back L at every voxel (what is scattered in equals what is
// scattered out), and every pixel renders L. Exact for the discrete operator
// when the light samples are the orders' own directions (then L is its fixed
// point: Σ_n w_n [T_n L + Σ_j T_j α_j L] = L Σ_n w_n [T_n + 1 − T_n]); the
// orders are cut where the estimated tail falls below the tolerance.
struct UniformLight {
  Medium m;
  glm::dvec3 L;
  EnvironmentMap env;
  ScatteringOrderSettings s;
  std::vector<LightDirection> lights;  // the orders' own directions
  MarchSettings march;
};
UniformLight nonAbsorbingBoxInUniformLight(double g) {
  UniformLight u{homogeneousBox(12, 4.0, 0.1), {1.0, 0.8, 0.6}, EnvironmentMap::constant({1.0f, 0.8f, 0.6f}), {}, {},
                 {.stepsPerVoxel = 2.0}};  // optical depth 4.8 across: ~15 orders per e-fold
  u.m.setConstantAlbedo(glm::vec3(1.0f));
  u.m.anisotropy = g;
  u.s.directions = 48;
  u.s.tolerance = 1e-4;
  u.s.maxOrders = 400;
  u.lights = sphereDirections(u.s.directions, u.s.seed);
  for (auto& l : u.lights) l.weight *= u.L;
  return u;
}

TEST_F(DeviceTest, NonAbsorbingMediumInUniformLightKeepsItsLight) {
  const auto [m, L, env, s, lights, march] = nonAbsorbingBoxInUniformLight(0.0);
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

// The same medium with a forward-scattering phase (g 0.6): the exact answer is
// still L in every direction, so every viewer's field must be L. Single
// scattering alone is not (the light from outside is directional at the
// boundary); the orders must bring it back. Orders without a phase (isotropic
// orders beside the phased single scattering) get the fluence exactly right
// here (the phase does not matter in uniform light) but not what each viewer
// sees; the orders' lobes must at least halve that. They keep each order's
// first moment only, and in this case it shows: ~5 % RMS per viewer and ~4 %
// in the fluence are left (printed; docs/DESIGN.md "Multiple scattering").
// This is where the lobes are weakest, not a bound they meet everywhere.
TEST_F(DeviceTest, NonAbsorbingMediumInUniformLightKeepsItsLightWithAPhase) {
  const auto [m, L, env, s, lights, march] = nonAbsorbingBoxInUniformLight(0.6);
  const ScatteringOrders orders = multipleScattering(context(), m, env, lights, march, s);
  const std::vector<Camera> views = ringCameras({0, 0, 0}, 3.0, 30.0, 3, {0, 1, 0}, 30.0, 8, 8, 10.0);
  DeviceScene scene(context(), m, env);
  scene.computeInscatter(lights, march, views);
  auto offL = [&](const std::vector<float>& f) {
    double d2 = 0.0, worst = 0.0;
    size_t n = 0;
    for (size_t v = 0; v < views.size(); ++v)
      for (uint32_t i = 0; i < m.grid.slotCount(); ++i) {
        if (m.sigmaT.at(i) <= 0.0f) continue;
        for (int c = 0; c < 3; ++c) {
          const double e = f[(v * m.grid.slotCount() + i) * 3 + c] / L[c] - 1.0;
          d2 += e * e, worst = std::max(worst, std::abs(e)), ++n;
        }
      }
    return std::pair{std::sqrt(d2 / double(n)), worst};
  };
  const auto single = offL(scene.downloadInscatter());
  scene.setMultipleScattering(orders.beyondSingle);  // orders without their phase
  const auto noLobes = offL(scene.downloadInscatter());
  scene.setMultipleScattering(orders.beyondSingle, orders.beyondSingleMoment);
  const auto lobes = offL(scene.downloadInscatter());
  {  // the fluence (band 0) and the total first moment, which is 0 in uniform light
    DeviceScene iso(context(), isotropic(m), env);
    std::vector<float> m1;
    iso.computeInscatter(lights, march, {}, &m1);
    const std::vector<float> e1 = iso.downloadInscatter();
    double d2 = 0, worst = 0, mm = 0;
    size_t n = 0;
    const size_t plane = m.grid.slotCount() * 3;
    for (uint32_t i = 0; i < m.grid.slotCount(); ++i) {
      if (m.sigmaT.at(i) <= 0.0f) continue;
      for (int c = 0; c < 3; ++c) {
        const double e = e1[i * 3 + c] + orders.beyondSingle[i * 3 + c];
        glm::dvec3 mt;
        for (int k = 0; k < 3; ++k) mt[k] = m1[c * plane + i * 3 + k] + orders.beyondSingleMoment[c * plane + i * 3 + k];
        const double x = e / L[c] - 1.0;
        d2 += x * x, worst = std::max(worst, std::abs(x)), ++n;
        mm = std::max(mm, glm::length(mt) / e);
      }
    }
    std::cout << "  fluence (band 0) off RMS " << std::sqrt(d2 / n) << ", largest " << worst
              << "; largest |total first moment| / radiance " << mm << "\n";
  }
  std::cout << describe(orders) << "\n  |Lscat / L - 1| over the medium and 3 viewers, RMS and largest: single scattering "
            << single.first << ", " << single.second << "; isotropic orders " << noLobes.first << ", "
            << noLobes.second << "; the orders' lobes " << lobes.first << ", " << lobes.second << "\n";
  EXPECT_TRUE(orders.converged);
  EXPECT_GT(single.first, 0.2);
  EXPECT_LE(lobes.first, 0.5 * noLobes.first);
}

// The device's orders against the twin's, on a cloud lit by a sky and a sun,
// with emission (a fire lighting its smoke): the same orders, the same field.
// With a Henyey-Greenstein phase (g 0.6) the orders' lobes and first moments too.
TEST_F(DeviceTest, OrdersOfScatteringMatchTheTwin) {
  for (double g : {0.0, 0.6}) {
    Medium m = proceduralCloud(20, 5.0, 5);
    m.setConstantAlbedo(glm::vec3(0.9f, 0.85f, 0.8f));
    m.setConstantEmission(glm::vec3(0.2f, 0.08f, 0.02f));
    m.anisotropy = g;
    const EnvironmentMap env = EnvironmentMap::constant(glm::vec3(0.3f, 0.4f, 0.6f));
    const auto lights = sampleLightDirections(env, {{{0.4, 1.0, 0.3}, {4.0, 3.8, 3.5}}}, 24, 3);
    const MarchSettings march{.stepsPerVoxel = 1.5};
    ScatteringOrderSettings s;
    s.directions = 16;
    s.tolerance = 1e-3;
    const ScatteringOrders dev = multipleScattering(context(), m, env, lights, march, s);
    const ScatteringOrders twin = twinOrders(m, env, lights, march, s);
    const double err = relativeRms(twin.beyondSingle, dev.beyondSingle);
    std::cout << "g " << g << "\ndevice: " << describe(dev) << "\ntwin:   " << describe(twin)
              << "\n  relative RMS device vs twin " << err;
    EXPECT_EQ(dev.orders, twin.orders);
    EXPECT_LE(err, 1e-5);
    EXPECT_GT(dev.multipleShare, 0.05);
    if (g == 0.0) {
      EXPECT_TRUE(dev.beyondSingleMoment.empty());
    } else {
      const double errMoment = relativeRms(twin.beyondSingleMoment, dev.beyondSingleMoment);
      std::cout << ", first moment " << errMoment;
      EXPECT_LE(errMoment, 1e-5);
      EXPECT_EQ(dev.beyondSingleMoment.size(), dev.beyondSingle.size() * 3);
    }
    std::cout << "\n";
  }
}

// The orders' lobe made from one directional light's single scattering is that
// light's phase: the first moment of L_1 and the lobe evaluated toward each
// viewer give back the anisotropic single-scattering field itself (the sign
// conventions of the moment, the lobe and the viewer's angle all meet here).
TEST_F(DeviceTest, OneSunsLobeIsItsPhase) {
  Medium m = proceduralCloud(16, 4.0, 2);
  m.anisotropy = 0.7;
  const EnvironmentMap env = EnvironmentMap::constant(glm::vec3(0.0f));
  const std::vector<LightDirection> sun = {{glm::normalize(glm::dvec3(0.4, 1.0, 0.3)), glm::dvec3(1.0, 0.9, 0.8)}};
  const std::vector<Camera> views = ringCameras({0, 0, 0}, 3.5, 25.0, 3, {0, 1, 0}, 40.0, 8, 8, 0.0);
  const MarchSettings march{.stepsPerVoxel = 1.5};
  DeviceScene iso(context(), isotropic(m), env);
  std::vector<float> moment;
  iso.computeInscatter(sun, march, {}, &moment);
  const std::vector<double> single = toDouble(iso.downloadInscatter());
  DeviceScene phased(context(), m, env);
  phased.computeInscatter(sun, march, views);
  const std::vector<double> expected = toDouble(phased.downloadInscatter());
  DeviceScene fromLobe(context(), m, env);
  fromLobe.computeInscatter({}, march, views);  // no light: zero fields, one per viewer
  fromLobe.setMultipleScattering(single, toDouble(moment));
  const double err = relativeRms(expected, toDouble(fromLobe.downloadInscatter()));
  std::cout << "per-viewer field from the lobe vs the phase's own: relative RMS " << err << "\n";
  EXPECT_LE(err, 1e-5);
  // And not by accident: the isotropic field is far from the phased one.
  std::vector<double> isoPerView;
  for (size_t v = 0; v < views.size(); ++v) isoPerView.insert(isoPerView.end(), single.begin(), single.end());
  EXPECT_GT(relativeRms(expected, isoPerView), 0.1);
}

// What the device's viewer fields gain from the orders is the twin's
// (DeviceScene::setMultipleScattering against CpuTwin::addScatteringOrders).
TEST_F(DeviceTest, PhasedOrdersInViewerFieldsMatchTheTwin) {
  Medium m = proceduralCloud(16, 5.0, 3);
  m.setConstantAlbedo(glm::vec3(0.9f));
  m.anisotropy = 0.6;
  const EnvironmentMap env = EnvironmentMap::constant(glm::vec3(0.3f, 0.4f, 0.6f));
  const auto lights = sampleLightDirections(env, {{{0.4, 1.0, 0.3}, {4.0, 3.8, 3.5}}}, 24, 3);
  const std::vector<Camera> views = ringCameras({0, 0, 0}, 3.5, 25.0, 2, {0, 1, 0}, 40.0, 8, 8, 0.0);
  const MarchSettings march{.stepsPerVoxel = 1.5};
  ScatteringOrderSettings s;
  s.directions = 16;
  const ScatteringOrders o = multipleScattering(context(), m, env, lights, march, s);
  DeviceScene scene(context(), m, env);
  scene.computeInscatter(lights, march, views);
  const std::vector<double> single = toDouble(scene.downloadInscatter());
  scene.setMultipleScattering(o.beyondSingle, o.beyondSingleMoment);
  CpuTwin twin(m, env, views, march);
  twin.setInscatter(single);
  twin.addScatteringOrders(o.beyondSingle, o.beyondSingleMoment);
  const double err = relativeRms(twin.inscatter(), toDouble(scene.downloadInscatter()));
  std::cout << describe(o) << "\n  viewer fields with the orders, device vs twin: relative RMS " << err << "\n";
  EXPECT_LE(err, 1e-5);
  EXPECT_GT(relativeRms(single, twin.inscatter()), 0.05);  // the orders are there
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
// Also with a Henyey-Greenstein phase, where the orders reach each view through their lobes.
TEST_F(DeviceTest, AdjointStaysExactTransposeWithMultipleScattering) {
  for (double g : {0.0, 0.6}) {
    DotProductScene s = standardDotProductScene();
    s.medium.anisotropy = g;
    ScatteringOrderSettings os;
    os.directions = 16;
    const ScatteringOrders o =
        multipleScattering(context(), s.medium, s.environment,
                           sampleLightDirections(s.environment, {}, s.lightDirections, 2), {.stepsPerVoxel = 1.5}, os);
    s.multipleScattering = o.beyondSingle;
    s.multipleScatteringMoment = o.beyondSingleMoment;
    std::cout << "g " << g << ": " << describe(o) << "\n";
    ASSERT_GT(o.multipleShare, 0.05);
    ASSERT_EQ(o.beyondSingleMoment.empty(), g == 0.0);
    for (Linearisation lin : {Linearisation::Albedo, Linearisation::Joint}) {
      const DotProductErrors e = checkDotProduct(s, {.stepsPerVoxel = 1.5}, lin);
      EXPECT_LE(e.twin, 1e-12);
      EXPECT_LE(e.device, 1e-5);
      EXPECT_LE(e.wDeviceVsTwin, 1e-4);
      EXPECT_LE(e.wtDeviceVsTwin, 1e-4);
    }
  }
}

}  // namespace
}  // namespace volstyle::test
