#version 460
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_shader_atomic_float : require
// Wᵀ as a gather: the fast path's adjoint for emission, albedo and joint on the
// march traversal (engine/operators/adjoint_gather.hpp says when it is used).
//
// ray_march.comp's Wᵀ walks each ray and adds y_k w_kj basis_i(x_kj) into every
// tap i of every sample j, one atomic per tap and channel per cell the ray
// leaves: on lavapipe those atomics were ~60 % of Wᵀ. Here one invocation owns
// one basis cell (the 8 voxels around it; box: one voxel): in every view it walks
// the pixels whose rays can cross the cell, finds the samples of each ray inside
// the cell by index (t0, dt and the first weight from the ray table the march
// wrote), sums their contributions for the cell's corners in registers, and adds
// them with one atomic per corner and channel per cell, all views together.
//
// It is the transpose of the implemented W by construction, not by a second
// copy of the march: the rays come from cameraRay (common.glsl) and the sample
// positions from iterBegin/iterMarchT (traversal.glsl), as in ray_march.comp; the
// weight w_kj = T_j alpha_j of every sample was written by the march itself (the
// ray_march_sample_weights variant: same lines, same skipping, same early
// termination; 0 where W takes nothing). Each sample lies in exactly one cell
// (floor(p), the cell W takes its taps from), so every (ray, sample) is counted
// once. The sums run in another order than W's (float rounding only; the
// dot-product and twin tests bound it).
#include "volstyle/common.glsl"
#include "volstyle/traversal.glsl"

layout(local_size_x = 64) in;
layout(constant_id = VS_SC_MODE) const int MODE = VS_MODE_EMISSION;  // EMISSION, ALBEDO or JOINT
layout(constant_id = VS_SC_BASIS) const int BASIS = VS_BASIS_TRILINEAR;
layout(constant_id = VS_SC_PRECISION) const uint PRECISION = 0u;  // VS_HALF_LSCAT: Lscat stored as packed halves
const bool HALF_LSCAT = (PRECISION & VS_HALF_LSCAT) != 0u;
const bool NEEDS_LSCAT = MODE != VS_MODE_EMISSION;
const bool JOINT = MODE == VS_MODE_JOINT;
const int CORNERS = (BASIS == VS_BASIS_BOX) ? 1 : 8;

layout(buffer_reference, std430, buffer_reference_align = 16) readonly buffer MarchParamsRef { MarchParams p; };
layout(push_constant) uniform Push { GatherPush pc; };
// Every per-pixel and per-sample read is a texel fetch (one SIMD gather on
// lavapipe, where a buffer load is a loop over the lanes: common.glsl).
layout(set = 0, binding = VS_GATHER_PIXELS) uniform samplerBuffer pixelTexels;
layout(set = 0, binding = VS_GATHER_RAYS) uniform usamplerBuffer rayTexels;
layout(set = 0, binding = VS_GATHER_WEIGHTS) uniform samplerBuffer weightTexels;

// Pixel coordinates (centre of pixel i at i) of index-space point q, or false
// when q is not in front of the camera.
bool projectToPixel(MarchParams P, vec4 cameraFromIndex[3], vec3 q, out vec2 pixel) {
  pixel = vec2(0.0);
  vec4 h = vec4(q, 1.0);
  vec3 cam = vec3(dot(cameraFromIndex[0], h), dot(cameraFromIndex[1], h), dot(cameraFromIndex[2], h));
  if (!(cam.z < -1e-6)) return false;
  vec2 ndc = vec2(cam.x / (-cam.z * P.tanHalfFovY * P.aspect), cam.y / (-cam.z * P.tanHalfFovY));
  pixel = vec2((ndc.x + 1.0) * 0.5 * float(P.width) - 0.5, (1.0 - ndc.y) * 0.5 * float(P.height) - 0.5);
  return true;
}

void main() {
  uint cellIndex = gl_GlobalInvocationID.x + gl_GlobalInvocationID.y * gl_NumWorkGroups.x * gl_WorkGroupSize.x;
  if (cellIndex >= pc.cellCount) return;
  MarchParams P = MarchParamsRef(pc.params).p;  // view 0: the grid's fields and dims are every view's
  ivec3 cell = IVec4Ref(pc.cells).v[cellIndex].xyz;
  UintRef brickTable = UintRef(P.brickTable);
  ivec3 gridDims = P.gridDims.xyz, brickDims = P.brickDims.xyz;

  // The cell's corners: their slots, and Lscat there (the march interpolates
  // Lscat from the same corner values with the same weights); per view, below,
  // when each view has its own field.
  uint slot[8];
  vec3 lscatCorner[8];
  for (int c = 0; c < 8; ++c) {
    slot[c] = VS_INVALID;
    lscatCorner[c] = vec3(0.0);
    if (c >= CORNERS) continue;
    slot[c] = voxelSlot(brickTable, gridDims, brickDims, cell + ivec3(c & 1, (c >> 1) & 1, (c >> 2) & 1));
    if (NEEDS_LSCAT && slot[c] != VS_INVALID) {
      if (HALF_LSCAT) {
        BasisTaps one;
        one.count = 1;
        one.slot[0] = slot[c];
        one.weight[0] = 1.0;
        lscatCorner[c] = sampleRGB(P.lscat, one, 0u, true);
      } else {
        lscatCorner[c] = texelFetch(lscatTexels, int(slot[c])).rgb;
      }
    }
  }

  vec3 first[8], second[8];  // sums per corner over all views: block 0, block 1 (albedo of JOINT)
  for (int c = 0; c < 8; ++c) {
    first[c] = vec3(0.0);
    second[c] = vec3(0.0);
  }
  vec3 cellLo = vec3(cell) - (BASIS == VS_BASIS_BOX ? 0.5 : 0.0);
  Vec4Ref cameras = Vec4Ref(pc.cameras);
  for (uint view = 0u; view < pc.viewCount; ++view) {
    P = MarchParamsRef(pc.params + uint64_t(view) * uint64_t(VS_MARCH_PARAMS_BYTES)).p;
    if (NEEDS_LSCAT && pc.perViewInscatter != 0u) {
      // An anisotropic phase: this view's own in-scatter field (buffer loads).
      for (int c = 0; c < CORNERS; ++c) {
        if (slot[c] == VS_INVALID) continue;
        BasisTaps one;
        one.count = 1;
        one.slot[0] = slot[c];
        one.weight[0] = 1.0;
        lscatCorner[c] = sampleRGB(P.lscat, one, 0u, HALF_LSCAT);
      }
    }
    vec4 cameraFromIndex[3] = vec4[3](cameras.v[view * 3u], cameras.v[view * 3u + 1u], cameras.v[view * 3u + 2u]);
    // The pixels whose rays may cross the cell: per row, the x-extent of the
    // projected cell (the hull of its 12 projected edges) on the row's centre line,
    // widened by `margin` pixels (far more than float rounding moves a ray);
    // every pixel of the view when a corner is not in front of the camera. Each ray
    // is then tested exactly, so a wide span costs time, never accuracy.
    const float margin = 0.05;
    vec2 q[8];
    bool inFront = true;
    vec2 mn = vec2(3.4e38), mx = vec2(-3.4e38);
    for (int c = 0; c < 8; ++c) {
      inFront = projectToPixel(P, cameraFromIndex, cellLo + vec3(c & 1, (c >> 1) & 1, (c >> 2) & 1), q[c]) && inFront;
      mn = min(mn, q[c]);
      mx = max(mx, q[c]);
    }
    int rowLo = 0, rowHi = int(P.height) - 1;
    if (inFront) {
      rowLo = max(rowLo, int(ceil(mn.y - margin)));
      rowHi = min(rowHi, int(floor(mx.y + margin)));
    }
    for (int py = rowLo; py <= rowHi; ++py) {
      int colLo = 0, colHi = int(P.width) - 1;
      if (inFront) {
        float y0 = float(py) - margin, y1 = float(py) + margin, xLo = 3.4e38, xHi = -3.4e38;
        for (int e = 0; e < 12; ++e) {
          // Edge e joins corners a and a + (1 << axis), axis = e / 4.
          int axis = e >> 2, k = e & 3;
          int lowBits = k & ((1 << axis) - 1), highBits = (k >> axis) << (axis + 1);
          int a = lowBits | highBits, b = a | (1 << axis);
          vec2 qa = q[a], qb = q[b];
          if (max(qa.y, qb.y) < y0 || min(qa.y, qb.y) > y1) continue;
          float s0 = 0.0, s1 = 1.0;
          if (qa.y != qb.y) {
            float u0 = (y0 - qa.y) / (qb.y - qa.y), u1 = (y1 - qa.y) / (qb.y - qa.y);
            s0 = clamp(min(u0, u1), 0.0, 1.0);
            s1 = clamp(max(u0, u1), 0.0, 1.0);
          }
          float x0 = mix(qa.x, qb.x, s0), x1 = mix(qa.x, qb.x, s1);
          xLo = min(xLo, min(x0, x1));
          xHi = max(xHi, max(x0, x1));
        }
        if (!(xHi >= xLo)) continue;
        colLo = max(colLo, int(ceil(xLo - margin)));
        colHi = min(colHi, int(floor(xHi + margin)));
      }
      for (int px = colLo; px <= colHi; ++px) {
        CameraRay ray = cameraRay(P, uvec2(px, py));
        // The cell's stretch of the ray, widened by 1e-3 voxels; the samples inside
        // it are then decided exactly by floor(p), as the march does.
        // (A NaN from a ray in a cell's face plane: every sample of the ray is tested.)
        vec2 inCell = intersectBox(ray.origin, ray.dir, cellLo - 1e-3, cellLo + 1.001);
        bool unknownStretch = isnan(inCell.x) || isnan(inCell.y);
        if (!unknownStretch && !(inCell.y >= max(inCell.x, 0.0))) continue;
        uint pixel = P.pixelOffset + uint(py) * P.width + uint(px);
        // The march's own t0, dt and sample count for this ray (written by it).
        uvec4 rayInfo = texelFetch(rayTexels, int(pixel));
        SampleIter it;
        it.t0 = uintBitsToFloat(rayInfo[VS_RAY_T0]);
        it.dt = uintBitsToFloat(rayInfo[VS_RAY_DT]);
        int n = int(rayInfo[VS_RAY_SAMPLES]);
        if (n == 0) continue;
        vec3 y = texelFetch(pixelTexels, int(pixel)).rgb;
        if (all(equal(y, vec3(0.0)))) continue;
        float last = float(n - 1);
        // Samples j with t0 + (j + 0.5) dt inside the widened stretch (its 1e-3
        // voxels either side are far more than the rounding of t and p).
        int j0 = unknownStretch ? 0 : int(clamp(ceil((inCell.x - it.t0) / it.dt - 0.5), 0.0, last));
        int j1 = unknownStretch ? n - 1 : int(clamp(floor((inCell.y - it.t0) / it.dt - 0.5), -1.0, last));
        int firstSample = int(rayInfo[VS_RAY_FIRST]);
        for (int j = j0; j <= j1; ++j) {
          vec3 p = ray.origin + ray.dir * iterMarchT(it, j);
          vec3 fl = floor(BASIS == VS_BASIS_BOX ? p + 0.5 : p);
          if (ivec3(fl) != cell) continue;
          float w = texelFetch(weightTexels, firstSample + j).x;
          if (!(w > 0.0)) continue;
          if (BASIS == VS_BASIS_BOX) {
            vec3 ls = lscatCorner[0];
            first[0] += (MODE == VS_MODE_ALBEDO) ? y * w * ls : y * w;
            if (JOINT) second[0] += y * w * ls;
            continue;
          }
          vec3 f = p - fl;
          float bw[8];
          vec3 ls = vec3(0.0);
          for (int c = 0; c < 8; ++c) {
            vec3 w3 = mix(1.0 - f, f, vec3(ivec3(c & 1, (c >> 1) & 1, (c >> 2) & 1)));
            bw[c] = w3.x * w3.y * w3.z;
            if (NEEDS_LSCAT) ls += bw[c] * lscatCorner[c];
          }
          vec3 yw1 = (MODE == VS_MODE_ALBEDO) ? y * w * ls : y * w;
          vec3 yw2 = y * w * ls;
          for (int c = 0; c < 8; ++c) {
            first[c] += yw1 * bw[c];
            if (JOINT) second[c] += yw2 * bw[c];
          }
        }
      }
    }
  }  // views

  FloatRef g = FloatRef(P.unknown);
  uint secondBase = P.slotCount * 3u;
  for (int c = 0; c < 8; ++c) {
    if (c >= CORNERS || slot[c] == VS_INVALID) continue;
    uint i = slot[c] * 3u;
    if (first[c] != vec3(0.0)) {
      atomicAdd(g.v[i], first[c].x);
      atomicAdd(g.v[i + 1u], first[c].y);
      atomicAdd(g.v[i + 2u], first[c].z);
    }
    if (JOINT && second[c] != vec3(0.0)) {
      atomicAdd(g.v[secondBase + i], second[c].x);
      atomicAdd(g.v[secondBase + i + 1u], second[c].y);
      atomicAdd(g.v[secondBase + i + 2u], second[c].z);
    }
  }
}
