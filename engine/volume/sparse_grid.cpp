#include "volume/sparse_grid.hpp"

#include <stdexcept>

namespace volstyle {

namespace {
glm::ivec3 roundUpToBricks(glm::ivec3 d) { return ((d + kBrickSize - 1) / kBrickSize) * kBrickSize; }
}  // namespace

void SparseGrid::allocateBrick(glm::ivec3 b) {
  if (glm::any(glm::lessThan(b, glm::ivec3(0))) || glm::any(glm::greaterThanEqual(b, brickDims_))) return;
  uint32_t& entry = brickTable_[size_t(b.x) + size_t(brickDims_.x) * (size_t(b.y) + size_t(brickDims_.y) * b.z)];
  if (entry != kInvalidSlot) return;
  entry = static_cast<uint32_t>(brickCoords_.size());
  brickCoords_.emplace_back(b * kBrickSize, 0);
}

SparseGrid SparseGrid::fromActiveVoxels(glm::ivec3 indexOrigin, glm::ivec3 dimsVoxels, const glm::dmat4& worldFromIndex,
                                        const std::vector<glm::ivec3>& activeLocal) {
  SparseGrid g;
  g.indexOrigin_ = indexOrigin;
  g.dims_ = roundUpToBricks(dimsVoxels);
  g.brickDims_ = g.dims_ / kBrickSize;
  g.worldFromIndex_ = worldFromIndex;
  size_t cells = size_t(g.brickDims_.x) * g.brickDims_.y * g.brickDims_.z;
  if (cells > (size_t(1) << 31)) throw std::runtime_error("volume bounding box too large for the brick table");
  g.brickTable_.assign(cells, kInvalidSlot);
  for (const auto& v : activeLocal) {
    glm::ivec3 l = v & (kBrickSize - 1);
    glm::ivec3 b = v >> 3;
    g.allocateBrick(b);
    // A voxel on a brick face also needs the neighbouring bricks (1-voxel dilation).
    if (glm::any(glm::equal(l, glm::ivec3(0))) || glm::any(glm::equal(l, glm::ivec3(kBrickSize - 1)))) {
      for (int dz = -1; dz <= 1; ++dz)
        for (int dy = -1; dy <= 1; ++dy)
          for (int dx = -1; dx <= 1; ++dx) g.allocateBrick((v + glm::ivec3(dx, dy, dz)) >> 3);
    }
  }
  return g;
}

SparseGrid SparseGrid::dense(glm::ivec3 indexOrigin, glm::ivec3 dimsVoxels, const glm::dmat4& worldFromIndex) {
  SparseGrid g;
  g.indexOrigin_ = indexOrigin;
  g.dims_ = roundUpToBricks(dimsVoxels);
  g.brickDims_ = g.dims_ / kBrickSize;
  g.worldFromIndex_ = worldFromIndex;
  g.brickTable_.assign(size_t(g.brickDims_.x) * g.brickDims_.y * g.brickDims_.z, kInvalidSlot);
  for (int z = 0; z < g.brickDims_.z; ++z)
    for (int y = 0; y < g.brickDims_.y; ++y)
      for (int x = 0; x < g.brickDims_.x; ++x) g.allocateBrick({x, y, z});
  return g;
}

uint32_t SparseGrid::slot(glm::ivec3 v) const {
  if (glm::any(glm::lessThan(v, glm::ivec3(0))) || glm::any(glm::greaterThanEqual(v, dims_))) return kInvalidSlot;
  glm::ivec3 b = v >> 3;
  uint32_t brick = brickTable_[size_t(b.x) + size_t(brickDims_.x) * (size_t(b.y) + size_t(brickDims_.y) * b.z)];
  if (brick == kInvalidSlot) return kInvalidSlot;
  glm::ivec3 l = v & (kBrickSize - 1);
  return brick * kBrickVoxels + uint32_t(l.x + kBrickSize * (l.y + kBrickSize * l.z));
}

glm::ivec3 SparseGrid::voxelOfSlot(uint32_t s) const {
  const glm::ivec4& o = brickCoords_[s / kBrickVoxels];
  uint32_t l = s % kBrickVoxels;
  return glm::ivec3(o) + glm::ivec3(l & 7u, (l >> 3) & 7u, l >> 6);
}

glm::dmat4 SparseGrid::worldFromGrid() const {
  glm::dmat4 shift(1.0);
  shift[3] = glm::dvec4(glm::dvec3(indexOrigin_), 1.0);
  return worldFromIndex_ * shift;
}

glm::dmat4 SparseGrid::gridFromWorld() const { return glm::inverse(worldFromGrid()); }

}  // namespace volstyle
