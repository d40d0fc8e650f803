// The outer loop of a solve with multiple scattering. stylize() holds the
// orders of scattering of a pass's start fixed (they depend on the albedo and
// emission it solves for); after each pass it renders the answer with its own
// orders, and when that moves the target residual by more than `tolerance` of
// it, solves again from a damped start in the same scene (the in-scatter
// field, the operator, the coverage and the preconditioner are kept), holding
// the same step between the held orders and the answer's.
#pragma once

#include "volume/medium.hpp"

#include <cmath>

namespace volstyle {

struct ScatteringPass {
  double heldResidual = 0.0;  // relative target residual with the orders the solve held (its start's)
  double ownResidual = 0.0;   // the same answer rendered with its own orders
  int iterations = 0;
  double seconds = 0.0;       // the pass's solve, its orders and its two renders
};

struct ScatteringPassSettings {
  int maxPasses = 3;
  double tolerance = 0.05;  // |own - held| <= tolerance * held: the held orders no longer move the answer
  bool converged(const ScatteringPass& p) const {
    return std::abs(p.ownResidual - p.heldResidual) <= tolerance * p.heldResidual;
  }
};

// The next pass's start, between this pass's start and its answer (albedo and
// emission; the rest is the answer's). A pass solves with the orders of its
// start held, so the answer overshoots: in a one-voxel model r = ρ (L1 + S(ρ)),
// S ∝ ρ, the map start -> answer has slope −k at the fixed point, k = S / (L1 +
// S), and the step ω = 1/(1 + k) from the start toward the answer cancels it
// (a Newton step of that model). k = `multipleShare`, the held orders' share
// of what the medium sends out.
Medium dampedStart(const Medium& start, const Medium& answer, double multipleShare);
inline double dampingStep(double multipleShare) { return 1.0 / (1.0 + multipleShare); }  // ω

}  // namespace volstyle
