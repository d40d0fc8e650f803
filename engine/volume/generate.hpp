// Procedural volumes the project generates itself: the bundled example, test
// volumes with analytic answers, and large sparse volumes for limit tests.
#pragma once

#include "volume/medium.hpp"

#include <cstdint>

namespace volstyle {

// A cube of `n` voxels per side with constant sigma_t, voxel size `voxelSize`,
// centred at the world origin.
Medium homogeneousBox(int n, double sigma, double voxelSize = 1.0);
// A billowy cloud: a union of noisy spheres in an n^3 grid spanning [-1, 1]^3 world
// units (voxel size 2/n), peak extinction `sigmaMax`. Deterministic from `seed`.
Medium proceduralCloud(int n, double sigmaMax, uint64_t seed = 7);
// A sparse volume: `count` small dense blobs of `blob`^3 voxels scattered in a
// large box; for volumes that exceed one storage-buffer binding.
Medium scatteredBlobs(int boxVoxels, int blob, int count, double sigma, uint64_t seed = 3);

}  // namespace volstyle
