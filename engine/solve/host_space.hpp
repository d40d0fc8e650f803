// The double-precision host Space: explicit sparse W and Laplacian, Eigen
// vectors. The reference for the device Space and what the solver tests run on.
#pragma once

#include "solve/space.hpp"

#include <Eigen/Core>
#include <Eigen/SparseCore>

#include <span>

namespace volstyle::solve {

class HostSpace {
 public:
  using Vec = Eigen::VectorXd;
  using Matrix = Eigen::SparseMatrix<double>;

  // residualFromUnknown: W (residuals × unknowns). laplacian: unknowns ×
  // unknowns, symmetric (not checked; may be empty when the Laplacian weight
  // is 0). lower / upper: per-unknown bounds, ±inf allowed, lower <= upper.
  // Throws std::invalid_argument on mismatched sizes or crossed bounds.
  HostSpace(Matrix residualFromUnknown, Matrix laplacian, Vec lower, Vec upper);
  // No bounds.
  HostSpace(Matrix residualFromUnknown, Matrix laplacian);

  Eigen::Index unknownCount() const { return residualFromUnknown_.cols(); }
  Eigen::Index residualCount() const { return residualFromUnknown_.rows(); }
  const Matrix& residualFromUnknown() const { return residualFromUnknown_; }
  const Matrix& laplacian() const { return laplacian_; }
  const Vec& lower() const { return lower_; }
  const Vec& upper() const { return upper_; }

  Vec unknown() const { return Vec::Zero(unknownCount()); }
  Vec residual() const { return Vec::Zero(residualCount()); }
  void applyW(const Vec& x, Vec& y) const;
  void applyWt(const Vec& x, Vec& y) const;
  void applyLaplacian(const Vec& x, Vec& y) const;
  void dots(std::span<const DotPair<Vec>> pairs, std::span<double> results) const;
  void axpby(double alpha, const Vec& x, double beta, Vec& y) const;
  void mul(const Vec& x, Vec& y) const;
  void copy(const Vec& x, Vec& y) const;
  void project(Vec& y) const;
  void freeVariables(const Vec& x, const Vec& gradient, Vec& isFree) const;
  void interiorVariables(const Vec& x, Vec& isInterior) const;
  double maxStep(const Vec& x, const Vec& direction) const;
  bool allFinite(const Vec& x) const;

 private:
  Matrix residualFromUnknown_;
  Matrix laplacian_;
  Vec lower_;
  Vec upper_;
};

static_assert(SolverSpace<HostSpace>);

}  // namespace volstyle::solve
