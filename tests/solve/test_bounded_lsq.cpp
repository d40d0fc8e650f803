// The least-squares solvers on the double-precision HostSpace, against dense
// Eigen references computed here: normal equations, closed forms, active-set
// enumeration and long projected-gradient runs. Problems are random with fixed
// seeds (each test traces its seed).
#include "solve/bounded_lsq.hpp"
#include "solve/host_space.hpp"

#include <Eigen/Dense>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <iostream>
#include <limits>
#include <numbers>
#include <optional>
#include <random>
#include <string>
#include <vector>

namespace volstyle::solve {
namespace {

using Eigen::MatrixXd;
using Eigen::VectorXd;
using Vec = HostSpace::Vec;

constexpr double kInf = std::numeric_limits<double>::infinity();

// A generator for one test's random problem; the seed is printed so that a
// failure can be replayed.
std::mt19937_64 seededGenerator(uint64_t seed) {
  std::cout << "  seed " << seed << "\n";
  return std::mt19937_64(seed);
}

VectorXd gaussianVector(Eigen::Index n, std::mt19937_64& rng, double sigma = 1.0) {
  std::normal_distribution<double> normal(0.0, sigma);
  VectorXd v(n);
  for (Eigen::Index i = 0; i < n; ++i) v[i] = normal(rng);
  return v;
}

VectorXd uniformVector(Eigen::Index n, std::mt19937_64& rng, double lo, double hi) {
  std::uniform_real_distribution<double> uniform(lo, hi);
  VectorXd v(n);
  for (Eigen::Index i = 0; i < n; ++i) v[i] = uniform(rng);
  return v;
}

MatrixXd gaussianMatrix(Eigen::Index rows, Eigen::Index cols, std::mt19937_64& rng) {
  std::normal_distribution<double> normal(0.0, 1.0 / std::sqrt(double(rows)));
  MatrixXd m(rows, cols);
  for (Eigen::Index j = 0; j < cols; ++j)
    for (Eigen::Index i = 0; i < rows; ++i) m(i, j) = normal(rng);
  return m;
}

// Like a ray march: every row touches a few unknowns with non-negative weights.
MatrixXd rayLikeMatrix(Eigen::Index rows, Eigen::Index cols, int perRow, std::mt19937_64& rng) {
  std::uniform_int_distribution<Eigen::Index> column(0, cols - 1);
  std::uniform_real_distribution<double> weight(0.1, 1.0);
  MatrixXd m = MatrixXd::Zero(rows, cols);
  for (Eigen::Index i = 0; i < rows; ++i)
    for (int k = 0; k < perRow; ++k) m(i, column(rng)) += weight(rng);
  return m;
}

// U diag(σ) Vᵀ with σ log-spaced from 1 down to `smallest`.
MatrixXd matrixWithSingularValues(Eigen::Index rows, Eigen::Index cols, double smallest, std::mt19937_64& rng) {
  const MatrixXd u = Eigen::HouseholderQR<MatrixXd>(gaussianMatrix(rows, cols, rng)).householderQ() *
                     MatrixXd::Identity(rows, cols);
  const MatrixXd v = Eigen::HouseholderQR<MatrixXd>(gaussianMatrix(cols, cols, rng)).householderQ() *
                     MatrixXd::Identity(cols, cols);
  VectorXd sigma(cols);
  for (Eigen::Index i = 0; i < cols; ++i) sigma[i] = std::pow(smallest, double(i) / double(cols - 1));
  return u * sigma.asDiagonal() * v.transpose();
}

// Graph Laplacian of an nx × ny × nz grid (7-point, Neumann): symmetric PSD.
MatrixXd gridLaplacian(int nx, int ny, int nz) {
  const int n = nx * ny * nz;
  MatrixXd l = MatrixXd::Zero(n, n);
  const auto index = [&](int x, int y, int z) { return x + nx * (y + ny * z); };
  for (int z = 0; z < nz; ++z)
    for (int y = 0; y < ny; ++y)
      for (int x = 0; x < nx; ++x) {
        const int i = index(x, y, z);
        const auto link = [&](int j) {
          l(i, j) -= 1.0;
          l(i, i) += 1.0;
        };
        if (x > 0) link(index(x - 1, y, z));
        if (x + 1 < nx) link(index(x + 1, y, z));
        if (y > 0) link(index(x, y - 1, z));
        if (y + 1 < ny) link(index(x, y + 1, z));
        if (z > 0) link(index(x, y, z - 1));
        if (z + 1 < nz) link(index(x, y, z + 1));
      }
  return l;
}

// A problem in dense form: the test's own objective, gradient and direct
// solutions, and the HostSpace / problem view handed to the solver.
struct DenseProblem {
  MatrixXd w;  // W
  VectorXd observations;
  VectorXd residualWeights;  // D²
  MatrixXd laplacian;        // empty when regularisation.laplacian == 0
  Regularisation regularisation;
  VectorXd prior;
  VectorXd lower, upper;
  std::optional<VectorXd> freeMask;
  std::optional<VectorXd> preconditioner;  // M⁻¹, handed to the solver when set

  Eigen::Index unknowns() const { return w.cols(); }

  MatrixXd hessian() const {
    MatrixXd a = w.transpose() * residualWeights.asDiagonal() * w;
    if (regularisation.laplacian > 0.0) a += regularisation.laplacian * laplacian * laplacian;
    a.diagonal().array() += regularisation.magnitude + regularisation.prior;
    return a;
  }
  VectorXd rhs() const {
    VectorXd b = w.transpose() * residualWeights.cwiseProduct(observations);
    if (regularisation.prior > 0.0) b += regularisation.prior * prior;
    return b;
  }
  double objective(const VectorXd& a) const {
    const VectorXd r = w * a - observations;
    double f = 0.5 * r.dot(residualWeights.cwiseProduct(r));
    if (regularisation.laplacian > 0.0) f += 0.5 * regularisation.laplacian * (laplacian * a).squaredNorm();
    f += 0.5 * regularisation.magnitude * a.squaredNorm();
    if (regularisation.prior > 0.0) f += 0.5 * regularisation.prior * (a - prior).squaredNorm();
    return f;
  }
  VectorXd gradient(const VectorXd& a) const { return hessian() * a - rhs(); }
  // ‖P g‖: zero on fixed variables and on those a bound holds.
  double projectedGradientNorm(const VectorXd& a) const {
    VectorXd g = gradient(a);
    for (Eigen::Index i = 0; i < g.size(); ++i) {
      const bool held = (a[i] <= lower[i] && g[i] > 0.0) || (a[i] >= upper[i] && g[i] < 0.0);
      if (held || (freeMask && (*freeMask)[i] == 0.0)) g[i] = 0.0;
    }
    return g.norm();
  }
  bool feasible(const VectorXd& a) const {
    return (a.array() >= lower.array()).all() && (a.array() <= upper.array()).all();
  }
  // The unconstrained optimum over the free variables (fixed ones at `start`).
  VectorXd directSolution(const VectorXd& start) const {
    const MatrixXd a = hessian();
    const VectorXd b = rhs();
    if (!freeMask) return a.ldlt().solve(b);
    std::vector<Eigen::Index> free;
    for (Eigen::Index i = 0; i < unknowns(); ++i)
      if ((*freeMask)[i] != 0.0) free.push_back(i);
    VectorXd fixedPart = start;
    for (Eigen::Index i : free) fixedPart[i] = 0.0;
    const VectorXd reducedRhs = b - a * fixedPart;
    MatrixXd aff(free.size(), free.size());
    VectorXd bf(free.size());
    for (size_t i = 0; i < free.size(); ++i) {
      bf[i] = reducedRhs[free[i]];
      for (size_t j = 0; j < free.size(); ++j) aff(i, j) = a(free[i], free[j]);
    }
    const VectorXd xf = aff.ldlt().solve(bf);
    VectorXd x = fixedPart;
    for (size_t i = 0; i < free.size(); ++i) x[free[i]] = xf[i];
    return x;
  }

  HostSpace space() const {
    HostSpace::Matrix l;
    if (regularisation.laplacian > 0.0) l = laplacian.sparseView();
    return HostSpace(w.sparseView(), l, lower, upper);
  }
  LeastSquaresProblem<Vec> view() const {
    return {.observations = observations,
            .residualWeights = residualWeights,
            .regularisation = regularisation,
            .prior = regularisation.prior > 0.0 ? &prior : nullptr,
            .freeMask = freeMask ? &*freeMask : nullptr,
            .preconditioner = preconditioner ? &*preconditioner : nullptr};
  }
};

DenseProblem unboundedProblem(MatrixXd w, VectorXd observations, VectorXd residualWeights) {
  DenseProblem p;
  const Eigen::Index n = w.cols();
  p.w = std::move(w);
  p.observations = std::move(observations);
  p.residualWeights = std::move(residualWeights);
  p.prior = VectorXd::Zero(n);
  p.lower = VectorXd::Constant(n, -kInf);
  p.upper = VectorXd::Constant(n, kInf);
  return p;
}

double relativeDifference(double value, double reference) {
  return std::abs(value - reference) / std::max(std::abs(reference), 1e-300);
}

double relativeError(const VectorXd& value, const VectorXd& reference) {
  return (value - reference).norm() / std::max(reference.norm(), 1e-300);
}

std::string logText(const SolveReport& report) {
  std::string text = std::string(name(report.stopReason)) + ": " + report.stopMessage + "\n";
  for (const IterationRecord& record : report.log) text += describe(record) + "\n";
  return text;
}

// The exact bounded optimum of a tiny strictly convex problem: every
// combination of free / at-lower / at-upper, solved on its free variables; the
// optimum is the feasible candidate of least objective (it is one of them).
VectorXd enumerateBoundedOptimum(const DenseProblem& p) {
  const Eigen::Index n = p.unknowns();
  const MatrixXd a = p.hessian();
  const VectorXd b = p.rhs();
  VectorXd best;
  double bestObjective = kInf;
  int64_t combinations = 1;
  for (Eigen::Index i = 0; i < n; ++i) combinations *= 3;
  for (int64_t code = 0; code < combinations; ++code) {
    VectorXd x = VectorXd::Zero(n);
    std::vector<Eigen::Index> free;
    bool possible = true;
    int64_t digits = code;
    for (Eigen::Index i = 0; i < n; ++i, digits /= 3) {
      const int state = int(digits % 3);
      if (state == 0) free.push_back(i);
      const double bound = state == 1 ? p.lower[i] : p.upper[i];
      if (state != 0 && !std::isfinite(bound)) possible = false;
      if (state != 0) x[i] = bound;
    }
    if (!possible) continue;
    if (!free.empty()) {
      const VectorXd reducedRhs = b - a * x;
      MatrixXd aff(free.size(), free.size());
      VectorXd bf(free.size());
      for (size_t i = 0; i < free.size(); ++i) {
        bf[i] = reducedRhs[free[i]];
        for (size_t j = 0; j < free.size(); ++j) aff(i, j) = a(free[i], free[j]);
      }
      const VectorXd xf = aff.ldlt().solve(bf);
      for (size_t i = 0; i < free.size(); ++i) x[free[i]] = xf[i];
    }
    if (!p.feasible(x)) continue;
    const double f = p.objective(x);
    if (f < bestObjective) {
      bestObjective = f;
      best = x;
    }
  }
  return best;
}

// The bounded optimum by projected gradient with step 1/‖A‖, run to a fixed
// point (the test keeps A well conditioned, so this is exact to rounding).
VectorXd projectedGradientOptimum(const DenseProblem& p) {
  const MatrixXd a = p.hessian();
  const VectorXd b = p.rhs();
  const double lipschitz = Eigen::SelfAdjointEigenSolver<MatrixXd>(a).eigenvalues().maxCoeff();
  VectorXd x = VectorXd::Zero(p.unknowns()).cwiseMax(p.lower).cwiseMin(p.upper);
  for (int k = 0; k < 400000; ++k) {
    const VectorXd next = (x - (a * x - b) / lipschitz).cwiseMax(p.lower).cwiseMin(p.upper);
    const double change = (next - x).norm();
    x = next;
    if (change <= 1e-16 * (1.0 + x.norm())) break;
  }
  return x;
}

SolveSettings tightSettings(int maxIterations) {
  SolveSettings settings;
  settings.maxIterations = maxIterations;
  settings.projectedGradientRelativeTolerance = 1e-10;
  settings.residualRelativeTolerance = 1e-12;
  return settings;
}

TEST(Cgls, ConsistentSystemReachesRelativeResidualAndMatchesNormalEquations) {
  const uint64_t seed = 1001;
  SCOPED_TRACE("seed " + std::to_string(seed));
  std::mt19937_64 rng = seededGenerator(seed);
  const VectorXd truth = gaussianVector(40, rng);
  const MatrixXd w = gaussianMatrix(90, 40, rng);
  DenseProblem p = unboundedProblem(w, w * truth, uniformVector(90, rng, 0.5, 2.0));
  HostSpace space = p.space();
  VectorXd a = VectorXd::Zero(40);
  SolveSettings settings;
  settings.projectedGradientRelativeTolerance = 0.0;
  settings.residualRelativeTolerance = 1e-9;
  const SolveReport report = solveCgls(space, p.view(), a, settings);

  EXPECT_EQ(report.stopReason, StopReason::Residual) << logText(report);
  const double relativeResidual = report.solution.residualNorm / report.weightedObservationNorm;
  EXPECT_LE(relativeResidual, 1e-8);
  EXPECT_LE(report.solution.iteration, 40);
  const VectorXd direct = p.directSolution(a);
  EXPECT_LE(relativeError(a, direct), 1e-7);
  EXPECT_LE(relativeError(a, truth), 1e-7);
  std::cout << "  CGLS consistent: " << report.solution.iteration << " iterations, relative residual "
            << relativeResidual << "\n";
}

TEST(Cgls, RegularisedUnconstrainedMatchesNormalEquations) {
  const uint64_t seed = 1002;
  SCOPED_TRACE("seed " + std::to_string(seed));
  std::mt19937_64 rng = seededGenerator(seed);
  const int n = 4 * 4 * 3;
  DenseProblem p = unboundedProblem(rayLikeMatrix(70, n, 6, rng), gaussianVector(70, rng),
                                    uniformVector(70, rng, 0.2, 3.0));
  p.laplacian = gridLaplacian(4, 4, 3);
  p.regularisation = {.laplacian = 0.3, .magnitude = 0.05, .prior = 0.2};
  p.prior = gaussianVector(n, rng);
  const VectorXd direct = p.directSolution(VectorXd::Zero(n));
  const double optimum = p.objective(direct);

  for (const bool bounded : {false, true}) {
    SCOPED_TRACE(bounded ? "solveBounded without bounds" : "solveCgls");
    HostSpace space = p.space();
    VectorXd a = VectorXd::Zero(n);
    const SolveSettings settings = tightSettings(300);
    const SolveReport report =
        bounded ? solveBounded(space, p.view(), a, settings) : solveCgls(space, p.view(), a, settings);
    EXPECT_TRUE(report.converged()) << logText(report);
    EXPECT_LE(relativeDifference(p.objective(a), optimum), 1e-8);
    EXPECT_LE(relativeDifference(report.solution.objective.total(), optimum), 1e-8);
    EXPECT_LE(relativeError(a, direct), 1e-6);
    std::cout << "  regularised " << (bounded ? "bounded" : "CGLS") << ": " << report.solution.iteration
              << " iterations, objective rel. error " << relativeDifference(p.objective(a), optimum) << "\n";
  }
}

DenseProblem tinyBoundedProblem(uint64_t seed) {
  std::mt19937_64 rng = seededGenerator(seed);
  // Joint-style stack: 4 albedo-like unknowns in [0, 1], 3 emission-like in [0, inf).
  const int n = 7;
  const VectorXd truth = uniformVector(n, rng, -1.0, 2.0);
  const MatrixXd w = gaussianMatrix(11, n, rng);
  DenseProblem p = unboundedProblem(w, w * truth + gaussianVector(11, rng, 0.05), uniformVector(11, rng, 0.5, 2.0));
  p.lower = VectorXd::Zero(n);
  p.upper << VectorXd::Constant(4, 1.0), VectorXd::Constant(3, kInf);
  p.regularisation.magnitude = 1e-3;
  return p;
}

TEST(Bounded, TinyProblemsMatchActiveSetEnumeration) {
  for (uint64_t seed = 2001; seed <= 2008; ++seed) {
    SCOPED_TRACE("seed " + std::to_string(seed));
    const DenseProblem p = tinyBoundedProblem(seed);
    const VectorXd reference = enumerateBoundedOptimum(p);
    ASSERT_EQ(reference.size(), p.unknowns());
    HostSpace space = p.space();
    VectorXd a = VectorXd::Constant(p.unknowns(), 0.5);
    const SolveReport report = solveBounded(space, p.view(), a, tightSettings(200));

    EXPECT_TRUE(report.converged()) << logText(report);
    EXPECT_TRUE(p.feasible(a));
    EXPECT_LE(relativeDifference(p.objective(a), p.objective(reference)), 1e-6);
    EXPECT_LE(relativeError(a, reference), 1e-6);
    EXPECT_LE(p.projectedGradientNorm(a), 1e-6 * report.initialProjectedGradientNorm);
    EXPECT_NEAR(report.initialProjectedGradientNorm, p.projectedGradientNorm(VectorXd::Constant(p.unknowns(), 0.5)),
                1e-12 * report.initialProjectedGradientNorm);
  }
}

TEST(Bounded, MediumProblemMatchesLongProjectedGradientRun) {
  const uint64_t seed = 3001;
  SCOPED_TRACE("seed " + std::to_string(seed));
  std::mt19937_64 rng = seededGenerator(seed);
  const int n = 5 * 4 * 3;
  // Emission-like: the truth dips negative in a region, observations are noisy.
  VectorXd truth = uniformVector(n, rng, -0.5, 1.5);
  const MatrixXd w = rayLikeMatrix(90, n, 8, rng);
  DenseProblem p = unboundedProblem(w, w * truth + gaussianVector(90, rng, 0.1), uniformVector(90, rng, 0.5, 2.0));
  p.laplacian = gridLaplacian(5, 4, 3);
  p.regularisation = {.laplacian = 0.05, .magnitude = 0.02, .prior = 0.0};
  p.lower = VectorXd::Zero(n);
  p.upper = VectorXd::Constant(n, kInf);
  const VectorXd reference = projectedGradientOptimum(p);
  ASSERT_LE(p.projectedGradientNorm(reference), 1e-10 * p.projectedGradientNorm(VectorXd::Zero(n)));

  HostSpace space = p.space();
  VectorXd a = VectorXd::Zero(n);
  const SolveReport report = solveBounded(space, p.view(), a, tightSettings(500));
  EXPECT_TRUE(report.converged()) << logText(report);
  EXPECT_TRUE(p.feasible(a));
  EXPECT_LE(relativeDifference(p.objective(a), p.objective(reference)), 1e-6);
  EXPECT_LE(p.projectedGradientNorm(a), 1e-6 * report.initialProjectedGradientNorm);
  const int64_t atBound = (reference.array() == 0.0).count();
  EXPECT_GT(atBound, 5);  // the bounds matter in this problem
  int releases = 0, projected = 0;
  for (const IterationRecord& record : report.log) {
    releases += record.direction == Direction::Release;
    projected += record.kind == StepKind::Projected || record.kind == StepKind::ToBreakpoint;
  }
  EXPECT_GT(projected, 0);  // the projected search was exercised
  std::cout << "  bounded medium: " << report.solution.iteration << " iterations (" << projected << " projected, "
            << releases << " release steps), " << report.counts.applyW << " W, " << report.counts.applyWt << " Wt, "
            << atBound << " of " << n << " unknowns at the bound\n";
}

TEST(Bounded, BeatsClampingWhenTheOptimumLeavesTheBox) {
  const uint64_t seed = 4001;
  SCOPED_TRACE("seed " + std::to_string(seed));
  std::mt19937_64 rng = seededGenerator(seed);
  const int n = 40;
  const VectorXd truth = gaussianVector(n, rng);  // about half negative
  const MatrixXd w = gaussianMatrix(60, n, rng);
  DenseProblem p = unboundedProblem(w, w * truth, VectorXd::Ones(60));
  p.lower = VectorXd::Zero(n);
  p.upper = VectorXd::Constant(n, kInf);
  HostSpace space = p.space();

  VectorXd bounded = VectorXd::Zero(n);
  const SolveReport boundedReport = solveBounded(space, p.view(), bounded, tightSettings(300));
  EXPECT_TRUE(boundedReport.converged()) << logText(boundedReport);

  VectorXd cglsThenClamp = VectorXd::Zero(n);
  solveCgls(space, p.view(), cglsThenClamp, tightSettings(300));
  space.project(cglsThenClamp);

  VectorXd clampedEachStep = VectorXd::Zero(n);
  SolveSettings clampSettings = tightSettings(300);
  clampSettings.divergenceFactor = kInf;  // the comparison method is not monotone
  solveCglsClampingEachStep(space, p.view(), clampedEachStep, clampSettings);

  const double fBounded = p.objective(bounded);
  const double fCglsThenClamp = p.objective(cglsThenClamp);
  const double fClampedEachStep = p.objective(clampedEachStep);
  EXPECT_TRUE(p.feasible(bounded) && p.feasible(cglsThenClamp) && p.feasible(clampedEachStep));
  EXPECT_LT(fBounded, fCglsThenClamp * (1.0 - 1e-3));
  EXPECT_LT(fBounded, fClampedEachStep * (1.0 - 1e-3));
  std::cout << "  objective: bounded " << fBounded << ", CGLS then clamp " << fCglsThenClamp
            << ", clamp every step " << fClampedEachStep << "\n";
}

TEST(Cgls, InconsistentBlocksGiveTheWeightedCompromise) {
  const uint64_t seed = 5001;
  SCOPED_TRACE("seed " + std::to_string(seed));
  std::mt19937_64 rng = seededGenerator(seed);
  const int n = 30;
  const MatrixXd m = MatrixXd::Identity(n, n) + 0.5 * gaussianMatrix(n, n, rng);
  const VectorXd first = gaussianVector(n, rng);   // what the first view "paints"
  const VectorXd second = gaussianVector(n, rng);  // what the second view paints
  MatrixXd w(2 * n, n);
  w << m, m;
  VectorXd observations(2 * n);
  observations << m * first, m * second;

  VectorXd solutionEqual, solutionFirstHeavy;
  for (const double firstWeight : {1.0, 9.0}) {
    VectorXd weights(2 * n);
    weights << VectorXd::Constant(n, firstWeight), VectorXd::Ones(n);
    DenseProblem p = unboundedProblem(w, observations, weights);
    HostSpace space = p.space();
    VectorXd a = VectorXd::Zero(n);
    const SolveReport report = solveCgls(space, p.view(), a, tightSettings(200));
    EXPECT_TRUE(report.converged()) << logText(report);
    // min w1‖M(a − first)‖² + w2‖M(a − second)‖²  =>  a = (w1 first + w2 second) / (w1 + w2)
    const VectorXd closedForm = (firstWeight * first + second) / (firstWeight + 1.0);
    EXPECT_LE(relativeError(a, closedForm), 1e-8) << "first-block weight " << firstWeight;
    (firstWeight == 1.0 ? solutionEqual : solutionFirstHeavy) = a;
  }
  EXPECT_LT((solutionFirstHeavy - first).norm(), 0.5 * (solutionEqual - first).norm());
  EXPECT_GT((solutionFirstHeavy - second).norm(), 1.5 * (solutionEqual - second).norm());
}

TEST(Solvers, FixedVariablesNeverChange) {
  const uint64_t seed = 6001;
  SCOPED_TRACE("seed " + std::to_string(seed));
  std::mt19937_64 rng = seededGenerator(seed);
  const int n = 4 * 3 * 3;
  DenseProblem p = unboundedProblem(rayLikeMatrix(60, n, 6, rng), gaussianVector(60, rng),
                                    uniformVector(60, rng, 0.5, 2.0));
  p.laplacian = gridLaplacian(4, 3, 3);
  p.regularisation = {.laplacian = 0.1, .magnitude = 0.01, .prior = 0.1};
  p.prior = uniformVector(n, rng, 0.0, 1.0);
  VectorXd mask = (uniformVector(n, rng, 0.0, 1.0).array() < 0.6).cast<double>();
  p.freeMask = mask;
  const VectorXd start = uniformVector(n, rng, -0.5, 1.5);  // some fixed values outside [0, inf)

  {
    SCOPED_TRACE("solveCgls");
    HostSpace space = p.space();
    VectorXd a = start;
    const SolveReport report = solveCgls(space, p.view(), a, tightSettings(300));
    EXPECT_TRUE(report.converged()) << logText(report);
    for (int i = 0; i < n; ++i) {
      if (mask[i] == 0.0) {
        EXPECT_EQ(a[i], start[i]) << "unknown " << i;
      }
    }
    EXPECT_LE(relativeError(a, p.directSolution(start)), 1e-7);
    EXPECT_EQ(report.solution.freeVariables, int64_t(mask.sum()));
  }
  {
    SCOPED_TRACE("solveBounded");
    p.lower = VectorXd::Zero(n);
    HostSpace space = p.space();
    VectorXd a = start;
    const SolveReport report = solveBounded(space, p.view(), a, tightSettings(300));
    EXPECT_TRUE(report.converged()) << logText(report);
    for (int i = 0; i < n; ++i) {
      if (mask[i] == 0.0)
        EXPECT_EQ(a[i], start[i]) << "unknown " << i;
      else
        EXPECT_GE(a[i], 0.0) << "unknown " << i;
    }
    EXPECT_LE(p.projectedGradientNorm(a), 1e-6 * report.initialProjectedGradientNorm);
    EXPECT_LE(report.solution.freeVariables, int64_t(mask.sum()));
  }
}

// A HostSpace whose W (or Wᵀ) starts returning NaN after some calls.
class PoisonedSpace : public HostSpace {
 public:
  PoisonedSpace(HostSpace space, int healthyWCalls, int healthyWtCalls)
      : HostSpace(std::move(space)), healthyWCalls_(healthyWCalls), healthyWtCalls_(healthyWtCalls) {}
  void applyW(const Vec& x, Vec& y) {
    HostSpace::applyW(x, y);
    if (healthyWCalls_-- <= 0) y[0] = std::numeric_limits<double>::quiet_NaN();
  }
  void applyWt(const Vec& x, Vec& y) {
    HostSpace::applyWt(x, y);
    if (healthyWtCalls_-- <= 0) y[y.size() - 1] = std::numeric_limits<double>::infinity();
  }

 private:
  int healthyWCalls_;
  int healthyWtCalls_;
};
static_assert(SolverSpace<PoisonedSpace>);

TEST(Solvers, NonFiniteValuesStopWithTheLastFiniteIterate) {
  const uint64_t seed = 7001;
  SCOPED_TRACE("seed " + std::to_string(seed));
  std::mt19937_64 rng = seededGenerator(seed);
  const int n = 30;
  const MatrixXd w = gaussianMatrix(50, n, rng);
  DenseProblem p = unboundedProblem(w, w * gaussianVector(n, rng), VectorXd::Ones(50));
  p.lower = VectorXd::Zero(n);
  constexpr int kNever = 1 << 30;

  struct Case {
    const char* what;
    bool bounded;
    int healthyW, healthyWt;
  };
  for (const Case& c : {Case{"CGLS, W poisoned", false, 4, kNever}, Case{"bounded, W poisoned", true, 5, kNever},
                        Case{"CGLS, Wt poisoned", false, kNever, 4}, Case{"bounded, Wt poisoned", true, kNever, 3}}) {
    SCOPED_TRACE(c.what);
    PoisonedSpace space(p.space(), c.healthyW, c.healthyWt);
    VectorXd a = VectorXd::Zero(n);
    const SolveReport report = c.bounded ? solveBounded(space, p.view(), a, tightSettings(100))
                                         : solveCgls(space, p.view(), a, tightSettings(100));
    EXPECT_EQ(report.stopReason, StopReason::NonFinite) << logText(report);
    EXPECT_TRUE(a.allFinite());
    EXPECT_GE(report.solution.iteration, 2);
    // The returned iterate is the one the report describes.
    EXPECT_LE(relativeDifference(p.objective(a), report.solution.objective.total()), 1e-10);
  }

  // NaN in the input: nothing runs, the start point is returned untouched.
  DenseProblem broken = p;
  broken.observations[3] = std::numeric_limits<double>::quiet_NaN();
  HostSpace space = broken.space();
  const VectorXd start = VectorXd::Constant(n, 0.25);
  VectorXd a = start;
  const SolveReport report = solveBounded(space, broken.view(), a);
  EXPECT_EQ(report.stopReason, StopReason::NonFinite);
  EXPECT_EQ(report.counts.applyW, 0);
  EXPECT_TRUE(report.log.empty());
  EXPECT_EQ(a, start);
}

// Wᵀ of the wrong sign: the "gradient" points uphill.
class WrongAdjointSpace : public HostSpace {
 public:
  explicit WrongAdjointSpace(HostSpace space) : HostSpace(std::move(space)) {}
  void applyWt(const Vec& x, Vec& y) {
    HostSpace::applyWt(x, y);
    y = -y;
  }
};

TEST(Solvers, ANonAdjointWtIsReportedAsDivergence) {
  const uint64_t seed = 7501;
  SCOPED_TRACE("seed " + std::to_string(seed));
  std::mt19937_64 rng = seededGenerator(seed);
  const int n = 20;
  const MatrixXd w = gaussianMatrix(30, n, rng);
  DenseProblem p = unboundedProblem(w, w * gaussianVector(n, rng), VectorXd::Ones(30));
  for (const bool bounded : {false, true}) {
    SCOPED_TRACE(bounded ? "solveBounded" : "solveCgls");
    WrongAdjointSpace space(p.space());
    const VectorXd start = VectorXd::Constant(n, 0.1);
    VectorXd a = start;
    const SolveReport report =
        bounded ? solveBounded(space, p.view(), a) : solveCgls(space, p.view(), a);
    EXPECT_EQ(report.stopReason, StopReason::Divergence) << logText(report);
    EXPECT_LE(relativeDifference(p.objective(a), p.objective(start)), 1e-12);
  }
}

TEST(Solvers, IllConditionedWStaysStable) {
  const uint64_t seed = 8001;
  SCOPED_TRACE("seed " + std::to_string(seed));
  std::mt19937_64 rng = seededGenerator(seed);
  const int n = 40;
  const MatrixXd w = matrixWithSingularValues(60, n, 1e-6, rng);
  const VectorXd truth = uniformVector(n, rng, 0.0, 1.0);
  DenseProblem p = unboundedProblem(w, w * truth + gaussianVector(60, rng, 1e-3), VectorXd::Ones(60));
  const VectorXd leastSquaresSolution =
      w.jacobiSvd(Eigen::ComputeThinU | Eigen::ComputeThinV).solve(p.observations);
  const double leastSquaresOptimum = p.objective(leastSquaresSolution);
  const auto checkMonotoneAndFinite = [](const SolveReport& report) {
    EXPECT_NE(report.stopReason, StopReason::Divergence) << logText(report);
    EXPECT_NE(report.stopReason, StopReason::NonFinite) << logText(report);
    for (size_t k = 1; k < report.log.size(); ++k)
      EXPECT_LE(report.log[k].objective.total(), report.log[k - 1].objective.total() * (1.0 + 1e-12))
          << "iteration " << k;
  };

  HostSpace space = p.space();
  VectorXd cgls = VectorXd::Zero(n);
  const SolveReport cglsReport = solveCgls(space, p.view(), cgls, tightSettings(300));
  checkMonotoneAndFinite(cglsReport);
  EXPECT_TRUE(cgls.allFinite());
  // CGLS iterates grow in norm towards the LS solution and never past it.
  EXPECT_LE(cgls.norm(), leastSquaresSolution.norm() * (1.0 + 1e-6));
  // With κ(WᵀW) = 1e12, CG in floating point needs ~10³ iterations for the
  // smallest singular values (a textbook CGLS is 5-15 % above the optimum after
  // 300 here); what matters is that it keeps decreasing without blowing up.
  EXPECT_LE(p.objective(cgls), 1.5 * leastSquaresOptimum);

  p.lower = VectorXd::Zero(n);
  p.upper = VectorXd::Ones(n);
  HostSpace boundedSpace = p.space();
  VectorXd bounded = VectorXd::Zero(n);
  const SolveReport boundedReport = solveBounded(boundedSpace, p.view(), bounded, tightSettings(300));
  checkMonotoneAndFinite(boundedReport);
  EXPECT_TRUE(bounded.allFinite());
  EXPECT_TRUE(p.feasible(bounded));
  VectorXd clamped = cgls.cwiseMax(p.lower).cwiseMin(p.upper);
  EXPECT_LE(p.objective(bounded), p.objective(clamped));
  std::cout << "  ill-conditioned: CGLS " << name(cglsReport.stopReason) << " after " << cglsReport.solution.iteration
            << " (objective " << p.objective(cgls) << ", LS optimum " << leastSquaresOptimum << "); bounded "
            << name(boundedReport.stopReason) << " after " << boundedReport.solution.iteration << " (objective "
            << p.objective(bounded) << ")\n";
}

TEST(Solvers, CostPerIterationIsOneWAndOneWt) {
  const uint64_t seed = 9001;
  SCOPED_TRACE("seed " + std::to_string(seed));
  std::mt19937_64 rng = seededGenerator(seed);
  const int n = 3 * 3 * 3;
  DenseProblem p = unboundedProblem(rayLikeMatrix(40, n, 5, rng), gaussianVector(40, rng), VectorXd::Ones(40));
  p.laplacian = gridLaplacian(3, 3, 3);
  p.regularisation = {.laplacian = 0.2, .magnitude = 0.0, .prior = 0.1};
  p.prior = gaussianVector(n, rng);
  p.lower = VectorXd::Constant(n, -1e6);  // bounds that never bind
  p.upper = VectorXd::Constant(n, 1e6);
  SolveSettings settings;
  settings.maxIterations = 12;
  settings.projectedGradientRelativeTolerance = 0.0;
  settings.residualRelativeTolerance = 0.0;
  settings.stagnationRelativeDecrease = -kInf;

  for (const bool bounded : {false, true}) {
    SCOPED_TRACE(bounded ? "solveBounded" : "solveCgls");
    HostSpace space = p.space();
    VectorXd a = VectorXd::Zero(n);
    const SolveReport report =
        bounded ? solveBounded(space, p.view(), a, settings) : solveCgls(space, p.view(), a, settings);
    ASSERT_EQ(report.stopReason, StopReason::MaxIterations) << logText(report);
    const int64_t k = report.solution.iteration;
    EXPECT_EQ(k, 12);
    // One W for the start residual, then one W (of d) and one Wᵀ (gradient) per step.
    EXPECT_EQ(report.counts.applyW, 1 + k);
    EXPECT_EQ(report.counts.applyWt, 1 + k);
    EXPECT_EQ(report.counts.applyLaplacian, 2 * (1 + k) + k);  // L a, L L a per iterate; L d per step
    // allFinite × 4 inputs, the start dots, one dots batch per iterate and per
    // direction, plus maxStep per step for the bounded method.
    EXPECT_EQ(report.counts.reductions, 4 + 1 + (1 + k) + k + (bounded ? k : 0));
    // At an iterate: data, Laplacian and prior terms, ‖φ‖² (bounded: + ‖ρ‖², free count).
    // For a direction: gᵀd, ‖D W d‖², ‖L d‖², ‖d‖².
    const int64_t iterateDots = bounded ? 6 : 4;
    const int64_t directionDots = 4;
    EXPECT_EQ(report.counts.dots, 1 + (1 + k) * iterateDots + k * directionDots);
    std::cout << "  " << (bounded ? "bounded" : "CGLS") << " per iteration: 1 W, 1 Wt, 3 Laplacians, "
              << iterateDots + directionDots << " dots in 2 batches"
              << (bounded ? " + maxStep" : "") << "\n";
  }
}

TEST(Solvers, LogMatchesTheObjectiveAndWarmStartsStopAtOnce) {
  const uint64_t seed = 9501;
  SCOPED_TRACE("seed " + std::to_string(seed));
  std::mt19937_64 rng = seededGenerator(seed);
  const int n = 3 * 3 * 2;
  DenseProblem p = unboundedProblem(rayLikeMatrix(30, n, 5, rng), gaussianVector(30, rng),
                                    uniformVector(30, rng, 0.5, 2.0));
  p.laplacian = gridLaplacian(3, 3, 2);
  p.regularisation = {.laplacian = 0.2, .magnitude = 0.03, .prior = 0.1};
  p.prior = gaussianVector(n, rng);
  p.lower = VectorXd::Zero(n);
  HostSpace space = p.space();

  VectorXd a = VectorXd::Zero(n);
  int callbacks = 0;
  SolveSettings settings = tightSettings(200);
  settings.onIteration = [&](const IterationRecord&) { ++callbacks; };
  const SolveReport report = solveBounded(space, p.view(), a, settings);
  ASSERT_TRUE(report.converged()) << logText(report);
  EXPECT_EQ(callbacks, int(report.log.size()));
  const ObjectiveTerms terms = evaluateObjective(space, p.view(), a);
  const ObjectiveTerms& logged = report.solution.objective;
  EXPECT_NEAR(logged.data, terms.data, 1e-10 * terms.total());
  EXPECT_NEAR(logged.laplacian, terms.laplacian, 1e-10 * terms.total());
  EXPECT_NEAR(logged.magnitude, terms.magnitude, 1e-10 * terms.total());
  EXPECT_NEAR(logged.prior, terms.prior, 1e-10 * terms.total());
  EXPECT_NEAR(terms.total(), p.objective(a), 1e-12 * terms.total());
  EXPECT_NEAR(report.solution.residualNorm, std::sqrt(2.0 * terms.data), 1e-10 * report.solution.residualNorm);
  EXPECT_NEAR(report.solution.projectedGradientNorm, p.projectedGradientNorm(a),
              1e-6 * report.initialProjectedGradientNorm);
  EXPECT_EQ(report.log.front().kind, StepKind::Start);

  // Re-solving from the solution (an edit loop's warm start) stops immediately
  // on an absolute tolerance.
  SolveSettings warm;
  warm.projectedGradientAbsoluteTolerance = 1e-6 * report.initialProjectedGradientNorm;
  const SolveReport again = solveBounded(space, p.view(), a, warm);
  EXPECT_EQ(again.stopReason, StopReason::ProjectedGradient);
  EXPECT_EQ(again.solution.iteration, 0);
}

TEST(Solvers, ZeroTolerancesEndByStagnationNotIterationLimit) {
  const uint64_t seed = 9801;
  SCOPED_TRACE("seed " + std::to_string(seed));
  const DenseProblem p = tinyBoundedProblem(seed);
  HostSpace space = p.space();
  VectorXd a = VectorXd::Zero(p.unknowns());
  SolveSettings settings;
  settings.maxIterations = 2000;
  settings.projectedGradientRelativeTolerance = 0.0;
  settings.residualRelativeTolerance = 0.0;
  const SolveReport report = solveBounded(space, p.view(), a, settings);
  EXPECT_TRUE(report.stopReason == StopReason::Stagnation || report.stopReason == StopReason::ZeroCurvature ||
              report.stopReason == StopReason::ProjectedGradient)
      << logText(report);
  EXPECT_LT(report.solution.iteration, 200);
  std::cout << "  zero tolerances: " << name(report.stopReason) << " after " << report.solution.iteration
            << " iterations: " << report.stopMessage << "\n";
}

// ---------------------------------------------------------------------------
// Diagonal (Jacobi) preconditioning.

// M⁻¹ as the device forms it: 1 / (Wᵀ D² W 1 + λ_0 + λ_p + λ_L c), the row-sum
// bound of A's diagonal for a nonnegative W; c = the largest diagonal entry of L L.
VectorXd rowSumPreconditioner(const DenseProblem& p) {
  VectorXd m = p.w.transpose() * p.residualWeights.cwiseProduct(p.w * VectorXd::Ones(p.unknowns()));
  m.array() += p.regularisation.magnitude + p.regularisation.prior;
  if (p.regularisation.laplacian > 0.0)
    m.array() += p.regularisation.laplacian * (p.laplacian * p.laplacian).diagonal().maxCoeff();
  return m.cwiseInverse();
}

// Log-spaced factors from `smallest` to 1, in random order (columns of one
// scale are not neighbours, the hard case for the row-sum bound).
VectorXd shuffledColumnScales(Eigen::Index n, double smallest, std::mt19937_64& rng) {
  std::vector<double> scales(static_cast<size_t>(n));
  for (Eigen::Index i = 0; i < n; ++i) scales[size_t(i)] = std::pow(smallest, double(i) / double(n - 1));
  std::shuffle(scales.begin(), scales.end(), rng);
  return Eigen::Map<VectorXd>(scales.data(), n);
}

// Iterations to stop for the tolerance in `settings`, and the report.
SolveReport solveWith(bool bounded, const DenseProblem& p, VectorXd& a, const SolveSettings& settings) {
  HostSpace space = p.space();
  return bounded ? solveBounded(space, p.view(), a, settings) : solveCgls(space, p.view(), a, settings);
}

void expectMonotone(const SolveReport& report) {
  for (size_t k = 1; k < report.log.size(); ++k)
    EXPECT_LE(report.log[k].objective.total(), report.log[k - 1].objective.total() * (1.0 + 1e-12) + 1e-300)
        << "iteration " << k;
}

// Like a ray through neighbouring voxels: every row touches `perRow` unknowns
// within a window of `window` consecutive indices (periodic).
MatrixXd bandedRayMatrix(Eigen::Index rows, Eigen::Index cols, int perRow, int window, std::mt19937_64& rng) {
  std::uniform_int_distribution<Eigen::Index> first(0, cols - 1);
  std::uniform_int_distribution<int> offset(0, window - 1);
  std::uniform_real_distribution<double> weight(0.1, 1.0);
  MatrixXd m = MatrixXd::Zero(rows, cols);
  for (Eigen::Index i = 0; i < rows; ++i) {
    const Eigen::Index start = first(rng);
    for (int k = 0; k < perRow; ++k) m(i, (start + offset(rng)) % cols) += weight(rng);
  }
  return m;
}

// W = W₀ diag(s), s over three decades (what extinction does to a ray march's
// columns), consistent targets: both methods reach ‖D(W a − o)‖ <= 1e-6 ‖D o‖
// in at most half the iterations with the preconditioner, and run on to the
// Eigen solution. Two layouts of the scales: smooth along the band of a
// banded W (columns that share rows have similar scales, as a smooth
// extinction gives: the row-sum bound is as good as the exact diagonal), and
// shuffled over a W with no locality (the worst case for the row-sum bound,
// which over-weights small columns that share rows with large ones).
TEST(Preconditioned, ScaledColumnsConvergeInFarFewerIterations) {
  const uint64_t seed = 10001;
  SCOPED_TRACE("seed " + std::to_string(seed));
  std::mt19937_64 rng = seededGenerator(seed);
  const int n = 200;
  const int rows = 400;
  for (const bool smooth : {true, false}) {
    const char* layout = smooth ? "smooth scales, banded W" : "shuffled scales, unstructured W";
    SCOPED_TRACE(layout);
    VectorXd scales(n);
    for (int i = 0; i < n; ++i)  // periodic like the band, 1e-3 .. 1
      scales[i] = std::pow(1e-3, 0.5 * (1.0 - std::cos(2.0 * std::numbers::pi * i / n)));
    if (!smooth) scales = shuffledColumnScales(n, 1e-3, rng);
    const MatrixXd w0 = smooth ? bandedRayMatrix(rows, n, 8, 12, rng) : rayLikeMatrix(rows, n, 8, rng);
    const MatrixXd w = w0 * scales.asDiagonal();
    ASSERT_GT(w.cwiseAbs().colwise().sum().minCoeff(), 0.0);  // every unknown seen
    const VectorXd truth = uniformVector(n, rng, 0.1, 1.0);
    DenseProblem p = unboundedProblem(w, w * truth, uniformVector(rows, rng, 0.5, 2.0));
    p.lower = VectorXd::Zero(n);  // solveBounded: the box [0, 2] holds the truth inside
    p.upper = VectorXd::Constant(n, 2.0);
    const VectorXd direct = p.directSolution(VectorXd::Zero(n));
    ASSERT_LE(relativeError(direct, truth), 1e-8);
    const VectorXd rowSum = rowSumPreconditioner(p);
    const VectorXd jacobi = p.hessian().diagonal().cwiseInverse();

    for (const bool bounded : {false, true}) {
      const char* method = bounded ? "solveBounded" : "solveCgls";
      SCOPED_TRACE(method);
      SolveSettings settings;
      settings.maxIterations = 5000;
      settings.projectedGradientRelativeTolerance = 0.0;
      settings.residualRelativeTolerance = 1e-6;
      settings.stagnationRelativeDecrease = -kInf;
      const auto solveWithPreconditioner = [&](const VectorXd* preconditioner, VectorXd& a) {
        p.preconditioner.reset();
        if (preconditioner != nullptr) p.preconditioner = *preconditioner;
        a = VectorXd::Zero(n);
        const SolveReport report = solveWith(bounded, p, a, settings);
        EXPECT_EQ(report.stopReason, StopReason::Residual) << logText(report);
        expectMonotone(report);
        if (bounded) {
          EXPECT_TRUE(p.feasible(a));
        }
        return report;
      };
      // Relative residual after 20 iterations (the field criterion is 1e-3).
      const auto residualAfter20 = [](const SolveReport& report) {
        return report.log[std::min<size_t>(20, report.log.size() - 1)].residualNorm / report.weightedObservationNorm;
      };

      VectorXd plain, preconditioned, exactDiagonal;
      const SolveReport plainReport = solveWithPreconditioner(nullptr, plain);
      const SolveReport report = solveWithPreconditioner(&rowSum, preconditioned);
      const SolveReport jacobiReport = solveWithPreconditioner(&jacobi, exactDiagonal);
      const int plainIterations = plainReport.solution.iteration;
      EXPECT_LE(2 * report.solution.iteration, plainIterations);
      EXPECT_LE(2 * jacobiReport.solution.iteration, plainIterations);
      if (smooth) {
        EXPECT_LE(report.solution.iteration, jacobiReport.solution.iteration + 5);
      }
      // The same number of W / Wᵀ per iteration with and without M.
      EXPECT_EQ(report.counts.applyWt, 1 + report.solution.iteration);
      if (!bounded) {
        EXPECT_EQ(report.counts.applyW, 1 + report.solution.iteration);
      }

      // Run on: the preconditioned solve reaches the Eigen solution.
      VectorXd tight = preconditioned;
      const SolveReport tightReport = solveWith(bounded, p, tight, tightSettings(2000));
      EXPECT_TRUE(tightReport.converged()) << logText(tightReport);
      EXPECT_LE(relativeError(tight, direct), 1e-7);

      std::cout << "  " << method << ", " << layout << ", to relative residual 1e-6: " << plainIterations
                << " iterations plain, " << report.solution.iteration << " with the row-sum M, "
                << jacobiReport.solution.iteration << " with M = diag(A); relative residual after 20: "
                << residualAfter20(plainReport) << ", " << residualAfter20(report) << ", "
                << residualAfter20(jacobiReport) << "\n";
    }
  }
}

// The bounded optimum by projected gradient in the Jacobi metric,
// x <- P(x − ω J (A x − b)), J = diag(A)⁻¹, ω = 1 / λ_max(J^½ A J^½): valid for a
// box (J is diagonal) and well conditioned after the scaling.
VectorXd scaledProjectedGradientOptimum(const DenseProblem& p) {
  const MatrixXd a = p.hessian();
  const VectorXd b = p.rhs();
  const VectorXd j = a.diagonal().cwiseInverse();
  const VectorXd root = j.cwiseSqrt();
  const MatrixXd scaled = root.asDiagonal() * a * root.asDiagonal();
  const double omega = 1.0 / Eigen::SelfAdjointEigenSolver<MatrixXd>(scaled).eigenvalues().maxCoeff();
  VectorXd x = VectorXd::Zero(p.unknowns()).cwiseMax(p.lower).cwiseMin(p.upper);
  for (int k = 0; k < 400000; ++k) {
    const VectorXd next = (x - omega * j.cwiseProduct(a * x - b)).cwiseMax(p.lower).cwiseMin(p.upper);
    const double change = (next - x).norm();
    x = next;
    if (change <= 1e-16 * (1.0 + x.norm())) break;
  }
  return x;
}

// Bounds that bind, scaled columns, the Laplacian and a free mask: the
// preconditioned bounded method still finds the bounded optimum (KKT), as
// exactly as the plain one, and monotonically.
TEST(Preconditioned, BoundedMatchesTheBoundedOptimum) {
  const uint64_t seed = 10101;
  SCOPED_TRACE("seed " + std::to_string(seed));
  std::mt19937_64 rng = seededGenerator(seed);
  const int n = 4 * 4 * 4;
  const VectorXd scales = shuffledColumnScales(n, 1e-3, rng);
  const MatrixXd w = rayLikeMatrix(150, n, 8, rng) * scales.asDiagonal();
  // Emission-like truth that dips below 0 and (albedo-like) above 1 in places.
  const VectorXd truth = uniformVector(n, rng, -0.5, 1.5);
  DenseProblem p = unboundedProblem(w, w * truth + gaussianVector(150, rng, 1e-3), uniformVector(150, rng, 0.5, 2.0));
  p.laplacian = gridLaplacian(4, 4, 4);
  p.regularisation = {.laplacian = 1e-6, .magnitude = 1e-7, .prior = 1e-7};
  p.prior = uniformVector(n, rng, 0.0, 1.0);
  p.lower = VectorXd::Zero(n);
  p.upper = VectorXd::Constant(n, 1.0);
  const VectorXd start = VectorXd::Zero(n);  // at the lower bound: release steps needed
  const VectorXd reference = scaledProjectedGradientOptimum(p);
  const double referenceKkt = p.projectedGradientNorm(reference) / p.projectedGradientNorm(start);
  ASSERT_LE(referenceKkt, 1e-9);
  const int64_t atBound = (reference.array() == 0.0 || reference.array() == 1.0).count();
  EXPECT_GT(atBound, 5);

  const SolveSettings settings = tightSettings(3000);
  VectorXd plain = start;
  const SolveReport plainReport = solveWith(true, p, plain, settings);
  p.preconditioner = rowSumPreconditioner(p);
  VectorXd preconditioned = start;
  const SolveReport report = solveWith(true, p, preconditioned, settings);

  EXPECT_TRUE(plainReport.converged()) << logText(plainReport);
  EXPECT_TRUE(report.converged()) << logText(report);
  expectMonotone(report);
  EXPECT_TRUE(p.feasible(preconditioned));
  EXPECT_LE(relativeDifference(p.objective(preconditioned), p.objective(reference)), 1e-6);
  EXPECT_LE(p.projectedGradientNorm(preconditioned), 1e-6 * report.initialProjectedGradientNorm);
  EXPECT_LE(relativeDifference(p.objective(plain), p.objective(reference)), 1e-6);
  EXPECT_LE(report.solution.iteration, plainReport.solution.iteration);
  int releases = 0, projected = 0;
  for (const IterationRecord& record : report.log) {
    releases += record.direction == Direction::Release;
    projected += record.kind == StepKind::Projected || record.kind == StepKind::ToBreakpoint;
  }
  EXPECT_GT(releases, 0);
  EXPECT_GT(projected, 0);
  std::cout << "  bounded, scaled columns, " << atBound << " of " << n << " at a bound: " << plainReport.solution.iteration
            << " iterations plain, " << report.solution.iteration << " preconditioned (" << releases << " release, "
            << projected << " projected steps)\n";

  // The free mask: fixed variables stay, the rest reaches KKT.
  VectorXd mask = (uniformVector(n, rng, 0.0, 1.0).array() < 0.7).cast<double>();
  p.freeMask = mask;
  VectorXd masked = start;
  const SolveReport maskedReport = solveWith(true, p, masked, settings);
  EXPECT_TRUE(maskedReport.converged()) << logText(maskedReport);
  for (int i = 0; i < n; ++i)
    if (mask[i] == 0.0) {
      EXPECT_EQ(masked[i], start[i]) << "unknown " << i;
    }
  EXPECT_LE(p.projectedGradientNorm(masked), 1e-6 * maskedReport.initialProjectedGradientNorm);
}

TEST(Preconditioned, TinyScaledProblemsMatchActiveSetEnumeration) {
  for (uint64_t seed = 10201; seed <= 10208; ++seed) {
    SCOPED_TRACE("seed " + std::to_string(seed));
    DenseProblem p = tinyBoundedProblem(seed);
    std::mt19937_64 rng(seed);
    p.w = p.w * shuffledColumnScales(p.unknowns(), 1e-3, rng).asDiagonal();
    p.preconditioner = p.hessian().diagonal().cwiseInverse();  // W is not nonnegative here: exact Jacobi
    const VectorXd reference = enumerateBoundedOptimum(p);
    ASSERT_EQ(reference.size(), p.unknowns());
    VectorXd a = VectorXd::Constant(p.unknowns(), 0.5);
    const SolveReport report = solveWith(true, p, a, tightSettings(400));
    EXPECT_TRUE(report.converged()) << logText(report);
    expectMonotone(report);
    EXPECT_TRUE(p.feasible(a));
    EXPECT_LE(relativeDifference(p.objective(a), p.objective(reference)), 1e-6);
    EXPECT_LE(p.projectedGradientNorm(a), 1e-6 * report.initialProjectedGradientNorm);
  }
}

// M⁻¹ = 1 everywhere is the identity: the same iterates as without it.
TEST(Preconditioned, UnitPreconditionerReproducesThePlainIteration) {
  const uint64_t seed = 10301;
  SCOPED_TRACE("seed " + std::to_string(seed));
  std::mt19937_64 rng = seededGenerator(seed);
  const int n = 3 * 3 * 3;
  DenseProblem p = unboundedProblem(rayLikeMatrix(40, n, 5, rng), gaussianVector(40, rng), VectorXd::Ones(40));
  p.laplacian = gridLaplacian(3, 3, 3);
  p.regularisation = {.laplacian = 0.2, .magnitude = 0.01, .prior = 0.1};
  p.prior = gaussianVector(n, rng);
  p.lower = VectorXd::Zero(n);
  for (const bool bounded : {false, true}) {
    SCOPED_TRACE(bounded ? "solveBounded" : "solveCgls");
    p.preconditioner.reset();
    VectorXd plain = VectorXd::Zero(n);
    const SolveReport plainReport = solveWith(bounded, p, plain, tightSettings(200));
    p.preconditioner = VectorXd::Ones(n);
    VectorXd unit = VectorXd::Zero(n);
    const SolveReport unitReport = solveWith(bounded, p, unit, tightSettings(200));
    ASSERT_EQ(plainReport.log.size(), unitReport.log.size());
    for (size_t k = 0; k < plainReport.log.size(); ++k) {
      EXPECT_EQ(plainReport.log[k].objective.total(), unitReport.log[k].objective.total()) << "iteration " << k;
      EXPECT_EQ(plainReport.log[k].direction, unitReport.log[k].direction) << "iteration " << k;
    }
    EXPECT_EQ(plain, unit);
    // The cost: no extra W, Wᵀ, Laplacian or synchronisation, only the
    // preconditioner's allFinite and 1 (CGLS) / 2 (bounded) dots per iterate.
    const int64_t iterates = int64_t(unitReport.log.size());
    EXPECT_EQ(unitReport.counts.applyW, plainReport.counts.applyW);
    EXPECT_EQ(unitReport.counts.applyWt, plainReport.counts.applyWt);
    EXPECT_EQ(unitReport.counts.applyLaplacian, plainReport.counts.applyLaplacian);
    EXPECT_EQ(unitReport.counts.reductions, plainReport.counts.reductions + 1);
    EXPECT_EQ(unitReport.counts.dots, plainReport.counts.dots + (bounded ? 2 : 1) * iterates);
  }
}

TEST(Preconditioned, ANonPositivePreconditionerStopsTheSolve) {
  const uint64_t seed = 10401;
  SCOPED_TRACE("seed " + std::to_string(seed));
  std::mt19937_64 rng = seededGenerator(seed);
  const int n = 20;
  const MatrixXd w = gaussianMatrix(30, n, rng);
  DenseProblem p = unboundedProblem(w, w * gaussianVector(n, rng), VectorXd::Ones(30));
  p.preconditioner = -VectorXd::Ones(n);
  for (const bool bounded : {false, true}) {
    SCOPED_TRACE(bounded ? "solveBounded" : "solveCgls");
    VectorXd a = VectorXd::Zero(n);
    const SolveReport report = solveWith(bounded, p, a, tightSettings(100));
    EXPECT_EQ(report.stopReason, StopReason::ZeroCurvature) << logText(report);
    EXPECT_EQ(report.solution.iteration, 0);
    EXPECT_EQ(a, VectorXd::Zero(n));
  }
  VectorXd broken = VectorXd::Ones(n);
  broken[2] = std::numeric_limits<double>::quiet_NaN();
  p.preconditioner = broken;
  VectorXd a = VectorXd::Zero(n);
  const SolveReport report = solveWith(false, p, a, tightSettings(100));
  EXPECT_EQ(report.stopReason, StopReason::NonFinite);
  EXPECT_EQ(report.counts.applyW, 0);
}

}  // namespace
}  // namespace volstyle::solve
