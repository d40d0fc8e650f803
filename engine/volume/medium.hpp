// The participating medium: sparse topology plus the per-voxel properties of the
// single-scattering model (DESIGN.md "The model").
#pragma once

#include "volume/refractive_index.hpp"
#include "volume/sparse_grid.hpp"

#include <string>
#include <vector>

namespace volstyle {

struct Medium {
  SparseGrid grid;
  VoxelField sigmaT;    // extinction, 1 component, world units^-1 (density * density_scale)
  VoxelField albedo;    // single-scattering albedo rho, 3 components (RGB), in [0, 1]
  VoxelField emission;  // emitted radiance Le, 3 components (RGB); the medium emits sigmaT * Le per unit length
  // Henyey-Greenstein asymmetry g of the phase function, in (-1, 1): 0 isotropic,
  // > 0 forward (clouds 0.6-0.9). The in-scatter then depends on the viewer.
  double anisotropy = 0.0;
  // Optional g per voxel (volume.anisotropy_grid; 1 component, each in (-1, 1)):
  // where present it replaces `anisotropy`.
  VoxelField anisotropyField;
  RefractiveIndexField refractiveIndex;  // optional (empty: straight rays); dense over the grid box, see refractive_index.hpp
  std::vector<std::string> warnings;  // things the loader changed (clamped negatives, ...)

  // A medium on `grid` with sigma_t from `sigma`, constant albedo and emission.
  static Medium withConstants(SparseGrid grid, VoxelField sigma, glm::vec3 albedo, glm::vec3 emission);
  void setConstantAlbedo(glm::vec3 rho);
  void setConstantEmission(glm::vec3 le);
  // Whether the phase is anything but isotropic (then the in-scatter depends on the viewer).
  bool anisotropic() const { return anisotropy != 0.0 || !anisotropyField.values.empty(); }
  double anisotropyAt(uint32_t slot) const {
    return anisotropyField.values.empty() ? anisotropy : double(anisotropyField.at(slot));
  }
};

}  // namespace volstyle
