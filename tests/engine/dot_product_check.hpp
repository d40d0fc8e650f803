// The dot-product test <W x, y> = <x, Wᵀ y> as one reusable check, for every
// operator path that must keep Wᵀ the exact transpose of W (march and exact
// traversal, fast and naive, and whatever path comes next): random x and y
// (every 4th residual entry, the alpha channel, zero; rounded to float, so the
// twin and the device see the same vectors), W and Wᵀ applied on the device
// (float, atomic accumulation) and in the double-precision CPU twin.
#pragma once

#include "operators/march_settings.hpp"
#include "operators/ray_operator.hpp"
#include "scene/camera.hpp"
#include "scene/lighting.hpp"
#include "volume/medium.hpp"

#include <string>
#include <vector>

namespace volstyle::test {

struct DotProductErrors {
  double twin = 0;     // |<Wx, y> - <x, Wᵀy>| / (‖Wx‖ ‖y‖), CPU twin (double)
  double device = 0;   // the same on the device (float)
  double wDeviceVsTwin = 0;   // relative RMS of the device W x against the twin's
  double wtDeviceVsTwin = 0;  // relative RMS of the device Wᵀ y against the twin's
  double scale = 0;    // ‖Wx‖ ‖y‖ of the twin (> 0, or the check tested nothing)
};

// The scene every dot-product test uses unless it needs its own: a 20-voxel
// procedural cloud, a constant environment, two 24x20 views on a ring.
struct DotProductScene {
  Medium medium;
  EnvironmentMap environment;
  std::vector<Camera> views;
  int lightDirections = 16;
  std::vector<double> multipleScattering;  // orders beyond the first, added to the in-scatter (empty: none)
  std::vector<double> multipleScatteringMoment;  // and their first moment (anisotropic phase; empty: none)
};
DotProductScene standardDotProductScene();

// Runs the check for one linearisation (seed from testSeed(), printed).
DotProductErrors checkDotProduct(const DotProductScene& scene, const MarchSettings& settings, Linearisation lin);

// "Emission_trilinear" style test-name part (gtest names allow no '+').
std::string caseName(Linearisation lin, Basis basis);

}  // namespace volstyle::test
