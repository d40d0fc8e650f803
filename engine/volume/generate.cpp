#include "volume/generate.hpp"

#include <cmath>
#include <random>
#include <vector>

namespace volstyle {

namespace {
glm::dmat4 scaleTranslate(double voxel, glm::dvec3 offset) {
  glm::dmat4 m(voxel);
  m[3] = glm::dvec4(offset, 1.0);
  return m;
}

Medium fromFunction(glm::ivec3 n, const glm::dmat4& worldFromIndex, const std::function<double(glm::ivec3)>& sigmaAt) {
  std::vector<glm::ivec3> active;
  std::vector<double> values;
  for (int z = 0; z < n.z; ++z)
    for (int y = 0; y < n.y; ++y)
      for (int x = 0; x < n.x; ++x) {
        double s = sigmaAt({x, y, z});
        if (s > 0) {
          active.emplace_back(x + 1, y + 1, z + 1);
          values.push_back(s);
        }
      }
  // Grid space has a one-voxel margin: local = index + 1.
  SparseGrid grid = SparseGrid::fromActiveVoxels(glm::ivec3(-1), n + 2, worldFromIndex, active);
  VoxelField sigma(grid, 1);
  for (size_t i = 0; i < active.size(); ++i) sigma.at(grid.slot(active[i])) = float(values[i]);
  return Medium::withConstants(std::move(grid), std::move(sigma), glm::vec3(0.8f), glm::vec3(0.0f));
}
}  // namespace

Medium homogeneousBox(int n, double sigma, double voxel) {
  // Voxel centres at index 0..n-1 -> world centred on the origin.
  glm::dmat4 m = scaleTranslate(voxel, glm::dvec3(-(n - 1) * 0.5 * voxel));
  return fromFunction(glm::ivec3(n), m, [&](glm::ivec3) { return sigma; });
}

Medium proceduralCloud(int n, double sigmaMax, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  struct Puff {
    glm::dvec3 c;
    double r;
  };
  std::vector<Puff> puffs;
  for (int i = 0; i < 14; ++i) {
    // The draws are sequenced z, y, x: the order GCC evaluates a constructor's
    // arguments in (C++ leaves it unspecified; clang goes x, y, z, so clang builds
    // generated a different volume and gcc-tuned tests failed under the sanitizers).
    const double cz = u(rng), cy = u(rng), cx = u(rng);
    glm::dvec3 c(0.55 * cx, 0.25 * cy, 0.35 * cz);
    puffs.push_back({c, 0.22 + 0.12 * (u(rng) * 0.5 + 0.5)});
  }
  double voxel = 2.0 / n;
  glm::dmat4 m = scaleTranslate(voxel, glm::dvec3(-1.0 + 0.5 * voxel));
  return fromFunction(glm::ivec3(n), m, [&](glm::ivec3 v) {
    glm::dvec3 p = glm::dvec3(v) * voxel - 1.0 + 0.5 * voxel;
    double d = 0.0;
    for (const auto& f : puffs) {
      double q = glm::length(p - f.c) / f.r;
      d = std::max(d, 1.0 - q);
    }
    // Cheap deterministic "noise" for billows.
    double noise = 0.5 + 0.25 * std::sin(11.0 * p.x + 3.0 * std::sin(7.0 * p.y)) * std::cos(9.0 * p.z + 2.0 * p.x) +
                   0.25 * std::sin(23.0 * p.y + 5.0 * p.z) * std::sin(19.0 * p.x);
    double s = std::clamp(d * 3.0, 0.0, 1.0) * (0.6 + 0.4 * noise);
    return s > 0.02 ? s * sigmaMax : 0.0;
  });
}

Medium scatteredBlobs(int boxVoxels, int blob, int count, double sigma, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_int_distribution<int> pos(2, boxVoxels - blob - 2);
  std::vector<glm::ivec3> active;
  active.reserve(size_t(count) * blob * blob * blob);
  for (int b = 0; b < count; ++b) {
    // z, y, x: GCC's order, as in proceduralCloud.
    const int oz = pos(rng), oy = pos(rng), ox = pos(rng);
    glm::ivec3 o(ox, oy, oz);
    for (int z = 0; z < blob; ++z)
      for (int y = 0; y < blob; ++y)
        for (int x = 0; x < blob; ++x) active.push_back(o + glm::ivec3(x, y, z));
  }
  glm::dmat4 m = scaleTranslate(1.0, glm::dvec3(-boxVoxels * 0.5));
  SparseGrid grid = SparseGrid::fromActiveVoxels(glm::ivec3(0), glm::ivec3(boxVoxels), m, active);
  VoxelField s(grid, 1);
  for (const auto& v : active) s.at(grid.slot(v)) = float(sigma);
  return Medium::withConstants(std::move(grid), std::move(s), glm::vec3(0.8f), glm::vec3(0.0f));
}

}  // namespace volstyle
