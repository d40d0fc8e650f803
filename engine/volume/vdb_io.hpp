// OpenVDB fog volumes in and out.
//
// Reading takes grids as DCCs write them (Houdini, Blender, USD, Arnold):
//  - the density: a float, double or half (float saved as half) scalar grid,
//    chosen by name; negative and non-finite values are clamped to 0 with one
//    warning in Medium::warnings.
//  - albedo / emission (optional), each one of
//      * a vec3 grid (float or double): Houdini `Cd`, Blender `color`;
//      * three scalar grids `<name>.x`, `<name>.y`, `<name>.z` (Houdini writes a
//        vector attribute split per component): asking for `Cd` finds them when
//        the file has no grid `Cd`; asking for one component is an error;
//      * a scalar grid (Blender `flame`, `heat`, `temperature`, or `density`):
//        as albedo it means grey (the value in R, G and B); as emission it
//        SCALES the default emission colour (Le = value * defaultEmission), so
//        a `heat` grid glows in the colour the job gives; a warning says when
//        that colour is black (nothing would be emitted).
//    sampled trilinearly in world space at the density's voxel centres (the
//    grids may have their own transforms). Albedo is clamped to [0, 1] and
//    emission to >= 0, each with a warning naming how many values changed.
//  - several grids with one name are ambiguous: the error lists each candidate
//    (type, active voxels, bounding box); `name#N` picks the N-th (0-based, in
//    file order), e.g. "density#1".
//
// Writing produces what a DCC expects of a fog volume (see jobs/recipes/README.md
// for Blender's Principled Volume and Houdini/Karma): float `density` = sigma_t
// per world unit, vec3 `albedo`, vec3 `emission` (Le), vec3 `emission_sigma`
// (sigma_t * Le); class fog volume, background 0, the medium's index-to-world
// transform, file and per-grid metadata.
#pragma once

#include "volume/medium.hpp"

#include <cstdint>
#include <filesystem>
#include <map>
#include <optional>
#include <string>

namespace volstyle {

struct VdbReadOptions {
  std::string densityGrid = "density";     // grid name, or "name#N" to pick one of several with that name
  double densityScale = 1.0;               // sigma_t = density * densityScale
  std::optional<std::string> albedoGrid;   // vec3, x/y/z triple or scalar grid (see above)
  std::optional<std::string> emissionGrid; // vec3, x/y/z triple or scalar grid (emitted radiance Le)
  glm::vec3 defaultAlbedo{0.8f};           // where there is no albedo grid
  glm::vec3 defaultEmission{0.0f};         // where there is no emission grid; the colour a scalar emission grid scales
  bool dense = false;                      // store every brick of the bounding box (benchmark reference)
  // When > 0: resample the density (trilinear) onto a coarser grid whose longest
  // active-box side has at most this many voxels (e.g. the paper's 128^3 case).
  int maxResolution = 0;
  // Optional refractive index n (a float, double or half scalar grid, e.g. `ior`):
  // sampled at every voxel centre of the density's grid box into a dense field
  // (Medium::refractiveIndex; inactive voxels read the grid's background value),
  // by index when it shares the density's transform, else trilinearly in world
  // space. Every value must be finite and > 0 (InputError naming the voxel).
  std::optional<std::string> refractiveIndexGrid;
  // Optional Henyey-Greenstein g per voxel (a float, double or half scalar
  // grid, e.g. `anisotropy` or Houdini's `phase`), sampled at every stored
  // voxel like a scalar colour grid (Medium::anisotropyField). Every value must
  // be finite and in (-1, 1) (InputError naming the grid and the voxel).
  std::optional<std::string> anisotropyGrid;
  // The most active voxels the density grid may have (active tiles count as the
  // voxels they cover), checked from the tree before any voxel is visited: one
  // flipped byte in a tile's value mask can activate a 4096^3 tile. The default
  // 2^31: the engine addresses voxel slots in 32 bits (brick * 512 + offset).
  std::uint64_t maxActiveVoxels = std::uint64_t(1) << 31;
};

// Throws InputError (one line, naming the file and the grid) for: a missing or
// corrupt file, no grid of that name (lists the grids present), several grids of
// that name (lists them), a level set, a density that is not scalar, an empty
// grid, a colour grid of an unusable type, an incomplete x/y/z triple.
Medium readVdb(const std::filesystem::path& file, const VdbReadOptions& options = {});

struct VdbWriteOptions {
  std::map<std::string, std::string> metadata;  // extra file-level string metadata, written as given
  bool writeAlbedo = true;
  bool writeEmission = true;
  // Typed file metadata (appended last so existing designated initialisers keep compiling):
  std::string jobId;                      // -> "volstyle:job_id" (omitted when empty)
  std::string colourSpace = "lin_rec709"; // -> "volstyle:colorspace": the scene-linear space of albedo/emission
};

// Writes float `density` (= sigma_t, world units^-1), vec3 `albedo`, vec3 `emission`
// (Le, radiance) and vec3 `emission_sigma` (sigma_t * Le, what Blender's Emission
// expects) as fog volumes (background 0) with the medium's transform. `density`
// and `emission_sigma` are active where sigma_t > 0; `albedo` and `emission` also
// on the one-voxel ring around them, so that a DCC's trilinear lookup between a
// dense voxel and an empty neighbour sees the same albedo and Le as volstyle.
// File metadata: `creator` ("volstyle <version>"), `volstyle:job_id`,
// `volstyle:colorspace`, `volstyle:grids`, `volstyle:conventions`; a medium with a
// refractive index also gets float `ior` (background 1, active where n != 1); per grid
// `volstyle:meaning` and `volstyle:units`. Written under a temporary name and
// renamed, so a reader never sees half a file.
void writeVdb(const std::filesystem::path& file, const Medium& medium, const VdbWriteOptions& options = {});

}  // namespace volstyle
