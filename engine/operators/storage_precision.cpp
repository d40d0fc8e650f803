#include "operators/storage_precision.hpp"

#include <volstyle/gpu_layout.h>

#include <fmt/format.h>

#include <bit>
#include <cmath>

namespace volstyle {

const char* name(Precision p) { return p == Precision::Fp16 ? "fp16" : "fp32"; }

uint32_t StoragePrecision::halfMask() const {
  auto bit = [](Precision p, uint32_t b) { return p == Precision::Fp16 ? b : 0u; };
  return bit(sigmaT, VS_HALF_SIGMA_T) | bit(emission, VS_HALF_EMISSION) | bit(albedo, VS_HALF_ALBEDO) |
         bit(lscat, VS_HALF_LSCAT) | bit(unknown, VS_HALF_UNKNOWN);
}

std::string describe(const StoragePrecision& s) {
  return fmt::format("sigma_t {}, emission {}, albedo {}, in-scatter {}, unknowns {}", name(s.sigmaT),
                     name(s.emission), name(s.albedo), name(s.lscat), name(s.unknown));
}

// Integer-only, so that host and shader (halfBits in common.glsl) agree bit for bit
// whatever rounding mode a driver's own float->half conversion uses.
uint16_t halfBits(float x) {
  const uint32_t f = std::bit_cast<uint32_t>(x);
  const uint32_t sign = (f >> 16) & 0x8000u;
  const uint32_t a = f & 0x7FFFFFFFu;
  if (a > 0x7F800000u) return uint16_t(sign | 0x7E00u);   // NaN
  if (a >= 0x477FE000u) return uint16_t(sign | 0x7BFFu);  // >= 65504 (and inf): saturate
  if (a >= 0x38800000u) {                                 // normal half: drop 13 mantissa bits
    uint32_t h = (a - 0x38000000u) >> 13;
    const uint32_t rest = a & 0x1FFFu;
    if (rest > 0x1000u || (rest == 0x1000u && (h & 1u))) ++h;  // carries into the exponent correctly
    return uint16_t(sign | h);
  }
  // Subnormal half: units of 2^-24. x = m 2^(e-150) with the implicit bit in m.
  const uint32_t e = a >> 23;
  const uint32_t shift = 126u - e;  // >= 14 here
  if (shift > 24u) return uint16_t(sign);  // below 2^-25: rounds to 0
  const uint32_t m = (a & 0x7FFFFFu) | 0x800000u;
  uint32_t q = m >> shift;
  const uint32_t rest = m & ((1u << shift) - 1u), halfway = 1u << (shift - 1u);
  if (rest > halfway || (rest == halfway && (q & 1u))) ++q;
  return uint16_t(sign | q);
}

float floatFromHalfBits(uint16_t h) {
  const uint32_t sign = uint32_t(h & 0x8000u) << 16;
  const uint32_t e = (h >> 10) & 0x1Fu, m = h & 0x3FFu;
  if (e == 0x1F) return std::bit_cast<float>(sign | 0x7F800000u | (m << 13));
  if (e == 0) {
    const float v = std::ldexp(float(m), -24);  // exact
    return sign ? -v : v;
  }
  return std::bit_cast<float>(sign | ((e + 112u) << 23) | (m << 13));
}

std::vector<uint32_t> packHalves(std::span<const float> values) {
  std::vector<uint32_t> words((values.size() + 1) / 2, 0u);
  for (size_t i = 0; i < values.size(); ++i) words[i / 2] |= uint32_t(halfBits(values[i])) << (16 * (i & 1));
  return words;
}

HalfFieldStats measureHalfStorage(std::span<const float> values) {
  HalfFieldStats s;
  s.count = values.size();
  for (float v : values) {
    if (v == 0.0f) continue;
    ++s.nonzero;
    if (!std::isfinite(v)) {
      ++s.overflow;
      continue;
    }
    const double a = std::fabs(double(v));
    if (a > kHalfMax) ++s.overflow;
    if (a < kHalfMinNormal) ++s.belowNormal;
    s.maxAbs = std::max(s.maxAbs, a);
    s.minNonzeroAbs = s.minNonzeroAbs == 0 ? a : std::min(s.minNonzeroAbs, a);
    const double err = std::fabs(double(roundToHalf(v)) - double(v));
    s.maxAbsError = std::max(s.maxAbsError, err);
    s.sumAbs += a;
    s.sumAbsError += err;
    s.maxRelError = std::max(s.maxRelError, err / a);
    if (err > kHalfCoarseRelError * a) ++s.coarse;
  }
  return s;
}

HalfFieldStats measureExtinctionHalfStorage(const Medium& medium) {
  HalfFieldStats s = measureHalfStorage(medium.sigmaT.values);
  const SparseGrid& g = medium.grid;
  const glm::ivec3 n = g.dims();
  double worst = 0.0;
  for (int axis = 0; axis < 3; ++axis) {
    const double h = glm::length(glm::dvec3(g.worldFromIndex()[axis]));  // world length of one voxel step
    const int u = (axis + 1) % 3, v = (axis + 2) % 3;
    for (int j = 0; j < n[v]; ++j)
      for (int i = 0; i < n[u]; ++i) {
        double tau = 0.0, tauHalf = 0.0;
        for (int k = 0; k < n[axis]; ++k) {
          glm::ivec3 p;
          p[axis] = k, p[u] = i, p[v] = j;
          const uint32_t slot = g.slot(p);
          if (slot == kInvalidSlot) continue;
          const float sigma = medium.sigmaT.at(slot);
          if (sigma == 0.0f) continue;
          tau += double(sigma) * h;
          tauHalf += double(roundToHalf(sigma)) * h;
          // |e^-a - e^-b| = e^-min(a,b) (1 - e^-|a-b|), without cancellation.
          worst = std::max(worst, std::exp(-std::min(tau, tauHalf)) * -std::expm1(-std::fabs(tau - tauHalf)));
        }
      }
  }
  s.maxTransmittanceError = worst;
  return s;
}

HalfVerdict halfStorageVerdict(const HalfFieldStats& s) {
  if (s.overflow > 0)
    return {false, fmt::format("{} of its {} nonzero values exceed 65504, the largest finite half (largest {:.4g}); "
                               "half storage would clip them",
                               s.overflow, s.nonzero, s.maxAbs)};
  if (s.maxAbsError > kHalfCoarseRelError * s.maxAbs)
    return {false, fmt::format("its values are all small (largest {:.3g}, below half's normal range from 6.1e-5 "
                               "up), so half would keep fewer than 3 significant digits even of its largest values "
                               "(rounding error up to {:.2g}, {:.2g}% of the largest)",
                               s.maxAbs, s.maxAbsError, 100.0 * s.maxAbsError / s.maxAbs)};
  if (s.maxTransmittanceError > kHalfMaxTransmittanceError)
    return {false, fmt::format("half would change the transmittance along some grid lines by up to {:.2g} (limit "
                               "{:g}): much of its optical depth lies in values below 6.1e-5 (smallest {:.3g}, "
                               "largest {:.3g}; {:.1f}% of the nonzero values), where half keeps fewer than 3 "
                               "significant digits, over long paths",
                               s.maxTransmittanceError, kHalfMaxTransmittanceError, s.minNonzeroAbs, s.maxAbs,
                               100.0 * double(s.belowNormal) / double(std::max<size_t>(1, s.nonzero)))};
  return {};
}

}  // namespace volstyle
