// Solve-grid coarsening and the way back (render.solve_coarsening, chosen by
// engine/stylize/auto_settings.hpp): a medium on a grid `factor` times coarser
// per axis, and a solved coarse field evaluated on the input grid.
//
// Spaces: coarse voxel J (coarse index space) is centred on the fine
// grid-space point factor·J + (factor−1)/2 and covers the fine voxels
// factor·J + [0, factor)³. The coarse grid keeps a one-voxel margin (index
// origin −1) so its active voxels sit inside [1, dims−1) as SparseGrid wants.
#pragma once

#include "operators/march_settings.hpp"
#include "volume/medium.hpp"

namespace volstyle {

// σt: the mean over the factor³ fine voxels (absent ones count 0), so the
// coarse cell holds the same extinction mass; albedo and emission: σt-weighted
// means (what the cell scatters and emits), plain means where σt is 0.
Medium coarsenMedium(const Medium& fine, int factor);

// The coarse field at every fine voxel centre with the solve's basis:
// trilinear = the coarse trilinear basis evaluated there (exact for the
// basis: the upsampled field renders the coarse solution's own function);
// box = the coarse voxel that covers the fine voxel (nearest, constant).
// Taps on coarse voxels that are not stored are left out and the weights
// renormalised.
VoxelField upsampleField(const SparseGrid& coarse, const VoxelField& coarseField, const SparseGrid& fine, int factor,
                         Basis basis);

// The other way (solve.grid_refinement): every stored voxel split into f³
// children, each field sampled at the child's centre from the input's
// trilinear basis (unstored taps count 0, as the renderer reads them), so the
// refined medium renders as the input does up to the basis' own
// interpolation error; children where σt is 0 are not stored. Fine voxel i
// (grid-local) is centred on the input grid-local point (i + ½)/f − ½.
Medium refineMedium(const Medium& coarse, int factor);

}  // namespace volstyle
