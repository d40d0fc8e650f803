#include "solve/host_space.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace volstyle::solve {

namespace {

void requireSize(Eigen::Index actual, Eigen::Index expected, const char* what) {
  if (actual != expected)
    throw std::invalid_argument(std::string("HostSpace: ") + what + " has " + std::to_string(actual) +
                                " entries, expected " + std::to_string(expected));
}

}  // namespace

HostSpace::HostSpace(Matrix residualFromUnknown, Matrix laplacian, Vec lower, Vec upper)
    : residualFromUnknown_(std::move(residualFromUnknown)),
      laplacian_(std::move(laplacian)),
      lower_(std::move(lower)),
      upper_(std::move(upper)) {
  const Eigen::Index n = unknownCount();
  if (laplacian_.size() != 0) {
    requireSize(laplacian_.rows(), n, "the Laplacian's row count");
    requireSize(laplacian_.cols(), n, "the Laplacian's column count");
  }
  requireSize(lower_.size(), n, "lower");
  requireSize(upper_.size(), n, "upper");
  if ((lower_.array() > upper_.array()).any()) throw std::invalid_argument("HostSpace: lower > upper somewhere");
}

HostSpace::HostSpace(Matrix residualFromUnknown, Matrix laplacian)
    : HostSpace(residualFromUnknown, std::move(laplacian),
                Vec::Constant(residualFromUnknown.cols(), -std::numeric_limits<double>::infinity()),
                Vec::Constant(residualFromUnknown.cols(), std::numeric_limits<double>::infinity())) {}

void HostSpace::applyW(const Vec& x, Vec& y) const { y = residualFromUnknown_ * x; }

void HostSpace::applyWt(const Vec& x, Vec& y) const { y = residualFromUnknown_.transpose() * x; }

void HostSpace::applyLaplacian(const Vec& x, Vec& y) const {
  if (laplacian_.size() == 0) throw std::logic_error("HostSpace: no Laplacian was given");
  y = laplacian_ * x;
}

void HostSpace::dots(std::span<const DotPair<Vec>> pairs, std::span<double> results) const {
  for (size_t i = 0; i < pairs.size(); ++i) results[i] = pairs[i].first->dot(*pairs[i].second);
}

void HostSpace::axpby(double alpha, const Vec& x, double beta, Vec& y) const {
  // BLAS convention: a zero coefficient does not read its operand.
  if (alpha == 0.0 && beta == 0.0)
    y.setZero();
  else if (alpha == 0.0)
    y *= beta;
  else if (beta == 0.0)
    y = alpha * x;
  else
    y = alpha * x + beta * y;
}

void HostSpace::mul(const Vec& x, Vec& y) const { y.array() *= x.array(); }

void HostSpace::copy(const Vec& x, Vec& y) const { y = x; }

void HostSpace::project(Vec& y) const { y = y.cwiseMax(lower_).cwiseMin(upper_); }

void HostSpace::freeVariables(const Vec& x, const Vec& gradient, Vec& isFree) const {
  isFree.resize(x.size());
  for (Eigen::Index i = 0; i < x.size(); ++i) {
    const bool heldBelow = x[i] <= lower_[i] && gradient[i] > 0.0;
    const bool heldAbove = x[i] >= upper_[i] && gradient[i] < 0.0;
    isFree[i] = (heldBelow || heldAbove) ? 0.0 : 1.0;
  }
}

void HostSpace::interiorVariables(const Vec& x, Vec& isInterior) const {
  isInterior = ((x.array() > lower_.array()) && (x.array() < upper_.array())).cast<double>();
}

double HostSpace::maxStep(const Vec& x, const Vec& direction) const {
  double step = std::numeric_limits<double>::infinity();
  for (Eigen::Index i = 0; i < x.size(); ++i) {
    if (direction[i] > 0.0)
      step = std::min(step, (upper_[i] - x[i]) / direction[i]);
    else if (direction[i] < 0.0)
      step = std::min(step, (lower_[i] - x[i]) / direction[i]);
  }
  return std::max(step, 0.0);
}

bool HostSpace::allFinite(const Vec& x) const { return x.allFinite(); }

}  // namespace volstyle::solve
