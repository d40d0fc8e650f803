// Vector operations on device buffers (compute shaders vector_ops.comp and
// vector_dot.comp): what the solver needs besides W and Wᵀ.
#pragma once

#include "vk/buffer.hpp"
#include "vk/kernel.hpp"

#include <memory>
#include <span>
#include <vector>

namespace volstyle {

class DeviceVectors {
 public:
  explicit DeviceVectors(const vk::Context& ctx);

  // Elementwise ops are recorded into a caller's command stream ...
  void fill(vk::Recorder& r, vk::DeviceBuffer& y, size_t n, float value) const;
  void axpby(vk::Recorder& r, double alpha, const vk::DeviceBuffer& x, double beta, vk::DeviceBuffer& y, size_t n) const;
  void mul(vk::Recorder& r, const vk::DeviceBuffer& d, vk::DeviceBuffer& y, size_t n) const;  // y = d ⊙ y
  void clamp(vk::Recorder& r, vk::DeviceBuffer& y, const vk::DeviceBuffer& lower, const vk::DeviceBuffer& upper,
             size_t n) const;
  // isFree = 0 where x sits on a bound and the gradient pushes it outward, else 1.
  void freeVariables(vk::Recorder& r, const vk::DeviceBuffer& x, const vk::DeviceBuffer& gradient, vk::DeviceBuffer& isFree,
                     const vk::DeviceBuffer& lower, const vk::DeviceBuffer& upper, size_t n) const;
  // isInterior = 1 where lower < x < upper, else 0.
  void interiorVariables(vk::Recorder& r, const vk::DeviceBuffer& x, vk::DeviceBuffer& isInterior,
                         const vk::DeviceBuffer& lower, const vk::DeviceBuffer& upper, size_t n) const;
  // ... or submitted on their own.
  void fill(vk::DeviceBuffer& y, size_t n, float value) const;
  void axpby(double alpha, const vk::DeviceBuffer& x, double beta, vk::DeviceBuffer& y, size_t n) const;
  void mul(const vk::DeviceBuffer& d, vk::DeviceBuffer& y, size_t n) const;
  void clamp(vk::DeviceBuffer& y, const vk::DeviceBuffer& lower, const vk::DeviceBuffer& upper, size_t n) const;

  // Reductions submit, wait, and finish the sum (or min) of the partials in double.
  double dot(const vk::DeviceBuffer& a, const vk::DeviceBuffer& b, size_t n) const;
  // Several dot products in one submission (one host/device synchronisation).
  struct DotPair {
    const vk::DeviceBuffer* a;
    const vk::DeviceBuffer* b;
    size_t n;
  };
  void dots(std::span<const DotPair> pairs, std::span<double> results) const;
  // Largest t >= 0 with lower <= x + t d <= upper elementwise (+inf if unbounded).
  double maxStep(const vk::DeviceBuffer& x, const vk::DeviceBuffer& d, const vk::DeviceBuffer& lower,
                 const vk::DeviceBuffer& upper, size_t n) const;

  const vk::Context& context() const { return ctx_; }

 private:
  double reduce(uint32_t op, const vk::DeviceBuffer& a, const vk::DeviceBuffer& b, const vk::DeviceBuffer* lower,
                const vk::DeviceBuffer* upper, size_t n) const;
  const vk::Kernel& op(uint32_t code) const { return *ops_[code]; }
  const vk::Context& ctx_;
  std::vector<std::unique_ptr<vk::Kernel>> ops_;  // one pipeline per VS_VOP_* code
  vk::Kernel reduce_;
  mutable vk::DeviceBuffer partials_;
};

}  // namespace volstyle
