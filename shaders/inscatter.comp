#version 460
#extension GL_GOOGLE_include_directive : require
// Single-scattering in-scatter field: for every stored voxel centre x,
// Lscat(x) = sum_l weight_l * Tr(x -> out of the grid, along omega_l), isotropic;
// with a Henyey-Greenstein phase (push viewCount > 0) one field per viewer v,
// each term times 4pi p_HG(dot(omega_l, direction from v to x)).
// The light samples (importance-sampled environment directions and directional
// lights, with the 1/4pi phase folded into their weights) come from the host, so
// the CPU twin (engine/operators/cpu_twin.cpp) integrates exactly the same set.
// GATHER mode (orders of scattering, engine/operators/multiple_scattering.hpp):
// the "lights" are directions over the sphere with weight 1/N, and each ray sums
// the radiance J the medium sends out along it, sum_j T_j alpha_j J(x_j), with
// the camera march's T_j = exp(-tau before j), alpha_j = 1 - exp(-sigma_j ds).
// With an anisotropic phase J depends on the direction it is sent in; the host
// then dispatches one direction at a time with J evaluated for it
// (DeviceScene::gatherScattered). Both modes can write the incident light's
// first moment per channel (momentOut: radiance x direction toward the light,
// one plane of vec3 per slot for R, G and B), from which the orders' lobes are
// made.
// Shadow rays use the camera march's traversal (volstyle/traversal.glsl: equal
// steps <= stepIndex with midpoint samples, or the exact cell walk), from the voxel
// centre to the exit of the basis support (see ray_march.comp).
#include "volstyle/common.glsl"  // inscatter_texels: VS_TEXEL_FIELDS (texel_views.hpp)
#include "volstyle/traversal.glsl"

layout(local_size_x = 64) in;
layout(constant_id = VS_SC_MODE) const int INSCATTER_MODE = VS_INSCATTER_LIGHTS;
const bool GATHER = INSCATTER_MODE == VS_INSCATTER_GATHER;
layout(constant_id = VS_SC_BASIS) const int BASIS = VS_BASIS_TRILINEAR;
layout(constant_id = VS_SC_FAST) const int FAST = 1;  // skip 4^3 blocks without extinction (exact: they add 0 to tau)
layout(constant_id = VS_SC_TRAVERSAL) const int TRAVERSAL = VS_TRAVERSAL_MARCH;
layout(constant_id = VS_SC_PRECISION) const uint PRECISION = 0u;  // VS_HALF_SIGMA_T: sigma_t stored as halves
const bool HALF_SIGMA = (PRECISION & VS_HALF_SIGMA_T) != 0u;
layout(buffer_reference, std430, buffer_reference_align = 16) readonly buffer InscatterParamsRef { InscatterParams p; };
layout(buffer_reference, std430, buffer_reference_align = 16) readonly buffer LightRef { LightSample v[]; };
layout(push_constant) uniform Push { InscatterPush pc; };

void main() {
  InscatterParams P = InscatterParamsRef(pc.params).p;
  uint slot = pc.firstSlot + linearInvocation();
  if (slot >= P.slotCount) return;
  uint brick = slot / VS_BRICK_VOXELS;
  uint local = slot % VS_BRICK_VOXELS;
  ivec3 v = IVec4Ref(P.brickCoords).v[brick].xyz +
            ivec3(local & 7u, (local >> 3) & 7u, local >> 6);
  vec3 x = vec3(v);
  UintRef brickTable = UintRef(P.brickTable);
  ivec3 gridDims = P.gridDims.xyz, brickDims = P.brickDims.xyz;
  LightRef lights = LightRef(P.lights);
  UintRef occupancy = UintRef(P.occupancy);
  ivec3 occDims = gridDims >> VS_OCC_SHIFT;

  // Per viewer (view-dependent phase): the unit world direction of its ray through x.
  const bool perView = pc.viewCount > 0u;
  const float g = P.anisotropyField != 0ul ? FloatRef(P.anisotropyField).v[slot] : P.anisotropy;
  mat3 worldFromIndex = transpose(mat3(P.worldFromIndex[0].xyz, P.worldFromIndex[1].xyz, P.worldFromIndex[2].xyz));
  vec3 rayDir[VS_INSCATTER_VIEWS];
  vec3 L[VS_INSCATTER_VIEWS];
  for (uint v = 0u; v < VS_INSCATTER_VIEWS; ++v) {
    L[v] = vec3(0.0);
    rayDir[v] = vec3(0.0, 0.0, 1.0);
    if (v < pc.viewCount)
      rayDir[v] = normalize(worldFromIndex * (x - Vec4Ref(P.viewers).v[pc.firstView + v].xyz));
  }
  vec3 moment[3] = vec3[3](vec3(0.0), vec3(0.0), vec3(0.0));  // isotropic fields: per channel, sum of lit x towardLight
  for (uint l = pc.firstLight; l < pc.firstLight + pc.lightCount; ++l) {
    LightSample ls = lights.v[l];
    vec3 dir = ls.dirIndex.xyz;
    float indexPerT = length(dir);
    vec2 span = intersectBox(x, dir, vec3(basisLo(BASIS)), vec3(gridDims) + basisHi(BASIS));
    float tau = 0.0;
    vec3 gathered = vec3(0.0);  // GATHER: sum_j T_j alpha_j J(x_j)
    vec3 towardLight = normalize(worldFromIndex * dir);
    if (span.y > 0.0) {
      SampleIter it = iterBegin(TRAVERSAL, BASIS, x, dir, 0.0, span.y, indexPerT, P.stepIndex);
      float tChecked = -1.0;
      float t, dt;
      while (iterNext(it, t, dt)) {
        float ds = dt * ls.dirIndex.w;
        vec3 p = x + dir * t;
        if (FAST != 0 && t >= tChecked) {
          // Same skipping rule as ray_march.comp: the block's taps all have sigma_t == 0.
          ivec3 b = ivec3(floor(p)) >> VS_OCC_SHIFT;
          vec3 lo = vec3(b * VS_OCC_SIZE);
          float tExit = intersectBox(x, dir, lo, lo + float(VS_OCC_SIZE)).y;
          if (!(tExit > t)) tExit = t;
          bool inGrid = all(greaterThanEqual(b, ivec3(0))) && all(lessThan(b, occDims));
          if (inGrid && (occupancyAt(occupancy, b.x + occDims.x * (b.y + occDims.y * b.z)) & VS_OCC_EXTINCTION) == 0u) {
            iterSkipTo(it, t, tExit);
            continue;
          }
          tChecked = tExit;
        }
        BasisTaps taps;
        if (FAST != 0) basisTapsFast(brickTable, gridDims, brickDims, p, BASIS, taps);
        else basisTaps(brickTable, gridDims, brickDims, p, BASIS, taps);
        float sigmaDs = sampleSigma(P.sigmaT, taps, HALF_SIGMA) * ds;
        if (GATHER && sigmaDs > 0.0) gathered += exp(-tau) * oneMinusExpNeg(sigmaDs) * sampleRGB(FloatRef(P.source), taps, 0u);
        tau += sigmaDs;
      }
    }
    vec3 lit = ls.weight.rgb * (GATHER ? gathered : vec3(exp(-tau)));
    if (!perView) {
      L[0] += lit;
      if (P.momentOut != 0ul)  // only the orders' transport asks for it: every job's in-scatter runs here
        for (uint c = 0u; c < 3u; ++c) moment[c] += lit[c] * towardLight;
      continue;
    }
    for (uint v = 0u; v < pc.viewCount; ++v) L[v] += lit * hgOverIsotropic(g, dot(towardLight, rayDir[v]));
  }
  FloatRef out3 = FloatRef(P.lscatOut);
  for (uint v = 0u; v < max(pc.viewCount, 1u); ++v) {
    uint i = (pc.firstView + v) * P.fieldStride + slot * 3u;
    vec3 sum = L[v];
    if (pc.accumulate != 0u) sum += vec3(out3.v[i], out3.v[i + 1u], out3.v[i + 2u]);
    out3.v[i] = sum.x;
    out3.v[i + 1u] = sum.y;
    out3.v[i + 2u] = sum.z;
  }
  if (!perView && P.momentOut != 0ul) {
    FloatRef m3 = FloatRef(P.momentOut);
    for (uint c = 0u; c < 3u; ++c) {
      uint i = c * P.fieldStride + slot * 3u;
      vec3 sum = moment[c];
      if (pc.accumulate != 0u) sum += vec3(m3.v[i], m3.v[i + 1u], m3.v[i + 2u]);
      m3.v[i] = sum.x;
      m3.v[i + 1u] = sum.y;
      m3.v[i + 2u] = sum.z;
    }
  }
}
