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

#include "volume/medium.hpp"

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
  size_t overflow = 0;     // |v| > 65504 (saturated) or non-finite
  size_t belowNormal = 0;  // 0 < |v| < 2^-14: subnormal or flushed to 0 (exact only if already a half there)
  size_t coarse = 0;       // relative rounding error > kHalfCoarseRelError: fewer than 3 significant digits kept
  double maxAbs = 0, minNonzeroAbs = 0;
  double maxAbsError = 0;              // largest |half(v) - v|
  double sumAbs = 0, sumAbsError = 0;  // L1 of the values and of their rounding errors
  double maxRelError = 0;              // over nonzero finite values
  // Extinction only (measureExtinctionHalfStorage): the largest change of the
  // transmittance from a grid face to any voxel along any grid line (x, y and z,
  // world step lengths), what a render sees of sigma_t's rounding; -1: not measured.
  double maxTransmittanceError = -1;
  double l1RelativeError() const { return sumAbs > 0 ? sumAbsError / sumAbs : 0.0; }
};
HalfFieldStats measureHalfStorage(std::span<const float> values);
HalfFieldStats measureExtinctionHalfStorage(const Medium& medium);

// The rule (a pure function of the statistics). Half storage is refused for a field
//  - when any value exceeds 65504 (it would saturate);
//  - when its largest rounding error exceeds kHalfCoarseRelError of its largest
//    value: a field so small (largest below ~3e-5) that half keeps fewer than 3
//    significant digits even of its peak;
//  - for extinction, when the transmittance along some grid line changes by more
//    than kHalfMaxTransmittanceError: the optical depth sits in values below 6.1e-5
//    (subnormal: absolute steps of 6e-8) over long world paths, e.g. a haze of
//    sigma_t ~1e-6 per metre across kilometres beside a dense cloud of ~1 per metre.
// Small values alone do not refuse: half's normal range keeps every value within
// 2^-11 = 4.9e-4, and subnormal ones err by at most 3e-8 absolute, which a render
// sees only through the optical depth (hence the transmittance test).
// `reason` says which, in plain words with the numbers, and is empty when ok.
inline constexpr double kHalfCoarseRelError = 1e-3;
inline constexpr double kHalfMaxTransmittanceError = 1e-3;
struct HalfVerdict {
  bool ok = true;
  std::string reason;
};
HalfVerdict halfStorageVerdict(const HalfFieldStats& stats);

}  // namespace volstyle
