// The solver's Space (solve/space.hpp) on the device: vectors are device
// buffers, W / Wᵀ are the ray-march operators, everything else is a compute
// kernel. The double-precision twin of this class is host_space.hpp.
#pragma once

#include "linalg/device_vectors.hpp"
#include "operators/ray_operator.hpp"
#include "solve/space.hpp"

#include <span>
#include <vector>

namespace volstyle::solve {

class DeviceSpace {
 public:
  struct Vec {
    vk::DeviceBuffer buffer;
    size_t size = 0;
  };

  // Bounds are per unknown (e.g. [0, inf) for the emission block, [0, 1] for the
  // albedo block of a joint solve); inf is stored as the largest float.
  DeviceSpace(RayOperator& op, Linearisation lin, std::span<const float> lower, std::span<const float> upper);

  Vec unknown();
  Vec residual();
  Vec unknownFrom(std::span<const float> values);
  Vec residualFrom(std::span<const float> values);
  std::vector<float> download(const Vec& v) const;

  void applyW(const Vec& x, Vec& y);
  void applyWt(const Vec& r, Vec& x);
  // y = W x for an x that is zero almost everywhere (RayOperator::applyWSparse),
  // and whether that costs less than a W for this system (RayOperator::sparseWPays).
  void applyWSparse(const Vec& x, Vec& y);
  bool sparseWPays() const;
  void applyLaplacian(const Vec& x, Vec& y);
  void dots(std::span<const DotPair<Vec>> pairs, std::span<double> results);
  void axpby(double alpha, const Vec& x, double beta, Vec& y);
  void mul(const Vec& d, Vec& y);
  void copy(const Vec& src, Vec& dst);
  void project(Vec& y);
  void freeVariables(const Vec& x, const Vec& gradient, Vec& isFree);
  void interiorVariables(const Vec& x, Vec& isInterior);
  double maxStep(const Vec& x, const Vec& direction);
  bool allFinite(const Vec& x);

  Linearisation linearisation() const { return lin_; }
  RayOperator& op() { return op_; }

 private:
  Vec make(size_t n, const char* label);
  RayOperator& op_;
  Linearisation lin_;
  DeviceVectors vectors_;
  vk::Kernel laplacian_;
  vk::DeviceBuffer lower_, upper_;
  // Host Laplacian (with host vector work): the 6 neighbour slots of every slot
  // (+x, -x, +y, -y, +z, -z; kInvalidSlot where not stored), built on first use.
  std::vector<uint32_t> neighbours_;
};

static_assert(SolverSpace<DeviceSpace>);

}  // namespace volstyle::solve
