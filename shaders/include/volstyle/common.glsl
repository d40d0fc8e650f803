// Common GLSL: extensions, buffer-reference types and sparse-grid addressing.
#extension GL_EXT_buffer_reference : require
#extension GL_EXT_buffer_reference2 : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require

#include "gpu_layout.h"

// Texel-buffer loads: the *_texels variants of ray_march.comp and inscatter.comp
// are compiled with VS_TEXEL_FIELDS defined (shaders/CMakeLists.txt) and get these
// views bound by RayOperator and DeviceScene::computeInscatter (texel_views.hpp;
// MarchSettings::texelLoads, fast path only). On lavapipe a buffer load whose
// address differs per lane is a loop over the SIMD lanes per 64-bit word, each
// turn a store and reload of the vector through the stack, where a texelFetch is
// one unrolled gather of a whole texel (docs/DESIGN.md "Fast path and naive path"). The values are the
// stored floats either way, bit for bit.
#ifdef VS_TEXEL_FIELDS
layout(set = 0, binding = VS_TEXEL_BRICKS) uniform usamplerBuffer brickTexels;
layout(set = 0, binding = VS_TEXEL_OCCUPANCY) uniform usamplerBuffer occupancyTexels;
layout(set = 0, binding = VS_TEXEL_SIGMA) uniform samplerBuffer sigmaTexels;
layout(set = 0, binding = VS_TEXEL_SIGMA_LSCAT) uniform samplerBuffer sigmaLscatTexels;
layout(set = 0, binding = VS_TEXEL_UNKNOWN0) uniform samplerBuffer unknown0Texels;
layout(set = 0, binding = VS_TEXEL_UNKNOWN1) uniform samplerBuffer unknown1Texels;
layout(set = 0, binding = VS_TEXEL_EMISSION) uniform samplerBuffer emissionTexels;
layout(set = 0, binding = VS_TEXEL_ALBEDO) uniform samplerBuffer albedoTexels;
layout(set = 0, binding = VS_TEXEL_LSCAT) uniform samplerBuffer lscatTexels;
const bool TEXELS = true;
#else
const bool TEXELS = false;
#endif

layout(buffer_reference, std430, buffer_reference_align = 4) buffer FloatRef { float v[]; };
layout(buffer_reference, std430, buffer_reference_align = 4) buffer UintRef { uint v[]; };
layout(buffer_reference, std430, buffer_reference_align = 16) buffer Vec4Ref { vec4 v[]; };
layout(buffer_reference, std430, buffer_reference_align = 16) buffer IVec4Ref { ivec4 v[]; };

// Entry i of the brick table.
uint brickAt(UintRef brickTable, uint i) {
#ifdef VS_TEXEL_FIELDS
  return texelFetch(brickTexels, int(i)).x;
#else
  return brickTable.v[i];
#endif
}

// Occupancy bits of 4^3 block i (VS_OCC_*).
uint occupancyAt(UintRef occupancy, uint i) {
#ifdef VS_TEXEL_FIELDS
  return texelFetch(occupancyTexels, int(i)).x;
#else
  return occupancy.v[i];
#endif
}

// Storage slot of voxel v (index space relative to the grid origin), or VS_INVALID
// when v lies outside the grid or in a brick that is not stored (value 0 there).
uint voxelSlot(UintRef brickTable, ivec3 gridDims, ivec3 brickDims, ivec3 v) {
  if (any(lessThan(v, ivec3(0))) || any(greaterThanEqual(v, gridDims))) return VS_INVALID;
  ivec3 b = v >> VS_BRICK_SHIFT;
  uint brick = brickAt(brickTable, b.x + brickDims.x * (b.y + brickDims.y * b.z));
  if (brick == VS_INVALID) return VS_INVALID;
  ivec3 l = v & (VS_BRICK_SIZE - 1);
  return brick * VS_BRICK_VOXELS + uint(l.x + VS_BRICK_SIZE * (l.y + VS_BRICK_SIZE * l.z));
}

// Basis functions at index-space point p: up to 8 (slot, weight) pairs.
// Trilinear: the 8 voxel centres around p, weights = tent products (triangle basis).
// Box: the nearest voxel centre, weight 1.
struct BasisTaps {
  uint slot[8];
  float weight[8];
  int count;
};

void basisTaps(UintRef brickTable, ivec3 gridDims, ivec3 brickDims, vec3 p, int basis, out BasisTaps taps) {
  if (basis == VS_BASIS_BOX) {
    ivec3 v = ivec3(floor(p + 0.5));
    taps.slot[0] = voxelSlot(brickTable, gridDims, brickDims, v);
    taps.weight[0] = 1.0;
    taps.count = 1;
    return;
  }
  vec3 fl = floor(p);
  ivec3 v0 = ivec3(fl);
  vec3 f = p - fl;
  taps.count = 8;
  for (int c = 0; c < 8; ++c) {
    ivec3 o = ivec3(c & 1, (c >> 1) & 1, (c >> 2) & 1);
    vec3 w3 = mix(1.0 - f, f, vec3(o));
    taps.slot[c] = voxelSlot(brickTable, gridDims, brickDims, v0 + o);
    taps.weight[c] = w3.x * w3.y * w3.z;
  }
}

// basisTaps with one brick-table lookup instead of eight when the 2x2x2 cell of a
// trilinear sample lies inside one brick (7/8 per axis); same slots, same weights.
void basisTapsFast(UintRef brickTable, ivec3 gridDims, ivec3 brickDims, vec3 p, int basis, out BasisTaps taps) {
  vec3 fl = floor(p);
  ivec3 v0 = ivec3(fl);
  ivec3 l = v0 & (VS_BRICK_SIZE - 1);
  bool interior = all(greaterThanEqual(v0, ivec3(0))) && all(lessThan(v0, gridDims)) &&
                  all(lessThan(l, ivec3(VS_BRICK_SIZE - 1)));
  if (basis == VS_BASIS_BOX || !interior) {
    basisTaps(brickTable, gridDims, brickDims, p, basis, taps);
    return;
  }
  ivec3 b = v0 >> VS_BRICK_SHIFT;
  uint brick = brickAt(brickTable, b.x + brickDims.x * (b.y + brickDims.y * b.z));
  uint base = brick * VS_BRICK_VOXELS + uint(l.x + VS_BRICK_SIZE * (l.y + VS_BRICK_SIZE * l.z));
  vec3 f = p - fl;
  taps.count = 8;
  for (int c = 0; c < 8; ++c) {
    ivec3 o = ivec3(c & 1, (c >> 1) & 1, (c >> 2) & 1);
    vec3 w3 = mix(1.0 - f, f, vec3(o));
    taps.slot[c] = brick == VS_INVALID ? VS_INVALID : base + uint(o.x + VS_BRICK_SIZE * (o.y + VS_BRICK_SIZE * o.z));
    taps.weight[c] = w3.x * w3.y * w3.z;
  }
}

float sampleScalar(FloatRef field, BasisTaps taps) {
  float s = 0.0;
  for (int c = 0; c < taps.count; ++c)
    if (taps.slot[c] != VS_INVALID) s += taps.weight[c] * field.v[taps.slot[c]];
  return s;
}

vec3 sampleRGB(FloatRef field, BasisTaps taps, uint base) {
  vec3 s = vec3(0.0);
  for (int c = 0; c < taps.count; ++c) {
    uint slot = taps.slot[c];
    if (slot != VS_INVALID) {
      uint i = base + slot * 3u;
      s += taps.weight[c] * vec3(field.v[i], field.v[i + 1u], field.v[i + 2u]);
    }
  }
  return s;
}

// ---- Half storage (VS_HALF_* in gpu_layout.h; engine/operators/storage_precision.hpp).
// A half field is uint words holding two IEEE halves each: element i sits in bits
// 16*(i&1) of word i/2, so unpackHalf2x16(word)[i&1] widens it (exactly). An RGB
// voxel (3 halves) spans two words, read as one 4-half window: 2 loads per tap where
// fp32 needs 3; a scalar field needs 1 load per tap either way, but half the bytes.
float loadHalf(UintRef field, uint i) {
  vec2 h = unpackHalf2x16(field.v[i >> 1]);
  return (i & 1u) == 0u ? h.x : h.y;
}

vec3 loadHalf3(UintRef field, uint i) {
  uint w = i >> 1;
  vec4 h = vec4(unpackHalf2x16(field.v[w]), unpackHalf2x16(field.v[w + 1u]));
  return (i & 1u) == 0u ? h.xyz : h.yzw;
}

// The fp32 field loads and their half twins, chosen by `packedHalf` (a specialization
// constant at every call site, so the unused branch compiles away).
float sampleScalar(uint64_t field, BasisTaps taps, bool packedHalf) {
  if (!packedHalf) return sampleScalar(FloatRef(field), taps);
  UintRef h = UintRef(field);
  float s = 0.0;
  for (int c = 0; c < taps.count; ++c)
    if (taps.slot[c] != VS_INVALID) s += taps.weight[c] * loadHalf(h, taps.slot[c]);
  return s;
}

vec3 sampleRGB(uint64_t field, BasisTaps taps, uint base, bool packedHalf) {
  if (!packedHalf) return sampleRGB(FloatRef(field), taps, base);
  UintRef h = UintRef(field);
  vec3 s = vec3(0.0);
  for (int c = 0; c < taps.count; ++c) {
    uint slot = taps.slot[c];
    if (slot != VS_INVALID) s += taps.weight[c] * loadHalf3(h, base + slot * 3u);
  }
  return s;
}

// 64-bit loads of 32-bit fields (the fast march's load path). On lavapipe
// (llvmpipe, Mesa 22.3: emit_load_global in lp_bld_nir_soa.c) a load whose
// address differs per lane is a loop over the SIMD lanes PER COMPONENT (mask
// test, scalar load, insert), so a sample's cost is about its count of scalar
// loads; one uint64_t load fetches two floats for the price of one. Results are
// bit-identical to sampleScalar/sampleRGB (same products, same order).
layout(buffer_reference, std430, buffer_reference_align = 8) readonly buffer U64Ref { uint64_t v[]; };

// Floats i, i+1, i+2 of an array of floats that starts 8-byte aligned, with two
// 64-bit loads (the pair holding i and the next): both stay inside the array
// when its length is even (every RGB field here: slotCount is a multiple of 512).
vec3 loadRGB64(U64Ref field, uint i) {
  uint e = i >> 1u;
  uvec2 a = unpackUint2x32(field.v[e]);
  uvec2 b = unpackUint2x32(field.v[e + 1u]);
  return uintBitsToFloat((i & 1u) != 0u ? uvec3(a.y, b.x, b.y) : uvec3(a.x, a.y, b.x));
}

// sampleRGB through loadRGB64: 2 loads per tap instead of 3. The loop bound is a
// constant (the tap count a guard) so that the compiler unrolls it and the tap
// arrays stay in registers: indexing them with a run-time index is, on llvmpipe,
// another per-lane loop.
vec3 sampleRGB64(U64Ref field, BasisTaps taps, uint base) {
  vec3 s = vec3(0.0);
  for (int c = 0; c < 8; ++c) {
    uint slot = taps.slot[c];
    if (c < taps.count && slot != VS_INVALID) s += taps.weight[c] * loadRGB64(field, base + slot * 3u);
  }
  return s;
}

// float -> half bits, round to nearest even, saturating at +-65504, NaN -> NaN: the
// integer steps of halfBits() in storage_precision.cpp, so host and device round
// alike (packHalf2x16's rounding mode is left to the implementation).
uint halfBits(float x) {
  uint f = floatBitsToUint(x);
  uint sgn = (f >> 16) & 0x8000u;
  uint a = f & 0x7FFFFFFFu;
  if (a > 0x7F800000u) return sgn | 0x7E00u;
  if (a >= 0x477FE000u) return sgn | 0x7BFFu;
  if (a >= 0x38800000u) {
    uint h = (a - 0x38000000u) >> 13;
    uint rest = a & 0x1FFFu;
    if (rest > 0x1000u || (rest == 0x1000u && (h & 1u) != 0u)) ++h;
    return sgn | h;
  }
  uint shift = 126u - (a >> 23);
  if (shift > 24u) return sgn;
  uint m = (a & 0x7FFFFFu) | 0x800000u;
  uint q = m >> shift;
  uint rest = m & ((1u << shift) - 1u), halfway = 1u << (shift - 1u);
  if (rest > halfway || (rest == halfway && (q & 1u) != 0u)) ++q;
  return sgn | q;
}

// (sigma_t, Lscat.rgb) at p from the packed per-slot vec4 copy of both fields
// (DeviceScene::sigmaLscat): 2 loads per tap instead of 1 + 3.
vec4 sampleSigmaLscat64(U64Ref packed, BasisTaps taps) {
  vec4 s = vec4(0.0);
  for (int c = 0; c < 8; ++c) {  // constant bound: see sampleRGB64
    uint slot = taps.slot[c];
    if (c < taps.count && slot != VS_INVALID) {
      uvec2 a = unpackUint2x32(packed.v[slot * 2u]);
      uvec2 b = unpackUint2x32(packed.v[slot * 2u + 1u]);
      s += taps.weight[c] * uintBitsToFloat(uvec4(a, b));
    }
  }
  return s;
}

#ifdef VS_TEXEL_FIELDS
// Texel twins of sampleScalar, sampleRGB64 and sampleSigmaLscat64: the same
// products summed in the same order, so bit-identical results. Constant loop
// bounds as in sampleRGB64.
float sampleScalarTexels(samplerBuffer field, BasisTaps taps) {
  float s = 0.0;
  for (int c = 0; c < 8; ++c) {
    uint slot = taps.slot[c];
    if (c < taps.count && slot != VS_INVALID) s += taps.weight[c] * texelFetch(field, int(slot)).x;
  }
  return s;
}

vec3 sampleRGBTexels(samplerBuffer field, BasisTaps taps) {
  vec3 s = vec3(0.0);
  for (int c = 0; c < 8; ++c) {
    uint slot = taps.slot[c];
    if (c < taps.count && slot != VS_INVALID) s += taps.weight[c] * texelFetch(field, int(slot)).rgb;
  }
  return s;
}

vec4 sampleSigmaLscatTexels(BasisTaps taps) {
  vec4 s = vec4(0.0);
  for (int c = 0; c < 8; ++c) {
    uint slot = taps.slot[c];
    if (c < taps.count && slot != VS_INVALID) s += taps.weight[c] * texelFetch(sigmaLscatTexels, int(slot));
  }
  return s;
}
#endif

// sigma_t at the taps, as the shader variant reads it: packed halves, texel
// fetches (texel variants, fp32) or buffer loads (fp32).
float sampleSigma(uint64_t sigmaT, BasisTaps taps, bool packedHalf) {
#ifdef VS_TEXEL_FIELDS
  if (!packedHalf) return sampleScalarTexels(sigmaTexels, taps);
#endif
  return sampleScalar(sigmaT, taps, packedHalf);
}

// The packed (sigma_t, Lscat.rgb) at the taps (fp32 fields only): texel fetches
// in the texel variants, 64-bit loads of `packed` otherwise.
vec4 sampleSigmaLscat(uint64_t packed, BasisTaps taps) {
#ifdef VS_TEXEL_FIELDS
  return sampleSigmaLscatTexels(taps);
#else
  return sampleSigmaLscat64(U64Ref(packed), taps);
#endif
}

// Support of the basis functions of voxels 0..dims-1 along each axis:
// [basisLo, dims + basisHi]. Box samples then land on voxel centres for
// axis-aligned rays instead of on the box boundaries.
float basisLo(int basis) { return basis == VS_BASIS_BOX ? -0.5 : -1.0; }
float basisHi(int basis) { return basis == VS_BASIS_BOX ? -0.5 : 0.0; }

// Slab test of a ray against the axis-aligned box [lo, hi]; returns (tNear, tFar).
vec2 intersectBox(vec3 origin, vec3 dir, vec3 lo, vec3 hi) {
  vec3 inv = 1.0 / dir;
  vec3 t0 = (lo - origin) * inv;
  vec3 t1 = (hi - origin) * inv;
  vec3 tmin = min(t0, t1), tmax = max(t0, t1);
  return vec2(max(max(tmin.x, tmin.y), tmin.z), min(min(tmax.x, tmax.y), tmax.z));
}

// The camera ray through the centre of pixel px of a view, in grid index space:
// pinhole camera looking down -Z, +Y up, row 0 at the top. ray_march.comp and
// adjoint_gather.comp both build their rays here, so the gather's samples are the
// march's, float for float.
struct CameraRay {
  vec3 dirCam;      // camera space, z = -1
  vec3 origin;      // index space
  vec3 dir;         // index space, |dir| = indexPerT
  float worldPerT;  // world length per unit of t (camera-to-world is rigid, checked on the host)
  float indexPerT;
};

CameraRay cameraRay(MarchParams P, uvec2 px) {
  CameraRay r;
  vec2 ndc = vec2((float(px.x) + 0.5) / float(P.width) * 2.0 - 1.0,
                  1.0 - (float(px.y) + 0.5) / float(P.height) * 2.0);
  r.dirCam = vec3(ndc.x * P.tanHalfFovY * P.aspect, ndc.y * P.tanHalfFovY, -1.0);
  mat3x4 M = mat3x4(P.indexFromCamera[0], P.indexFromCamera[1], P.indexFromCamera[2]);
  r.origin = vec3(M[0].w, M[1].w, M[2].w);
  r.dir = vec3(dot(M[0].xyz, r.dirCam), dot(M[1].xyz, r.dirCam), dot(M[2].xyz, r.dirCam));
  r.worldPerT = length(r.dirCam);
  r.indexPerT = length(r.dir);
  return r;
}

// Environment map lookup, lat-long, map frame: Z up, image centre = +X,
// s = 0.5 - atan(y, x) / 2pi, t = acos(z) / pi; bilinear between texel centres,
// wrapping in s and clamping in t.
vec3 envLookup(Vec4Ref env, uint w, uint h, vec3 d) {
  d = normalize(d);
  float s = 0.5 - atan(d.y, d.x) * (0.5 / 3.14159265358979);
  float t = acos(clamp(d.z, -1.0, 1.0)) * (1.0 / 3.14159265358979);
  float x = s * float(w) - 0.5;
  float y = t * float(h) - 0.5;
  float fx = floor(x), fy = floor(y);
  float ax = x - fx, ay = y - fy;
  int x0 = int(fx), y0 = int(fy);
  int iw = int(w), ih = int(h);
  int xa = ((x0 % iw) + iw) % iw, xb = (xa + 1) % iw;
  int ya = clamp(y0, 0, ih - 1), yb = clamp(y0 + 1, 0, ih - 1);
  vec3 c00 = env.v[ya * iw + xa].rgb, c10 = env.v[ya * iw + xb].rgb;
  vec3 c01 = env.v[yb * iw + xa].rgb, c11 = env.v[yb * iw + xb].rgb;
  return mix(mix(c00, c10, ax), mix(c01, c11, ax), ay);
}

// Linear thread index of a 1-D workload dispatched as a 2-D grid of workgroups
// (maxComputeWorkGroupCount[0] may be as small as 65535; see vk/kernel.hpp).
uint linearInvocation() {
  return gl_GlobalInvocationID.x + gl_NumWorkGroups.x * gl_WorkGroupSize.x * gl_GlobalInvocationID.y;
}

// 1 - exp(-x) without the cancellation of the direct form for small x (a ray
// step's opacity is often ~1e-3, where the direct form loses 4 digits in float).
float oneMinusExpNeg(float x) {
  if (x < 0.03) return x * (1.0 - x * (0.5 - x * (1.0 / 6.0 - x * (1.0 / 24.0 - x * (1.0 / 120.0)))));
  return 1.0 - exp(-x);
}

// 4pi times the Henyey-Greenstein phase (engine/scene/phase.hpp, the double twin).
float hgOverIsotropic(float g, float cosTheta) {
  float d = 1.0 + g * g - 2.0 * g * cosTheta;
  return (1.0 - g * g) / (d * sqrt(d));
}
