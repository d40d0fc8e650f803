// The forward operator W and its adjoint Wᵀ on the device, plus the full render.
// Both run shaders/ray_march.comp (two variants of one source); the CPU twin of
// this class is cpu_twin.hpp, beside it.
//
// Vector layouts:
//  - residual space ("pixels"): 4 floats per pixel (RGB + transmittance for
//    renders, RGB + 0 for W x), views concatenated in order;
//  - unknown space: 3 floats per voxel slot (RGB), two stacked blocks for Joint.
#pragma once

#include "operators/device_scene.hpp"
#include "operators/march_settings.hpp"
#include "scene/camera.hpp"
#include "vk/buffer.hpp"
#include "vk/kernel.hpp"

#include <cstdint>
#include <map>
#include <memory>
#include <vector>

namespace volstyle {

class AdjointGather;
class DeviceVectors;
class TexelViews;

class RayOperator {
 public:
  RayOperator(DeviceScene& scene, std::vector<Camera> views, MarchSettings settings);
  ~RayOperator();

  size_t pixelCount() const { return pixelCount_; }
  size_t residualSize() const { return pixelCount_ * kPixelComponents; }
  size_t unknownSize(Linearisation l) const { return scene_.slotCount() * 3 * unknownBlocks(l); }
  const std::vector<Camera>& views() const { return views_; }
  size_t pixelOffset(size_t view) const { return pixelOffset_[view]; }
  const MarchSettings& settings() const { return settings_; }
  // Whether the march reads its fields through texel buffers (settings().texelLoads,
  // the fast path, a device that offers it and fields within its texel limit).
  bool texelLoads() const { return texels_ != nullptr; }
  DeviceScene& scene() { return scene_; }
  // Whether Wᵀ of `l` runs as the cell gather (adjoint_gather.hpp: fast path, march
  // traversal, straight rays, emission/albedo/joint, settings().gatherAdjoint)
  // rather than the march's atomic scatter.
  bool gathersAdjoint(Linearisation l) const;
  // Builds what the gather needs for the scene's current extinction (once per
  // extinction field; applyWt does it itself). recordWt gathers only when it is
  // current, and scatters otherwise.
  void prepareAdjoint();

  // Full single-scattering render of every view into `pixels` (residualSize floats).
  void render(vk::DeviceBuffer& pixels);
  // The same for view `view` alone, into its part of `pixels` (pixelOffset(view)):
  // one submission per view, so a caller can stop between views, with the
  // pipeline compiled once for all of them.
  void renderView(size_t view, vk::DeviceBuffer& pixels);
  // y = W x. With settings().storage.unknown == Fp16, W reads x rounded to half (a
  // packed copy made on the device first); Wᵀ always writes fp32.
  void applyW(Linearisation l, const vk::DeviceBuffer& x, vk::DeviceBuffer& y);
  // y = W x for an x that is zero in most 4³ blocks (the solver's projection
  // corrections): the same W, cheaper where Wᵀ gathers (AdjointGather::recordSparseW:
  // only the blocks where x is non-zero are marched); applyW elsewhere.
  void applyWSparse(Linearisation l, const vk::DeviceBuffer& x, vk::DeviceBuffer& y);
  // Whether applyWSparse of `l` costs less than applyW (the gather's stored
  // weights, fp32 unknowns); where it does not, it is applyW.
  bool sparseWPays(Linearisation l) const;
  // x = Wᵀ y (x is overwritten). The gather and the scatter compute the same Wᵀ
  // up to float rounding (summation order).
  void applyWt(Linearisation l, const vk::DeviceBuffer& y, vk::DeviceBuffer& x);

  // Recording variants, for callers that batch several steps in one submission.
  void recordRender(vk::Recorder& r, vk::DeviceBuffer& pixels);
  void recordW(vk::Recorder& r, Linearisation l, const vk::DeviceBuffer& x, vk::DeviceBuffer& y);
  void recordWt(vk::Recorder& r, Linearisation l, const vk::DeviceBuffer& y, vk::DeviceBuffer& x);

 private:
  enum class Pass { Render, Forward, Adjoint };
  const vk::Kernel& kernel(bool adjoint, int mode);
  std::vector<size_t> inscatterFields() const;  // per view, DeviceScene::inscatterFieldOf
  // Writes this pass's per-view parameter blocks and returns their buffer.
  vk::DeviceBuffer& params(Pass pass, int mode, uint64_t unknownAddr, uint64_t pixelAddr);
  // Dispatches views [first, first + count) (all by default). `unknown`: the
  // buffer at unknownAddr when the march reads it as fp32 (texel views of it).
  void recordMarch(vk::Recorder& r, Pass pass, int mode, uint64_t unknownAddr, uint64_t pixelAddr, size_t first = 0,
                   size_t count = SIZE_MAX, const vk::DeviceBuffer* unknown = nullptr);

  DeviceScene& scene_;
  std::vector<Camera> views_;
  std::vector<size_t> pixelOffset_;
  size_t pixelCount_ = 0;
  MarchSettings settings_;
  std::vector<gpu::MarchParams> baseParams_;  // per view, addresses of the scene filled in
  std::map<std::pair<bool, int>, std::unique_ptr<vk::Kernel>> kernels_;
  std::map<Pass, vk::DeviceBuffer> paramBuffers_;
  std::unique_ptr<DeviceVectors> vectors_;
  std::unique_ptr<HalfPacker> packer_;  // fp16 unknowns only
  vk::DeviceBuffer packedUnknown_;      // x as packed halves, for the forward W
  std::unique_ptr<AdjointGather> gather_;  // when the settings allow the gather for some mode
  TexelViews* texels_ = nullptr;  // the scene's, when this operator reads fields through texel buffers
  vk::DeviceBuffer refractionParams_;  // gpu::RefractionParams when the scene refracts (refraction_setup.hpp)
};

}  // namespace volstyle
