#include "stylize/residual_causes.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>

namespace volstyle {

std::string_view name(ResidualCause cause) {
  switch (cause) {
    case ResidualCause::None: return "none";
    case ResidualCause::MoreIterations: return "more_iterations";
    case ResidualCause::Regularisation: return "regularization";
    case ResidualCause::ConflictingViews: return "conflicting_views";
    case ResidualCause::BeyondReach: return "beyond_reach";
    case ResidualCause::FinerThanGrid: return "finer_than_grid";
  }
  return "?";
}

namespace {

using Vec = solve::DeviceSpace::Vec;

// D² (W a − o)² per residual entry, on the host (one W).
std::vector<double> squaredResidual(solve::DeviceSpace& space, const Vec& a, const ResidualCausesInput& in) {
  auto y = space.residual();
  space.applyW(a, y);
  const std::vector<float> wa = space.download(y);
  std::vector<double> out(wa.size());
  for (size_t k = 0; k < wa.size(); ++k) {
    const double d = double(wa[k]) - in.observations[k];
    out[k] = double(in.weights[k]) * d * d;
  }
  return out;
}

double sumOver(const std::vector<double>& e, std::pair<size_t, size_t> range) {
  double s = 0.0;
  for (size_t k = range.first; k < range.second; ++k) s += e[k];
  return s;
}

// The Jacobi preconditioner of an unregularised problem from its row sums.
std::vector<float> inverted(std::span<const float> rowSums) {
  std::vector<float> inv(rowSums.size());
  for (size_t i = 0; i < rowSums.size(); ++i) {
    const double m = rowSums[i];
    inv[i] = float(std::min(m > 0.0 && std::isfinite(m) ? 1.0 / m : 1.0, 1e15));  // as stylize's (see there)
  }
  return inv;
}

}  // namespace

ResidualCauses explainResidual(const ResidualCausesInput& in) {
  const auto start = std::chrono::steady_clock::now();
  solve::DeviceSpace& space = in.space;
  ResidualCauses out;
  out.measured = true;
  out.stageIterations = in.stageIterations;
  const size_t views = in.viewEntries.size();

  solve::SolveSettings rules = in.stopRules;
  rules.maxIterations = in.stageIterations;
  rules.onIteration = nullptr;
  // What could be removed is asked, so no stop at a noise or model-error level.
  rules.residualAbsoluteTolerance = 0.0;
  auto continued = [&](const solve::LeastSquaresProblem<Vec>& problem, Vec& a) {
    const solve::SolveReport r = solve::solveBounded(space, problem, a, rules);
    out.stepsTaken += r.solution.iteration;
    // A stage that stops for lack of progress has done what it can too.
    out.stagesConverged = out.stagesConverged && r.stopReason != solve::StopReason::MaxIterations;
  };

  const std::vector<double> e0 = squaredResidual(space, in.answer, in);
  for (size_t v = 0; v < views; ++v) out.viewFinal.push_back(sumOver(e0, in.viewEntries[v]));
  for (double x : out.viewFinal) out.finalSquared += x;

  // 1. More iterations of the same problem (only if the solve ran out of them).
  Vec a = space.unknown();
  space.copy(in.answer, a);
  std::vector<double> eMore = e0;
  if (in.stoppedAtIterationCap) {
    continued(in.problem, a);
    eMore = squaredResidual(space, a, in);
  }
  // 2. Without regularisation, from there.
  std::optional<Vec> precond;
  if (!in.dataRowSums.empty()) precond = space.unknownFrom(inverted(in.dataRowSums));
  const solve::LeastSquaresProblem<Vec> unregularised{in.problem.observations, in.problem.residualWeights, {},
                                                      nullptr, in.problem.freeMask, precond ? &*precond : nullptr};
  const solve::Regularisation& reg = in.problem.regularisation;
  const bool regularised = reg.laplacian > 0.0 || reg.magnitude > 0.0 || reg.prior > 0.0;
  std::vector<double> eFree = eMore;
  if (regularised) {
    continued(unregularised, a);
    eFree = squaredResidual(space, a, in);
  }
  // 3. Each view alone, from the unregularised joint answer.
  std::vector<double> eAlone(e0.size(), 0.0);
  if (views == 1) {
    eAlone = eFree;
  } else {
    std::vector<float> viewWeights(in.weights.size());
    Vec wm = space.residual(), aView = space.unknown();
    if (precond) space.applyW(*in.problem.freeMask, wm);
    for (size_t v = 0; v < views; ++v) {
      std::fill(viewWeights.begin(), viewWeights.end(), 0.0f);
      const auto [first, end] = in.viewEntries[v];
      std::copy(in.weights.begin() + first, in.weights.begin() + end, viewWeights.begin() + first);
      Vec wV = space.residualFrom(viewWeights);
      std::optional<Vec> viewPrecond;
      if (precond) {  // this view's own row sums: one mul, one Wᵀ
        Vec m = space.residual();
        space.copy(wm, m);
        space.mul(wV, m);
        Vec rows = space.unknown();
        space.applyWt(m, rows);
        viewPrecond = space.unknownFrom(inverted(space.download(rows)));
      }
      const solve::LeastSquaresProblem<Vec> alone{in.problem.observations, wV, {}, nullptr, in.problem.freeMask,
                                                  viewPrecond ? &*viewPrecond : nullptr};
      space.copy(a, aView);
      continued(alone, aView);
      const std::vector<double> e = squaredResidual(space, aView, in);
      std::copy(e.begin() + first, e.begin() + end, eAlone.begin() + first);
    }
  }

  // The shares, whole and per pixel.
  out.pixelCause.resize(views);
  for (size_t v = 0; v < views; ++v) {
    const auto [first, end] = in.viewEntries[v];
    double freeV = 0.0, aloneV = 0.0;
    out.pixelCause[v].assign((end - first) / 4, ResidualCause::None);
    for (size_t k = first; k < end; k += 4) {
      double parts[6] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
      for (size_t c = 0; c < 3; ++c) {
        const size_t i = k + c;
        const double b = in.beyondReachSquared[i];
        parts[size_t(ResidualCause::MoreIterations)] += e0[i] - eMore[i];
        parts[size_t(ResidualCause::Regularisation)] += eMore[i] - eFree[i];
        parts[size_t(ResidualCause::ConflictingViews)] += eFree[i] - eAlone[i];
        parts[size_t(ResidualCause::BeyondReach)] += b;
        parts[size_t(ResidualCause::FinerThanGrid)] += eAlone[i] - b;
        freeV += eFree[i];
        aloneV += eAlone[i];
        out.beyondReach += b;
      }
      size_t best = 0;
      for (size_t c = 1; c < 6; ++c)
        if (parts[c] > parts[best] && parts[c] > 0.0) best = c;
      out.pixelCause[v][(k - first) / 4] = ResidualCause(best);
    }
    out.viewConflict.push_back(std::max(0.0, freeV - aloneV));
  }
  // Whole-job shares from the stage totals (each clamped at 0, see the header).
  double eMoreSum = 0.0, eFreeSum = 0.0, eAloneSum = 0.0;
  for (size_t k = 0; k < e0.size(); ++k) eMoreSum += eMore[k], eFreeSum += eFree[k], eAloneSum += eAlone[k];
  out.moreIterations = std::max(0.0, out.finalSquared - eMoreSum);
  out.regularisation = std::max(0.0, eMoreSum - eFreeSum);
  out.conflictingViews = std::max(0.0, eFreeSum - eAloneSum);
  out.finerThanGrid = std::max(0.0, eAloneSum - out.beyondReach);
  out.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return out;
}

}  // namespace volstyle
