// Uniform texel-buffer views of the scene's fields and of unknown vectors, for
// the shaders compiled with VS_TEXEL_FIELDS (the *_texels variants of
// ray_march.comp and inscatter.comp; bindings VS_TEXEL_* in gpu_layout.h).
//
// Why: on lavapipe a buffer load whose address differs per SIMD lane is a loop
// over the lanes per 64-bit word (each turn a store and reload of the vector
// through the stack), while a texelFetch is one unrolled gather of a whole texel.
// The values are the stored floats either way, so W, Wᵀ and renders do not
// change (tests/engine/test_fast_paths.cpp); MarchSettings::texelLoads says
// whether the fast path uses them.
#pragma once

#include "operators/device_scene.hpp"
#include "vk/buffer.hpp"

#include <vector>

namespace volstyle {

class TexelViews {
 public:
  explicit TexelViews(DeviceScene& scene);

  // Whether the device offers texel loads (vk::Context::texelFieldLoads), every
  // texel buffer of this scene fits its texel limit, and the unknowns' block 1
  // meets its offset alignment.
  static bool available(const DeviceScene& scene);

  // One view per binding, in VS_TEXEL_* order: the scene's fields, and `unknown`
  // (null: none) as its block 0 and, when it holds two blocks, block 1. A field
  // the scene does not have gets a placeholder view. `inscatterField`: which of
  // a view-dependent scene's in-scatter fields (DeviceScene::inscatterFieldOf).
  std::vector<::vk::BufferView> forDispatch(const vk::DeviceBuffer* unknown, size_t inscatterField = 0);

 private:
  const vk::DeviceBuffer& orPlaceholder(const vk::DeviceBuffer& b) const { return b.valid() ? b : placeholder_; }

  DeviceScene& scene_;
  vk::DeviceBuffer placeholder_;  // bound where a dispatch reads no such field
};

}  // namespace volstyle
