// Sparse brick layout of a volume, shared by every per-voxel field.
//
// Spaces:
//  - VDB index space: the integer voxel coordinates of the source file; voxel
//    centres sit at integer coordinates (OpenVDB convention).
//  - grid space ("local"): VDB index space shifted so that the grid's box starts
//    at 0: local = index - indexOrigin. Shaders work in grid space; the box
//    [0, dims) is split into 8^3 bricks and only bricks near active voxels are
//    stored.
//  - world space: worldFromIndex (the file's affine transform).
#pragma once

#include <glm/glm.hpp>

#include <cstdint>
#include <functional>
#include <vector>

namespace volstyle {

inline constexpr uint32_t kInvalidSlot = 0xFFFFFFFFu;
inline constexpr int kBrickSize = 8;
inline constexpr int kBrickVoxels = 512;

class SparseGrid {
 public:
  SparseGrid() = default;

  // Stores every brick holding an active voxel or within one voxel of one, so
  // that trilinear taps of samples next to the active set always have storage.
  // `activeLocal` lists active voxels in grid space, inside [1, dims-1).
  static SparseGrid fromActiveVoxels(glm::ivec3 indexOrigin, glm::ivec3 dimsVoxels, const glm::dmat4& worldFromIndex,
                                     const std::vector<glm::ivec3>& activeLocal);
  // Every brick of the box stored (the dense reference layout).
  static SparseGrid dense(glm::ivec3 indexOrigin, glm::ivec3 dimsVoxels, const glm::dmat4& worldFromIndex);

  glm::ivec3 indexOrigin() const { return indexOrigin_; }
  glm::ivec3 dims() const { return dims_; }            // voxels, multiple of 8
  glm::ivec3 brickDims() const { return brickDims_; }  // dims / 8
  size_t brickCount() const { return brickCoords_.size(); }
  size_t slotCount() const { return brickCount() * kBrickVoxels; }
  const std::vector<uint32_t>& brickTable() const { return brickTable_; }
  const std::vector<glm::ivec4>& brickCoords() const { return brickCoords_; }  // grid-space voxel origin per brick

  // Storage slot of a grid-space voxel, or kInvalidSlot (outside or not stored).
  uint32_t slot(glm::ivec3 local) const;
  // Grid-space voxel of a slot.
  glm::ivec3 voxelOfSlot(uint32_t slot) const;

  const glm::dmat4& worldFromIndex() const { return worldFromIndex_; }
  glm::dmat4 worldFromGrid() const;   // grid space -> world
  glm::dmat4 gridFromWorld() const;   // world -> grid space

 private:
  void allocateBrick(glm::ivec3 brick);
  glm::ivec3 indexOrigin_{0};
  glm::ivec3 dims_{0};
  glm::ivec3 brickDims_{0};
  std::vector<uint32_t> brickTable_;
  std::vector<glm::ivec4> brickCoords_;
  glm::dmat4 worldFromIndex_{1.0};
};

// A per-voxel field in a SparseGrid's layout: values[slot * components + c].
struct VoxelField {
  int components = 1;
  std::vector<float> values;

  VoxelField() = default;
  VoxelField(const SparseGrid& grid, int comps, float fill = 0.0f)
      : components(comps), values(grid.slotCount() * comps, fill) {}
  float& at(uint32_t slot, int c = 0) { return values[size_t(slot) * components + c]; }
  float at(uint32_t slot, int c = 0) const { return values[size_t(slot) * components + c]; }
};

}  // namespace volstyle
