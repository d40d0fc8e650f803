#include "volume/medium.hpp"

namespace volstyle {

namespace {
void fillRGB(VoxelField& f, const SparseGrid& g, glm::vec3 v) {
  f = VoxelField(g, 3);
  for (size_t s = 0; s < g.slotCount(); ++s)
    for (int c = 0; c < 3; ++c) f.values[s * 3 + c] = v[c];
}
}  // namespace

Medium Medium::withConstants(SparseGrid grid, VoxelField sigma, glm::vec3 albedo, glm::vec3 emission) {
  Medium m;
  m.grid = std::move(grid);
  m.sigmaT = std::move(sigma);
  m.setConstantAlbedo(albedo);
  m.setConstantEmission(emission);
  return m;
}

void Medium::setConstantAlbedo(glm::vec3 rho) { fillRGB(albedo, grid, rho); }
void Medium::setConstantEmission(glm::vec3 le) { fillRGB(emission, grid, le); }

}  // namespace volstyle
