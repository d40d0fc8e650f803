#include "operators/half_packer.hpp"

#include <volstyle/gpu_layout.h>

#include <stdexcept>

namespace volstyle {

HalfPacker::HalfPacker(const vk::Context& ctx) : kernel_(ctx, "pack_half", {}, sizeof(gpu::PackHalfPush)) {}

void HalfPacker::record(vk::Recorder& r, const vk::DeviceBuffer& values, vk::DeviceBuffer& words, size_t count) const {
  if (values.size() < count * sizeof(float) || words.size() < packedBytes(count))
    throw std::logic_error("HalfPacker: buffers smaller than the packed count");
  gpu::PackHalfPush push{values.address(), words.address(), uint32_t(count), 0};
  r.dispatch1D(kernel_, push, (count + 1) / 2, 256);
}

}  // namespace volstyle
