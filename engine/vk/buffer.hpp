// A storage buffer with host-mapped memory and a device address.
//
// Every volstyle buffer is addressed from shaders through its device address
// (see shaders/include/volstyle/gpu_layout.h for why). Memory is host-visible and
// coherent so uploads and downloads are memcpy; device-local host-visible memory
// is preferred (all memory on lavapipe; resizable BAR on GPUs), plain host memory
// is the fallback.
#pragma once

#include "vk/context.hpp"

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

namespace volstyle::vk {

class DeviceBuffer {
 public:
  DeviceBuffer() = default;
  DeviceBuffer(const Context& ctx, size_t bytes, std::string label);
  DeviceBuffer(DeviceBuffer&&) noexcept;
  DeviceBuffer& operator=(DeviceBuffer&&) noexcept;
  ~DeviceBuffer();

  size_t size() const { return bytes_; }
  uint64_t address() const { return address_; }
  const std::string& label() const { return label_; }
  bool valid() const { return address_ != 0; }
  // A uniform texel-buffer view of this buffer from byte `offset` as `format`
  // (`texelBytes` per texel), whole texels up to the end (at most the device's
  // texel limit). Made on first use and kept with the buffer, so that it lives
  // exactly as long as the memory it views (operators/texel_views.hpp).
  ::vk::BufferView texelView(::vk::Format format, size_t offset, size_t texelBytes) const;

  template <class T>
  std::span<T> view() { return {static_cast<T*>(mapped_), bytes_ / sizeof(T)}; }
  template <class T>
  std::span<const T> view() const { return {static_cast<const T*>(mapped_), bytes_ / sizeof(T)}; }

  void upload(const void* src, size_t bytes, size_t offset = 0);
  void download(void* dst, size_t bytes, size_t offset = 0) const;
  void fillZero();

  // Bytes held by all live DeviceBuffers, and the peak since start (benchmarks).
  static size_t liveBytes();
  static size_t peakBytes();
  // Restarts the peak at the bytes live now (benchmarks measuring one case).
  static void resetPeak();

 private:
  void release();
  ::vk::raii::Buffer buffer_{nullptr};
  ::vk::raii::DeviceMemory memory_{nullptr};
  void* mapped_ = nullptr;
  size_t bytes_ = 0;
  uint64_t address_ = 0;
  std::string label_;
  const Context* ctx_ = nullptr;
  struct TexelView {
    ::vk::Format format;
    size_t offset;
    ::vk::raii::BufferView view;
  };
  mutable std::vector<TexelView> texelViews_;  // released before the buffer
};

}  // namespace volstyle::vk
