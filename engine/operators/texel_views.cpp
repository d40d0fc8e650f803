#include "operators/texel_views.hpp"

namespace volstyle {

TexelViews::TexelViews(DeviceScene& scene)
    : scene_(scene), placeholder_(scene.context(), 48, "texel placeholder") {}  // 48: whole R32, RGB32 and RGBA32 texels

bool TexelViews::available(const DeviceScene& scene) {
  const vk::Context& ctx = scene.context();
  if (!ctx.texelFieldLoads()) return false;
  const uint64_t limit = ctx.maxTexelBufferElements();
  // Block 1 of the unknowns is viewed from slotCount * 12 bytes (forDispatch).
  const bool aligned = (scene.slotCount() * 12) % ctx.minTexelBufferOffsetAlignment() == 0;
  return aligned && scene.slotCount() <= limit && scene.brickTable.size() / 4 <= limit &&
         scene.occupancy.size() / 4 <= limit;
}

std::vector<::vk::BufferView> TexelViews::forDispatch(const vk::DeviceBuffer* unknown, size_t inscatterField) {
  using F = ::vk::Format;
  std::vector<::vk::BufferView> v(VS_TEXEL_BINDINGS);
  v[VS_TEXEL_BRICKS] = scene_.brickTable.texelView(F::eR32Uint, 0, 4);
  v[VS_TEXEL_OCCUPANCY] = orPlaceholder(scene_.occupancy).texelView(F::eR32Uint, 0, 4);
  v[VS_TEXEL_SIGMA] = orPlaceholder(scene_.sigmaT).texelView(F::eR32Sfloat, 0, 4);
  // A view-dependent scene's fields lie one after another, slotCount texels each
  // (offsets multiples of 6144 bytes, as block 1 of the unknowns below).
  const size_t field = scene_.sigmaLscat.valid() ? inscatterField : 0;
  v[VS_TEXEL_SIGMA_LSCAT] =
      orPlaceholder(scene_.sigmaLscat).texelView(F::eR32G32B32A32Sfloat, field * scene_.slotCount() * 16, 16);
  v[VS_TEXEL_EMISSION] = orPlaceholder(scene_.emission).texelView(F::eR32G32B32Sfloat, 0, 12);
  v[VS_TEXEL_ALBEDO] = orPlaceholder(scene_.albedo).texelView(F::eR32G32B32Sfloat, 0, 12);
  const bool fp32Lscat = scene_.storage().lscat == Precision::Fp32;  // halves are read by address
  v[VS_TEXEL_LSCAT] =
      orPlaceholder(scene_.lscat).texelView(F::eR32G32B32Sfloat, fp32Lscat ? inscatterField * scene_.slotCount() * 12 : 0, 12);
  // Block 1 of the unknowns starts at slotCount * 12 bytes, a multiple of 6144
  // (slotCount is a multiple of 512), which available() checks against the
  // device's texel offset alignment.
  const size_t block = scene_.slotCount() * 12;
  const bool twoBlocks = unknown != nullptr && unknown->size() >= 2 * block;
  v[VS_TEXEL_UNKNOWN0] = (unknown ? *unknown : placeholder_).texelView(F::eR32G32B32Sfloat, 0, 12);
  v[VS_TEXEL_UNKNOWN1] = (twoBlocks ? *unknown : placeholder_).texelView(F::eR32G32B32Sfloat, twoBlocks ? block : 0, 12);
  return v;
}

}  // namespace volstyle
