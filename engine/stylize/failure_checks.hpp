// Detectors for the regimes where the stylizer's methods fail (docs/ACCURACY.md "Where
// methods fail"): log-domain observations that have no logarithm, voxels no
// view (or only one view) sees, targets noisy enough that an unregularised
// solve fits the noise. Host-side and pure: stylize.cpp gathers the inputs on
// the device and turns the results into warnings and StylizeResult fields.
#pragma once

#include "io/image_io.hpp"

#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

namespace volstyle {

// ----- Log-domain (extinction) observations: o = −ln T, T = (L − Qo) / (L_bg − Qo).

// What one pixel channel's target says under the constant-Qo model.
enum class LogDomainPixel {
  Valid,            // 0 < T <= 1 (+ rounding): an optical depth >= 0
  AtOrBeyondQo,     // T <= 0: the target is at Qo or on the far side of it (log of a non-positive number)
  BeyondBackground, // T > 1: brighter (or, when Qo > L_bg, darker) than the background allows; would need σt < 0
  BackgroundAtQo,   // L_bg = Qo: the pixel carries no information about extinction
};

struct LogDomainObservation {
  LogDomainPixel kind = LogDomainPixel::Valid;
  double opticalDepth = 0.0;  // −ln T, for Valid only (T within rounding above 1 is taken as 1: depth 0)
};

// T within this much above 1 is rounding of an unattenuated background (depth 0),
// beyond it the target asks for negative extinction.
inline constexpr double kBackgroundTolerance = 1e-3;

// Works on either side of Qo: a medium darker than its background (Qo < L_bg)
// and a glowing one in front of a dark background (Qo > L_bg) both give 0 < T <= 1.
LogDomainObservation logDomainObservation(double target, double background, double qo);

// Pixel channels given weight 0 in one view, by cause.
struct LogDomainCounts {
  size_t atOrBeyondQo = 0;
  size_t beyondBackground = 0;
  size_t backgroundAtQo = 0;
  size_t total() const { return atOrBeyondQo + beyondBackground + backgroundAtQo; }
};

// "view 'a': 12 pixel channels at or below Qo, ..." or empty when nothing was rejected.
std::string describeLogDomainRejections(const std::string& viewName, const LogDomainCounts& counts,
                                        size_t weightedChannels, bool qoAboveBackground);

// Above this (max − min) / mean of the medium's own radiance, the log-domain
// extinction solve is warned that its premise (constant Qo) does not hold;
// the same fraction bounds how far solve.qo may sit from the medium's mean.
// Measured (tests/stylize/test_failure_regimes.cpp): the σt error of a 4-view
// solve is 0.05 at constant Qo, 0.10 at 1 % variation, 0.22 at 4 %, 0.32 at
// 10 %: it doubles by 1 %, so 10 % would warn far too late.
inline constexpr double kQoVariationWarn = 0.02;

// ----- Coverage: how many target views see each voxel the solve may change.

// A voxel counts as seen by a view when the view's W column of that voxel (summed
// over the view's weighted pixels) is at least this fraction of the view's
// largest column: a unit change there moves the view's pixels by at least 1e-4
// of what the most visible voxel does. Behind an optical depth of ln(1e4) ≈ 9.2
// a voxel falls below it.
inline constexpr double kSeenRelativeColumn = 1e-4;

struct CoverageSummary {
  size_t voxels = 0;               // voxels the solve may change (before coverage holds any fixed)
  size_t seenByNone = 0;           // no view's pixels depend on them
  size_t seenByOne = 0;            // one view only: set along that view's rays (stripes, paper §6)
  size_t seenByTwoOrMore = 0;
  size_t hiddenByOpticalDepth = 0; // of seenByNone: geometrically seen (by the same rule on the path-length W)
                                   // by some view, but behind too much extinction
  size_t tooFaint = 0;             // of seenByNone: geometrically seen, and no view's rays hold enough optical
                                   // depth to hide anything: their own extinction is too low to show
  std::vector<size_t> seenOnlyBy;  // per view: voxels seen by that view alone
  double fraction(size_t count) const { return voxels == 0 ? 0.0 : double(count) / double(voxels); }
};

// columns[v][slot]: view v's W column sum of the voxel in the solve's linearisation
// (blocks and channels summed); crossings[v][slot]: the same for the geometric W
// (path length of the view's rays through the voxel's basis support).
// candidate[slot] = 1 for voxels the solve may change. seenByAny (per slot) is
// set to 1 where at least one view sees the voxel.
CoverageSummary summariseCoverage(const std::vector<std::vector<double>>& columns,
                                  const std::vector<std::vector<double>>& crossings,
                                  const std::vector<uint8_t>& candidate, std::vector<uint8_t>& seenByAny);

// ----- Noise in the painted targets (semi-convergence of unregularised solves).

// Standard deviation of additive white noise per colour channel (RMS over
// R, G, B), by Immerkær's mask ("Fast noise variance estimation", CVIU 1996):
// [1 −2 1; −2 4 −2; 1 −2 1] annihilates locally linear structure. Immerkær
// averages |mask ∗ I|; we take the median (σ = median / (6 · 0.6745), as
// Donoho's MAD estimator does), so that the silhouette edges of a clean
// render, a minority of the pixels, do not pass for noise. Only 3×3
// neighbourhoods whose nine pixels all have weight > 0 count (weights: per
// pixel, empty = all). Returns 0 when no neighbourhood qualifies.
double estimateNoiseSigma(const ImageRGBA& image, std::span<const float> weight);

// Above this σ / mean luminance of the weighted pixels, an unregularised solve
// is warned that it will fit noise.
inline constexpr double kNoiseWarnRelative = 0.01;

}  // namespace volstyle
