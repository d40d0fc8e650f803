#version 460
#extension GL_GOOGLE_include_directive : require
// The occupancy grid of a mostly-zero x (AdjointGather::recordSparseW): a 4^3
// block keeps the scene's VS_OCC_* bits when one of its samples has a tap with
// x != 0, and gets 0 otherwise, so that W of x through the stored sample weights
// (ray_march.comp, VS_STORED_WEIGHTS) skips every other block exactly.
//
// A sample p of block b = floor(p) >> 2 taps the voxels floor(p) and floor(p) + 1
// per axis (trilinear; box: floor(p + 0.5), one of the two), so voxel v is seen
// by the samples of blocks (v - 1) >> 2 and v >> 2 per axis.
#include "volstyle/common.glsl"

layout(local_size_x = 64) in;
layout(push_constant) uniform Push { CorrectionBlocksPush pc; };

void main() {
  uint slot = gl_GlobalInvocationID.x + gl_GlobalInvocationID.y * gl_NumWorkGroups.x * gl_WorkGroupSize.x;
  if (slot >= pc.slotCount) return;
  FloatRef x = FloatRef(pc.x);
  bool nonZero = false;
  for (uint b = 0u; b < pc.blocks; ++b) {
    uint i = (b * pc.slotCount + slot) * 3u;
    nonZero = nonZero || x.v[i] != 0.0 || x.v[i + 1u] != 0.0 || x.v[i + 2u] != 0.0;
  }
  if (!nonZero) return;
  uint l = slot & uint(VS_BRICK_VOXELS - 1);
  ivec3 v = IVec4Ref(pc.brickCoords).v[slot / uint(VS_BRICK_VOXELS)].xyz + ivec3(l & 7u, (l >> 3) & 7u, l >> 6);
  ivec3 occDims = pc.gridDims.xyz >> VS_OCC_SHIFT;
  ivec3 lo = max((v - 1) >> VS_OCC_SHIFT, ivec3(0)), hi = min(v >> VS_OCC_SHIFT, occDims - 1);
  UintRef occupancy = UintRef(pc.occupancy), mask = UintRef(pc.mask);
  for (int z = lo.z; z <= hi.z; ++z)
    for (int y = lo.y; y <= hi.y; ++y)
      for (int xb = lo.x; xb <= hi.x; ++xb) {
        uint b = uint(xb + occDims.x * (y + occDims.y * z));
        atomicOr(mask.v[b], occupancy.v[b]);
      }
}
