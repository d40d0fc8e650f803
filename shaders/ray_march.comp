#version 460
#extension GL_GOOGLE_include_directive : require
// The ray march behind the forward operator W (VS_ADJOINT=0) and its adjoint Wᵀ
// (VS_ADJOINT=1). Both variants come from this one source: the sample positions,
// transmittance and basis weights are computed by the same lines, and the only
// difference is at the marked places, where the forward variant READS the basis
// coefficient and the adjoint variant ATOMICALLY ADDS y_k * weight into it. This is
// what makes the implemented Wᵀ the exact transpose of the implemented W.
// (The fast path's Wᵀ for emission, albedo and joint on the march traversal is
// adjoint_gather.comp, beside this file: it gathers per basis cell the samples
// of these rays, with the weights this march writes in its VS_SAMPLE_WEIGHTS
// variant; the scatter below stays the Wᵀ of every other case and its reference.)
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
#endif
// VS_SAMPLE_WEIGHTS=1 (forward, fast path, march traversal): instead of W, write
// every sample's weight T_j alpha_j for the adjoint gather (adjoint_gather.comp),
// from these same lines, so that the gather's Wᵀ weighs each sample as W does.
// VS_STORED_WEIGHTS=1 (forward, texel fields): W reading those weights instead of
// marching T, for an x that is zero in most blocks (the solver's projection
// corrections): the occupancy bound to it then marks only the blocks where x is
// non-zero, and skipping blocks with extinction is exact because T is not
// accumulated along the ray but read (AdjointGather::recordSparseW).
#ifndef VS_SAMPLE_WEIGHTS
#define VS_SAMPLE_WEIGHTS 0
#endif
#ifndef VS_STORED_WEIGHTS
#define VS_STORED_WEIGHTS 0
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
// 64-bit loads of fp32 fields on the fast path (common.glsl: sampleRGB64,
// sampleSigmaLscat64): bit-identical values, fewer loads on lavapipe. A product,
// not &&: glslang emits invalid SPIR-V for && of spec constants at global scope.
const bool WIDE = (FAST * WIDE_LOADS) != 0;

layout(buffer_reference, std430, buffer_reference_align = 16) readonly buffer MarchParamsRef { MarchParams p; };
#if VS_SAMPLE_WEIGHTS || VS_STORED_WEIGHTS
layout(push_constant) uniform Push { SampleWeightsPush pc; };
#else
layout(push_constant) uniform Push { MarchPush pc; };
#endif
#if VS_STORED_WEIGHTS
layout(set = 0, binding = VS_GATHER_RAYS) uniform usamplerBuffer rayTexels;
layout(set = 0, binding = VS_GATHER_WEIGHTS) uniform samplerBuffer weightTexels;
#endif

// A field as stored: packed halves (fp16), texel fetches or 64-bit loads (fp32,
// fast path) or 32-bit loads (fp32, naive path). `packedHalf` is a specialisation
// constant; `texels` (VS_TEXEL_*) names the view of the same field (at `base`),
// a constant at every call site, so the unused branches compile away.
vec3 fieldRGB(uint64_t field, BasisTaps taps, uint base, bool packedHalf, int texels) {
  if (packedHalf) return sampleRGB(field, taps, base, true);
#ifdef VS_TEXEL_FIELDS
  if (texels == VS_TEXEL_UNKNOWN0) return sampleRGBTexels(unknown0Texels, taps);
  if (texels == VS_TEXEL_UNKNOWN1) return sampleRGBTexels(unknown1Texels, taps);
  if (texels == VS_TEXEL_EMISSION) return sampleRGBTexels(emissionTexels, taps);
  if (texels == VS_TEXEL_ALBEDO) return sampleRGBTexels(albedoTexels, taps);
  return sampleRGBTexels(lscatTexels, taps);
#else
  if (WIDE) return sampleRGB64(U64Ref(field), taps, base);
  return sampleRGB(FloatRef(field), taps, base);
#endif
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
  if (v != vec3(0.0)) {
    atomicAdd(g.v[i], v.x);
    atomicAdd(g.v[i + 1u], v.y);
    atomicAdd(g.v[i + 2u], v.z);
  }
  if (useSecond && a != vec3(0.0)) {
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

// Adds a sample's yw1 (block 0) and yw2 (block 1) to the held cell, flushing
// first when the sample lies in another cell. (Measured and dropped: a sliding
// 2x2x2 window that flushes only the voxels leaving it when the ray steps to a
// neighbouring cell, about half the atomics, was 1.2x SLOWER in process CPU
// time on lavapipe: the shifts and per-tap flush guards cost more than the
// atomics they save.)
void holdOrFlush(FloatRef g, inout HeldCell h, ivec3 cell, BasisTaps taps, vec3 yw1, vec3 yw2, uint secondBase,
                 bool useSecond) {
  if (h.taps.count == 0 || cell != h.cell) {
    flushHeld(g, h, secondBase, useSecond);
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
  if (px.x >= P.width || px.y >= P.height) return;
  uint pixel = P.pixelOffset + px.y * P.width + px.x;
  Vec4Ref pixels = Vec4Ref(P.pixels);

#if VS_ADJOINT
  vec3 y = pixels.v[pixel].rgb;
  if (all(equal(y, vec3(0.0)))) return;  // masked or exactly matched pixel: nothing to scatter
#endif

  CameraRay ray = cameraRay(P, px);  // common.glsl
  vec3 dirCam = ray.dirCam, origin = ray.origin, dir = ray.dir;
  float worldPerT = ray.worldPerT, indexPerT = ray.indexPerT;

  UintRef brickTable = UintRef(P.brickTable);
  ivec3 gridDims = P.gridDims.xyz, brickDims = P.brickDims.xyz;
  FloatRef unknown = FloatRef(P.unknown);
  uint albedoBase = (MODE == VS_MODE_JOINT) ? P.slotCount * 3u : 0u;
  const int unknownAlbedoTexels = (MODE == VS_MODE_JOINT) ? VS_TEXEL_UNKNOWN1 : VS_TEXEL_UNKNOWN0;  // the same block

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
  held.taps.count = 0;
  held.cell = ivec3(0);
#endif
  vec2 span = intersectBox(origin, dir, vec3(basisLo(BASIS)), vec3(gridDims) + basisHi(BASIS));
  span.x = max(span.x, 0.0);
#if VS_SAMPLE_WEIGHTS
  UintRef rays = UintRef(pc.rays);
  if (pc.countOnly != 0u) {  // pass 1: the ray's samples (the gather's t0, dt; n for the host's prefix sum)
    uvec3 ray = uvec3(0u);
    if (span.y > span.x) {
      SampleIter it = iterBegin(TRAVERSAL, BASIS, origin, dir, span.x, span.y, indexPerT, P.stepIndex);
      ray = uvec3(floatBitsToUint(it.t0), floatBitsToUint(it.dt), uint(it.n));
    }
    rays.v[pixel * 4u + VS_RAY_T0] = ray.x;
    rays.v[pixel * 4u + VS_RAY_DT] = ray.y;
    rays.v[pixel * 4u + VS_RAY_SAMPLES] = ray.z;
    return;
  }
  FloatRef sampleWeights = FloatRef(pc.weights);  // zero-filled by the host: skipped samples stay 0
  uint firstSample = rays.v[pixel * 4u + VS_RAY_FIRST];
#endif
#if VS_STORED_WEIGHTS
  int firstSample = int(texelFetch(rayTexels, int(pixel))[VS_RAY_FIRST]);
#endif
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
    while (true) {
      float ds;
      vec3 p;
      if (REFRACT != 0) {
        if (!refractNext(bent, R, gridDims, vec3(basisLo(BASIS)), vec3(gridDims) + basisHi(BASIS), p, ds)) break;
        if (FAST != 0) {
          // A curved ray cannot jump to a straight-line block exit: skip the
          // sample, not the block (the occupancy promise holds per sample).
          ivec3 b = ivec3(floor(p)) >> VS_OCC_SHIFT;
          bool inGrid = all(greaterThanEqual(b, ivec3(0))) && all(lessThan(b, occDims));
          if (inGrid && (occupancyAt(occupancy, b.x + occDims.x * (b.y + occDims.y * b.z)) & occupiedBit) == 0u) continue;
        }
      } else {
        if (!iterNext(it, t, dt)) break;
        ds = dt * worldPerT;
        p = origin + dir * t;
      }
      if (REFRACT == 0 && FAST != 0 && t >= tChecked) {
        ivec3 b = ivec3(floor(p)) >> VS_OCC_SHIFT;
        vec3 lo = vec3(b * VS_OCC_SIZE);
        float tExit = intersectBox(origin, dir, lo, lo + float(VS_OCC_SIZE)).y;
        if (!(tExit > t)) tExit = t;  // grazing or degenerate: decide again at the next sample
        bool inGrid = all(greaterThanEqual(b, ivec3(0))) && all(lessThan(b, occDims));
        if (inGrid && (occupancyAt(occupancy, b.x + occDims.x * (b.y + occDims.y * b.z)) & occupiedBit) == 0u) {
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
        if (fastScatter) holdOrFlush(unknown, held, cell, taps, y * ds, vec3(0.0), 0u, false);
        else scatterRGB(unknown, taps, 0u, y * ds);
#else
        acc += ds * fieldRGB(P.unknown, taps, 0u, HALF_UNKNOWN, VS_TEXEL_UNKNOWN0);
#endif
        continue;
      }
      // Fast path, sigma_t and Lscat stored fp32: both from their packed copy, one
      // texel fetch per tap (texel variant) or two 64-bit loads instead of four
      // 32-bit ones; emission needs sigma_t alone (one fetch or load per tap).
      const bool packedSL = (WIDE || TEXELS) && !HALF_SIGMA && !HALF_LSCAT && MODE != VS_MODE_EMISSION;
      float sigma;
      vec3 lsHere = vec3(0.0);
      if (packedSL) {
        vec4 sl = sampleSigmaLscat(P.sigmaLscat, taps);
        sigma = sl.x;
        lsHere = sl.yzw;
      } else {
        sigma = sampleSigma(P.sigmaT, taps, HALF_SIGMA);
      }
#if VS_STORED_WEIGHTS
      float wT = texelFetch(weightTexels, firstSample + it.j - 1).x;  // iterNext has advanced j
#else
      float wT = T * oneMinusExpNeg(sigma * ds);
#endif
#if VS_SAMPLE_WEIGHTS
      if (wT > 0.0) sampleWeights.v[firstSample + uint(it.j - 1)] = wT;  // iterNext has advanced j
      if (false) {
#else
      if (wT > 0.0) {
#endif
        if (MODE == VS_MODE_RENDER) {
#if !VS_ADJOINT
          vec3 le = fieldRGB(P.emission, taps, 0u, HALF_EMISSION, VS_TEXEL_EMISSION);
          vec3 rho = fieldRGB(P.albedo, taps, 0u, HALF_ALBEDO, VS_TEXEL_ALBEDO);
          vec3 ls = packedSL ? lsHere : fieldRGB(P.lscat, taps, 0u, HALF_LSCAT, VS_TEXEL_LSCAT);
          acc += wT * (le + rho * ls);
#endif
        }
#if VS_ADJOINT
        if (fastScatter && MODE != VS_MODE_RENDER) {
          // One held cell for both blocks of JOINT; albedo alone uses block 0.
          vec3 ls = packedSL ? lsHere
                             : (MODE == VS_MODE_EMISSION) ? vec3(0.0) : fieldRGB(P.lscat, taps, 0u, HALF_LSCAT, VS_TEXEL_LSCAT);
          vec3 yw1 = (MODE == VS_MODE_ALBEDO) ? y * wT * ls : y * wT;
          holdOrFlush(unknown, held, cell, taps, yw1, y * wT * ls, albedoBase, useSecond);
        } else
#endif
        {
          if (MODE == VS_MODE_EMISSION || MODE == VS_MODE_JOINT) {
#if VS_ADJOINT
            scatterRGB(unknown, taps, 0u, y * wT);
#else
            acc += wT * fieldRGB(P.unknown, taps, 0u, HALF_UNKNOWN, VS_TEXEL_UNKNOWN0);
#endif
          }
          if (MODE == VS_MODE_ALBEDO || MODE == VS_MODE_JOINT) {
            vec3 ls = packedSL ? lsHere : fieldRGB(P.lscat, taps, 0u, HALF_LSCAT, VS_TEXEL_LSCAT);
#if VS_ADJOINT
            scatterRGB(unknown, taps, albedoBase, y * wT * ls);
#else
            acc += wT * ls * fieldRGB(P.unknown, taps, albedoBase, HALF_UNKNOWN, unknownAlbedoTexels);
#endif
          }
        }
      }
#if !VS_STORED_WEIGHTS
      float term = sigma * ds - tauCarry;
      float sum = tau + term;
      tauCarry = (sum - tau) - term;
      tau = sum;
      T = exp(-tau);
      if (T < P.minTransmittance) { T = 0.0; break; }
#endif
    }
  }
#if VS_ADJOINT
  if (fastScatter) flushHeld(unknown, held, albedoBase, useSecond);
#endif

#if !VS_ADJOINT && !VS_SAMPLE_WEIGHTS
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
