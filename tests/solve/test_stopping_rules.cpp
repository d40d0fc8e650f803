// Stopping rules where the solve fails without one: semi-convergence of an
// unregularised CGLS on noisy observations, and the discrepancy principle
// (SolveSettings::residualAbsoluteTolerance) that stops it near the error
// minimum without knowing the truth. Dense problems on the HostSpace.
#include "solve/bounded_lsq.hpp"
#include "solve/host_space.hpp"

#include <Eigen/Dense>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <iostream>
#include <random>

namespace volstyle::solve {
namespace {

using Eigen::MatrixXd;
using Eigen::VectorXd;

// A discretised 1-D blur (a smoothing kernel, like W's averaging along and
// across rays): singular values decay fast, the classic setting of
// semi-convergence (Hansen, "Discrete Inverse Problems", ch. 6).
MatrixXd blurMatrix(int n, double width) {
  MatrixXd w(n, n);
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) {
      const double d = (i - j) / width;
      w(i, j) = std::exp(-0.5 * d * d) / (width * std::sqrt(2.0 * M_PI));
    }
  return w;
}

struct NoisyProblem {
  MatrixXd w;
  VectorXd truth, observations, weights;
  double noiseSigma = 0.0;
};

NoisyProblem noisyBlur(uint64_t seed, double relativeNoise) {
  std::cout << "  seed " << seed << "\n";
  std::mt19937_64 rng(seed);
  const int n = 120;
  NoisyProblem p;
  p.w = blurMatrix(n, 3.0);
  p.truth.resize(n);
  for (int i = 0; i < n; ++i) p.truth[i] = 1.0 + 0.6 * std::sin(0.11 * i) + (i > 50 && i < 70 ? 0.8 : 0.0);
  const VectorXd clean = p.w * p.truth;
  p.noiseSigma = relativeNoise * clean.cwiseAbs().mean();
  std::normal_distribution<double> normal(0.0, p.noiseSigma);
  p.observations = clean;
  for (Eigen::Index i = 0; i < n; ++i) p.observations[i] += normal(rng);
  p.weights = VectorXd::Ones(n);
  return p;
}

// Relative error of CGLS after exactly k steps from zero, for k = 0..kMax.
std::vector<double> errorCurve(const NoisyProblem& p, int kMax) {
  std::vector<double> errors;
  for (int k = 0; k <= kMax; ++k) {
    HostSpace space(Eigen::SparseMatrix<double>(p.w.sparseView()), {});
    LeastSquaresProblem<VectorXd> problem{p.observations, p.weights};
    SolveSettings s;
    s.maxIterations = k;
    s.projectedGradientRelativeTolerance = 0.0;
    s.residualRelativeTolerance = 0.0;
    s.stagnationWindow = 1000;
    VectorXd a = VectorXd::Zero(p.w.cols());
    solveCgls(space, problem, a, s);
    errors.push_back((a - p.truth).norm() / p.truth.norm());
  }
  return errors;
}

TEST(StoppingRules, UnregularisedNoisySolveSemiConvergesAndTheDiscrepancyRuleStopsNearTheMinimum) {
  const NoisyProblem p = noisyBlur(4242, 0.01);
  const int kMax = 150;
  const std::vector<double> errors = errorCurve(p, kMax);
  const auto best = std::min_element(errors.begin(), errors.end());
  const int kBest = int(best - errors.begin());
  std::cout << "  CGLS relative error vs iterations (noise 1%):";
  for (int k : {0, 1, 2, 4, 8, 12, 16, 24, 32, 48, 64, 96, 128, 150}) std::cout << " k" << k << "=" << errors[k];
  std::cout << "\n  minimum " << *best << " at k = " << kBest << ", at k = " << kMax << ": " << errors[kMax] << "\n";
  // Semi-convergence: the error falls, then rises well above its minimum.
  EXPECT_GT(kBest, 1);
  EXPECT_LT(kBest, kMax / 2);
  EXPECT_GT(errors[kMax], 2.0 * *best);

  // The discrepancy principle: stop when ‖W a − o‖ <= τ σ sqrt(m), τ = 1.1.
  HostSpace space(Eigen::SparseMatrix<double>(p.w.sparseView()), {});
  LeastSquaresProblem<VectorXd> problem{p.observations, p.weights};
  SolveSettings s;
  s.maxIterations = kMax;
  s.projectedGradientRelativeTolerance = 0.0;
  s.residualAbsoluteTolerance = 1.1 * p.noiseSigma * std::sqrt(double(p.observations.size()));
  VectorXd a = VectorXd::Zero(p.w.cols());
  const SolveReport report = solveCgls(space, problem, a, s);
  const double stopError = (a - p.truth).norm() / p.truth.norm();
  std::cout << "  discrepancy rule: stopped at k = " << report.solution.iteration << " (" << report.stopMessage
            << "), error " << stopError << " = " << stopError / *best << " x the minimum\n";
  EXPECT_EQ(report.stopReason, StopReason::Residual);
  EXPECT_TRUE(report.converged());
  // The rule errs early, never late (late is where the error blows up): it
  // stops at or before the minimum, at an error close to the minimum's.
  EXPECT_LE(report.solution.iteration, kBest);
  EXPECT_LE(stopError, 1.25 * *best);
  EXPECT_LE(report.solution.residualNorm, s.residualAbsoluteTolerance);
}

// Wᵀ of the wrong sign: the "gradient" points uphill, f rises at once.
class WrongAdjointSpace : public HostSpace {
 public:
  using HostSpace::HostSpace;
  void applyWt(const Vec& x, Vec& y) const {
    HostSpace::applyWt(x, y);
    y = -y;
  }
};

TEST(StoppingRules, TheDivergenceFloorForFloatRoundingStillCatchesRealDivergence) {
  // stylize passes divergenceAbsoluteTolerance = ½(1e-5 ‖D o‖)² so that float
  // rounding near an optimal start is not called divergence; a real one (f
  // rising by far more) must still be.
  const NoisyProblem p = noisyBlur(99, 0.01);
  WrongAdjointSpace space(Eigen::SparseMatrix<double>(p.w.sparseView()), {});
  LeastSquaresProblem<VectorXd> problem{p.observations, p.weights};
  SolveSettings s;
  s.divergenceAbsoluteTolerance = 0.5 * 1e-10 * p.observations.squaredNorm();
  const VectorXd start = VectorXd::Constant(p.w.cols(), 0.5);
  VectorXd a = start;
  const SolveReport report = solveCgls(space, problem, a, s);
  std::cout << "  " << name(report.stopReason) << ": " << report.stopMessage << "\n";
  EXPECT_EQ(report.stopReason, StopReason::Divergence);
  EXPECT_LE((a - start).norm(), 1e-12 * start.norm()) << "the rising step is undone";
}

TEST(StoppingRules, DiscrepancyLevelMustBeNonNegative) {
  const NoisyProblem p = noisyBlur(1, 0.01);
  HostSpace space(Eigen::SparseMatrix<double>(p.w.sparseView()), {});
  LeastSquaresProblem<VectorXd> problem{p.observations, p.weights};
  SolveSettings s;
  s.residualAbsoluteTolerance = -1.0;
  VectorXd a = VectorXd::Zero(p.w.cols());
  EXPECT_THROW(solveCgls(space, problem, a, s), std::invalid_argument);
}

}  // namespace
}  // namespace volstyle::solve
