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
//   L_{k+1}(x) = (1/N) Σ_n Σ_j T_j α_j J_k(x_j → x)  along N directions over the sphere
// with the shadow rays' traversal and step. With a Henyey-Greenstein phase each
// order also carries its incident light's first moment M_k per colour channel
// (Σ radiance × direction toward the light), and J_k(x_j → x) is, per channel,
// a phase lobe with the exact first moment of the scattered light: mean cosine
// g |M_k| / L_k along M_k (scene/phase.hpp orderLobe; isotropic when g = 0). Bands beyond
// the first are the lobe's, not the field's: docs/DESIGN.md measures what that
// leaves against Cycles
// (DeviceScene::gatherScattered / CpuTwin::gatherScattered). The sum over
// k ≥ 2 stops once a geometric estimate of the orders left out is below
// `tolerance` of everything the medium sends out, or, sooner in a bright thick
// medium, once that geometric tail is itself known within `tolerance`: then it
// is added (the last order's field × r / (1 − r), with each voxel's ratio r of
// its last two orders).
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
#include <memory>
#include <string>
#include <vector>

namespace volstyle {

namespace vk {
class Context;
}
class DeviceScene;

struct ScatteringOrderSettings {
  int directions = 32;      // per order, one stratified set for every order
  int maxOrders = 64;       // highest order k (k = 1: single scattering)
  double tolerance = 1e-3;  // estimated tail, relative to all the medium sends out
  int coarsening = 1;       // orders ≥ 2 on a grid this many times coarser per axis
  bool extrapolate = true;  // add the geometric tail once it is known within `tolerance`
  double extrapolationRatioCap = 0.95;  // no extrapolation while the orders fall off slower than this
  // > 0: exactly this many orders (and the tail extrapolated after them when
  // `extrapolate`), whatever the stop rule says (it is still reported): the
  // passes of a solve hold the length of their first series, so that the
  // orders they iterate on are a smooth function of the albedo (a stop that
  // moves between passes stalls them: docs/DESIGN.md).
  int fixedOrders = 0;
  uint64_t seed = 7;
};

struct ScatteringOrders {
  std::vector<double> beyondSingle;  // Σ_{k ≥ 2} L_k, RGB per slot of the medium's grid
  // Σ_{k ≥ 2} M_k per colour channel (world): planes R, G, B of 3 per slot,
  // with an anisotropic phase; empty when isotropic (DeviceScene::
  // setMultipleScattering takes both).
  std::vector<double> beyondSingleMoment;
  std::vector<double> orderShares;   // per order k = 1, 2, ...: σt-weighted luminance of ρ L_k (k = 1 also Le), of the total
  int orders = 1;                    // highest order included
  double tailEstimate = 0.0;         // the error left, relative to the total: the orders left out, or, with an
                                     // extrapolated tail, what that tail may be off by
  double extrapolatedShare = 0.0;    // the extrapolated tail's share of the total (0: none)
  bool converged = false;            // tail below tolerance before maxOrders
  double multipleShare = 0.0;        // share of orders ≥ 2 (and scattered emission) in what the medium sends out
  double seconds = 0.0;
};

// `directions` directions over the sphere (a Fibonacci lattice turned by a
// rotation drawn from `seed`), weight 1/N each (RGB).
std::vector<LightDirection> sphereDirections(int directions, uint64_t seed);

// One order's gather: its in-scatter L_k (RGB per slot) and first moment M_k
// (planes R, G, B of 3 per slot; DeviceScene::computeInscatter's `moment`).
struct GatheredOrder {
  std::vector<double> inscatter, moment;
};

// The recursion above, given the medium, its single-scattering field L_1 (with
// its first moment M_1 when the phase is anisotropic; empty: orders ≥ 2
// isotropic) and a gatherer (source J and its lobe per slot -> the next order,
// along `dirs`; an empty lobe is isotropic). Shared by the device path and the
// CPU twin so that both run the same orders.
using OrderGatherer = std::function<GatheredOrder(const std::vector<LightDirection>& dirs,
                                                  const std::vector<double>& source,
                                                  const std::vector<double>& sourceLobe)>;
ScatteringOrders ordersOfScattering(const Medium& medium, const std::vector<double>& singleScattering,
                                    const std::vector<double>& singleMoment, const ScatteringOrderSettings& settings,
                                    const OrderGatherer& gather);

struct OrdersScene;

// The orders' transport for one extinction and one set of lights, made once:
// the medium's σt on the orders' grid (coarsened by `coarsening`) in its own
// fp32 scene and its single-scattering field L_1 (isotropic phase; with its
// first moment where the medium's phase is not). L_1 and
// every gather depend on σt and the lights only, so orders() runs the series
// for any albedo and emission on the same grid: the passes of an albedo or
// emission solve share one (stylize.hpp).
class ScatteringTransport {
 public:
  // `computed`: a scene of this medium whose in-scatter field holds single
  // scattering from these lights with this march. Where it is one isotropic
  // field on the orders' grid (coarsening 1), L_1 is read from it instead of
  // computed again, at its storage precision (fp16 there: docs/DESIGN.md
  // "Multiple scattering").
  ScatteringTransport(const vk::Context& ctx, const Medium& medium, const EnvironmentMap& env,
                      const std::vector<LightDirection>& lights, const MarchSettings& march, int coarsening,
                      const DeviceScene* computed = nullptr);
  ~ScatteringTransport();
  ScatteringTransport(const ScatteringTransport&) = delete;
  ScatteringTransport& operator=(const ScatteringTransport&) = delete;

  // The orders for `current`'s albedo and emission (its σt must be the one
  // given above), Σ_{k≥2} L_k upsampled onto its grid with `march.basis`.
  // `seconds`: this series only.
  ScatteringOrders orders(const Medium& current, const ScatteringOrderSettings& settings);
  double setupSeconds() const { return setupSeconds_; }  // the scene and L_1

 private:
  int factor_;
  SparseGrid fineGrid_;
  Basis basis_;
  std::unique_ptr<OrdersScene> scene_;
  double setupSeconds_ = 0.0;
};

// On the device, once: ScatteringTransport(medium, ...).orders(medium) (its
// `seconds` include the set-up).
ScatteringOrders multipleScattering(const vk::Context& ctx, const Medium& medium, const EnvironmentMap& env,
                                    const std::vector<LightDirection>& lights, const MarchSettings& march,
                                    const ScatteringOrderSettings& settings, const DeviceScene* computed = nullptr);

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
