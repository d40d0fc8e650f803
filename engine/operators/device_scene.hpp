// The medium and its lighting on the device: sparse topology, per-voxel fields
// and the environment map, in buffers the operators address directly.
#pragma once

#include "operators/march_settings.hpp"
#include "scene/lighting.hpp"
#include "vk/buffer.hpp"
#include "vk/kernel.hpp"
#include "volume/medium.hpp"

#include <vector>

namespace volstyle {

class DeviceScene {
 public:
  DeviceScene(const vk::Context& ctx, const Medium& medium, const EnvironmentMap& env);

  const vk::Context& context() const { return ctx_; }
  const SparseGrid& grid() const { return grid_; }
  const EnvironmentMap& environment() const { return env_; }
  size_t slotCount() const { return grid_.slotCount(); }

  void uploadAlbedo(const VoxelField& rho);
  void uploadEmission(const VoxelField& le);
  void uploadSigmaT(const VoxelField& sigma);

  // Lscat for every stored voxel from `lights` (isotropic phase), on the device.
  void computeInscatter(const std::vector<LightDirection>& lights, const MarchSettings& settings);
  std::vector<float> downloadInscatter() const;

  vk::DeviceBuffer brickTable, brickCoords, sigmaT, lscat, emission, albedo, envMap;
  // VS_OCC_* bits per 4^3 block (gpu_layout.h), recomputed on uploadSigmaT.
  vk::DeviceBuffer occupancy;
  // Packed copy (sigma_t, Lscat.rgb) per slot, vec4 (16 bytes a slot), for the fast
  // march's 64-bit loads (sampleSigmaLscat64): rebuilt on uploadSigmaT and after
  // computeInscatter, from the float fields on the host.
  vk::DeviceBuffer sigmaLscat;
  // Fraction of blocks whose VS_OCC_EXTINCTION bit is clear: what the fast march may skip.
  double skippableBlockFraction() const { return skippableFraction_; }

  // The occupancy grid of `grid` with extinction `sigmaT` (per slot), on the host.
  static std::vector<uint32_t> occupancyGrid(const SparseGrid& grid, const std::vector<float>& sigmaT);

 private:
  void updateOccupancy(const std::vector<float>& sigmaT);
  void packSigmaLscat(const std::vector<float>& lscatValues);
  std::vector<float> sigmaHost_;  // sigma_t per slot as last uploaded (for packSigmaLscat)
  double skippableFraction_ = 0.0;
  const vk::Context& ctx_;
  SparseGrid grid_;
  EnvironmentMap env_;
};

}  // namespace volstyle
