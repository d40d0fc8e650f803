// The benchmarks' camera framing: `count` views on a ring around the volume's box,
// far enough that the box's bounding sphere fills a 40° field of view (15° up,
// 30° apart), and the step length that puts `stepsDiagonal` steps along the grid
// diagonal (the flagship's "256 steps along the diagonal").
#pragma once

#include "scene/camera.hpp"
#include "volume/medium.hpp"

#include <glm/glm.hpp>

#include <cmath>
#include <vector>

namespace volstyle::bench {

inline std::vector<Camera> ringAroundVolume(const Medium& m, int count, int pixels) {
  const glm::dvec3 d(m.grid.dims());
  const glm::dvec3 lo(m.grid.worldFromGrid() * glm::dvec4(0, 0, 0, 1)), hi(m.grid.worldFromGrid() * glm::dvec4(d, 1));
  const double radius = glm::length(hi - lo) * 0.5;
  return ringCameras((lo + hi) * 0.5, radius / std::sin(glm::radians(20.0)), 15.0, count, {0, 1, 0}, 40.0, pixels,
                     pixels, 30.0);
}

// Steps per voxel that put `stepsDiagonal` steps along the grid diagonal.
inline double stepsPerVoxelForDiagonal(const Medium& m, double stepsDiagonal) {
  return stepsDiagonal / glm::length(glm::dvec3(m.grid.dims()));
}

}  // namespace volstyle::bench
