// Vector operations on device buffers (compute shaders vector_ops.comp and
// vector_dot.comp): what the solver needs besides W and Wᵀ.
#pragma once

#include "vk/buffer.hpp"
#include "vk/kernel.hpp"

#include <memory>
#include <span>
#include <vector>

namespace volstyle {

// Where the submitted-on-their-own ops and the reductions run. On a CPU device
// (lavapipe) device memory IS host memory (every DeviceBuffer is mapped and
// coherent) and every submission is waited for, so the host can do the
// elementwise work directly: lavapipe lowers each load and store of a
// non-uniform address to a loop over its 8 SIMD lanes, which made an axpby of
// 2.5M floats cost ~46 ms there against ~1.3 ms as a host loop
// (volstyle_bench_kernels). Host reductions also sum in double.
enum class VectorExecution {
  Auto,    // Host on a CPU device, Device otherwise
  Device,  // compute kernels (vector_ops.comp, vector_dot.comp)
  Host,    // loops over the mapped buffers (only valid while no device work is pending)
};

class DeviceVectors {
 public:
  explicit DeviceVectors(const vk::Context& ctx, VectorExecution execution = VectorExecution::Auto);
  bool onHost() const { return onHost_; }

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
  // ... or submitted on their own (on the host when onHost()).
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

  // isFree / isInterior on their own (host loops when onHost()).
  void freeVariables(const vk::DeviceBuffer& x, const vk::DeviceBuffer& gradient, vk::DeviceBuffer& isFree,
                     const vk::DeviceBuffer& lower, const vk::DeviceBuffer& upper, size_t n) const;
  void interiorVariables(const vk::DeviceBuffer& x, vk::DeviceBuffer& isInterior, const vk::DeviceBuffer& lower,
                         const vk::DeviceBuffer& upper, size_t n) const;

  const vk::Context& context() const { return ctx_; }

 private:
  double reduce(uint32_t op, const vk::DeviceBuffer& a, const vk::DeviceBuffer& b, const vk::DeviceBuffer* lower,
                const vk::DeviceBuffer* upper, size_t n) const;
  const vk::Kernel& op(uint32_t code) const { return *ops_[code]; }
  const vk::Context& ctx_;
  bool onHost_ = false;
  std::vector<std::unique_ptr<vk::Kernel>> ops_;  // one pipeline per VS_VOP_* code
  vk::Kernel reduce_;
  mutable vk::DeviceBuffer partials_;
};

}  // namespace volstyle
