// Compute kernels (one embedded SPIR-V shader + specialization constants) and a
// recorder that inserts the barriers between dispatches.
#pragma once

#include "vk/context.hpp"

#include <cstdint>
#include <span>
#include <string>
#include <vector>

namespace volstyle::vk {

class Kernel {
 public:
  // `specConstants[i]` is bound to constant_id i (int32). `texelBindings` > 0:
  // the shader reads set 0, bindings 0..texelBindings-1, as uniform texel
  // buffers, bound per dispatch by push descriptors (Recorder::dispatch's views;
  // needs Context::texelFieldLoads()).
  Kernel(const Context& ctx, const std::string& shaderName, std::vector<int32_t> specConstants, uint32_t pushBytes,
         uint32_t texelBindings = 0);
  ::vk::Pipeline pipeline() const { return *pipeline_; }
  ::vk::PipelineLayout layout() const { return *layout_; }
  uint32_t pushBytes() const { return pushBytes_; }
  uint32_t texelBindings() const { return texelBindings_; }
  const std::string& name() const { return name_; }

 private:
  std::string name_;
  uint32_t pushBytes_;
  uint32_t texelBindings_ = 0;
  ::vk::raii::ShaderModule module_{nullptr};
  ::vk::raii::DescriptorSetLayout setLayout_{nullptr};  // texelBindings > 0 only
  ::vk::raii::PipelineLayout layout_{nullptr};
  ::vk::raii::Pipeline pipeline_{nullptr};
};

// Records dispatches into one command buffer. Each dispatch after the first waits
// for all earlier shader writes (the solver's steps depend on each other), and
// finish() makes the writes visible to host reads after the fence.
class Recorder {
 public:
  explicit Recorder(const ::vk::raii::CommandBuffer& cmd) : cmd_(cmd) {}
  template <class Push>
  void dispatch(const Kernel& k, const Push& push, uint32_t gx, uint32_t gy = 1, uint32_t gz = 1) {
    dispatch(k, push, {}, gx, gy, gz);
  }
  // The same for a kernel with texel bindings: views[i] is bound to binding i
  // (one view per binding, k.texelBindings() of them).
  template <class Push>
  void dispatch(const Kernel& k, const Push& push, std::span<const ::vk::BufferView> views, uint32_t gx, uint32_t gy,
                uint32_t gz) {
    static_assert(sizeof(Push) <= 128, "push constants beyond the guaranteed 128 bytes");
    dispatchRaw(k, &push, sizeof(Push), views, gx, gy, gz);
  }
  // A 1-D workload of `threads` threads in groups of `groupSize`, split over a
  // 2-D grid when it exceeds the 65535 groups guaranteed per dimension.
  // `views`: as for dispatch, for a kernel with texel bindings.
  template <class Push>
  void dispatch1D(const Kernel& k, const Push& push, uint64_t threads, uint32_t groupSize,
                  std::span<const ::vk::BufferView> views = {}) {
    uint64_t groups = (threads + groupSize - 1) / groupSize;
    if (groups == 0) return;
    uint32_t gx = static_cast<uint32_t>(std::min<uint64_t>(groups, 65535));
    uint32_t gy = static_cast<uint32_t>((groups + gx - 1) / gx);
    dispatch(k, push, views, gx, gy, 1);
  }
  void finish();

 private:
  void dispatchRaw(const Kernel& k, const void* push, uint32_t bytes, std::span<const ::vk::BufferView> views,
                   uint32_t gx, uint32_t gy, uint32_t gz);
  const ::vk::raii::CommandBuffer& cmd_;
  bool first_ = true;
};

}  // namespace volstyle::vk
