// Storage precision of the fields the ray march reads (issue 7 item 2): fp32, or
// fp16 packed two per 32-bit word and widened with unpackHalf2x16 in the shaders.
// Only STORAGE is 16-bit: every sum (quadrature, Wᵀ atomics, in-scatter, dots and
// reductions) stays fp32 on the device and double in the CPU twin.
//
// Also here: the exact float -> half rounding both sides use (round to nearest
// even, saturating at +-65504, the same integer steps as halfBits() in
// shaders/include/volstyle/common.glsl), and the check that says, before a solve,
// whether a field survives half storage.
#pragma once

#include <cstdint>
#include <span>
#include <string>
#include <vector>

namespace volstyle {

enum class Precision { Fp32, Fp16 };
const char* name(Precision p);  // "fp32" | "fp16"

// Per field group: what the march reads (sigma_t, emission, albedo, in-scatter)
// and the solver's unknown vector as W reads it (Wᵀ writes fp32 gradients).
struct StoragePrecision {
  Precision sigmaT = Precision::Fp32;
  Precision emission = Precision::Fp32;
  Precision albedo = Precision::Fp32;
  Precision lscat = Precision::Fp32;
  Precision unknown = Precision::Fp32;

  static StoragePrecision uniform(Precision p) { return {p, p, p, p, p}; }
  uint32_t halfMask() const;  // VS_HALF_* bits (gpu_layout.h), the VS_SC_PRECISION specialization constant
  bool anyHalf() const { return halfMask() != 0; }
  bool operator==(const StoragePrecision&) const = default;
};
std::string describe(const StoragePrecision& s);  // e.g. "sigma_t fp16, emission fp16, ..., unknowns fp32"

// IEEE binary16 limits.
inline constexpr float kHalfMax = 65504.0f;              // largest finite half
inline constexpr float kHalfMinNormal = 6.103515625e-5f;  // 2^-14: below it, fewer than 11 significant bits

// float -> half bits, round to nearest even; |x| >= 65504 saturates to +-65504 (never
// inf: a saturated field is wrong, an inf one poisons every ray through it); NaN -> NaN.
uint16_t halfBits(float x);
float floatFromHalfBits(uint16_t h);
inline float roundToHalf(float x) { return floatFromHalfBits(halfBits(x)); }
// What the device stores for `x`: x rounded to half when p is Fp16, else x itself.
inline float stored(Precision p, float x) { return p == Precision::Fp16 ? roundToHalf(x) : x; }
// The device layout of a half field: element i in bits 16*(i&1) of word i/2 (unpackHalf2x16 order).
std::vector<uint32_t> packHalves(std::span<const float> values);

// How a field fares in half storage, measured by rounding every value.
struct HalfFieldStats {
  size_t count = 0, nonzero = 0;
  size_t overflow = 0;   // |v| > 65504 (saturated) or non-finite
  size_t belowNormal = 0;  // 0 < |v| < 2^-14: subnormal or flushed to 0 (exact only if already a half there)
  size_t coarse = 0;       // relative rounding error > kHalfCoarseRelError: fewer than 3 significant digits kept
  double maxAbs = 0, minNonzeroAbs = 0;
  double sumAbs = 0, sumAbsError = 0;  // L1 of the values and of their rounding errors
  double maxRelError = 0;              // over nonzero finite values
  double l1RelativeError() const { return sumAbs > 0 ? sumAbsError / sumAbs : 0.0; }
};
HalfFieldStats measureHalfStorage(std::span<const float> values);

// The rule (a pure function of the statistics): half storage is refused for a field
//  - when any value exceeds 65504 (it would saturate), or
//  - when more than kHalfMaxCoarseShare of its nonzero values would be rounded by more
//    than kHalfCoarseRelError relative, i.e. keep fewer than 3 significant digits.
//    In half's normal range the rounding error is at most 2^-11 = 4.9e-4, so only
//    values below 6.1e-5 (subnormal) can; a field whose detail lives there (a thin
//    haze in a scene of large dynamic range) is refused, while one whose small values
//    are already halves (a VDB saved as half: gaffer_smoke) rounds exactly and passes.
// `reason` says which, in plain words with the numbers, and is empty when ok.
inline constexpr double kHalfCoarseRelError = 1e-3;
inline constexpr double kHalfMaxCoarseShare = 0.01;
struct HalfVerdict {
  bool ok = true;
  std::string reason;
};
HalfVerdict halfStorageVerdict(const HalfFieldStats& stats);

}  // namespace volstyle
