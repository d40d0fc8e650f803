// Multiple scattering by orders of scattering (render.scattering "multiple"):
// the light that has scattered once or more inside the medium, and the
// medium's own emission, scattered again, added to the in-scatter field that
// the march (W, Wᵀ and renders) reads. docs/DESIGN.md "Multiple scattering"
// says why this method and what it approximates.
//
// Order k's in-scatter L_k (RGB per voxel slot) comes from the radiance the
// medium sends out after k - 1 scatterings, J_{k-1}:
//   J_1 = Le + ρ ⊙ L_1      (L_1: the single-scattering field from the lights)
//   J_k = ρ ⊙ L_k           (k ≥ 2)
//   L_{k+1}(x) = (1/N) Σ_n Σ_j T_j α_j J_k(x_j)  along N directions over the sphere
// (isotropic phase for orders ≥ 2), with the shadow rays' traversal and step
// (DeviceScene::gatherScattered / CpuTwin::gatherScattered). The sum over
// k ≥ 2 stops once a geometric extrapolation of the orders left out is below
// `tolerance` of everything the medium sends out.
//
// For a fixed medium the added field is a constant of the render: W and Wᵀ
// stay exact transposes. It depends on ρ and Le, so a solve of them holds it
// at the current values and an outer loop recomputes it (stylize.hpp).
#pragma once

#include "operators/march_settings.hpp"
#include "scene/camera.hpp"
#include "scene/lighting.hpp"
#include "volume/medium.hpp"

#include <functional>
#include <string>
#include <vector>

namespace volstyle {

namespace vk {
class Context;
}

struct ScatteringOrderSettings {
  int directions = 32;      // per order, one stratified set for every order
  int maxOrders = 64;       // highest order k (k = 1: single scattering)
  double tolerance = 1e-3;  // estimated tail, relative to all the medium sends out
  int coarsening = 1;       // orders ≥ 2 on a grid this many times coarser per axis
  uint64_t seed = 7;
};

struct ScatteringOrders {
  std::vector<double> beyondSingle;  // Σ_{k ≥ 2} L_k, RGB per slot of the medium's grid
  std::vector<double> orderShares;   // per order k = 1, 2, ...: σt-weighted luminance of ρ L_k (k = 1 also Le), of the total
  int orders = 1;                    // highest order included
  double tailEstimate = 0.0;         // the orders left out, estimated, relative to the total
  bool converged = false;            // tail below tolerance before maxOrders
  double multipleShare = 0.0;        // share of orders ≥ 2 (and scattered emission) in what the medium sends out
  double seconds = 0.0;
};

// `directions` directions over the sphere (a Fibonacci lattice turned by a
// rotation drawn from `seed`), weight 1/N each (RGB).
std::vector<LightDirection> sphereDirections(int directions, uint64_t seed);

// The recursion above, given the medium, its single-scattering field L_1 and a
// gatherer (source J per slot -> in-scatter per slot, along `dirs`). Shared by
// the device path and the CPU twin so that both run the same orders.
using OrderGatherer = std::function<std::vector<double>(const std::vector<LightDirection>& dirs,
                                                        const std::vector<double>& source)>;
ScatteringOrders ordersOfScattering(const Medium& medium, const std::vector<double>& singleScattering,
                                    const ScatteringOrderSettings& settings, const OrderGatherer& gather);

// On the device: the medium (coarsened by settings.coarsening, isotropic phase)
// in its own scene, L_1 from `lights`, the orders, and Σ_{k≥2} L_k upsampled
// onto `medium`'s grid with `march.basis`.
ScatteringOrders multipleScattering(const vk::Context& ctx, const Medium& medium, const EnvironmentMap& env,
                                    const std::vector<LightDirection>& lights, const MarchSettings& march,
                                    const ScatteringOrderSettings& settings);

// A bound, before any transport, on what the orders beyond single scattering
// add, relative to the light the medium emits and scatters once: a scattered
// or emitted photon scatters (again) with probability q <= max albedo x (1 -
// exp(-max sigma_t x the grid box's diagonal)), so the rest carries at most
// q / (1 - q) of that energy. 0 without albedo; render.scattering "auto" needs
// no estimate when it is within render.accuracy (a thin or absorbing medium).
double multipleScatteringBound(const Medium& medium);

// What leaving the orders out would do to a render, for render.scattering
// "auto": the orders on the coarse grid of `settings`, and the relative RMS
// (RGB) by which renders of `cameras` (rendered at most 64 pixels a side, same
// frustum) change when they are added: the render error of single scattering.
struct ScatteringEstimate {
  ScatteringOrders orders;  // beyondSingle on the coarse grid
  double renderChange = 0.0;
};
ScatteringEstimate estimateMultipleScattering(const vk::Context& ctx, const Medium& medium, const EnvironmentMap& env,
                                              const std::vector<LightDirection>& lights, const MarchSettings& march,
                                              const ScatteringOrderSettings& settings,
                                              const std::vector<Camera>& cameras);

// One log line: orders, tail, share and time.
std::string describe(const ScatteringOrders& orders);

}  // namespace volstyle
