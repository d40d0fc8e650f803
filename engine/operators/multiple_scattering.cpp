#include "operators/multiple_scattering.hpp"

#include "operators/device_scene.hpp"
#include "operators/ray_operator.hpp"
#include "scene/phase.hpp"
#include "vk/buffer.hpp"
#include "volume/resample.hpp"

#include <fmt/format.h>
#include <glm/gtc/quaternion.hpp>

#include <chrono>
#include <cmath>
#include <limits>
#include <memory>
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
// What a render sees of a radiance the medium sends out: Σ_slots σt · luminance.
double sentOut(const Medium& m, const std::vector<double>& j) {
  double s = 0.0;
  for (uint32_t i = 0; i < m.grid.slotCount(); ++i)
    s += double(m.sigmaT.at(i)) * luminance({j[size_t(i) * 3], j[size_t(i) * 3 + 1], j[size_t(i) * 3 + 2]});
  return s;
}

std::vector<double> timesAlbedo(const Medium& m, const std::vector<double>& l) {
  std::vector<double> j(l.size());
  for (size_t i = 0; i < l.size(); ++i) j[i] = double(m.albedo.values[i]) * l[i];
  return j;
}

// The lobes of J = Le + ρ ⊙ L per slot and colour channel (scene/phase.hpp
// orderLobe), given L's first moment (planes R, G, B of 3 per slot): the
// scattered part's lobe, shortened by the share of J that the isotropic
// emission is.
std::vector<double> sourceLobe(const Medium& m, const std::vector<double>& l, const std::vector<double>& moment,
                               const std::vector<double>& j) {
  const size_t n = l.size();
  std::vector<double> lobe(n * 3, 0.0);
  for (uint32_t s = 0; s < m.grid.slotCount(); ++s)
    for (size_t c = 0; c < 3; ++c) {
      const size_t i = size_t(s) * 3 + c, p = c * n + size_t(s) * 3;
      if (!(j[i] > 0.0)) continue;
      const double scattered = double(m.albedo.values[i]) * l[i];
      const glm::dvec3 mu =
          orderLobe(m.anisotropyAt(s), glm::dvec3(moment[p], moment[p + 1], moment[p + 2]), l[i]) * (scattered / j[i]);
      for (int k = 0; k < 3; ++k) lobe[p + k] = mu[k];
    }
  return lobe;
}
}  // namespace

ScatteringOrders ordersOfScattering(const Medium& medium, const std::vector<double>& single,
                                    const std::vector<double>& singleMoment, const ScatteringOrderSettings& settings,
                                    const OrderGatherer& gather) {
  const size_t n = medium.grid.slotCount() * 3;
  if (single.size() != n) throw std::logic_error("ordersOfScattering: the single-scattering field must hold 3 per slot");
  const bool phased = medium.anisotropic() && !singleMoment.empty();
  if (phased && singleMoment.size() != 3 * n)
    throw std::logic_error("ordersOfScattering: the first moment must hold 9 per slot");
  ScatteringOrders out;
  out.beyondSingle.assign(n, 0.0);
  if (phased) out.beyondSingleMoment.assign(3 * n, 0.0);
  const std::vector<LightDirection> dirs = sphereDirections(settings.directions, settings.seed);
  std::vector<double> j = timesAlbedo(medium, single);  // J_1 = Le + ρ L_1
  for (size_t i = 0; i < n; ++i) j[i] += double(medium.emission.values[i]);
  std::vector<double> lobe = phased ? sourceLobe(medium, single, singleMoment, j) : std::vector<double>{};
  std::vector<double> sent = {sentOut(medium, j)};
  double total = sent[0];
  double predictedBefore = 0.0;  // the last order's extrapolated total
  double changeBefore = std::numeric_limits<double>::infinity();  // and what it said it may be off by
  out.orders = 1;
  out.converged = true;
  std::vector<double> lBefore;  // L_{k-1}, for each voxel's ratio
  const bool fixed = settings.fixedOrders > 0;
  const int last = fixed ? settings.fixedOrders : settings.maxOrders;
  for (int k = 2; k <= last; ++k) {
    GatheredOrder gathered = gather(dirs, j, lobe);
    std::vector<double> lk = std::move(gathered.inscatter);
    for (size_t i = 0; i < n; ++i) out.beyondSingle[i] += lk[i];
    if (phased)
      for (size_t i = 0; i < 3 * n; ++i) out.beyondSingleMoment[i] += gathered.moment[i];
    j = timesAlbedo(medium, lk);
    if (phased) lobe = sourceLobe(medium, lk, gathered.moment, j);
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
    const bool atEnd = fixed && k == last;
    // The orders fall off geometrically once the light has spread (ratio r < 1
    // where anything is absorbed or escapes): what is left is about m r / (1 - r).
    const double r = m / previous;
    if (!(r < 1.0)) {
      out.tailEstimate = std::numeric_limits<double>::infinity();
      out.converged = false;
      predictedBefore = 0.0;
      changeBefore = std::numeric_limits<double>::infinity();
      lBefore = std::move(lk);
      continue;
    }
    const double left = m * r / (1.0 - r);
    out.tailEstimate = left / total;
    out.converged = out.tailEstimate <= settings.tolerance;
    if (out.converged && (!fixed || (atEnd && !settings.extrapolate))) break;
    // Extrapolated: the total with the orders left out added as that series.
    // Its change from one order to the next falls off like the orders do, so
    // what it may still be off by is about that change x r / (1 - r); once
    // that is within the tolerance (twice running), the orders left out are
    // added as the last order's field x r / (1 - r) (docs/DESIGN.md "Multiple
    // scattering").
    const double predicted = total + left;
    // Two such changes in a row must agree: one alone, in the first orders,
    // can be small by chance (docs/DESIGN.md gives the case).
    const double change = predictedBefore > 0.0 ? std::abs(predicted - predictedBefore) / predicted * r / (1.0 - r)
                                                 : std::numeric_limits<double>::infinity();
    const bool stable = settings.extrapolate && k >= 4 && std::isfinite(changeBefore) && r <= settings.extrapolationRatioCap;
    const double uncertainty = stable ? std::max(change, changeBefore) : 0.0;
    predictedBefore = predicted;
    changeBefore = change;
    if (fixed && !atEnd) {
      lBefore = std::move(lk);
      continue;
    }
    if (stable && (atEnd || uncertainty <= settings.tolerance)) {
      // Per voxel with its own ratio: where the light is still spreading (the
      // boundary) the orders fall off at another rate than the total's.
      for (size_t i = 0; i < n; ++i) {
        const double ri = lBefore[i] > 0.0 ? std::clamp(lk[i] / lBefore[i], 0.0, settings.extrapolationRatioCap) : r;
        out.beyondSingle[i] += ri / (1.0 - ri) * lk[i];
        // The moment's tail with the same ratio (entry i = slot × 3 + channel c: plane c, slot's 3).
        if (phased)
          for (size_t axis = 0; axis < 3; ++axis) {
            const size_t p = (i % 3) * n + (i / 3) * 3 + axis;
            out.beyondSingleMoment[p] += ri / (1.0 - ri) * gathered.moment[p];
          }
      }
      out.extrapolatedShare = left / predicted;
      total = predicted;
      out.tailEstimate = uncertainty;
      out.converged = uncertainty <= settings.tolerance;
      break;
    }
    lBefore = std::move(lk);
  }
  for (double m : sent) out.orderShares.push_back(total > 0.0 ? m / total : 0.0);
  // Le counts in order 1 (the total), its scattering ρ·gather(Le) in order 2;
  // an extrapolated tail counts in the total, not in orderShares.
  out.multipleShare = total > 0.0 ? 1.0 - sent[0] / total : 0.0;
  return out;
}

namespace {
std::vector<double> toDouble(const std::vector<float>& v) { return {v.begin(), v.end()}; }
std::vector<float> toFloat(const std::vector<double>& v) { return {v.begin(), v.end()}; }

Medium isotropic(Medium m) {
  m.anisotropy = 0.0;
  m.anisotropyField = {};
  return m;
}

}  // namespace

// The medium on the orders' grid in its own fp32 scene of isotropic phase (the
// orders carry the phase in their lobes), with its single-scattering field
// computed, and its first moment where the medium's phase is anisotropic.
struct OrdersScene {
  Medium medium;  // with its phase: the lobes' g
  MarchSettings march;
  std::unique_ptr<DeviceScene> scene;
  std::vector<double> single;        // L_1 on the orders' grid
  std::vector<double> singleMoment;  // its first moment, or empty (isotropic)
  OrdersScene(const vk::Context& ctx, const Medium& input, const EnvironmentMap& env,
              const std::vector<LightDirection>& lights, const MarchSettings& m, int factor,
              const DeviceScene* computed = nullptr)
      : medium(factor > 1 ? coarsenMedium(input, factor) : input), march(m) {
    march.storage = {};       // fp32: the sums of many orders
    scene = std::make_unique<DeviceScene>(ctx, isotropic(medium), env, march.storage);
    if (computed) {
      single = toDouble(computed->downloadInscatter());
    } else {
      std::vector<float> moment;
      scene->computeInscatter(lights, march, {}, medium.anisotropic() ? &moment : nullptr);
      single = toDouble(scene->downloadInscatter());
      singleMoment = toDouble(moment);
    }
  }
  ScatteringOrders orders(const ScatteringOrderSettings& settings) {
    return ordersOfScattering(medium, single, singleMoment, settings,
                              [&](const std::vector<LightDirection>& dirs, const std::vector<double>& source,
                                  const std::vector<double>& lobe) {
                                std::vector<float> moment;
                                GatheredOrder g;
                                g.inscatter = toDouble(scene->gatherScattered(dirs, toFloat(source), toFloat(lobe), march,
                                                                              singleMoment.empty() ? nullptr : &moment));
                                g.moment = toDouble(moment);
                                return g;
                              });
  }
};

ScatteringTransport::ScatteringTransport(const vk::Context& ctx, const Medium& medium, const EnvironmentMap& env,
                                         const std::vector<LightDirection>& lights, const MarchSettings& march,
                                         int coarsening, const DeviceScene* computed)
    : factor_(std::max(1, coarsening)), fineGrid_(medium.grid), basis_(march.basis) {
  const auto t0 = std::chrono::steady_clock::now();
  const bool reuse = computed && factor_ == 1 && !medium.anisotropic() && computed->inscatterFieldCount() == 1 &&
            !computed->holdsMultipleScattering() && computed->grid().slotCount() == medium.grid.slotCount();
  scene_ = std::make_unique<OrdersScene>(ctx, medium, env, lights, march, factor_, reuse ? computed : nullptr);
  setupSeconds_ = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

ScatteringTransport::~ScatteringTransport() = default;

ScatteringOrders ScatteringTransport::orders(const Medium& current, const ScatteringOrderSettings& settings) {
  const auto t0 = std::chrono::steady_clock::now();
  if (current.grid.slotCount() != fineGrid_.slotCount())
    throw std::logic_error("ScatteringTransport::orders: the medium is not on the grid the transport was made for");
  Medium& m = scene_->medium;
  if (factor_ > 1) {
    Medium coarse = coarsenMedium(current, factor_);
    m.albedo = std::move(coarse.albedo);
    m.emission = std::move(coarse.emission);
  } else {
    m.albedo = current.albedo;
    m.emission = current.emission;
  }
  ScatteringOrders out = scene_->orders(settings);
  if (factor_ > 1) {
    auto upsampled = [&](const std::vector<double>& f) {
      VoxelField coarse(m.grid, 3);
      for (size_t i = 0; i < coarse.values.size(); ++i) coarse.values[i] = float(f[i]);
      return toDouble(upsampleField(m.grid, coarse, fineGrid_, factor_, basis_).values);
    };
    out.beyondSingle = upsampled(out.beyondSingle);
    if (!out.beyondSingleMoment.empty()) {  // plane by plane
      const size_t coarse = out.beyondSingleMoment.size() / 3;
      std::vector<double> fine;
      for (size_t c = 0; c < 3; ++c) {
        const std::vector<double> plane = upsampled(std::vector<double>(out.beyondSingleMoment.begin() + c * coarse,
                                                                        out.beyondSingleMoment.begin() + (c + 1) * coarse));
        fine.insert(fine.end(), plane.begin(), plane.end());
      }
      out.beyondSingleMoment = std::move(fine);
    }
  }
  out.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return out;
}

ScatteringOrders multipleScattering(const vk::Context& ctx, const Medium& medium, const EnvironmentMap& env,
                                    const std::vector<LightDirection>& lights, const MarchSettings& march,
                                    const ScatteringOrderSettings& settings, const DeviceScene* computed) {
  ScatteringTransport transport(ctx, medium, env, lights, march, settings.coarsening, computed);
  ScatteringOrders out = transport.orders(medium, settings);
  out.seconds += transport.setupSeconds();
  return out;
}

double multipleScatteringBound(const Medium& medium) {
  double albedoMax = 0.0, sigmaMax = 0.0;
  for (float a : medium.albedo.values) albedoMax = std::max(albedoMax, double(a));
  for (float s : medium.sigmaT.values) sigmaMax = std::max(sigmaMax, double(s));
  if (albedoMax <= 0.0 || sigmaMax <= 0.0) return 0.0;
  // The longest straight path through the grid box, in world units.
  const glm::dmat4 m = medium.grid.worldFromGrid();
  const glm::dvec3 d = glm::dvec3(medium.grid.dims());
  const double diagonal = glm::length(glm::dvec3(m * glm::dvec4(d, 0.0)));
  const double q = albedoMax * (1.0 - std::exp(-sigmaMax * diagonal));
  return q < 1.0 ? q / (1.0 - q) : std::numeric_limits<double>::infinity();
}

ScatteringEstimate estimateMultipleScattering(const vk::Context& ctx, const Medium& medium, const EnvironmentMap& env,
                                              const std::vector<LightDirection>& lights, const MarchSettings& march,
                                              const ScatteringOrderSettings& settings,
                                              const std::vector<Camera>& cameras) {
  const auto t0 = std::chrono::steady_clock::now();
  OrdersScene os(ctx, medium, env, lights, march, std::max(1, settings.coarsening));
  ScatteringEstimate e;
  e.orders = os.orders(settings);
  std::vector<Camera> small;
  for (Camera c : cameras) {
    const double s = std::min(1.0, 64.0 / std::max(c.width, c.height));
    c.width = std::max(1, int(std::lround(c.width * s)));
    c.height = std::max(1, int(std::lround(c.height * s)));
    small.push_back(c);
  }
  if (!small.empty()) {
    RayOperator op(*os.scene, small, os.march);
    vk::DeviceBuffer px(ctx, op.residualSize() * 4, "scattering estimate renders");
    auto rgb = [&] {
      op.render(px);
      std::vector<double> v;
      const auto f = px.view<const float>();
      for (size_t i = 0; i < f.size(); ++i)
        if (i % 4 != 3) v.push_back(f[i]);
      return v;
    };
    const std::vector<double> single = rgb();
    os.scene->setMultipleScattering(e.orders.beyondSingle);  // isotropic scene: the estimate's renders leave the phase out
    const std::vector<double> all = rgb();
    double d2 = 0.0, n2 = 0.0;
    for (size_t i = 0; i < all.size(); ++i) {
      d2 += (all[i] - single[i]) * (all[i] - single[i]);
      n2 += all[i] * all[i];
    }
    e.renderChange = n2 > 0.0 ? std::sqrt(d2 / n2) : 0.0;
  }
  e.orders.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return e;
}

std::string describe(const ScatteringOrders& o) {
  return fmt::format("{} orders of scattering{} ({}; estimated error left {:.2g}): multiple scattering is {:.1f}% of "
                     "the light the medium sends out, {:.1f} s",
                     o.orders,
                     o.extrapolatedShare > 0.0
                         ? fmt::format(" and the rest extrapolated ({:.1f}% of the light)", 100.0 * o.extrapolatedShare)
                         : "",
                     o.converged ? "converged" : "stopped at the order cap", o.tailEstimate, 100.0 * o.multipleShare,
                     o.seconds);
}

}  // namespace volstyle
