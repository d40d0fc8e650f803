#include "vk/buffer.hpp"

#include "vk/device_faults.hpp"
#include "vk/fault_injection.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cstring>
#include <stdexcept>

namespace volstyle::vk {
namespace {
std::atomic<size_t> gLiveBytes{0};
std::atomic<size_t> gPeakBytes{0};
}  // namespace

DeviceBuffer::DeviceBuffer(const Context& ctx, size_t bytes, std::string label) : label_(std::move(label)) {
  bytes_ = std::max<size_t>(bytes, 16);
  if (bytes_ > ctx.selected().maxMemoryAllocationSize)
    throw std::runtime_error(fmt::format("buffer '{}' needs {} MiB, more than the device's single allocation limit of {} MiB",
                                         label_, bytes_ >> 20, ctx.selected().maxMemoryAllocationSize >> 20));
  using U = ::vk::BufferUsageFlagBits;
  buffer_ = ::vk::raii::Buffer(ctx.device(), ::vk::BufferCreateInfo({}, bytes_,
                                                                  U::eStorageBuffer | U::eShaderDeviceAddress |
                                                                      U::eUniformTexelBuffer | U::eTransferSrc |
                                                                      U::eTransferDst));
  auto req = buffer_.getMemoryRequirements();
  using M = ::vk::MemoryPropertyFlagBits;
  uint32_t type = ctx.findMemoryType(req.memoryTypeBits, M::eDeviceLocal | M::eHostVisible | M::eHostCoherent);
  if (type == UINT32_MAX) type = ctx.findMemoryType(req.memoryTypeBits, M::eHostVisible | M::eHostCoherent);
  if (type == UINT32_MAX) throw std::runtime_error("no host-visible coherent memory type for buffer '" + label_ + "'");
  ::vk::MemoryAllocateFlagsInfo flags(::vk::MemoryAllocateFlagBits::eDeviceAddress);
  ::vk::MemoryAllocateInfo alloc(req.size, type, &flags);
  try {
    faults::beforeAllocate();  // test seam: throws ::vk::OutOfDeviceMemoryError when injected
    memory_ = ::vk::raii::DeviceMemory(ctx.device(), alloc);
  } catch (const ::vk::OutOfDeviceMemoryError& e) {
    throw OutOfDeviceMemory(fmt::format("out of device memory allocating {} MiB for '{}' on {}: {}", req.size >> 20,
                                        label_, ctx.selected().name, e.what()));
  } catch (const ::vk::OutOfHostMemoryError& e) {
    throw OutOfDeviceMemory(fmt::format("out of host memory allocating {} MiB of device memory for '{}' on {}: {}",
                                        req.size >> 20, label_, ctx.selected().name, e.what()));
  } catch (const ::vk::SystemError& e) {
    throw std::runtime_error(fmt::format("cannot allocate {} MiB for '{}': {}", req.size >> 20, label_, e.what()));
  }
  buffer_.bindMemory(*memory_, 0);
  mapped_ = memory_.mapMemory(0, bytes_);
  address_ = ctx.device().getBufferAddress(::vk::BufferDeviceAddressInfo(*buffer_));
  ctx_ = &ctx;
  size_t live = gLiveBytes += bytes_;
  size_t peak = gPeakBytes.load();
  while (live > peak && !gPeakBytes.compare_exchange_weak(peak, live)) {
  }
}

DeviceBuffer::DeviceBuffer(DeviceBuffer&& o) noexcept { *this = std::move(o); }

DeviceBuffer& DeviceBuffer::operator=(DeviceBuffer&& o) noexcept {
  if (this != &o) {
    release();
    buffer_ = std::move(o.buffer_);
    memory_ = std::move(o.memory_);
    mapped_ = o.mapped_;
    bytes_ = o.bytes_;
    address_ = o.address_;
    label_ = std::move(o.label_);
    ctx_ = o.ctx_;
    texelViews_ = std::move(o.texelViews_);
    o.mapped_ = nullptr;
    o.bytes_ = 0;
    o.address_ = 0;
    o.texelViews_.clear();
  }
  return *this;
}

DeviceBuffer::~DeviceBuffer() { release(); }

::vk::BufferView DeviceBuffer::texelView(::vk::Format format, size_t offset, size_t texelBytes) const {
  for (const auto& v : texelViews_)
    if (v.format == format && v.offset == offset) return *v.view;
  if (!valid() || offset + texelBytes > bytes_)
    throw std::logic_error(fmt::format("buffer '{}': no texel of {} bytes at offset {}", label_, texelBytes, offset));
  const size_t texels = std::min<size_t>((bytes_ - offset) / texelBytes, ctx_->maxTexelBufferElements());
  ::vk::BufferViewCreateInfo info({}, *buffer_, format, offset, texels * texelBytes);
  texelViews_.push_back({format, offset, ::vk::raii::BufferView(ctx_->device(), info)});
  return *texelViews_.back().view;
}

void DeviceBuffer::release() {
  texelViews_.clear();
  if (address_ != 0) gLiveBytes -= bytes_;
  buffer_ = nullptr;
  memory_ = nullptr;  // unmaps implicitly
  mapped_ = nullptr;
  address_ = 0;
  bytes_ = 0;
}

void DeviceBuffer::upload(const void* src, size_t bytes, size_t offset) {
  if (offset + bytes > bytes_) throw std::out_of_range("upload past the end of buffer '" + label_ + "'");
  std::memcpy(static_cast<char*>(mapped_) + offset, src, bytes);
}

void DeviceBuffer::download(void* dst, size_t bytes, size_t offset) const {
  if (offset + bytes > bytes_) throw std::out_of_range("download past the end of buffer '" + label_ + "'");
  std::memcpy(dst, static_cast<const char*>(mapped_) + offset, bytes);
}

void DeviceBuffer::fillZero() { std::memset(mapped_, 0, bytes_); }

size_t DeviceBuffer::liveBytes() { return gLiveBytes.load(); }
size_t DeviceBuffer::peakBytes() { return gPeakBytes.load(); }
void DeviceBuffer::resetPeak() { gPeakBytes.store(gLiveBytes.load()); }

}  // namespace volstyle::vk
