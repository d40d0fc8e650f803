// Wᵀ as a gather over basis cells: the fast path's adjoint for emission, albedo
// and joint on the march traversal with straight rays (shaders/adjoint_gather.comp
// says how). RayOperator's W and the scatter Wᵀ live in ray_march.comp; this is a
// second way to apply the same Wᵀ, chosen by RayOperator where it applies.
//
// Why: the scatter adds every sample into its 8 taps with one atomic per tap and
// channel when the ray leaves a cell — on lavapipe ~60 % of Wᵀ, and every way of
// running fewer of them per ray or per subgroup cost more than it saved (measured;
// docs/DESIGN.md "Wᵀ as a gather over cells"). Rays through one cell are many (a cell covers several pixels
// in each view), so gathering per cell runs ~48 atomics per cell (all views
// summed first) instead of ~48 per sample.
//
// What it needs, built by prepare() once per extinction field (the weights do not
// depend on the unknowns, the residual or Lscat):
//  - the weight T_j alpha_j of every sample of every camera ray, written by the
//    march itself (ray_march.comp's sample-weights variant: a pass writing each
//    ray's t0, dt and sample count, a prefix sum of the counts on the host, a
//    weights pass), 4 bytes per sample (what the naive path marches: 74 MB for
//    the flagship's 2 views of 512²) and 16 per ray;
//  - the cells to gather: every basis cell with a stored corner whose 4³ block
//    the march does not skip, in raster order (neighbouring lanes see
//    neighbouring footprints), 16 bytes a cell.
// The same weights give W of a mostly-zero x cheaply (recordSparseW), which the
// solver's projected search uses for the correction of a projected step.
//
// Where it pays (docs/PERFORMANCE.md "Operators alone"): the gather costs per sample and per cell and
// view visited, the scatter per sample; at ~1 pixel per voxel (a 256 grid in
// 512² views) both cost the same, coarser footprints favour the gather. The
// operator does not choose between them by that count yet.
#pragma once

#include "operators/device_scene.hpp"
#include "operators/march_settings.hpp"
#include "vk/buffer.hpp"
#include "vk/kernel.hpp"

#include <volstyle/gpu_layout.h>

#include <glm/glm.hpp>

#include <cstdint>
#include <memory>
#include <vector>

namespace volstyle {

class DeviceVectors;
class TexelViews;

class AdjointGather {
 public:
  // Whether the gather computes Wᵀ of `mode` (VS_MODE_*) for these settings.
  static bool applies(const MarchSettings& settings, bool refracts, int mode);

  // `views`: the march's per-view parameters (addresses of the scene filled in),
  // `cameraFromGrid`: per view, grid index space -> camera space (double, rows
  // are taken from it), `texels`: the scene's texel views. The gather reads
  // everything per pixel and per sample through texel buffers (one SIMD gather
  // on lavapipe where a buffer load is a loop over the lanes), so it is only
  // built where the march itself reads through them.
  AdjointGather(DeviceScene& scene, const MarchSettings& settings, std::vector<gpu::MarchParams> views,
                std::vector<glm::dmat4> cameraFromGrid, TexelViews& texels);
  ~AdjointGather();

  // Builds the sample weights and the cell list for the scene's current
  // extinction, unless they are current already (two submissions and one
  // download of the ray counts). False when the samples do not fit 31-bit
  // offsets or one texel view; then the caller keeps the scatter.
  bool prepare();
  bool current() const { return builtFor_ == scene_.extinctionVersion() && usable_; }
  // prepare() found the samples too many for the gather (the last time it built).
  bool refused() const { return builtFor_ != 0 && !usable_; }

  // x += Wᵀ y for every view, with `params` the adjoint pass's per-view
  // MarchParams (x in unknown) and `y` the residual they point to (read through
  // a texel view). x must be zeroed first. Requires current(). `perViewInscatter`:
  // each view's params point to its own in-scatter field (anisotropic phase).
  void record(vk::Recorder& r, int mode, const vk::DeviceBuffer& params, const vk::DeviceBuffer& y,
              bool perViewInscatter = false) const;

  // y = W x for an fp32 x that is zero in most blocks (the solver's projection
  // corrections), from the same sample weights: a pass marks the 4³ blocks whose
  // samples tap a non-zero x, then the march (VS_STORED_WEIGHTS) skips every
  // other block — exactly, because it reads T_j alpha_j instead of accumulating
  // T. `params`: the forward pass's per-view MarchParams (x in unknown, y in
  // pixels); `blocks`: unknown blocks of the mode; `inscatterFields`: each view's
  // in-scatter field (DeviceScene::inscatterFieldOf). Requires current().
  void recordSparseW(vk::Recorder& r, const DeviceVectors& vectors, int mode, const vk::DeviceBuffer& params,
                     const vk::DeviceBuffer& x, int blocks, const std::vector<size_t>& inscatterFields);

  // The cells adjoint_gather.comp visits for `grid` with occupancy grid
  // `occupancy` (DeviceScene::occupancyGrid), (x, y, z, 0) in grid index space:
  // trilinear, the lower corners of cells with a stored corner voxel, minus those
  // in 4³ blocks without extinction (the march skips their samples, or they weigh
  // 0); box, the stored voxels. Raster order, x fastest.
  static std::vector<gpu::ivec4> cells(const SparseGrid& grid, const std::vector<uint32_t>& occupancy, Basis basis);

 private:
  const vk::Kernel& weightsKernel();
  const vk::Kernel& gatherKernel(int mode) const;
  const vk::Kernel& storedWeightsKernel(int mode);

  DeviceScene& scene_;
  MarchSettings settings_;
  std::vector<gpu::MarchParams> views_;
  vk::DeviceBuffer cameras_;  // vec4[3] per view: rows of grid index space -> camera space
  TexelViews* texels_;
  size_t pixelCount_ = 0;
  uint64_t builtFor_ = 0;  // DeviceScene::extinctionVersion() of the weights; 0 = none
  bool usable_ = true;
  size_t sampleCount_ = 0, cellCount_ = 0;
  vk::DeviceBuffer params_;      // views_, for the weights pass
  vk::DeviceBuffer rays_;        // uvec4[pixel]: VS_RAY_* (gpu_layout.h)
  vk::DeviceBuffer weights_;     // float[sampleCount_]
  vk::DeviceBuffer cells_;       // ivec4[cellCount_]
  vk::DeviceBuffer sparseOccupancy_;  // uint per 4³ block: recordSparseW's occupancy of x
  std::unique_ptr<vk::Kernel> correctionBlocksKernel_;
  std::unique_ptr<vk::Kernel> storedWeightsKernels_[5];  // by VS_MODE_*
  std::unique_ptr<vk::Kernel> weightsKernel_;
  mutable std::unique_ptr<vk::Kernel> gatherKernels_[5];  // by VS_MODE_*
};

}  // namespace volstyle
