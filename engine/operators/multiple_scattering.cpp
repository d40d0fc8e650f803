#include "operators/multiple_scattering.hpp"

#include "operators/device_scene.hpp"
#include "volume/resample.hpp"

#include <fmt/format.h>
#include <glm/gtc/quaternion.hpp>

#include <chrono>
#include <cmath>
#include <limits>
#include <numbers>
#include <random>

namespace volstyle {

std::vector<LightDirection> sphereDirections(int n, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> normal;
  // A uniformly random rotation: a normalised Gaussian quaternion.
  const glm::dquat q = glm::normalize(glm::dquat(normal(rng), normal(rng), normal(rng), normal(rng)));
  const glm::dmat3 turn = glm::mat3_cast(q);
  const double golden = std::numbers::pi * (3.0 - std::sqrt(5.0));
  std::vector<LightDirection> out;
  for (int i = 0; i < n; ++i) {
    const double z = 1.0 - (2.0 * i + 1.0) / n;
    const double r = std::sqrt(std::max(0.0, 1.0 - z * z));
    const double phi = golden * i;
    out.push_back({turn * glm::dvec3(r * std::cos(phi), r * std::sin(phi), z), glm::dvec3(1.0 / n)});
  }
  return out;
}

namespace {
double luminance(double r, double g, double b) { return 0.2126 * r + 0.7152 * g + 0.0722 * b; }

// What a render sees of a radiance the medium sends out: Σ_slots σt · luminance.
double sentOut(const Medium& m, const std::vector<double>& j) {
  double s = 0.0;
  for (uint32_t i = 0; i < m.grid.slotCount(); ++i)
    s += double(m.sigmaT.at(i)) * luminance(j[size_t(i) * 3], j[size_t(i) * 3 + 1], j[size_t(i) * 3 + 2]);
  return s;
}

std::vector<double> timesAlbedo(const Medium& m, const std::vector<double>& l) {
  std::vector<double> j(l.size());
  for (size_t i = 0; i < l.size(); ++i) j[i] = double(m.albedo.values[i]) * l[i];
  return j;
}
}  // namespace

ScatteringOrders ordersOfScattering(const Medium& medium, const std::vector<double>& single,
                                    const ScatteringOrderSettings& settings, const OrderGatherer& gather) {
  const size_t n = medium.grid.slotCount() * 3;
  if (single.size() != n) throw std::logic_error("ordersOfScattering: the single-scattering field must hold 3 per slot");
  ScatteringOrders out;
  out.beyondSingle.assign(n, 0.0);
  const std::vector<LightDirection> dirs = sphereDirections(settings.directions, settings.seed);
  std::vector<double> j = timesAlbedo(medium, single);  // J_1 = Le + ρ L_1
  for (size_t i = 0; i < n; ++i) j[i] += double(medium.emission.values[i]);
  std::vector<double> sent = {sentOut(medium, j)};
  double total = sent[0];
  out.orders = 1;
  out.converged = true;
  for (int k = 2; k <= settings.maxOrders; ++k) {
    const std::vector<double> lk = gather(dirs, j);
    for (size_t i = 0; i < n; ++i) out.beyondSingle[i] += lk[i];
    j = timesAlbedo(medium, lk);
    const double m = sentOut(medium, j);
    sent.push_back(m);
    total += m;
    out.orders = k;
    const double previous = sent[sent.size() - 2];
    if (!(m > 0.0) || !(previous > 0.0)) {
      out.tailEstimate = 0.0;
      out.converged = true;
      break;
    }
    // The orders fall off geometrically once the light has spread (ratio r < 1
    // where anything is absorbed or escapes): what is left is about m r / (1 - r).
    const double r = m / previous;
    out.tailEstimate = r < 1.0 ? m * r / (1.0 - r) / total : std::numeric_limits<double>::infinity();
    out.converged = out.tailEstimate <= settings.tolerance;
    if (out.converged) break;
  }
  for (double m : sent) out.orderShares.push_back(total > 0.0 ? m / total : 0.0);
  // Le counts in order 1 (the total), its scattering ρ·gather(Le) in order 2.
  out.multipleShare = total > 0.0 ? 1.0 - sent[0] / total : 0.0;
  return out;
}

namespace {
std::vector<double> toDouble(const std::vector<float>& v) { return {v.begin(), v.end()}; }
std::vector<float> toFloat(const std::vector<double>& v) { return {v.begin(), v.end()}; }
}  // namespace

ScatteringOrders multipleScattering(const vk::Context& ctx, const Medium& medium, const EnvironmentMap& env,
                                    const std::vector<LightDirection>& lights, const MarchSettings& march,
                                    const ScatteringOrderSettings& settings) {
  const auto t0 = std::chrono::steady_clock::now();
  const int factor = std::max(1, settings.coarsening);
  Medium m = factor > 1 ? coarsenMedium(medium, factor) : medium;
  m.anisotropy = 0.0;  // orders ≥ 2: isotropic
  MarchSettings mm = march;
  mm.storage = {};  // fp32: the sums of many orders
  DeviceScene scene(ctx, m, env, mm.storage);
  scene.computeInscatter(lights, mm);
  ScatteringOrders out = ordersOfScattering(
      m, toDouble(scene.downloadInscatter()), settings,
      [&](const std::vector<LightDirection>& dirs, const std::vector<double>& source) {
        return toDouble(scene.gatherScattered(dirs, toFloat(source), mm));
      });
  if (factor > 1) {
    VoxelField coarse(m.grid, 3);
    for (size_t i = 0; i < coarse.values.size(); ++i) coarse.values[i] = float(out.beyondSingle[i]);
    out.beyondSingle = toDouble(upsampleField(m.grid, coarse, medium.grid, factor, march.basis).values);
  }
  out.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return out;
}

std::string describe(const ScatteringOrders& o) {
  return fmt::format("{} orders of scattering ({}; estimated tail {:.2g}): multiple scattering is {:.1f}% of the light "
                     "the medium sends out, {:.1f} s",
                     o.orders, o.converged ? "converged" : "stopped at the order cap", o.tailEstimate,
                     100.0 * o.multipleShare, o.seconds);
}

}  // namespace volstyle
