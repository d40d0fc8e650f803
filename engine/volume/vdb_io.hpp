// OpenVDB fog volumes in and out.
#pragma once

#include "volume/medium.hpp"

#include <filesystem>
#include <map>
#include <optional>
#include <string>

namespace volstyle {

struct VdbReadOptions {
  std::string densityGrid = "density";
  double densityScale = 1.0;             // sigma_t = density * densityScale
  std::optional<std::string> albedoGrid;   // vec3 or float grid, sampled at the density's voxels
  std::optional<std::string> emissionGrid; // vec3 or float grid (emitted radiance Le)
  glm::vec3 defaultAlbedo{0.8f};
  glm::vec3 defaultEmission{0.0f};
  bool dense = false;                    // store every brick of the bounding box (benchmark reference)
  // When > 0: resample the density (trilinear) onto a coarser grid whose longest
  // active-box side has at most this many voxels (e.g. the paper's 128^3 case).
  int maxResolution = 0;
};

// Throws InputError (one line, naming the file) for: a missing or corrupt file,
// no grid of that name (lists the grids present), several grids of that name
// (lists them), a level set, a non-scalar density grid, an empty grid.
Medium readVdb(const std::filesystem::path& file, const VdbReadOptions& options = {});

struct VdbWriteOptions {
  std::map<std::string, std::string> metadata;  // written as file-level string metadata
  bool writeAlbedo = true;
  bool writeEmission = true;
};

// Writes float `density` (= sigma_t, world units^-1), vec3 `albedo`, vec3 `emission`
// (Le, radiance) and vec3 `emission_sigma` (sigma_t * Le, what Blender's Emission
// expects) as fog volumes with the medium's transform. Written under a temporary
// name and renamed, so a reader never sees half a file.
void writeVdb(const std::filesystem::path& file, const Medium& medium, const VdbWriteOptions& options = {});

}  // namespace volstyle
