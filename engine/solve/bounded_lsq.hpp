// Matrix-free, bound-constrained, regularised linear least squares.
//
// Objective (a: unknown coefficients, o: observations, D²: residual weights,
// L: symmetric Laplacian, p: prior):
//
//   f(a) = ½‖D(W a − o)‖² + ½λ_L‖L a‖² + ½λ_0‖a‖² + ½λ_p‖a − p‖²
//        =   data         + laplacian    + magnitude  + prior
//   subject to lower <= a <= upper (per element, held by the Space) and
//   a_i = start value where the free mask is 0.
//
// Gradient and Hessian (L = Lᵀ):
//
//   g = Wᵀ D²(W a − o) + λ_L L L a + λ_0 a + λ_p (a − p)
//   A = Wᵀ D² W + λ_L L L + (λ_0 + λ_p) I,   dᵀA d = ‖D W d‖² + λ_L‖L d‖² + (λ_0 + λ_p)‖d‖²
//
// The residual r = W a − o is kept up to date (r += t W d) and the gradient is
// recomputed from it with one Wᵀ per iteration (the CGLS form, stabler than
// updating Wᵀr by a recurrence); the regularisation part of g is recomputed
// from a exactly. Every iteration therefore costs one W (of the direction) and
// one Wᵀ, plus a few Laplacian stencils and elementwise ops, whatever the method.
//
// Methods
//
// * solveCgls: conjugate gradients on the normal equations A a = b (the paper's
//   method), restricted to the free mask. Ignores the bounds.
// * solveCglsClampingEachStep: CGLS that clamps a into the box after every
//   step and carries on with the CG recurrence. FOR COMPARISON ONLY: clamping
//   breaks conjugacy and the line search, so it neither converges to the
//   bounded optimum nor decreases f monotonically.
// * solveBounded: an active-set CG method of the GPCG family (Moré & Toraldo
//   1991, "On the solution of large quadratic programming problems with bound
//   constraints") with the release rule of MPRGP (Dostál & Schöberl 2005,
//   "Minimizing quadratic functions subject to bound constraints with the rate
//   of convergence and finite termination"). At every iterate the projected
//   gradient P g splits into the face gradient φ (g on the free variables
//   strictly inside the box) and the release gradient ρ (g on variables at a
//   bound that a descent step would move inward). Then
//     - if ‖ρ‖ <= Γ‖φ‖ (the face still has more to gain): a CG step on the face,
//       d = −φ + β d, with the exact line minimum t = −gᵀd / dᵀAd. CG carries
//       on (Fletcher–Reeves β = ‖φ‖²/‖φ_prev‖²) as long as the steps are exact
//       line minima that stay inside the box, i.e. the face does not change;
//     - otherwise a release step along d = −ρ, which moves variables off their
//       bounds, and CG restarts on the larger face.
//   A step that would leave the box (t > maxStep) becomes Moré–Toraldo's
//   projected search: the first of t, t/2, ... with sufficient decrease
//   f(a + s) <= f(a) + μ gᵀs, s = P(a + t d) − a, evaluated from the quadratic
//   model (exact here), so that one step can put many variables on their
//   bounds; should every trial fail it steps to the first bound along d, which
//   always decreases f. CG restarts on the smaller face. f decreases
//   monotonically. Where no bound binds, ρ = 0 and the iteration is CGLS's.
//   Γ = 1 (SolveSettings::releaseRatio), as Dostál recommends, was also the
//   best of 0.25–8 on ill-conditioned test problems here. Why this and not
//   Moré–Toraldo as published or projected Barzilai–Borwein (with the
//   iteration counts measured): docs/DESIGN.md, "The bounded solver".
//
//
// Diagonal (Jacobi) preconditioning, LeastSquaresProblem::preconditioner
//
// When W's columns scale with something that spans decades (a ray march's
// columns scale with the local extinction), A's diagonal does too and CG
// converges slowly (κ(A) grows with the square of the column scale range).
// The caller may pass M⁻¹ > 0 elementwise, M ≈ diag(A). The recommended M is
// the row-sum bound of A for a nonnegative W,
//   M = Wᵀ D² W 1 + λ_0 + λ_p + λ_L c      (one W and one Wᵀ, once per solve),
// c ≈ the diagonal of L L (deg² + deg of the stencil; the row sums of L L
// vanish), or the exact Jacobi M = diag(A) where that is at hand. For a
// nonnegative W, diag(Wᵀ D² W 1) − Wᵀ D² W is diagonally dominant, hence PSD
// (the SIRT / Gershgorin argument), so M^-½ A M^-½ has no eigenvalue above 1
// from the data and identity parts (c >= λ_max(L L) would bound the Laplacian
// part too; CG does not need that bound, only the clustering). Both methods are
// then the same iterations in the variables M^½ a; diag(A) undoes a diagonal
// scaling W = W₀ S of the columns exactly, the row-sum bound to the extent that
// columns sharing rows have similar scales (as a smooth extinction gives):
//   - solveCgls becomes PCG on the normal equations: z = M⁻¹ φ,
//     d = −z + β d with β = φᵀz / φ_prevᵀz_prev, t = −gᵀd / dᵀAd;
//   - solveBounded preconditions in the face only (the "preconditioning in
//     face" variant of MPRGP, P-MPRGP; Dostál, "Optimal Quadratic Programming
//     Algorithms", 2009): the face CG step uses z = M⁻¹ φ and the same β;
//     the release step goes along d = −M⁻¹ ρ; the release test compares the
//     M⁻¹-norms, ρᵀM⁻¹ρ > Γ² φᵀM⁻¹φ. Everything else (maxStep, the projected
//     search, the step to the first breakpoint, the restarts) is unchanged.
//   Why that is sound for any diagonal M > 0, and what a bad M⁻¹ does:
//   docs/DESIGN.md, "The bounded solver".
//
//
// Cost: one W and one Wᵀ per iteration, plus one W per projected-search
// trial; the operation and synchronisation counts are in docs/DESIGN.md.
//
// Stopping rules, checked at every iterate in this order:
//   projected gradient  ‖P g‖ <= max(rel · ‖P g_0‖, abs), P g = g on the
//                       variables free to move, 0 on fixed ones and on those
//                       held by a bound
//   residual            ‖D(W a − o)‖ <= rel · ‖D o‖ (consistent systems), or
//                       <= an absolute level (the discrepancy principle, noisy o)
//   iterations          maxIterations steps taken
//   stagnation          f fell by <= rel · f over the last `stagnationWindow` steps and
//                       ‖P g‖ did not halve over them either
//   divergence          f > divergenceFactor · (lowest f so far) + max(1e-12 f_0,
//                       divergenceAbsoluteTolerance): the
//                       methods are monotone, so this means Wᵀ is not the adjoint
//                       of W (or the Space is broken); the last step is undone
//   non-finite          NaN/Inf in an input (allFinite) or in any operator result
//                       (seen in the batched dots, which propagate NaN): the
//                       offending step is undone or never taken, so the returned
//                       iterate is the last finite one
//   zero curvature      dᵀA d <= 0 along a descent direction: the gradient is
//                       numerically zero on the free set
//
// Warm start: the caller passes the start point in `solution`; it receives the
// result. The bounded methods first project the free variables into the box;
// fixed variables (free mask 0) are never changed, not even projected.
#pragma once

#include "solve/space.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <limits>
#include <optional>
#include <span>
#include <stdexcept>
#include <string>
#include <string_view>
#include <type_traits>
#include <utility>
#include <vector>

namespace volstyle::solve {

struct Regularisation {
  double laplacian = 0.0;  // λ_L, weight of ½‖L a‖²
  double magnitude = 0.0;  // λ_0, weight of ½‖a‖²
  double prior = 0.0;      // λ_p, weight of ½‖a − p‖²
};

template <class Vec>
struct LeastSquaresProblem {
  const Vec& observations;     // o, residual vector
  const Vec& residualWeights;  // D² (weights of the squared residuals), residual vector, >= 0
  Regularisation regularisation{};
  const Vec* prior = nullptr;     // p, unknown vector; required when regularisation.prior > 0
  const Vec* freeMask = nullptr;  // unknown vector: 1 = solve for, 0 = keep the start value; null = all free
  // M⁻¹, unknown vector, elementwise, every entry > 0 and finite: the inverse of
  // a diagonal (Jacobi) preconditioner M ≈ diag(A), e.g. the row-sum bound
  // 1 / (Wᵀ D² W 1 + λ_0 + λ_p + λ_L c) for a nonnegative W (see the top of
  // this file). null = no preconditioning (the iteration and its cost are
  // exactly those without this member).
  const Vec* preconditioner = nullptr;
};

struct ObjectiveTerms {
  double data = 0.0;       // ½‖D(W a − o)‖²
  double laplacian = 0.0;  // ½λ_L‖L a‖²
  double magnitude = 0.0;  // ½λ_0‖a‖²
  double prior = 0.0;      // ½λ_p‖a − p‖²
  double total() const { return data + laplacian + magnitude + prior; }
};

// Wall time spent inside Space calls.
struct OperatorSeconds {
  double applyW = 0.0;
  double applyWt = 0.0;
  double applyLaplacian = 0.0;
  double vector = 0.0;  // elementwise ops, allocation and reductions
  double applyWSparse = 0.0;  // part of applyW: W of projection corrections (TimedSpace::applyWSparse)
  OperatorSeconds minus(const OperatorSeconds& earlier) const {
    return {applyW - earlier.applyW, applyWt - earlier.applyWt, applyLaplacian - earlier.applyLaplacian,
            vector - earlier.vector, applyWSparse - earlier.applyWSparse};
  }
};

struct OperatorCounts {
  int64_t applyW = 0;
  int64_t applyWt = 0;
  int64_t applyLaplacian = 0;
  int64_t reductions = 0;  // host/device synchronisations: dots batches, maxStep, allFinite
  int64_t dots = 0;        // inner products inside the dots batches
  int64_t applyWSparse = 0;  // part of applyW: W of projection corrections
};

// The search direction of a step.
enum class Direction {
  None,       // the start point
  Conjugate,  // CG on the free face: d = −φ + β d (β = 0: a restart)
  Release,    // d = −ρ: moves variables at a bound into the box
};
std::string_view name(Direction direction);

// How the step along d was taken.
enum class StepKind {
  Start,         // the start point: no step taken
  Interior,      // exact line minimum along d, inside the box (or no bounds)
  Projected,     // projected step P(a + t d) (projected search, or the clamping comparison method)
  ToBreakpoint,  // projected search failed: step to the first bound along d
};
std::string_view name(StepKind kind);

struct IterationRecord {
  int iteration = 0;
  ObjectiveTerms objective;
  double residualNorm = 0.0;           // ‖D(W a − o)‖
  double projectedGradientNorm = 0.0;  // ‖P g‖: g on free variables, 0 on fixed and bound-held ones
  double releaseGradientNorm = 0.0;    // ‖ρ‖: the part of P g on variables at a bound (solveBounded)
  double step = 0.0;                   // t of the step that led here
  double beta = 0.0;                   // CG coefficient of that step's direction; 0: a restart
  Direction direction = Direction::None;
  StepKind kind = StepKind::Start;
  int64_t freeVariables = -1;  // variables free to move here; -1 when not counted (CGLS without a mask)
  OperatorSeconds seconds;     // spent since the previous record
};
// One line: iteration, objective terms, norms, step.
std::string describe(const IterationRecord& record);

enum class StopReason {
  ProjectedGradient,  // converged: projected gradient tolerance
  Residual,           // converged: relative residual tolerance
  MaxIterations,
  Stagnation,
  Divergence,     // the step that raised f is undone
  NonFinite,      // the returned iterate is the last finite one
  ZeroCurvature,  // no curvature along a descent direction: gradient numerically zero
};
std::string_view name(StopReason reason);

struct SolveSettings {
  int maxIterations = 100;                           // steps (each one W and one Wᵀ, plus projected-search trials)
  double projectedGradientRelativeTolerance = 1e-6;  // of the start point's ‖P g‖
  double projectedGradientAbsoluteTolerance = 0.0;   // for warm starts already near the optimum
  double residualRelativeTolerance = 1e-8;           // of ‖D o‖
  // Stop once ‖D(W a − o)‖ <= this (0 = off): Morozov's discrepancy principle.
  // With noisy observations (noise n, E‖D n‖² known) an unregularised solve
  // first approaches the truth and then fits the noise (semi-convergence);
  // stopping when the residual reaches the noise level, τ·sqrt(E‖D n‖²) with
  // τ slightly above 1, stops near the error minimum without knowing the truth.
  double residualAbsoluteTolerance = 0.0;
  // What that level is, for the stop message (the caller knows: the noise of
  // the observations, or the forward model's own error).
  std::string residualAbsoluteToleranceMeaning =
      "the noise level of the observations (discrepancy principle: iterating further would fit the noise)";
  int stagnationWindow = 10;                         // steps
  double stagnationRelativeDecrease = 1e-13;         // of f
  double divergenceFactor = 1.01;                    // f above this × the lowest f so far
  // ... and above the lowest f by more than this (absolute; 0 = only the 1e-12 f_0
  // below). A float Space evaluates f to about ½(c u ‖D o‖)², not to 1e-12 f_0:
  // near a start that is already optimal, rises of that size are rounding, not
  // divergence (stylize passes ½(1e-5 ‖D o‖)²).
  double divergenceAbsoluteTolerance = 0.0;
  double sufficientDecrease = 1e-2;                  // μ of the projected search, in (0, 1)
  int maxProjectedSearchTrials = 4;                  // each one W
  double releaseRatio = 1.0;                         // Γ: release variables when ‖ρ‖ > Γ‖φ‖
  int residualRefreshInterval = 0;                   // recompute r = W a − o every k steps (1 W each); 0 = never
  std::function<void(const IterationRecord&)> onIteration;  // called for every record, as it is made
};

struct SolveReport {
  StopReason stopReason = StopReason::MaxIterations;
  std::string stopMessage;
  IterationRecord solution;  // the returned iterate; solution.iteration = steps it took
  double initialProjectedGradientNorm = 0.0;
  double weightedObservationNorm = 0.0;  // ‖D o‖
  // Every evaluated iterate, in order; the last one may be the one rejected by
  // a Divergence or NonFinite stop (then it is not `solution`).
  std::vector<IterationRecord> log;
  OperatorCounts counts;
  OperatorSeconds seconds;  // totals
  bool converged() const { return stopReason == StopReason::ProjectedGradient || stopReason == StopReason::Residual; }
};

namespace detail {

using Clock = std::chrono::steady_clock;

inline double secondsSince(Clock::time_point start) {
  return std::chrono::duration<double>(Clock::now() - start).count();
}

// Inner products that are needed at the same point, evaluated with one
// synchronisation.
template <class Vec>
class DotBatch {
 public:
  size_t add(const Vec& a, const Vec& b) {
    if (size_ == kCapacity) throw std::logic_error("DotBatch: capacity exceeded");
    pairs_[size_] = {&a, &b};
    return size_++;
  }
  double operator[](size_t index) const { return values_[index]; }
  std::span<const DotPair<Vec>> pairs() const { return {pairs_.data(), size_}; }
  std::span<double> values() { return {values_.data(), size_}; }
  size_t size() const { return size_; }
  bool allFinite() const {
    for (size_t i = 0; i < size_; ++i)
      if (!std::isfinite(values_[i])) return false;
    return true;
  }

 private:
  static constexpr size_t kCapacity = 10;
  std::array<DotPair<Vec>, kCapacity> pairs_{};
  std::array<double, kCapacity> values_{};
  size_t size_ = 0;
};

// Forwards to the Space, timing and counting each call.
template <SolverSpace S>
class TimedSpace {
 public:
  using Vec = typename S::Vec;
  explicit TimedSpace(S& space) : space_(space) {}

  Vec unknown() { return timedVector([&] { return space_.unknown(); }); }
  Vec residual() { return timedVector([&] { return space_.residual(); }); }
  void applyW(const Vec& x, Vec& y) {
    const auto start = Clock::now();
    space_.applyW(x, y);
    seconds_.applyW += secondsSince(start);
    ++counts_.applyW;
  }
  // Whether the Space's W of a vector that is zero almost everywhere costs less
  // than a W (the Space says so with sparseWPays(); without it, it has none).
  bool sparseWPays() const {
    if constexpr (requires { { space_.sparseWPays() } -> std::convertible_to<bool>; })
      return space_.sparseWPays();
    else
      return false;
  }
  // W of a vector that is zero almost everywhere (a projection's correction):
  // the Space's applyWSparse where it has one, else applyW. Counted as a W, and
  // apart as applyWSparse.
  void applyWSparse(const Vec& x, Vec& y) {
    const auto start = Clock::now();
    if constexpr (requires { space_.applyWSparse(x, y); })
      space_.applyWSparse(x, y);
    else
      space_.applyW(x, y);
    const double s = secondsSince(start);
    seconds_.applyW += s;
    seconds_.applyWSparse += s;
    ++counts_.applyW;
    ++counts_.applyWSparse;
  }
  void applyWt(const Vec& x, Vec& y) {
    const auto start = Clock::now();
    space_.applyWt(x, y);
    seconds_.applyWt += secondsSince(start);
    ++counts_.applyWt;
  }
  void applyLaplacian(const Vec& x, Vec& y) {
    const auto start = Clock::now();
    space_.applyLaplacian(x, y);
    seconds_.applyLaplacian += secondsSince(start);
    ++counts_.applyLaplacian;
  }
  void dots(DotBatch<Vec>& batch) {
    timedVector([&] { space_.dots(batch.pairs(), batch.values()); });
    ++counts_.reductions;
    counts_.dots += static_cast<int64_t>(batch.size());
  }
  void axpby(double alpha, const Vec& x, double beta, Vec& y) {
    timedVector([&] { space_.axpby(alpha, x, beta, y); });
  }
  void mul(const Vec& x, Vec& y) { timedVector([&] { space_.mul(x, y); }); }
  void copy(const Vec& x, Vec& y) { timedVector([&] { space_.copy(x, y); }); }
  void project(Vec& y) { timedVector([&] { space_.project(y); }); }
  void freeVariables(const Vec& x, const Vec& gradient, Vec& isFree) {
    timedVector([&] { space_.freeVariables(x, gradient, isFree); });
  }
  void interiorVariables(const Vec& x, Vec& isInterior) {
    timedVector([&] { space_.interiorVariables(x, isInterior); });
  }
  double maxStep(const Vec& x, const Vec& direction) {
    ++counts_.reductions;
    return timedVector([&] { return space_.maxStep(x, direction); });
  }
  bool allFinite(const Vec& x) {
    ++counts_.reductions;
    return timedVector([&] { return space_.allFinite(x); });
  }

  const OperatorSeconds& seconds() const { return seconds_; }
  const OperatorCounts& counts() const { return counts_; }

 private:
  template <class F>
  auto timedVector(F&& work) {
    const auto start = Clock::now();
    if constexpr (std::is_void_v<decltype(work())>) {
      work();
      seconds_.vector += secondsSince(start);
    } else {
      auto result = work();
      seconds_.vector += secondsSince(start);
      return result;
    }
  }

  S& space_;
  OperatorSeconds seconds_;
  OperatorCounts counts_;
};

// Where the objective's inner products sit in a DotBatch.
struct ObjectiveDotIndices {
  size_t data = 0;
  std::optional<size_t> laplacian, magnitude, prior;
};

// Adds the objective's dots to `batch`. `laplacianOfA` / `aMinusPrior` are
// read only when their weights are non-zero.
template <class Vec>
ObjectiveDotIndices addObjectiveDots(DotBatch<Vec>& batch, const Regularisation& weights, const Vec& residual,
                                     const Vec& weightedResidual, const Vec& a, const Vec* laplacianOfA,
                                     const Vec* aMinusPrior) {
  ObjectiveDotIndices indices;
  indices.data = batch.add(residual, weightedResidual);
  if (weights.laplacian > 0.0) indices.laplacian = batch.add(*laplacianOfA, *laplacianOfA);
  if (weights.magnitude > 0.0) indices.magnitude = batch.add(a, a);
  if (weights.prior > 0.0) indices.prior = batch.add(*aMinusPrior, *aMinusPrior);
  return indices;
}

template <class Vec>
ObjectiveTerms objectiveFromDots(const DotBatch<Vec>& batch, const Regularisation& weights,
                                 const ObjectiveDotIndices& indices) {
  ObjectiveTerms terms;
  terms.data = 0.5 * batch[indices.data];
  if (indices.laplacian) terms.laplacian = 0.5 * weights.laplacian * batch[*indices.laplacian];
  if (indices.magnitude) terms.magnitude = 0.5 * weights.magnitude * batch[*indices.magnitude];
  if (indices.prior) terms.prior = 0.5 * weights.prior * batch[*indices.prior];
  return terms;
}

template <class Vec>
void validate(const LeastSquaresProblem<Vec>& problem, const SolveSettings& settings) {
  const Regularisation& weights = problem.regularisation;
  if (!(weights.laplacian >= 0.0 && weights.magnitude >= 0.0 && weights.prior >= 0.0))
    throw std::invalid_argument("least squares: regularisation weights must be >= 0");
  if (weights.prior > 0.0 && problem.prior == nullptr)
    throw std::invalid_argument("least squares: a prior weight needs a prior vector");
  if (settings.maxIterations < 0) throw std::invalid_argument("least squares: maxIterations must be >= 0");
  if (!(settings.residualAbsoluteTolerance >= 0.0))
    throw std::invalid_argument("least squares: residualAbsoluteTolerance must be >= 0");
  if (settings.stagnationWindow < 1) throw std::invalid_argument("least squares: stagnationWindow must be >= 1");
  if (!(settings.divergenceFactor >= 1.0))
    throw std::invalid_argument("least squares: divergenceFactor must be >= 1");
  if (!(settings.divergenceAbsoluteTolerance >= 0.0))
    throw std::invalid_argument("least squares: divergenceAbsoluteTolerance must be >= 0");
  if (!(settings.sufficientDecrease > 0.0 && settings.sufficientDecrease < 1.0))
    throw std::invalid_argument("least squares: sufficientDecrease must be in (0, 1)");
  if (settings.maxProjectedSearchTrials < 1)
    throw std::invalid_argument("least squares: maxProjectedSearchTrials must be >= 1");
  if (!(settings.releaseRatio > 0.0)) throw std::invalid_argument("least squares: releaseRatio must be > 0");
}

enum class Method { Cgls, CglsClampingEachStep, Bounded };

// One solve: the state vectors, the iteration and the stopping rules shared by
// the three methods.
template <SolverSpace S>
class LeastSquaresSolver {
  using Vec = typename S::Vec;

 public:
  LeastSquaresSolver(S& space, const LeastSquaresProblem<Vec>& problem, Vec& solution, const SolveSettings& settings,
                     Method method)
      : space_(space),
        problem_(problem),
        weights_(problem.regularisation),
        identityWeight_(weights_.magnitude + weights_.prior),
        a_(solution),
        settings_(settings),
        method_(method),
        residual_(space_.residual()),
        weightedResidual_(space_.residual()),
        gradient_(space_.unknown()),
        direction_(space_.unknown()),
        directionImage_(space_.residual()),
        weightedDirectionImage_(space_.residual()) {
    validate(problem, settings);
    if (problem.freeMask != nullptr || method_ == Method::Bounded) faceGradient_ = space_.unknown();
    if (method_ == Method::Bounded) {
      freeSet_ = space_.unknown();
      face_ = space_.unknown();
      releaseGradient_ = space_.unknown();
    }
    if (weights_.laplacian > 0.0) {
      laplacianOfA_ = space_.unknown();
      laplacianSquaredOfA_ = space_.unknown();
      laplacianOfDirection_ = space_.unknown();
    }
    if (weights_.prior > 0.0) aMinusPrior_ = space_.unknown();
    if (problem.preconditioner != nullptr) {
      preconditionedFaceGradient_ = space_.unknown();
      if (method_ == Method::Bounded) preconditionedReleaseGradient_ = space_.unknown();
    }
    if (method_ != Method::Cgls) {
      step_ = space_.unknown();
      stepImage_ = space_.residual();
    }
    if (method_ == Method::Bounded) {
      weightedStepImage_ = space_.residual();
      if (weights_.laplacian > 0.0) laplacianOfStep_ = space_.unknown();
    }
  }

  SolveReport run() {
    SolveReport report;
    if (!inputsFinite(report)) return report;
    if (method_ != Method::Cgls) moveIntoBox();

    // r = W a − o, and ‖D o‖ (plus the constant free count of the unbounded methods).
    space_.applyW(a_, residual_);
    space_.axpby(-1.0, problem_.observations, 1.0, residual_);
    space_.copy(problem_.observations, weightedResidual_);
    space_.mul(problem_.residualWeights, weightedResidual_);
    DotBatch<Vec> startDots;
    const size_t observationIndex = startDots.add(problem_.observations, weightedResidual_);
    std::optional<size_t> maskIndex;
    if (problem_.freeMask != nullptr && method_ != Method::Bounded)
      maskIndex = startDots.add(*problem_.freeMask, *problem_.freeMask);
    space_.dots(startDots);
    report.weightedObservationNorm = std::sqrt(startDots[observationIndex]);
    if (maskIndex) constantFreeCount_ = std::llround(startDots[*maskIndex]);

    Evaluation current = evaluate(0, Direction::None, StepKind::Start, 0.0, 0.0);
    addToLog(report, current.record);
    report.initialProjectedGradientNorm = current.record.projectedGradientNorm;
    if (!current.finite)
      return finish(report, current.record, StopReason::NonFinite,
                    "the start point's residual or gradient is not finite (W or Wᵀ produced NaN/Inf)");

    double lowestObjective = current.record.objective.total();
    const double startObjective = lowestObjective;
    const double releaseRatio2 = settings_.releaseRatio * settings_.releaseRatio;
    double previousFaceMeasure = 0.0;
    Direction previousDirection = Direction::None;
    StepKind previousKind = StepKind::Start;
    for (int iteration = 1;; ++iteration) {
      if (auto stop = convergedOrExhausted(report, current.record)) {
        return finish(report, current.record, stop->first, stop->second);
      }
      if (problem_.preconditioner != nullptr &&
          (current.faceMeasure < 0.0 || current.releaseMeasure < 0.0 ||
           (current.faceMeasure == 0.0 && current.faceGradientNorm2 > 0.0) ||
           (current.releaseMeasure == 0.0 && current.releaseGradientNorm2 > 0.0)))
        return finish(report, current.record, StopReason::ZeroCurvature,
                      fmt::format("the preconditioner is not positive on the free variables (φᵀM⁻¹φ = {:g}, "
                                  "ρᵀM⁻¹ρ = {:g})",
                                  current.faceMeasure, current.releaseMeasure));

      Direction direction = Direction::Conjugate;
      double beta = 0.0;
      Curvature curvature;
      if (method_ == Method::Bounded && current.releaseMeasure > releaseRatio2 * current.faceMeasure) {
        direction = Direction::Release;
        curvature = setDirection(*releaseDescent_, 0.0);
      } else {
        // solveBounded continues CG only across exact line minima on the same
        // face; the CGLS methods never restart.
        const bool continues = method_ == Method::Bounded
                                   ? previousDirection == Direction::Conjugate && previousKind == StepKind::Interior
                                   : iteration > 1;
        beta = continues ? current.faceMeasure / previousFaceMeasure : 0.0;
        curvature = setDirection(*faceDescent_, beta);
        if (method_ == Method::Bounded && beta != 0.0 && curvature.finite && !(curvature.slope < 0.0)) {
          // Rounding cost the CG direction its descent property: restart.
          beta = 0.0;
          curvature = setDirection(*faceDescent_, beta);
        }
      }
      if (!curvature.finite)
        return finish(report, current.record, StopReason::NonFinite,
                      fmt::format("W produced NaN/Inf for the search direction of step {}", iteration));
      if (!(curvature.curvature > 0.0))
        return finish(report, current.record, StopReason::ZeroCurvature,
                      fmt::format("no curvature along the search direction (dᵀAd = {:g}, gᵀd = {:g})",
                                  curvature.curvature, curvature.slope));

      const double exactStep = -curvature.slope / curvature.curvature;
      const std::optional<Step> step = takeStep(exactStep);
      if (!step)
        return finish(report, current.record, StopReason::NonFinite,
                      fmt::format("W produced NaN/Inf in the projected search of step {}", iteration));

      previousFaceMeasure = current.faceMeasure;
      previousDirection = direction;
      previousKind = step->kind;
      if (settings_.residualRefreshInterval > 0 && iteration % settings_.residualRefreshInterval == 0) {
        // Residual replacement: r += t W d accumulates rounding (float on the
        // device), and the gradient Wᵀ D² r inherits it; recompute r = W a − o.
        space_.applyW(a_, residual_);
        space_.axpby(-1.0, problem_.observations, 1.0, residual_);
      }
      Evaluation next = evaluate(iteration, direction, step->kind, step->length, beta);
      addToLog(report, next.record);
      if (!next.finite) {
        undoStep();
        return finish(report, current.record, StopReason::NonFinite,
                      fmt::format("Wᵀ or the objective became NaN/Inf after step {}; step undone", iteration));
      }
      const double objective = next.record.objective.total();
      if (objective > settings_.divergenceFactor * lowestObjective +
                          std::max(1e-12 * startObjective, settings_.divergenceAbsoluteTolerance)) {
        undoStep();
        return finish(report, current.record, StopReason::Divergence,
                      fmt::format("objective rose to {:.6g} from a lowest {:.6g} at step {} (W and Wᵀ not adjoint?); "
                                  "step undone",
                                  objective, lowestObjective, iteration));
      }
      lowestObjective = std::min(lowestObjective, objective);
      current = std::move(next);
    }
  }

 private:
  struct Evaluation {
    IterationRecord record;
    double faceGradientNorm2 = 0.0;     // ‖φ‖²
    double releaseGradientNorm2 = 0.0;  // ‖ρ‖²
    // What β and the release test use: φᵀz and ρᵀM⁻¹ρ with a preconditioner
    // (z = M⁻¹φ), ‖φ‖² and ‖ρ‖² without.
    double faceMeasure = 0.0;
    double releaseMeasure = 0.0;
    bool finite = false;
  };
  struct Curvature {
    double slope = 0.0;      // gᵀd
    double curvature = 0.0;  // dᵀAd
    bool finite = false;
  };
  struct Step {
    StepKind kind;
    double length;
  };

  bool inputsFinite(SolveReport& report) {
    const auto check = [&](const Vec& v, const char* what) {
      if (space_.allFinite(v)) return true;
      report.stopReason = StopReason::NonFinite;
      report.stopMessage = fmt::format("input {} contains NaN/Inf; nothing solved", what);
      return false;
    };
    const bool finite = check(a_, "start point") && check(problem_.observations, "observations") &&
                        check(problem_.residualWeights, "residual weights") &&
                        (weights_.prior == 0.0 || check(*problem_.prior, "prior")) &&
                        (problem_.freeMask == nullptr || check(*problem_.freeMask, "free mask")) &&
                        (problem_.preconditioner == nullptr || check(*problem_.preconditioner, "preconditioner"));
    if (!finite) collectCosts(report);
    return finite;
  }

  // a += mask ⊙ (P(a) − a): the free variables into the box, fixed ones untouched.
  void moveIntoBox() {
    space_.copy(a_, *step_);
    space_.project(*step_);
    space_.axpby(-1.0, a_, 1.0, *step_);
    if (problem_.freeMask != nullptr) space_.mul(*problem_.freeMask, *step_);
    space_.axpby(1.0, *step_, 1.0, a_);
  }

  // Weighted residual, gradient, the face and release gradients at a, and the
  // objective: one Wᵀ, two Laplacians, one batch of dots.
  Evaluation evaluate(int iteration, Direction direction, StepKind kind, double stepLength, double beta) {
    space_.copy(residual_, weightedResidual_);
    space_.mul(problem_.residualWeights, weightedResidual_);
    space_.applyWt(weightedResidual_, gradient_);
    if (weights_.laplacian > 0.0) {
      space_.applyLaplacian(a_, *laplacianOfA_);
      space_.applyLaplacian(*laplacianOfA_, *laplacianSquaredOfA_);
      space_.axpby(weights_.laplacian, *laplacianSquaredOfA_, 1.0, gradient_);
    }
    if (identityWeight_ > 0.0) space_.axpby(identityWeight_, a_, 1.0, gradient_);
    if (weights_.prior > 0.0) {
      space_.axpby(-weights_.prior, *problem_.prior, 1.0, gradient_);
      space_.copy(a_, *aMinusPrior_);
      space_.axpby(-1.0, *problem_.prior, 1.0, *aMinusPrior_);
    }

    // φ = face ⊙ g; solveBounded also ρ = (free − face) ⊙ g, so P g = φ + ρ.
    const Vec* face = problem_.freeMask;
    if (method_ == Method::Bounded) {
      space_.freeVariables(a_, gradient_, *freeSet_);
      space_.interiorVariables(a_, *face_);
      if (problem_.freeMask != nullptr) {
        space_.mul(*problem_.freeMask, *freeSet_);
        space_.mul(*problem_.freeMask, *face_);
      }
      face = &*face_;
    }
    workingGradient_ = &gradient_;
    if (face != nullptr) {
      space_.copy(gradient_, *faceGradient_);
      space_.mul(*face, *faceGradient_);
      workingGradient_ = &*faceGradient_;
    }
    if (method_ == Method::Bounded) {
      space_.copy(gradient_, *releaseGradient_);
      space_.mul(*freeSet_, *releaseGradient_);
      space_.axpby(-1.0, *faceGradient_, 1.0, *releaseGradient_);
    }
    // The (preconditioned) descent vectors: d = −faceDescent + β d, d = −releaseDescent.
    faceDescent_ = workingGradient_;
    releaseDescent_ = releaseGradient_ ? &*releaseGradient_ : nullptr;
    if (problem_.preconditioner != nullptr) {
      space_.copy(*workingGradient_, *preconditionedFaceGradient_);
      space_.mul(*problem_.preconditioner, *preconditionedFaceGradient_);
      faceDescent_ = &*preconditionedFaceGradient_;
      if (method_ == Method::Bounded) {
        space_.copy(*releaseGradient_, *preconditionedReleaseGradient_);
        space_.mul(*problem_.preconditioner, *preconditionedReleaseGradient_);
        releaseDescent_ = &*preconditionedReleaseGradient_;
      }
    }

    DotBatch<Vec> batch;
    const ObjectiveDotIndices objective =
        addObjectiveDots(batch, weights_, residual_, weightedResidual_, a_,
                         laplacianOfA_ ? &*laplacianOfA_ : nullptr, aMinusPrior_ ? &*aMinusPrior_ : nullptr);
    const size_t faceIndex = batch.add(*workingGradient_, *workingGradient_);
    std::optional<size_t> releaseIndex, freeCountIndex, faceMeasureIndex, releaseMeasureIndex;
    if (method_ == Method::Bounded) {
      releaseIndex = batch.add(*releaseGradient_, *releaseGradient_);
      freeCountIndex = batch.add(*freeSet_, *freeSet_);
    }
    if (problem_.preconditioner != nullptr) {
      faceMeasureIndex = batch.add(*workingGradient_, *faceDescent_);
      if (method_ == Method::Bounded) releaseMeasureIndex = batch.add(*releaseGradient_, *releaseDescent_);
    }
    space_.dots(batch);

    Evaluation evaluation;
    evaluation.finite = batch.allFinite();
    evaluation.faceGradientNorm2 = batch[faceIndex];
    evaluation.releaseGradientNorm2 = releaseIndex ? batch[*releaseIndex] : 0.0;
    evaluation.faceMeasure = faceMeasureIndex ? batch[*faceMeasureIndex] : evaluation.faceGradientNorm2;
    evaluation.releaseMeasure = releaseMeasureIndex ? batch[*releaseMeasureIndex] : evaluation.releaseGradientNorm2;
    IterationRecord& record = evaluation.record;
    record.iteration = iteration;
    record.objective = objectiveFromDots(batch, weights_, objective);
    record.residualNorm = std::sqrt(2.0 * record.objective.data);
    record.projectedGradientNorm = std::sqrt(evaluation.faceGradientNorm2 + evaluation.releaseGradientNorm2);
    record.releaseGradientNorm = std::sqrt(evaluation.releaseGradientNorm2);
    record.step = stepLength;
    record.beta = beta;
    record.direction = direction;
    record.kind = kind;
    record.freeVariables = freeCountIndex ? std::llround(batch[*freeCountIndex]) : constantFreeCount_;
    record.seconds = space_.seconds().minus(secondsAtLastRecord_);
    secondsAtLastRecord_ = space_.seconds();
    return evaluation;
  }

  // d = −descent + β d, its image W d and the line's slope and curvature: one
  // W, one Laplacian, one batch of dots.
  Curvature setDirection(const Vec& descent, double beta) {
    space_.axpby(-1.0, descent, beta, direction_);
    space_.applyW(direction_, directionImage_);
    space_.copy(directionImage_, weightedDirectionImage_);
    space_.mul(problem_.residualWeights, weightedDirectionImage_);
    if (weights_.laplacian > 0.0) space_.applyLaplacian(direction_, *laplacianOfDirection_);

    DotBatch<Vec> batch;
    const size_t slope = batch.add(gradient_, direction_);
    const size_t curvature = addCurvatureDots(batch, direction_, directionImage_, weightedDirectionImage_,
                                              laplacianOfDirection_ ? &*laplacianOfDirection_ : nullptr);
    space_.dots(batch);
    return {batch[slope], curvatureFromDots(batch, curvature), batch.allFinite()};
  }

  // Adds ‖D W v‖², ‖L v‖², ‖v‖² (the latter two when weighted) in this order;
  // returns the index of the first.
  size_t addCurvatureDots(DotBatch<Vec>& batch, const Vec& v, const Vec& image, const Vec& weightedImage,
                          const Vec* laplacianOfV) const {
    const size_t first = batch.add(image, weightedImage);
    if (weights_.laplacian > 0.0) batch.add(*laplacianOfV, *laplacianOfV);
    if (identityWeight_ > 0.0) batch.add(v, v);
    return first;
  }
  double curvatureFromDots(const DotBatch<Vec>& batch, size_t first) const {
    size_t next = first;
    double curvature = batch[next++];
    if (weights_.laplacian > 0.0) curvature += weights_.laplacian * batch[next++];
    if (identityWeight_ > 0.0) curvature += identityWeight_ * batch[next++];
    return curvature;
  }

  // Moves a (and r) along d by the method's rule; empty if a projected-search
  // trial produced non-finite values (then nothing moved).
  std::optional<Step> takeStep(double exactStep) {
    switch (method_) {
      case Method::Cgls:
        space_.axpby(exactStep, direction_, 1.0, a_);
        space_.axpby(exactStep, directionImage_, 1.0, residual_);
        lastStepAlongDirection_ = exactStep;
        return Step{StepKind::Interior, exactStep};
      case Method::CglsClampingEachStep:
        setProjectedStep(exactStep);
        acceptProjectedStep();
        return Step{StepKind::Projected, exactStep};
      case Method::Bounded:
        return takeBoundedStep(exactStep);
    }
    throw std::logic_error("least squares: unknown method");
  }

  std::optional<Step> takeBoundedStep(double exactStep) {
    const double boxStep = space_.maxStep(a_, direction_);
    if (exactStep <= boxStep) {
      moveAlongDirection(exactStep);
      return Step{StepKind::Interior, exactStep};
    }
    const double mu = settings_.sufficientDecrease;
    double trialStep = exactStep;
    for (int trial = 0; trial < settings_.maxProjectedSearchTrials; ++trial) {
      setProjectedStep(trialStep);
      space_.copy(*stepImage_, *weightedStepImage_);
      space_.mul(problem_.residualWeights, *weightedStepImage_);
      if (weights_.laplacian > 0.0) space_.applyLaplacian(*step_, *laplacianOfStep_);
      DotBatch<Vec> batch;
      const size_t slope = batch.add(gradient_, *step_);
      const size_t curvature = addCurvatureDots(batch, *step_, *stepImage_, *weightedStepImage_,
                                                laplacianOfStep_ ? &*laplacianOfStep_ : nullptr);
      space_.dots(batch);
      if (!batch.allFinite()) return std::nullopt;
      // f(a + s) − f(a) = gᵀs + ½ sᵀAs <= μ gᵀs
      const double gs = batch[slope];
      if (gs < 0.0 && (1.0 - mu) * gs + 0.5 * curvatureFromDots(batch, curvature) <= 0.0) {
        acceptProjectedStep();
        return Step{StepKind::Projected, trialStep};
      }
      trialStep *= 0.5;
      if (trialStep <= boxStep) break;
    }
    // f is decreasing along d up to the exact step, hence up to the first bound.
    moveAlongDirection(boxStep);
    return Step{StepKind::ToBreakpoint, boxStep};
  }

  // a += mask ⊙ (P(a + t d) − a), r += t W d: a step that stays in the box up to
  // rounding. Projecting keeps a exactly feasible (variables that reach a bound
  // sit on it, so that freeVariables sees them there).
  void moveAlongDirection(double t) {
    setStepVector(t);
    space_.axpby(1.0, *step_, 1.0, a_);
    space_.axpby(t, directionImage_, 1.0, residual_);
    lastStepAlongDirection_.reset();
  }

  // s = mask ⊙ (P(a + t d) − a) and W s = t W d + W e, with the projection's
  // correction e = s − mask ⊙ ((a + t d) − a) computed by the same float steps as
  // s, so that e is exactly 0 wherever the projection left a variable alone (W d
  // is at hand; t W d stands for W of the unprojected step as in
  // moveAlongDirection). W e costs a fraction of a W where the Space's sparse W
  // pays (the device's gather path: only the blocks where e is non-zero are
  // marched); elsewhere W s is applied directly, without the correction's vector work.
  void setProjectedStep(double t) {
    setStepVector(t);
    if (!space_.sparseWPays()) {
      space_.applyW(*step_, *stepImage_);
      return;
    }
    if (!correction_) correction_ = space_.unknown();
    space_.copy(a_, *correction_);
    space_.axpby(t, direction_, 1.0, *correction_);
    space_.axpby(-1.0, a_, 1.0, *correction_);
    if (problem_.freeMask != nullptr) space_.mul(*problem_.freeMask, *correction_);
    space_.axpby(1.0, *step_, -1.0, *correction_);
    space_.applyWSparse(*correction_, *stepImage_);
    space_.axpby(t, directionImage_, 1.0, *stepImage_);
  }
  void setStepVector(double t) {
    space_.copy(a_, *step_);
    space_.axpby(t, direction_, 1.0, *step_);
    space_.project(*step_);
    space_.axpby(-1.0, a_, 1.0, *step_);
    if (problem_.freeMask != nullptr) space_.mul(*problem_.freeMask, *step_);
  }
  void acceptProjectedStep() {
    space_.axpby(1.0, *step_, 1.0, a_);
    space_.axpby(1.0, *stepImage_, 1.0, residual_);
    lastStepAlongDirection_.reset();
  }

  // Back to the previous iterate (a only: the solve is ending).
  void undoStep() {
    if (lastStepAlongDirection_)
      space_.axpby(-*lastStepAlongDirection_, direction_, 1.0, a_);
    else
      space_.axpby(-1.0, *step_, 1.0, a_);
  }

  std::optional<std::pair<StopReason, std::string>> convergedOrExhausted(const SolveReport& report,
                                                                         const IterationRecord& record) const {
    const double gradientThreshold =
        std::max(settings_.projectedGradientRelativeTolerance * report.initialProjectedGradientNorm,
                 settings_.projectedGradientAbsoluteTolerance);
    if (record.projectedGradientNorm <= gradientThreshold)
      return std::pair{StopReason::ProjectedGradient,
                       fmt::format("projected gradient {:.3g} <= {:.3g} (start {:.3g})", record.projectedGradientNorm,
                                   gradientThreshold, report.initialProjectedGradientNorm)};
    const double residualThreshold = settings_.residualRelativeTolerance * report.weightedObservationNorm;
    if (record.residualNorm <= residualThreshold)
      return std::pair{StopReason::Residual, fmt::format("residual {:.3g} <= {:.3g} (‖D o‖ = {:.3g})",
                                                         record.residualNorm, residualThreshold,
                                                         report.weightedObservationNorm)};
    if (record.residualNorm <= settings_.residualAbsoluteTolerance)
      return std::pair{StopReason::Residual,
                       fmt::format("residual {:.3g} <= {:.3g}, {}", record.residualNorm,
                                   settings_.residualAbsoluteTolerance, settings_.residualAbsoluteToleranceMeaning)};
    if (record.iteration >= settings_.maxIterations)
      return std::pair{StopReason::MaxIterations, fmt::format("{} iterations", record.iteration)};
    const int window = settings_.stagnationWindow;
    if (record.iteration >= window) {
      const IterationRecord& then = report.log[static_cast<size_t>(record.iteration - window)];
      const double earlier = then.objective.total();
      const double now = record.objective.total();
      // Near the optimum in float, f is flat to within its rounding while the
      // projected gradient still falls: stagnation needs both to have stalled.
      const bool gradientStalled = record.projectedGradientNorm > 0.5 * then.projectedGradientNorm;
      if (earlier - now <= settings_.stagnationRelativeDecrease * std::abs(now) && gradientStalled)
        return std::pair{StopReason::Stagnation,
                         fmt::format("objective fell only from {:.12g} to {:.12g} over {} iterations", earlier, now,
                                     window)};
    }
    return std::nullopt;
  }

  void addToLog(SolveReport& report, const IterationRecord& record) const {
    report.log.push_back(record);
    if (settings_.onIteration) settings_.onIteration(record);
  }

  void collectCosts(SolveReport& report) const {
    report.counts = space_.counts();
    report.seconds = space_.seconds();
  }

  SolveReport finish(SolveReport& report, const IterationRecord& solution, StopReason reason, std::string message) {
    report.stopReason = reason;
    report.stopMessage = std::move(message);
    report.solution = solution;
    collectCosts(report);
    return std::move(report);
  }

  TimedSpace<S> space_;
  const LeastSquaresProblem<Vec>& problem_;
  const Regularisation weights_;
  const double identityWeight_;  // λ_0 + λ_p: the multiple of I in A
  Vec& a_;
  const SolveSettings& settings_;
  const Method method_;

  Vec residual_;                // r = W a − o
  Vec weightedResidual_;        // D² ⊙ r
  Vec gradient_;                // g
  Vec direction_;               // d
  Vec directionImage_;          // W d
  Vec weightedDirectionImage_;  // D² ⊙ W d
  std::optional<Vec> faceGradient_;         // φ, when some variables are not free
  std::optional<Vec> freeSet_;              // solveBounded: 1 where a variable may move
  std::optional<Vec> face_;                 // solveBounded: 1 where a free variable is inside the box
  std::optional<Vec> releaseGradient_;      // solveBounded: ρ
  std::optional<Vec> laplacianOfA_;         // L a
  std::optional<Vec> laplacianSquaredOfA_;  // L L a
  std::optional<Vec> laplacianOfDirection_;  // L d
  std::optional<Vec> aMinusPrior_;           // a − p
  std::optional<Vec> step_;                  // s: the last projected step
  std::optional<Vec> stepImage_;             // W s
  std::optional<Vec> correction_;            // e = s − mask ⊙ t d: what the projection changed of the step (where sparse W pays)
  std::optional<Vec> weightedStepImage_;     // D² ⊙ W s
  std::optional<Vec> laplacianOfStep_;       // L s
  std::optional<Vec> preconditionedFaceGradient_;     // z = M⁻¹ φ, with a preconditioner
  std::optional<Vec> preconditionedReleaseGradient_;  // M⁻¹ ρ, solveBounded with a preconditioner
  const Vec* workingGradient_ = nullptr;  // φ: faceGradient_, or gradient_ when every variable is free
  const Vec* faceDescent_ = nullptr;      // z: M⁻¹ φ, or φ without a preconditioner
  const Vec* releaseDescent_ = nullptr;   // M⁻¹ ρ, or ρ without a preconditioner (solveBounded)
  std::optional<double> lastStepAlongDirection_;  // the last step was a += t d (CGLS); else a += s
  int64_t constantFreeCount_ = -1;
  OperatorSeconds secondsAtLastRecord_;
};

}  // namespace detail

// f(a) and its terms. One W, one Laplacian, one batch of dots.
template <SolverSpace S>
ObjectiveTerms evaluateObjective(S& space, const LeastSquaresProblem<typename S::Vec>& problem,
                                 const typename S::Vec& a) {
  using Vec = typename S::Vec;
  const Regularisation& weights = problem.regularisation;
  Vec residual = space.residual();
  space.applyW(a, residual);
  space.axpby(-1.0, problem.observations, 1.0, residual);
  Vec weightedResidual = space.residual();
  space.copy(residual, weightedResidual);
  space.mul(problem.residualWeights, weightedResidual);
  std::optional<Vec> laplacianOfA, aMinusPrior;
  if (weights.laplacian > 0.0) {
    laplacianOfA = space.unknown();
    space.applyLaplacian(a, *laplacianOfA);
  }
  if (weights.prior > 0.0) {
    aMinusPrior = space.unknown();
    space.copy(a, *aMinusPrior);
    space.axpby(-1.0, *problem.prior, 1.0, *aMinusPrior);
  }
  detail::DotBatch<Vec> batch;
  const detail::ObjectiveDotIndices indices =
      detail::addObjectiveDots(batch, weights, residual, weightedResidual, a, laplacianOfA ? &*laplacianOfA : nullptr,
                               aMinusPrior ? &*aMinusPrior : nullptr);
  space.dots(batch.pairs(), batch.values());
  return detail::objectiveFromDots(batch, weights, indices);
}

// The paper's method: CG on the normal equations, over the free mask, bounds ignored.
template <SolverSpace S>
SolveReport solveCgls(S& space, const LeastSquaresProblem<typename S::Vec>& problem, typename S::Vec& solution,
                      const SolveSettings& settings = {}) {
  return detail::LeastSquaresSolver<S>(space, problem, solution, settings, detail::Method::Cgls).run();
}

// FOR COMPARISON ONLY: CGLS that clamps into the bounds after every step (one
// extra W per step). Not monotone; set divergenceFactor to infinity to let it run.
template <SolverSpace S>
SolveReport solveCglsClampingEachStep(S& space, const LeastSquaresProblem<typename S::Vec>& problem,
                                      typename S::Vec& solution, const SolveSettings& settings = {}) {
  return detail::LeastSquaresSolver<S>(space, problem, solution, settings, detail::Method::CglsClampingEachStep)
      .run();
}

// The bound-constrained method (active-set CG with release steps, see the top of this file).
template <SolverSpace S>
SolveReport solveBounded(S& space, const LeastSquaresProblem<typename S::Vec>& problem, typename S::Vec& solution,
                         const SolveSettings& settings = {}) {
  return detail::LeastSquaresSolver<S>(space, problem, solution, settings, detail::Method::Bounded).run();
}

}  // namespace volstyle::solve
