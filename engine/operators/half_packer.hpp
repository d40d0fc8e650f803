// fp32 vector -> packed halves on the device (shaders/pack_half.comp): what turns
// the fp32 in-scatter accumulation and the solver's fp32 unknown vector into the
// fp16 storage the march reads when StoragePrecision asks for it.
#pragma once

#include "vk/buffer.hpp"
#include "vk/kernel.hpp"

namespace volstyle {

class HalfPacker {
 public:
  explicit HalfPacker(const vk::Context& ctx);
  // Bytes of `count` packed halves (whole 32-bit words).
  static size_t packedBytes(size_t count) { return (count + 1) / 2 * sizeof(uint32_t); }
  // words = the `count` floats at `values`, rounded as halfBits() does.
  void record(vk::Recorder& r, const vk::DeviceBuffer& values, vk::DeviceBuffer& words, size_t count) const;

 private:
  vk::Kernel kernel_;
};

}  // namespace volstyle
