#include "stylize/failure_checks.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>

namespace volstyle {

LogDomainObservation logDomainObservation(double target, double background, double qo) {
  const double towardBackground = background - qo;
  // Relative to the magnitudes involved, so that a float-rounded Qo equal to the
  // background still counts as equal.
  if (!(std::abs(towardBackground) > 1e-6 * (std::abs(background) + std::abs(qo))))
    return {LogDomainPixel::BackgroundAtQo, 0.0};
  const double transmittance = (target - qo) / towardBackground;
  if (!(transmittance > 0.0)) return {LogDomainPixel::AtOrBeyondQo, 0.0};
  if (transmittance > 1.0 + kBackgroundTolerance) return {LogDomainPixel::BeyondBackground, 0.0};
  return {LogDomainPixel::Valid, -std::log(std::min(transmittance, 1.0))};
}

std::string describeLogDomainRejections(const std::string& viewName, const LogDomainCounts& counts,
                                        size_t weightedChannels, bool qoAboveBackground) {
  if (counts.total() == 0) return {};
  std::vector<std::string> parts;
  if (counts.atOrBeyondQo > 0)
    parts.push_back(fmt::format("{} {} Qo (log of a non-positive number)", counts.atOrBeyondQo,
                                qoAboveBackground ? "at or above" : "at or below"));
  if (counts.beyondBackground > 0)
    parts.push_back(fmt::format("{} {} than the background allows (they would need negative extinction)",
                                counts.beyondBackground, qoAboveBackground ? "darker" : "brighter"));
  if (counts.backgroundAtQo > 0)
    parts.push_back(fmt::format("{} where the background equals Qo (no information)", counts.backgroundAtQo));
  std::string joined;
  for (size_t i = 0; i < parts.size(); ++i) joined += (i == 0 ? "" : "; ") + parts[i];
  return fmt::format(
      "extinction, view '{}': {} of {} weighted pixel channels ({:.1f}%) cannot be used by the log-domain solve and "
      "were given weight 0: {}. Check solve.qo against the painting and the background, or paint those pixels "
      "between Qo and the background",
      viewName, counts.total(), weightedChannels, 100.0 * double(counts.total()) / double(std::max<size_t>(weightedChannels, 1)),
      joined);
}

CoverageSummary summariseCoverage(const std::vector<std::vector<double>>& columns,
                                  const std::vector<std::vector<double>>& crossings,
                                  const std::vector<uint8_t>& candidate, std::vector<uint8_t>& seenByAny) {
  const size_t views = columns.size(), slots = candidate.size();
  CoverageSummary summary;
  summary.seenOnlyBy.assign(views, 0);
  seenByAny.assign(slots, 0);
  // Per view, relative to its largest column. A view that sees nothing at all
  // (largest 0) sees no voxel: the threshold stays above every column.
  auto thresholds = [&](const std::vector<std::vector<double>>& sums) {
    std::vector<double> threshold(views, 0.0);
    for (size_t v = 0; v < views; ++v) {
      double largest = 0.0;
      for (size_t s = 0; s < slots; ++s)
        if (candidate[s]) largest = std::max(largest, sums[v][s]);
      threshold[v] = largest > 0.0 ? kSeenRelativeColumn * largest : std::numeric_limits<double>::infinity();
    }
    return threshold;
  };
  const std::vector<double> threshold = thresholds(columns), crossingThreshold = thresholds(crossings);
  for (size_t s = 0; s < slots; ++s) {
    if (!candidate[s]) continue;
    ++summary.voxels;
    size_t seen = 0, only = 0;
    bool crossed = false;
    for (size_t v = 0; v < views; ++v) {
      if (columns[v][s] >= threshold[v]) {
        ++seen;
        only = v;
      }
      crossed = crossed || crossings[v][s] >= crossingThreshold[v];
    }
    if (seen == 0) {
      ++summary.seenByNone;
      if (crossed) ++summary.hiddenByOpticalDepth;
    } else {
      seenByAny[s] = 1;
      if (seen == 1) {
        ++summary.seenByOne;
        ++summary.seenOnlyBy[only];
      } else {
        ++summary.seenByTwoOrMore;
      }
    }
  }
  return summary;
}

double estimateNoiseSigma(const ImageRGBA& image, std::span<const float> weight) {
  const int w = image.width, h = image.height;
  if (w < 3 || h < 3) return 0.0;
  auto usable = [&](int x, int y) {
    const size_t i = size_t(y) * w + x;
    if (!weight.empty() && !(weight[i] > 0.0f)) return false;
    for (int c = 0; c < 3; ++c)
      if (!std::isfinite(image.rgba[i * 4 + c])) return false;
    return true;
  };
  double variance = 0.0;
  for (int c = 0; c < 3; ++c) {
    auto at = [&](int x, int y) { return double(image.rgba[(size_t(y) * w + x) * 4 + c]); };
    std::vector<double> responses;
    for (int y = 1; y + 1 < h; ++y)
      for (int x = 1; x + 1 < w; ++x) {
        bool ok = true;
        for (int dy = -1; dy <= 1 && ok; ++dy)
          for (int dx = -1; dx <= 1 && ok; ++dx) ok = usable(x + dx, y + dy);
        if (!ok) continue;
        responses.push_back(std::abs(4.0 * at(x, y) - 2.0 * (at(x - 1, y) + at(x + 1, y) + at(x, y - 1) + at(x, y + 1)) +
                                     (at(x - 1, y - 1) + at(x + 1, y - 1) + at(x - 1, y + 1) + at(x + 1, y + 1))));
      }
    if (responses.empty()) return 0.0;
    auto middle = responses.begin() + responses.size() / 2;
    std::nth_element(responses.begin(), middle, responses.end());
    // White noise of σ gives responses of standard deviation 6σ (Σ mask² = 36),
    // whose median absolute value is 0.6745 · 6σ.
    const double sigma = *middle / (6.0 * 0.6745);
    variance += sigma * sigma / 3.0;
  }
  return std::sqrt(variance);
}

}  // namespace volstyle
