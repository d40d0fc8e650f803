// Curved rays (issue 7 item 4) in the CPU twin, against closed forms:
//  - a constant index (n != 1) gives exactly the straight march (to rounding);
//  - a linear index n = n0 + G y bends a ray as the exact solution of the ray
//    equation says: the path is a catenary, n cos(theta) is invariant; the Euler
//    error of the exit point and direction falls like the step (order fitted).
#include "core/errors.hpp"
#include "operators/cpu_twin.hpp"
#include "operators/refraction_setup.hpp"
#include "operators/traversal.hpp"
#include "scene/camera.hpp"
#include "volume/generate.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <iostream>

namespace volstyle::test {
namespace {

double relRms(const std::vector<double>& ref, const std::vector<double>& x) {
  double num = 0, den = 0;
  for (size_t i = 0; i < ref.size(); ++i) {
    num += (x[i] - ref[i]) * (x[i] - ref[i]);
    den += ref[i] * ref[i];
  }
  return std::sqrt(num / std::max(den, 1e-300));
}

std::vector<Camera> views() { return ringCameras({0, 0, 0}, 3.5, 25.0, 2, {0, 1, 0}, 40.0, 20, 16, 17.0); }

TEST(RefractionTwin, ConstantIndexGivesStraightRays) {
  Medium straight = proceduralCloud(20, 4.0, 3);
  straight.setConstantEmission({0.2f, 0.1f, 0.05f});
  Medium bent = straight;
  bent.refractiveIndex = refractiveIndexFrom(bent.grid.dims(), [](glm::dvec3) { return 1.33; });
  EnvironmentMap env = EnvironmentMap::constant({1.0f, 0.9f, 0.8f});
  for (Basis basis : {Basis::Trilinear, Basis::Box}) {
    MarchSettings s{.stepsPerVoxel = 1.5, .basis = basis};
    // 1. Every camera ray's samples: the curved tracer's equal the straight march's.
    const RefractionGeometry g = *refractionGeometry(bent, s);
    double maxPos = 0, maxDs = 0;
    size_t rays = 0, extraTiny = 0;
    for (const Camera& cam : views()) {
      const glm::dmat4 gridFromCamera = bent.grid.gridFromWorld() * cam.worldFromCamera;
      for (int py = 0; py < cam.height; ++py)
        for (int px = 0; px < cam.width; ++px) {
          const glm::dvec3 dirCam = cam.directionCamera(px, py), o(gridFromCamera[3]);
          const glm::dvec3 d = glm::dmat3(gridFromCamera) * dirCam;
          double t0 = 0, t1 = 1e300;
          for (int a = 0; a < 3; ++a) {
            const double ta = (g.lo[a] - o[a]) / d[a], tb = (g.hi[a] - o[a]) / d[a];
            t0 = std::max(t0, std::min(ta, tb));
            t1 = std::min(t1, std::max(ta, tb));
          }
          if (!(t1 > t0)) continue;
          ++rays;
          std::vector<std::pair<glm::dvec3, double>> a, b;
          forEachSample(s, o, d, t0, t1, glm::length(d), [&](double t, double dt) { a.push_back({o + d * t, dt * glm::length(dirCam)}); });
          const int n = std::max(1, int(std::ceil((t1 - t0) * glm::length(d) / s.stepIndex())));
          const double h = (t1 - t0) / n * glm::length(dirCam);
          traceRefractedRay(g, o + d * t0, glm::normalize(g.worldFromGrid * d), h, [&](glm::dvec3 p, double ds) {
            b.push_back({p, ds});
            return true;
          });
          ASSERT_GE(b.size(), a.size());
          for (size_t i = 0; i < a.size(); ++i) {
            maxPos = std::max(maxPos, glm::length(a[i].first - b[i].first));
            maxDs = std::max(maxDs, std::abs(a[i].second - b[i].second) / a[i].second);
          }
          for (size_t i = a.size(); i < b.size(); ++i) {  // a rounding sliver at the exit face
            EXPECT_LE(b[i].second, 1e-12 * h);
            ++extraTiny;
          }
        }
    }
    std::cout << (basis == Basis::Box ? "box" : "trilinear") << ": constant n = 1.33, " << rays
              << " rays: max sample position difference " << maxPos << " voxels, max relative ds difference " << maxDs
              << ", " << extraTiny << " exit slivers\n";
    EXPECT_GT(rays, 100u);
    EXPECT_LE(maxPos, 1e-11);  // ~50 steps of double rounding on coordinates ~20
    EXPECT_LE(maxDs, 1e-11);
    if (basis == Basis::Box) continue;
    // 2. The operators (trilinear: continuous in the sample position). The box
    // basis is discontinuous at voxel faces, and straight rays through two
    // parallel faces put samples EXACTLY on faces (step = dims / n), where a
    // 1e-15 difference picks the other voxel; its check is the samples above.
    CpuTwin ta(straight, env, views(), s), tb(bent, env, views(), s);
    std::vector<double> ls(straight.grid.slotCount() * 3);
    for (size_t i = 0; i < ls.size(); ++i) ls[i] = 0.3 + 0.1 * std::sin(double(i));
    ta.setInscatter(ls);
    tb.setInscatter(ls);
    std::vector<double> x(ta.unknownSize(Linearisation::Joint));
    for (size_t i = 0; i < x.size(); ++i) x[i] = std::cos(0.37 * double(i));
    const double eRender = relRms(ta.render(), tb.render());
    const double eW = relRms(ta.applyW(Linearisation::Joint, x), tb.applyW(Linearisation::Joint, x));
    std::cout << "trilinear: constant n = 1.33 vs straight: render " << eRender << ", W (joint) " << eW << "\n";
    EXPECT_LE(eRender, 1e-12);
    EXPECT_LE(eW, 1e-12);
  }
}

TEST(RefractionTwin, TraversalExactIsRefused) {
  Medium m = proceduralCloud(16, 4.0, 3);
  m.refractiveIndex = refractiveIndexFrom(m.grid.dims(), [](glm::dvec3 p) { return 1.0 + 0.01 * p.y; });
  MarchSettings s{.traversal = Traversal::Exact};
  try {
    CpuTwin t(m, EnvironmentMap::constant({1, 1, 1}), views(), s);
    FAIL() << "exact traversal with refraction was accepted";
  } catch (const SettingError& e) {
    EXPECT_NE(std::string(e.what()).find("render.traversal"), std::string::npos) << e.what();
  }
}

// The exact ray in n(y) = n0 + G y (grid units; a similarity voxel-to-world map
// leaves the ray equation unchanged in grid units). With d/dtau = n d/ds:
//   x = x0 + C tau, C = n(y0) cos(theta0);  n(y(tau)) = N0 (cosh(G tau) + sin(theta0) sinh(G tau)).
struct ExactExit {
  double y, slope;  // at the plane x = X: y and dy/dx
};
ExactExit exactLinearIndex(double n0, double G, double x0, double y0, double theta0, double X) {
  const double N0 = n0 + G * y0, C = N0 * std::cos(theta0);
  const double tau = (X - x0) / C;
  const double eta = N0 * (std::cosh(G * tau) + std::sin(theta0) * std::sinh(G * tau));
  const double dydtau = N0 * (std::sinh(G * tau) + std::sin(theta0) * std::cosh(G * tau));
  return {(eta - n0) / G, dydtau / C};
}

TEST(RefractionTwin, LinearGradientDeflectsAsTheRayEquationSays) {
  // A 64^3 grid box, voxel 0.05 world units; n = 1.25 + y/128 (exact in float
  // at every voxel centre, so the stored field is the linear field exactly).
  const double voxel = 0.05, n0 = 1.25, G = 1.0 / 128.0;
  Medium m = homogeneousBox(56, 1.0, voxel);
  ASSERT_EQ(m.grid.dims(), glm::ivec3(64));
  m.refractiveIndex = refractiveIndexFrom(m.grid.dims(), [&](glm::dvec3 p) { return n0 + G * p.y; });
  // From the support box's x = -1 face to its x = 64 face (trilinear support [-1, dims]).
  const double x0 = -1.0, y0 = 12.0, z0 = 31.5, theta0 = glm::radians(12.0), X = 64.0;
  const ExactExit exact = exactLinearIndex(n0, G, x0, y0, theta0, X);
  ASSERT_LT(exact.y, 62.0) << "the test ray must leave through the x face, inside the linear region";
  const glm::dvec3 u0 = glm::normalize(glm::dmat3(m.grid.worldFromGrid()) * glm::dvec3(std::cos(theta0), std::sin(theta0), 0));

  double prevY = 0, prevSlope = 0;
  std::vector<double> orders;
  for (double stepIndex : {1.0, 0.5, 0.25, 0.125, 0.0625}) {
    RefractionGeometry g = refractionGeometry(m.grid, MarchSettings{.stepsPerVoxel = 1.0 / stepIndex}, &m.refractiveIndex);
    double length = 0;
    RefractedExit e = traceRefractedRay(g, {x0, y0, z0}, u0, stepIndex * voxel, [&](glm::dvec3, double ds) {
      length += ds;
      return true;
    });
    ASSERT_FALSE(e.trapped);
    ASSERT_NEAR(e.position.x, X, 1e-9) << "left through the x face";
    const glm::dvec3 d = glm::dmat3(g.gridFromWorld) * e.directionWorld;  // grid space (uniform voxels)
    const double slope = d.y / d.x;
    const double errY = std::abs(e.position.y - exact.y), errSlope = std::abs(slope - exact.slope);
    // The invariant n cos(theta) = C of the exact ray, on the Euler ray's exit.
    glm::dvec3 grad;
    const double nExit = m.refractiveIndex.sample(e.position, grad);
    const double invariantErr = std::abs(nExit * d.x / glm::length(d) - (n0 + G * y0) * std::cos(theta0));
    std::cout << "step " << stepIndex << " voxel: exit y " << e.position.y << " (exact " << exact.y << ", error "
              << errY << "), dy/dx " << slope << " (exact " << exact.slope << ", error " << errSlope
              << "), n cos(theta) error " << invariantErr << ", path " << length / voxel << " voxels, z drift "
              << std::abs(e.position.z - z0) << "\n";
    EXPECT_LE(std::abs(e.position.z - z0), 1e-9) << "no force out of the x-y plane";
    if (stepIndex < 1.0) {
      const double oy = std::log2(prevY / errY), os = std::log2(prevSlope / errSlope);
      std::cout << "  observed order: exit y " << oy << ", direction " << os << "\n";
      orders.push_back(oy);
      orders.push_back(os);
    }
    prevY = errY;
    prevSlope = errSlope;
    if (stepIndex == 0.0625) {
      EXPECT_LE(errY, 0.05) << "voxels";
      EXPECT_LE(errSlope, 1e-3);
      EXPECT_LE(invariantErr, 1e-3);
    }
  }
  // Forward Euler is first order: halving the step halves the error.
  for (double o : orders) {
    EXPECT_GT(o, 0.85);
    EXPECT_LT(o, 1.15);
  }
  // The bend is real, not a rounding effect: the exit is many voxels above the straight line.
  EXPECT_GT(exact.y - (y0 + (X - x0) * std::tan(theta0)), 3.0);
}

}  // namespace
}  // namespace volstyle::test
