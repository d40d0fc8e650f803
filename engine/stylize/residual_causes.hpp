// Why a solve's residual is not zero, measured rather than guessed.
//
// The job's answer a leaves the squared residual E = ‖D(W a − o)‖². It is split
// into causes, each what solving again without that cause removes. The
// continuations start from the answer and are thrown away afterwards (the
// volume written is the job's answer):
//
//   more iterations    the same problem, K steps further (only when the solve
//                      stopped at its iteration cap)                  E − E'
//   regularisation     the same data without the regularisation, from there
//                                                                     E' − E₁
//   conflicting views  each view solved alone (its weights only) from the
//                      unregularised answer: what it gives up for the others
//                                                                     E₁ − Σ_v E_v
//   beyond reach       pixel by pixel, the distance of the painting to what
//                      the unknowns can make that pixel within their bounds
//                      (the ReachReport): no solve reaches it         B
//   finer than grid    what even one view alone cannot reach beyond that:
//                      paint that changes faster than the unknowns' footprint
//                      in the image (or more iterations of that view alone)
//                                                                     Σ_v E_v − B
//
// The five telescope to E (each clamped at 0: a continuation that does not
// lower the residual explains none of it). Every stage is a bounded solve of
// K steps, so an ill-conditioned stage that has not converged leaves its rest
// to the stages after it; `stagesConverged` says whether that happened. Cost:
// K × (views + 1 or 2) solver steps, run by default only when the painting
// is not reached (StylizeSettings::explainResidual).
#pragma once

#include "solve/bounded_lsq.hpp"
#include "solve/device_space.hpp"

#include <cstdint>
#include <span>
#include <string>
#include <utility>
#include <vector>

namespace volstyle {

enum class ResidualCause : uint8_t {
  None = 0,  // no residual at that pixel (or masked)
  MoreIterations,
  Regularisation,
  ConflictingViews,
  BeyondReach,
  FinerThanGrid,
};
std::string_view name(ResidualCause cause);

struct ResidualCauses {
  bool measured = false;
  int stageIterations = 0;  // K
  double finalSquared = 0.0;  // E = Σ D² (W a − o)² of the job's answer, RGB over the target views
  double moreIterations = 0.0, regularisation = 0.0, conflictingViews = 0.0, beyondReach = 0.0, finerThanGrid = 0.0;
  // Per target view: its part of E, and how much of it the view gives up for
  // the others (its residual² after the unregularised joint continuation minus
  // after its own).
  std::vector<double> viewFinal, viewConflict;
  bool stagesConverged = true;  // every continuation stopped by a convergence rule, not its step limit
  int stepsTaken = 0;           // solver steps over all stages
  double seconds = 0.0;
  // Per target view, per pixel: the cause holding most of that pixel's
  // squared residual (None where it has none or no weight).
  std::vector<std::vector<ResidualCause>> pixelCause;
  double share(double part) const { return finalSquared > 0.0 ? part / finalSquared : 0.0; }
};

struct ResidualCausesInput {
  using Vec = solve::DeviceSpace::Vec;
  solve::DeviceSpace& space;
  const solve::LeastSquaresProblem<Vec>& problem;  // the job's
  const Vec& answer;                               // the job's solution a
  bool stoppedAtIterationCap = false;
  solve::SolveSettings stopRules;  // the job's; each stage replaces the step limit with K and drops level stops
  int stageIterations = 20;        // K
  std::span<const float> observations, weights;  // o and D² on the host, residual layout (RGBA per pixel)
  // D² dist(o, reachable interval)² per residual entry (0 where reachable).
  std::span<const float> beyondReachSquared;
  // [first, end) residual entries of each target view, and its pixel count.
  std::vector<std::pair<size_t, size_t>> viewEntries;
  // Wᵀ D² W m (m the free mask) when the job preconditions, else empty: the
  // unregularised stage's Jacobi preconditioner (its per-view stages measure their own).
  std::span<const float> dataRowSums;
};

ResidualCauses explainResidual(const ResidualCausesInput& in);

}  // namespace volstyle
