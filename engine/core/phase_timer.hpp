// Wall time of a run's named phases, each from the end of the one before, for
// the phase tables in report.json and the log (where the time to a result goes).
#pragma once

#include <chrono>
#include <string>
#include <utility>
#include <vector>

namespace volstyle {

struct PhaseTime {
  std::string phase;
  double seconds = 0.0;
};

class PhaseTimer {
 public:
  using Clock = std::chrono::steady_clock;

  // Ends the current phase now, under `name`.
  void mark(std::string name) {
    const Clock::time_point now = Clock::now();
    phases_.push_back({std::move(name), std::chrono::duration<double>(now - last_).count()});
    last_ = now;
  }
  // Phases measured elsewhere (a callee's own table), as part of this one's
  // current phase: added under "prefix/name"; the current phase keeps running.
  void nest(const std::string& prefix, const std::vector<PhaseTime>& inner) {
    for (const PhaseTime& p : inner) nested_.push_back({prefix + "/" + p.phase, p.seconds});
  }
  const std::vector<PhaseTime>& phases() const { return phases_; }
  const std::vector<PhaseTime>& nested() const { return nested_; }

 private:
  Clock::time_point last_ = Clock::now();
  std::vector<PhaseTime> phases_, nested_;
};

}  // namespace volstyle
