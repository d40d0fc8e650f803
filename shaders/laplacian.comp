#version 460
#extension GL_GOOGLE_include_directive : require
// Graph Laplacian of the sparse grid (6-neighbourhood over stored voxels):
// y_i = sum_{j in N(i), j stored} (x_i - x_j), per component and block. It is
// symmetric positive semi-definite, so the solver can use L itself as LᵀL's root.
#include "volstyle/common.glsl"
layout(local_size_x = 64) in;
layout(push_constant) uniform Push { LaplacianPush pc; };

void main() {
  uint slot = linearInvocation();
  if (slot >= pc.slotCount) return;
  uint brick = slot / VS_BRICK_VOXELS;
  uint local = slot % VS_BRICK_VOXELS;
  ivec3 v = IVec4Ref(pc.brickCoords).v[brick].xyz + ivec3(local & 7u, (local >> 3) & 7u, local >> 6);
  UintRef brickTable = UintRef(pc.brickTable);
  uint nb[6];
  nb[0] = voxelSlot(brickTable, pc.gridDims.xyz, pc.brickDims.xyz, v + ivec3(1, 0, 0));
  nb[1] = voxelSlot(brickTable, pc.gridDims.xyz, pc.brickDims.xyz, v - ivec3(1, 0, 0));
  nb[2] = voxelSlot(brickTable, pc.gridDims.xyz, pc.brickDims.xyz, v + ivec3(0, 1, 0));
  nb[3] = voxelSlot(brickTable, pc.gridDims.xyz, pc.brickDims.xyz, v - ivec3(0, 1, 0));
  nb[4] = voxelSlot(brickTable, pc.gridDims.xyz, pc.brickDims.xyz, v + ivec3(0, 0, 1));
  nb[5] = voxelSlot(brickTable, pc.gridDims.xyz, pc.brickDims.xyz, v - ivec3(0, 0, 1));
  FloatRef x = FloatRef(pc.x);
  FloatRef y = FloatRef(pc.y);
  for (uint b = 0u; b < pc.blocks; ++b) {
    uint blockBase = b * pc.slotCount * pc.components;
    for (uint c = 0u; c < pc.components; ++c) {
      uint i = blockBase + slot * pc.components + c;
      float xi = x.v[i];
      float s = 0.0;
      for (int k = 0; k < 6; ++k)
        if (nb[k] != VS_INVALID) s += xi - x.v[blockBase + nb[k] * pc.components + c];
      y.v[i] = s;
    }
  }
}
