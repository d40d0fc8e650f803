// Ray marching converges to exact traversal as steps grow, at the rate the
// quadrature predicts (twin only, double precision, so nothing but the quadrature
// differs):
//  - box basis: the field jumps at voxel faces and a midpoint sample misplaces each
//    jump by up to half a step: first order, error ~ h (h = 1 / steps per voxel);
//  - trilinear basis: the field is continuous, a cubic inside each cell with kinks
//    at the faces; the midpoint rule is second order there: error ~ h^2.
// The in-scatter field is shared (computed once by the reference), so the camera
// march alone is measured. Reference: exact traversal (box: exact for the
// piecewise-constant field; trilinear: cell walk with 64 Gauss parts per voxel).
#include "device_fixture.hpp"

#include "operators/cpu_twin.hpp"
#include "volume/generate.hpp"

#include <cmath>
#include <iostream>

namespace volstyle::test {
namespace {

struct Scene {
  Medium medium = proceduralCloud(16, 4.0, 5);
  EnvironmentMap env = EnvironmentMap::constant({0.6f, 0.7f, 1.0f});
  std::vector<Camera> views = ringCameras({0, 0, 0}, 3.2, 25.0, 2, {0, 1, 0}, 40.0, 20, 20, 11.0);
  std::vector<LightDirection> lights = sampleLightDirections(env, {{{1, 1, 0}, {2, 2, 2}}}, 16, 3);
  Scene() { medium.setConstantEmission({0.3f, 0.1f, 0.05f}); }
};

std::vector<double> renderWith(const Scene& s, MarchSettings settings, const std::vector<double>& lscat) {
  CpuTwin twin(s.medium, s.env, s.views, settings);
  twin.setInscatter(lscat);
  return twin.render();
}

// Least-squares slope of log(err) against log(h).
double fittedOrder(const std::vector<double>& h, const std::vector<double>& err) {
  double n = double(h.size()), sx = 0, sy = 0, sxx = 0, sxy = 0;
  for (size_t i = 0; i < h.size(); ++i) {
    double x = std::log(h[i]), y = std::log(err[i]);
    sx += x;
    sy += y;
    sxx += x * x;
    sxy += x * y;
  }
  return (n * sxy - sx * sy) / (n * sxx - sx * sx);
}

double measureOrder(Basis basis, Traversal traversal, double refSteps, const std::vector<double>& steps) {
  Scene s;
  MarchSettings ref{.stepsPerVoxel = refSteps, .basis = basis, .traversal = Traversal::Exact};
  CpuTwin refTwin(s.medium, s.env, s.views, ref);
  std::vector<double> lscat = refTwin.computeInscatter(s.lights);
  std::vector<double> truth = refTwin.render();
  std::vector<double> h, err;
  for (double spv : steps) {
    auto r = renderWith(s, {.stepsPerVoxel = spv, .basis = basis, .traversal = traversal}, lscat);
    h.push_back(1.0 / spv);
    err.push_back(relativeRms(truth, r));
    std::cout << (basis == Basis::Box ? "box" : "trilinear") << ' ' << name(traversal) << " steps/voxel " << spv
              << ": relative RMS vs exact " << err.back() << "\n";
  }
  double order = fittedOrder(h, err);
  std::cout << "  fitted order " << order << "\n";
  return order;
}

TEST(MarchConvergence, BoxMarchIsFirstOrder) {
  double order = measureOrder(Basis::Box, Traversal::March, 1.0, {2, 4, 8, 16, 32});
  EXPECT_GT(order, 0.8);
  EXPECT_LT(order, 1.3);
}

TEST(MarchConvergence, TrilinearMarchIsSecondOrder) {
  double order = measureOrder(Basis::Trilinear, Traversal::March, 64.0, {1, 2, 4, 8, 16});
  EXPECT_GT(order, 1.7);
  EXPECT_LT(order, 2.4);
}

// The trilinear cell walk's only error is the radiance integral inside a part (its
// optical depth is exact at every part): a 2-node rule per part, local error
// O(h^3), second order overall. Measured: ~70x below the march at 1 step per
// voxel; the rate is pre-asymptotic at 1-2 parts (1.5) and reaches ~1.8-2 from
// 4 parts on, which is where it is fitted.
TEST(MarchConvergence, TrilinearExactConverges) {
  double order = measureOrder(Basis::Trilinear, Traversal::Exact, 64.0, {4, 8, 16});
  EXPECT_GT(order, 1.7);
}

// Box exact traversal is exact: the number of steps does not change it.
TEST(MarchConvergence, BoxExactIgnoresStepCount) {
  Scene s;
  CpuTwin a(s.medium, s.env, s.views, {.stepsPerVoxel = 1.0, .basis = Basis::Box, .traversal = Traversal::Exact});
  auto lscat = a.computeInscatter(s.lights);
  auto r1 = a.render();
  auto r8 = renderWith(s, {.stepsPerVoxel = 8.0, .basis = Basis::Box, .traversal = Traversal::Exact}, lscat);
  double d = relativeRms(r1, r8);
  std::cout << "box exact, 1 vs 8 steps/voxel: " << d << "\n";
  EXPECT_LE(d, 1e-14);
}

}  // namespace
}  // namespace volstyle::test
