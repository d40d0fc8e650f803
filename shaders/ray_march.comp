#version 460
#extension GL_GOOGLE_include_directive : require
// The ray march behind the forward operator W (VS_ADJOINT=0) and its adjoint Wᵀ
// (VS_ADJOINT=1). Both variants come from this one source: the sample positions,
// transmittance and basis weights are computed by the same lines, and the only
// difference is at the marked places, where the forward variant READS the basis
// coefficient and the adjoint variant ATOMICALLY ADDS y_k * weight into it. This is
// what makes the implemented Wᵀ the exact transpose of the implemented W.
//
// Quadrature (the CPU twin, engine/operators/cpu_twin.cpp, does the same in double):
// the ray's overlap with the support of the basis functions (index space, voxel
// centres at integers: [-1, dims] for trilinear, [-0.5, dims - 0.5] for box) is cut
// into samples by volstyle/traversal.glsl: with TRAVERSAL == MARCH, n =
// ceil(length / stepIndex) equal steps of world length ds, sample j at the midpoint
// of step j; with EXACT, per-cell segments (Amanatides-Woo), each sample with its
// own ds. With sigma_j the extinction there,
// alpha_j = 1 - exp(-sigma_j ds) and T_j the transmittance before step j,
//   render   L = T_n Lbg + sum_j T_j alpha_j (Le(x_j) + rho(x_j) Lscat(x_j))
//   emission (W a)_k = sum_j T_j alpha_j a(x_j)
//   albedo   (W a)_k = sum_j T_j alpha_j Lscat(x_j) a(x_j)
//   extinct. (W a)_k = sum_j ds a(x_j)           (optical depth, per channel)
// where a(x) = sum_i a_i basis_i(x). T_j = exp(-tau_j) from the optical depth
// tau_j accumulated with compensated summation: a running product of per-step
// transmittances drifts by ~1e-4 over a thousand steps in float. sum_j T_j alpha_j = 1 - T_n exactly, so a
// constant emitter gives Le (1 - T) without quadrature error in the weights.
#if VS_ADJOINT
#extension GL_EXT_shader_atomic_float : require
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_arithmetic : require
#extension GL_KHR_shader_subgroup_ballot : require
#endif
#include "volstyle/common.glsl"
#include "volstyle/traversal.glsl"
#include "volstyle/refraction.glsl"

layout(local_size_x = 8, local_size_y = 8, local_size_z = 1) in;
layout(constant_id = VS_SC_MODE) const int MODE = VS_MODE_RENDER;
layout(constant_id = VS_SC_BASIS) const int BASIS = VS_BASIS_TRILINEAR;
layout(constant_id = VS_SC_FAST) const int FAST = 1;
layout(constant_id = VS_SC_TRAVERSAL) const int TRAVERSAL = VS_TRAVERSAL_MARCH;
layout(constant_id = VS_SC_PRECISION) const uint PRECISION = 0u;  // VS_HALF_* bits: fields stored as packed halves
const bool HALF_SIGMA = (PRECISION & VS_HALF_SIGMA_T) != 0u;
const bool HALF_EMISSION = (PRECISION & VS_HALF_EMISSION) != 0u;
const bool HALF_ALBEDO = (PRECISION & VS_HALF_ALBEDO) != 0u;
const bool HALF_LSCAT = (PRECISION & VS_HALF_LSCAT) != 0u;
#if VS_ADJOINT
const bool HALF_UNKNOWN = false;  // Wᵀ writes fp32 gradients
#else
const bool HALF_UNKNOWN = (PRECISION & VS_HALF_UNKNOWN) != 0u;
#endif
// Refraction (refraction.glsl): curved rays, march traversal only (the host refuses exact).
layout(constant_id = VS_SC_REFRACT) const int REFRACT = 0;
layout(constant_id = VS_SC_WIDE_LOADS) const int WIDE_LOADS = 1;
layout(constant_id = VS_SC_ADJOINT_VARIANT) const int ADJ_VARIANT = 0;
// 64-bit loads of fp32 fields on the fast path (common.glsl: sampleRGB64,
// sampleSigmaLscat64): bit-identical values, fewer loads on lavapipe. A product,
// not &&: glslang emits invalid SPIR-V for && of spec constants at global scope.
const bool WIDE = (FAST * WIDE_LOADS) != 0;

#if VS_ADJOINT
#define RAY_DONE() rayDone = true
#else
#define RAY_DONE()
#endif

layout(buffer_reference, std430, buffer_reference_align = 16) readonly buffer MarchParamsRef { MarchParams p; };
layout(push_constant) uniform Push { MarchPush pc; };

// A field as stored: packed halves (fp16), 64-bit loads (fp32, fast path) or
// 32-bit loads (fp32, naive path). `packedHalf` is a specialisation constant.
vec3 fieldRGB(uint64_t field, BasisTaps taps, uint base, bool packedHalf) {
  if (packedHalf) return sampleRGB(field, taps, base, true);
  if (WIDE) return sampleRGB64(U64Ref(field), taps, base);
  return sampleRGB(FloatRef(field), taps, base);
}

#if VS_ADJOINT
// Scatter y (RGB) * w into the coefficients of every basis tap, at block `base`:
// the naive path, one atomic add per tap and channel.
void scatterRGB(FloatRef g, BasisTaps taps, uint base, vec3 yw) {
  for (int c = 0; c < taps.count; ++c) {
    uint slot = taps.slot[c];
    if (slot == VS_INVALID) continue;
    vec3 v = yw * taps.weight[c];
    uint i = base + slot * 3u;
    atomicAdd(g.v[i], v.x);
    atomicAdd(g.v[i + 1u], v.y);
    atomicAdd(g.v[i + 2u], v.z);
  }
}

// Fast path: consecutive samples of one ray in the same trilinear cell (or box
// voxel) share all their taps, so their contributions are summed per tap in
// registers and flushed with one atomic per tap and channel when the ray leaves
// the cell. Same products as scatterRGB, summed in another order (float rounding
// only; the dot-product test bounds it).
struct HeldCell {
  ivec3 cell;
  BasisTaps taps;  // slots of the held cell (weights unused)
  vec3 first[8];   // block 0 (emission, albedo alone, or extinction)
  vec3 second[8];  // block 1 (albedo of JOINT)
};

// Loops over the taps run to the constant 8 with the count as a guard, so that
// they unroll and the held sums stay in registers (a run-time index into them
// is a per-lane loop on llvmpipe).
void flushTap(FloatRef g, uint slot, vec3 v, vec3 a, uint secondBase, bool useSecond) {
  if (slot == VS_INVALID) return;
  uint i = slot * 3u;
  const bool guardZero = (ADJ_VARIANT & 15) != 8;  // variant 8: no zero test (regular lane masks)
  if (!guardZero || v != vec3(0.0)) {
    atomicAdd(g.v[i], v.x);
    atomicAdd(g.v[i + 1u], v.y);
    atomicAdd(g.v[i + 2u], v.z);
  }
  if (useSecond && (!guardZero || a != vec3(0.0))) {
    uint k = secondBase + i;
    atomicAdd(g.v[k], a.x);
    atomicAdd(g.v[k + 1u], a.y);
    atomicAdd(g.v[k + 2u], a.z);
  }
}

void flushHeld(FloatRef g, inout HeldCell h, uint secondBase, bool useSecond) {
  for (int c = 0; c < 8; ++c)
    if (c < h.taps.count) flushTap(g, h.taps.slot[c], h.first[c], h.second[c], secondBase, useSecond);
  h.taps.count = 0;
}

// Sliding cell (variant 6, trilinear): when the sample's cell c differs from the
// held cell h, the voxels that are corners of both (old corner o is new corner
// o - d, d = c - h, where that lies in {0,1}^3) keep their sums; only the others
// are flushed. A voxel is a corner of the cells of one contiguous run of samples
// (the ray is straight, the set of points whose cell has it as a corner is a
// box), so each voxel a ray touches is flushed once per ray. Constant indices
// only: selects, no run-time-indexed (scratch) arrays.
// One axis of slideHeld's shift; `bit` is a constant at each call, so that after
// unrolling every index is a constant.
void shiftAxis(inout HeldCell h, int da, const int bit, bool useSecond) {
  vec3 f0 = h.first[0], f1 = h.first[1], f2 = h.first[2], f3 = h.first[3];
  vec3 f4 = h.first[4], f5 = h.first[5], f6 = h.first[6], f7 = h.first[7];
  vec3 g0 = h.second[0], g1 = h.second[1], g2 = h.second[2], g3 = h.second[3];
  vec3 g4 = h.second[4], g5 = h.second[5], g6 = h.second[6], g7 = h.second[7];
  bool up = da == 1, down = da == -1, stay = da == 0;
#define VS_SHIFT(k, F, G, FO, GO)                                                  \
  {                                                                                \
    bool fromOther = ((k & bit) != 0) ? down : up;                                 \
    h.first[k] = stay ? F : fromOther ? FO : vec3(0.0);                            \
    if (useSecond) h.second[k] = stay ? G : fromOther ? GO : vec3(0.0);            \
  }
  if (bit == 1) {
    VS_SHIFT(0, f0, g0, f1, g1) VS_SHIFT(1, f1, g1, f0, g0) VS_SHIFT(2, f2, g2, f3, g3) VS_SHIFT(3, f3, g3, f2, g2)
    VS_SHIFT(4, f4, g4, f5, g5) VS_SHIFT(5, f5, g5, f4, g4) VS_SHIFT(6, f6, g6, f7, g7) VS_SHIFT(7, f7, g7, f6, g6)
  } else if (bit == 2) {
    VS_SHIFT(0, f0, g0, f2, g2) VS_SHIFT(1, f1, g1, f3, g3) VS_SHIFT(2, f2, g2, f0, g0) VS_SHIFT(3, f3, g3, f1, g1)
    VS_SHIFT(4, f4, g4, f6, g6) VS_SHIFT(5, f5, g5, f7, g7) VS_SHIFT(6, f6, g6, f4, g4) VS_SHIFT(7, f7, g7, f5, g5)
  } else {
    VS_SHIFT(0, f0, g0, f4, g4) VS_SHIFT(1, f1, g1, f5, g5) VS_SHIFT(2, f2, g2, f6, g6) VS_SHIFT(3, f3, g3, f7, g7)
    VS_SHIFT(4, f4, g4, f0, g0) VS_SHIFT(5, f5, g5, f1, g1) VS_SHIFT(6, f6, g6, f2, g2) VS_SHIFT(7, f7, g7, f3, g3)
  }
#undef VS_SHIFT
}

void slideHeld(FloatRef g, inout HeldCell h, ivec3 cell, uint secondBase, bool useSecond, bool live) {
  ivec3 d = cell - h.cell;
  if ((ADJ_VARIANT & 15) == 7) {
    // Variant 7: the leaving corners packed to the front (flush slot j = the j-th
    // leaving corner), so that a lane's atomics are active in a prefix of the
    // slots and the lanes' masks agree from slot to slot.
    bool leave[8];
    int rank[8];
    int n = 0;
    for (int c = 0; c < 8; ++c) {
      ivec3 o = ivec3(c & 1, (c >> 1) & 1, (c >> 2) & 1);
      bvec3 keep = bvec3(d.x == 0 || d.x == 2 * o.x - 1, d.y == 0 || d.y == 2 * o.y - 1, d.z == 0 || d.z == 2 * o.z - 1);
      leave[c] = !all(keep) && c < h.taps.count;
      rank[c] = n;
      n += leave[c] ? 1 : 0;
    }
    for (int j = 0; j < 8; ++j) {
      vec3 a = vec3(0.0), b = vec3(0.0);
      uint slot = VS_INVALID;
      for (int c = j; c < 8; ++c) {
        if (leave[c] && rank[c] == j) {
          a = h.first[c];
          b = h.second[c];
          slot = h.taps.slot[c];
        }
      }
      flushTap(g, slot, a, b, secondBase, useSecond);
    }
  } else {
    // Unrolled by hand, literal indices: a loop here that the compiler keeps would
    // index the held arrays at run time (scratch memory, per-lane loops on llvmpipe).
    bool noFlush = h.taps.count == 0 || (ADJ_VARIANT & 15) == 10 && !live;
#define VS_LEAVE(c)                                                                                         \
  {                                                                                                         \
    const ivec3 o = ivec3(c & 1, (c >> 1) & 1, (c >> 2) & 1);                                               \
    bool kept = (d.x == 0 || d.x == 2 * o.x - 1) && (d.y == 0 || d.y == 2 * o.y - 1) &&                    \
                (d.z == 0 || d.z == 2 * o.z - 1);                                                           \
    if (!noFlush && !kept) flushTap(g, h.taps.slot[c], h.first[c], h.second[c], secondBase, useSecond); \
  }
    VS_LEAVE(0) VS_LEAVE(1) VS_LEAVE(2) VS_LEAVE(3) VS_LEAVE(4) VS_LEAVE(5) VS_LEAVE(6) VS_LEAVE(7)
#undef VS_LEAVE
  }
  // Shift axis by axis: new corner k takes old corner k + d (per axis, where it exists).
  shiftAxis(h, d.x, 1, useSecond);
  shiftAxis(h, d.y, 2, useSecond);
  shiftAxis(h, d.z, 4, useSecond);
}

// Subgroup flush (variant 3): the active lanes that hold the same cell sum their
// held values with subgroupAdd and share the atomics out, one tap per lane. A
// waterfall over the distinct cells among the active lanes: correct for any set
// of active lanes, each lane's values are added exactly once.
void flushHeldSubgroup(FloatRef g, inout HeldCell h, uint secondBase, bool useSecond) {
  bool pending = h.taps.count > 0;
  while (pending) {
    ivec3 lead = ivec3(subgroupBroadcastFirst(h.cell.x), subgroupBroadcastFirst(h.cell.y),
                       subgroupBroadcastFirst(h.cell.z));
    if (h.cell == lead) {
      uvec4 members = subgroupBallot(true);
      uint n = subgroupBallotBitCount(members);
      uint r = subgroupBallotExclusiveBitCount(members);
      vec3 s1[8], s2[8];
      for (int c = 0; c < 8; ++c) {
        s1[c] = subgroupAdd(h.first[c]);
        s2[c] = useSecond ? subgroupAdd(h.second[c]) : vec3(0.0);
      }
      for (uint t = r; t < uint(h.taps.count); t += n) {
        vec3 a = vec3(0.0), b = vec3(0.0);
        uint slot = VS_INVALID;
        for (int c = 0; c < 8; ++c) {
          if (t == uint(c)) {
            a = s1[c];
            b = s2[c];
            slot = h.taps.slot[c];
          }
        }
        flushTap(g, slot, a, b, secondBase, useSecond);
      }
      pending = false;
    }
  }
  h.taps.count = 0;
}

// Adds a sample's yw1 (block 0) and yw2 (block 1) to the held cell, flushing
// first when the sample lies in another cell. (Measured and dropped: a sliding
// 2x2x2 window that flushes only the voxels leaving it when the ray steps to a
// neighbouring cell, about half the atomics, was 1.2x SLOWER in process CPU
// time on lavapipe: the shifts and per-tap flush guards cost more than the
// atomics they save.)
void holdOrFlush(FloatRef g, inout HeldCell h, ivec3 cell, BasisTaps taps, vec3 yw1, vec3 yw2, uint secondBase,
                 bool useSecond, bool live) {
  if (h.taps.count == 0 || cell != h.cell) {
    const int scheme = ADJ_VARIANT & 15;
    if ((scheme == 6 || scheme == 7 || scheme == 10) && BASIS == VS_BASIS_TRILINEAR) {
      slideHeld(g, h, cell, secondBase, useSecond, live);
      h.cell = cell;
      h.taps = taps;
      for (int c = 0; c < 8; ++c) {
        if (c >= taps.count) continue;
        h.first[c] += yw1 * taps.weight[c];
        if (useSecond) h.second[c] += yw2 * taps.weight[c];
      }
      return;
    }
    if (scheme == 3) flushHeldSubgroup(g, h, secondBase, useSecond);
    else if (scheme != 1 && scheme != 2 && scheme != 10 || live) flushHeld(g, h, secondBase, useSecond);
    h.cell = cell;
    h.taps = taps;
    for (int c = 0; c < 8; ++c) {
      h.first[c] = vec3(0.0);
      h.second[c] = vec3(0.0);
    }
  }
  for (int c = 0; c < 8; ++c) {
    if (c >= taps.count) continue;
    h.first[c] += yw1 * taps.weight[c];
    if (useSecond) h.second[c] += yw2 * taps.weight[c];
  }
}

// Nested variants (4, 5): adds a sample to the held cell, which is empty or the
// sample's own; no atomics here (they run once per pass of the outer loop).
void holdAdd(inout HeldCell h, ivec3 cell, BasisTaps taps, vec3 yw1, vec3 yw2, bool useSecond) {
  if (h.taps.count == 0) {
    h.cell = cell;
    h.taps = taps;
    for (int c = 0; c < 8; ++c) {
      h.first[c] = vec3(0.0);
      h.second[c] = vec3(0.0);
    }
  }
  for (int c = 0; c < 8; ++c) {
    if (c >= taps.count) continue;
    h.first[c] += yw1 * taps.weight[c];
    if (useSecond) h.second[c] += yw2 * taps.weight[c];
  }
}
#endif

void main() {
  MarchParams P = MarchParamsRef(pc.params).p;
  uvec2 px = gl_GlobalInvocationID.xy;
#if VS_ADJOINT
  if ((ADJ_VARIANT & 16) != 0) {  // subgroups of 4x2 pixels instead of 8x1 rows
    uint i = gl_LocalInvocationIndex, lane = i & 7u, sg = i >> 3u;
    px = gl_WorkGroupID.xy * 8u + uvec2((sg & 1u) * 4u + (lane & 3u), (sg >> 1u) * 2u + (lane >> 2u));
  }
#endif
  if (px.x >= P.width || px.y >= P.height) return;
  uint pixel = P.pixelOffset + px.y * P.width + px.x;
  Vec4Ref pixels = Vec4Ref(P.pixels);

#if VS_ADJOINT
  vec3 y = pixels.v[pixel].rgb;
  if (all(equal(y, vec3(0.0)))) return;  // masked or exactly matched pixel: nothing to scatter
#endif

  // Ray through the pixel centre; camera looks down -Z, +Y up, row 0 at the top.
  vec2 ndc = vec2((float(px.x) + 0.5) / float(P.width) * 2.0 - 1.0,
                  1.0 - (float(px.y) + 0.5) / float(P.height) * 2.0);
  vec3 dirCam = vec3(ndc.x * P.tanHalfFovY * P.aspect, ndc.y * P.tanHalfFovY, -1.0);
  mat3x4 M = mat3x4(P.indexFromCamera[0], P.indexFromCamera[1], P.indexFromCamera[2]);
  vec3 origin = vec3(M[0].w, M[1].w, M[2].w);
  vec3 dir = vec3(dot(M[0].xyz, dirCam), dot(M[1].xyz, dirCam), dot(M[2].xyz, dirCam));
  float worldPerT = length(dirCam);  // camera-to-world is rigid (checked on the host)
  float indexPerT = length(dir);

  UintRef brickTable = UintRef(P.brickTable);
  ivec3 gridDims = P.gridDims.xyz, brickDims = P.brickDims.xyz;
  FloatRef unknown = FloatRef(P.unknown);
  uint albedoBase = (MODE == VS_MODE_JOINT) ? P.slotCount * 3u : 0u;

  vec3 acc = vec3(0.0);
  float T = 1.0;
  float tau = 0.0, tauCarry = 0.0;  // Kahan summation of the optical depth
  // Fast path, empty-space skipping: 4^3 blocks whose occupancy bit is clear
  // contribute nothing (see VS_OCC_* in gpu_layout.h); extinction's W does not
  // weigh by sigma_t, so there only unstored voxels are empty.
  UintRef occupancy = UintRef(P.occupancy);
  ivec3 occDims = gridDims >> VS_OCC_SHIFT;
  const uint occupiedBit = (MODE == VS_MODE_EXTINCTION) ? VS_OCC_STORED : VS_OCC_EXTINCTION;
#if VS_ADJOINT
  const bool fastScatter = FAST != 0;
  const bool useSecond = MODE == VS_MODE_JOINT;
  HeldCell held;
  bool live = P.stepIndex < 0.0;  // measurement variant 1: a flush that never runs (the compiler cannot tell)
  held.taps.count = 0;
  held.cell = ivec3(0);
  for (int c = 0; c < 8; ++c) {
    held.first[c] = vec3(0.0);
    held.second[c] = vec3(0.0);
  }
  // Nested variants: the march loop stops at the first sample in a new cell
  // (stashed, `waiting`), the outer loop flushes and resumes: the atomics run
  // once per outer pass, not in every sample iteration.
  const bool NESTED = (ADJ_VARIANT & 15) >= 4;
  bool waiting = false, rayDone = false;
  ivec3 pendCell = ivec3(0);
  BasisTaps pendTaps;
  pendTaps.count = 0;
  vec3 pendYw1 = vec3(0.0), pendYw2 = vec3(0.0);
#endif
  vec2 span = intersectBox(origin, dir, vec3(basisLo(BASIS)), vec3(gridDims) + basisHi(BASIS));
  span.x = max(span.x, 0.0);
  RefractRay bent;  // REFRACT: the curved ray, its exit direction for the background
  bent.done = false;
  bent.steps = 0;
  if (span.y > span.x) {
    SampleIter it = iterBegin(TRAVERSAL, BASIS, origin, dir, span.x, span.y, indexPerT, P.stepIndex);
    float tChecked = -1.0;  // fast path: the ray is known to be in an occupied block up to here
    float t, dt;
    RefractionParams R;
    if (REFRACT != 0) {
      R = RefractionParamsRef(P.refraction).p;
      bent = refractBegin(R, gridDims, origin + dir * span.x, dir, it.dt * worldPerT);
    }
#if VS_ADJOINT
    do {
    if (waiting) {
      holdAdd(held, pendCell, pendTaps, pendYw1, pendYw2, useSecond);
      waiting = false;
    }
    while (!rayDone) {
#else
    while (true) {
#endif
      float ds;
      vec3 p;
      if (REFRACT != 0) {
        if (!refractNext(bent, R, gridDims, vec3(basisLo(BASIS)), vec3(gridDims) + basisHi(BASIS), p, ds)) {
          RAY_DONE();
          break;
        }
        if (FAST != 0) {
          // A curved ray cannot jump to a straight-line block exit: skip the
          // sample, not the block (the occupancy promise holds per sample).
          ivec3 b = ivec3(floor(p)) >> VS_OCC_SHIFT;
          bool inGrid = all(greaterThanEqual(b, ivec3(0))) && all(lessThan(b, occDims));
          if (inGrid && (occupancy.v[b.x + occDims.x * (b.y + occDims.y * b.z)] & occupiedBit) == 0u) continue;
        }
      } else {
        if (!iterNext(it, t, dt)) {
          RAY_DONE();
          break;
        }
        ds = dt * worldPerT;
        p = origin + dir * t;
      }
      if (REFRACT == 0 && FAST != 0 && t >= tChecked) {
        ivec3 b = ivec3(floor(p)) >> VS_OCC_SHIFT;
        vec3 lo = vec3(b * VS_OCC_SIZE);
        float tExit = intersectBox(origin, dir, lo, lo + float(VS_OCC_SIZE)).y;
        if (!(tExit > t)) tExit = t;  // grazing or degenerate: decide again at the next sample
        bool inGrid = all(greaterThanEqual(b, ivec3(0))) && all(lessThan(b, occDims));
        if (inGrid && (occupancy.v[b.x + occDims.x * (b.y + occDims.y * b.z)] & occupiedBit) == 0u) {
          // This sample and every other one inside the block add exactly nothing.
          iterSkipTo(it, t, tExit);
          continue;
        }
        tChecked = tExit;
      }
      BasisTaps taps;
      if (FAST != 0) basisTapsFast(brickTable, gridDims, brickDims, p, BASIS, taps);
      else basisTaps(brickTable, gridDims, brickDims, p, BASIS, taps);
#if VS_ADJOINT
      ivec3 cell = ivec3(floor(BASIS == VS_BASIS_BOX ? p + 0.5 : p));
#endif
      if (MODE == VS_MODE_EXTINCTION) {
#if VS_ADJOINT
        if (fastScatter && NESTED) {
          if (held.taps.count != 0 && cell != held.cell) {
            waiting = true;
            pendCell = cell;
            pendTaps = taps;
            pendYw1 = y * ds;
            break;
          }
          holdAdd(held, cell, taps, y * ds, vec3(0.0), false);
        } else if (fastScatter) holdOrFlush(unknown, held, cell, taps, y * ds, vec3(0.0), 0u, false, live);
        else scatterRGB(unknown, taps, 0u, y * ds);
#else
        acc += ds * fieldRGB(P.unknown, taps, 0u, HALF_UNKNOWN);
#endif
        continue;
      }
      // Fast path, sigma_t and Lscat stored fp32: both from their packed copy in
      // 64-bit loads (2 per tap instead of 4; emission needs sigma_t alone, 1 load
      // per tap as it is).
      const bool packedSL = WIDE && !HALF_SIGMA && !HALF_LSCAT && MODE != VS_MODE_EMISSION;
      float sigma;
      vec3 lsHere = vec3(0.0);
      if (packedSL) {
        vec4 sl = sampleSigmaLscat64(U64Ref(P.sigmaLscat), taps);
        sigma = sl.x;
        lsHere = sl.yzw;
      } else {
        sigma = sampleScalar(P.sigmaT, taps, HALF_SIGMA);
      }
      float wT = T * oneMinusExpNeg(sigma * ds);
      if (wT > 0.0) {
        if (MODE == VS_MODE_RENDER) {
#if !VS_ADJOINT
          vec3 le = fieldRGB(P.emission, taps, 0u, HALF_EMISSION);
          vec3 rho = fieldRGB(P.albedo, taps, 0u, HALF_ALBEDO);
          vec3 ls = packedSL ? lsHere : fieldRGB(P.lscat, taps, 0u, HALF_LSCAT);
          acc += wT * (le + rho * ls);
#endif
        }
#if VS_ADJOINT
        if (fastScatter && MODE != VS_MODE_RENDER) {
          // One held cell for both blocks of JOINT; albedo alone uses block 0.
          vec3 ls = packedSL ? lsHere
                             : (MODE == VS_MODE_EMISSION) ? vec3(0.0) : fieldRGB(P.lscat, taps, 0u, HALF_LSCAT);
          vec3 yw1 = (MODE == VS_MODE_ALBEDO) ? y * wT * ls : y * wT;
          if (NESTED) {
            if (held.taps.count != 0 && cell != held.cell) {
              waiting = true;
              pendCell = cell;
              pendTaps = taps;
              pendYw1 = yw1;
              pendYw2 = y * wT * ls;
            } else {
              holdAdd(held, cell, taps, yw1, y * wT * ls, useSecond);
            }
          } else {
            holdOrFlush(unknown, held, cell, taps, yw1, y * wT * ls, albedoBase, useSecond, live);
          }
        } else
#endif
        {
          if (MODE == VS_MODE_EMISSION || MODE == VS_MODE_JOINT) {
#if VS_ADJOINT
            scatterRGB(unknown, taps, 0u, y * wT);
#else
            acc += wT * fieldRGB(P.unknown, taps, 0u, HALF_UNKNOWN);
#endif
          }
          if (MODE == VS_MODE_ALBEDO || MODE == VS_MODE_JOINT) {
            vec3 ls = packedSL ? lsHere : fieldRGB(P.lscat, taps, 0u, HALF_LSCAT);
#if VS_ADJOINT
            scatterRGB(unknown, taps, albedoBase, y * wT * ls);
#else
            acc += wT * ls * fieldRGB(P.unknown, taps, albedoBase, HALF_UNKNOWN);
#endif
          }
        }
      }
      float term = sigma * ds - tauCarry;
      float sum = tau + term;
      tauCarry = (sum - tau) - term;
      tau = sum;
      T = exp(-tau);
      if (T < P.minTransmittance) {
        T = 0.0;
        RAY_DONE();
        break;
      }
#if VS_ADJOINT
      if (NESTED && waiting) break;
#endif
    }
#if VS_ADJOINT
    if (NESTED) {
      if ((ADJ_VARIANT & 15) == 5) flushHeldSubgroup(unknown, held, albedoBase, useSecond);
      else flushHeld(unknown, held, albedoBase, useSecond);
    }
    } while (NESTED && waiting);
#endif
  }
#if VS_ADJOINT
  if (fastScatter) flushHeld(unknown, held, albedoBase, useSecond);
#endif

#if !VS_ADJOINT
  if (MODE == VS_MODE_RENDER) {
    vec3 bg = P.constantBackground.rgb;
    if (P.envWidth > 0u) {
      mat3x4 E = mat3x4(P.envFromCamera[0], P.envFromCamera[1], P.envFromCamera[2]);
      vec3 dEnv = vec3(dot(E[0].xyz, dirCam), dot(E[1].xyz, dirCam), dot(E[2].xyz, dirCam));
      if (REFRACT != 0 && bent.steps > 0) dEnv = refractExitEnv(bent, RefractionParamsRef(P.refraction).p);
      bg = envLookup(Vec4Ref(P.envMap), P.envWidth, P.envHeight, dEnv);
    }
    pixels.v[pixel] = vec4(acc + T * bg, T);
  } else {
    pixels.v[pixel] = vec4(acc, 0.0);
  }
#endif
}
