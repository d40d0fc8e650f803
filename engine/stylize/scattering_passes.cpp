#include "stylize/scattering_passes.hpp"

namespace volstyle {

Medium dampedStart(const Medium& start, const Medium& answer, double multipleShare) {
  const double omega = dampingStep(multipleShare);
  Medium next = answer;
  for (size_t i = 0; i < next.albedo.values.size(); ++i)
    next.albedo.values[i] = float((1.0 - omega) * start.albedo.values[i] + omega * answer.albedo.values[i]);
  for (size_t i = 0; i < next.emission.values.size(); ++i)
    next.emission.values[i] = float((1.0 - omega) * start.emission.values[i] + omega * answer.emission.values[i]);
  return next;
}

}  // namespace volstyle
