// Layouts shared by GLSL and C++: push constants, parameter blocks read through
// buffer device addresses, specialization-constant ids and mode enums.
// Every struct is std430 on the GLSL side; the C++ side static_asserts sizes and
// offsets in engine/vk/gpu_layout_checks.cpp, so a change here that breaks one side
// fails the build.
//
// Why buffer device addresses and not descriptor bindings: lavapipe limits one
// storage-buffer binding to 128 MiB (maxStorageBufferRange) and offers no
// non-uniform descriptor indexing, while a buffer itself may be up to 2 GiB.
// Addresses are not subject to maxStorageBufferRange, so a volume larger than one
// binding needs no special path at all.
#ifndef VOLSTYLE_GPU_LAYOUT_H
#define VOLSTYLE_GPU_LAYOUT_H

#ifdef __cplusplus
#include <cstdint>
namespace volstyle::gpu {
using uint = uint32_t;
using DeviceAddress = uint64_t;
struct vec4 { float x, y, z, w; };
struct ivec4 { int32_t x, y, z, w; };
#define VS_ADDR DeviceAddress
#else
#define VS_ADDR uint64_t
#endif

// Sparse grid: the index-space box [0, gridDims) is split into bricks of 8^3
// voxels; brickTable[bx + by*brickDims.x + bz*brickDims.x*brickDims.y] holds the
// brick's storage index or VS_INVALID. A voxel's storage "slot" is
// brick*512 + (x + 8y + 64z); a field with C components stores slot*C + c.
#define VS_BRICK_SHIFT 3
#define VS_BRICK_SIZE 8
#define VS_BRICK_VOXELS 512
#define VS_INVALID 0xFFFFFFFFu

// Occupancy grid for the fast march's empty-space skipping: one uint of VS_OCC_*
// bits per block of 4^3 voxels (dims = gridDims / 4, x fastest). A clear bit
// promises that every voxel in the block's box grown by one voxel on each side,
// [4b - 1, 4b + 5), is unstored (VS_OCC_STORED) or has sigma_t == 0
// (VS_OCC_EXTINCTION). Every basis tap of a sample inside the block lies in that
// range (trilinear: floor(p) + {0,1}; box: floor(p + 0.5)) with a voxel to spare
// for rounding, so the sample contributes exactly nothing and the fast march may
// jump over the block without changing W or Wᵀ.
#define VS_OCC_SHIFT 2
#define VS_OCC_SIZE 4
#define VS_OCC_STORED 1u      // some voxel in range is stored
#define VS_OCC_EXTINCTION 2u  // some stored voxel in range has sigma_t != 0

// Specialization constants of ray_march.comp
#define VS_SC_MODE 0
#define VS_SC_BASIS 1
#define VS_SC_FAST 2  // 1: empty-space skipping, aggregated Wᵀ atomics; 0: the naive reference path
#define VS_SC_TRAVERSAL 3  // VS_TRAVERSAL_*: how rays are cut into samples (traversal.glsl)

#define VS_SC_PRECISION 4  // VS_HALF_* bits: which fields are stored as packed halves (ray_march, inscatter)
#define VS_SC_REFRACT 5  // 1: camera rays bend in the refractive-index field (refraction.glsl); 0: straight
#define VS_SC_WIDE_LOADS 6  // fast path, fp32 fields only: 1 = 64-bit field loads (sampleRGB64, sampleSigmaLscat64); 0 = 32-bit

// Texel-buffer bindings of the ray_march_*_texels and inscatter_texels shaders
// (set 0, push descriptors; engine/operators/texel_views.hpp).
// Each views one buffer of the scene or one block of the unknowns, indexed by slot
// (the brick table and occupancy by their own index); an unused binding holds a
// placeholder view.
#define VS_TEXEL_BRICKS 0       // R32_UINT: brick table
#define VS_TEXEL_OCCUPANCY 1    // R32_UINT: occupancy bits of the 4^3 blocks
#define VS_TEXEL_SIGMA 2        // R32_SFLOAT: sigma_t
#define VS_TEXEL_SIGMA_LSCAT 3  // R32G32B32A32_SFLOAT: (sigma_t, Lscat.rgb), the packed copy
#define VS_TEXEL_UNKNOWN0 4     // R32G32B32_SFLOAT: x, block 0
#define VS_TEXEL_UNKNOWN1 5     // R32G32B32_SFLOAT: x, block 1 (albedo of JOINT)
#define VS_TEXEL_EMISSION 6     // R32G32B32_SFLOAT
#define VS_TEXEL_ALBEDO 7       // R32G32B32_SFLOAT
#define VS_TEXEL_LSCAT 8        // R32G32B32_SFLOAT
#define VS_TEXEL_BINDINGS 9
// adjoint_gather.comp: the VS_TEXEL_* bindings above, then these three.
#define VS_GATHER_PIXELS 9   // R32G32B32A32_SFLOAT: y
#define VS_GATHER_RAYS 10    // R32G32B32A32_UINT: per ray, VS_RAY_* (SampleWeightsPush)
#define VS_GATHER_WEIGHTS 11 // R32_SFLOAT: T_j alpha_j per sample
#define VS_GATHER_BINDINGS 12

// Storage precision per field group (engine/operators/storage_precision.hpp): a set
// bit means the field is stored as IEEE halves, two per 32-bit word (element i in
// bits 16*(i&1) of word i/2), read with unpackHalf2x16; every sum stays fp32.
#define VS_HALF_SIGMA_T 1u
#define VS_HALF_EMISSION 2u
#define VS_HALF_ALBEDO 4u
#define VS_HALF_LSCAT 8u
#define VS_HALF_UNKNOWN 16u  // x as the forward W reads it (a packed copy; Wᵀ writes fp32)

#define VS_TRAVERSAL_MARCH 0  // equal steps, midpoint samples
#define VS_TRAVERSAL_EXACT 1  // Amanatides-Woo over basis cells (exact for box)

// What the march computes (forward) or accumulates (adjoint).
#define VS_MODE_RENDER 0      // full single-scattering render (forward only)
#define VS_MODE_EMISSION 1    // unknown: emitted radiance Le (RGB)
#define VS_MODE_ALBEDO 2      // unknown: single-scattering albedo rho (RGB)
#define VS_MODE_JOINT 3       // unknowns: [Le ; rho] stacked, one march
#define VS_MODE_EXTINCTION 4  // unknown: sigma_t per channel; W x = optical depth

#define VS_BASIS_TRILINEAR 0  // triangle basis (trilinear interpolation of voxel centres)
#define VS_BASIS_BOX 1        // box basis (nearest voxel centre)

// Parameters of one camera view for ray_march.comp (read via the address in
// MarchPush). Matrices are 3x4 row-major, rows stored as vec4.
#define VS_MARCH_PARAMS_BYTES 288  // sizeof(MarchParams): its array stride (adjoint_gather.comp walks the views)
struct MarchParams {
  VS_ADDR brickTable;   // uint[]
  VS_ADDR occupancy;       // uint[] per 4^3 block: VS_OCC_* bits (fast path's empty-space skipping)
  VS_ADDR refraction;      // RefractionParams (refraction.glsl), 0 without an index field
  VS_ADDR sigmaLscat;      // vec4[slot] (sigma_t, Lscat.rgb): the fast march's packed copy (DeviceScene::sigmaLscat)
  VS_ADDR reserved1;       // keeps the matrices 16-byte aligned
  VS_ADDR sigmaT;       // float[slot]        extinction, world units^-1
  VS_ADDR lscat;        // float[slot*3]      in-scattered radiance (isotropic)
  VS_ADDR emission;     // float[slot*3]      Le (used by RENDER)
  VS_ADDR albedo;       // float[slot*3]      rho (used by RENDER)
  VS_ADDR unknown;      // float[slot*3 (+ slotCount*3 for JOINT)]: x (forward) or Wᵀy (adjoint)
  VS_ADDR pixels;       // vec4[pixel]: W x / render (forward) or y (adjoint)
  VS_ADDR envMap;       // vec4[envWidth*envHeight], lat-long, already scaled by intensity
  vec4 indexFromCamera[3];  // camera space (looks down -Z) -> grid index space
  vec4 envFromCamera[3];    // camera space -> environment-map frame (Z up, +X centre)
  vec4 constantBackground;  // radiance when envWidth == 0
  ivec4 gridDims;           // voxels (multiple of 8); w unused
  ivec4 brickDims;          // bricks; w unused
  uint width;               // pixels of this view
  uint height;
  uint pixelOffset;         // first pixel of this view in the residual vector
  uint slotCount;           // voxel slots (bricks*512): offset of the 2nd JOINT block / 3
  float tanHalfFovY;
  float aspect;             // width / height
  float stepIndex;          // ray-march step, index-space length
  float pad1;               // std430 padding to the next 16 bytes
  uint envWidth;
  uint envHeight;
  float minTransmittance;   // early termination threshold (0 = march to the end)
  uint pad0;
};

// Curved camera rays (refraction.glsl; CPU twin engine/operators/refraction.hpp):
// the scene-wide part, read via MarchParams::refraction.
// Wᵀ as a gather (adjoint_gather.comp, engine/operators/adjoint_gather.hpp):
// the per-sample weights T_j alpha_j of every camera ray are marched once per
// extinction field by the ray_march_sample_weights variant of ray_march.comp,
// then each occupied basis cell collects the samples of the rays through it.
// Per camera ray (uvec4 per pixel): the march's t0 and dt as float bits, its
// sample count n, and the index of its first weight (the host's prefix sum of n).
#define VS_RAY_T0 0
#define VS_RAY_DT 1
#define VS_RAY_SAMPLES 2
#define VS_RAY_FIRST 3

struct SampleWeightsPush {
  VS_ADDR params;   // MarchParams of the view
  VS_ADDR rays;     // uvec4[pixel] (VS_RAY_*): the count pass writes t0, dt, n; the weights pass reads the first index
  VS_ADDR weights;  // float[sum of n]: T_j alpha_j of sample j of each ray (0 where the march skips or stops)
  uint countOnly;   // 1: write t0, dt, n per ray; 0: write the weights
  uint pad0;
};

struct GatherPush {
  VS_ADDR params;   // MarchParams[viewCount], consecutive: y in pixels, Wᵀy accumulated into unknown
  VS_ADDR cameras;  // vec4[3 * viewCount]: rows of index space -> camera space per view (pixel footprints)
  VS_ADDR cells;    // ivec4[cellCount]: lower corner (trilinear) or voxel (box) of each cell, index space
  uint cellCount;
  uint viewCount;
  uint perViewInscatter;  // 1: each view's MarchParams.lscat is its own field (anisotropic phase)
  uint pad0;
};

// correction_blocks.comp: occupancy restricted to the 4^3 blocks whose samples
// touch a non-zero entry of x (mask must be zeroed first).
struct CorrectionBlocksPush {
  VS_ADDR x;            // float[blocks * slotCount * 3]
  VS_ADDR brickCoords;  // ivec4[brick]: brick origin in voxels
  VS_ADDR occupancy;    // uint[]: the scene's VS_OCC_* bits
  VS_ADDR mask;         // uint[]: out, occupancy's bits where a sample may see x != 0, else 0
  ivec4 gridDims;
  uint slotCount;
  uint blocks;          // 2 for JOINT
  uint pad0;
  uint pad1;
};

struct RefractionParams {
  VS_ADDR index;            // float[gridDims.x * gridDims.y * gridDims.z]: n at every voxel of the box, x fastest
  VS_ADDR pad0;
  vec4 worldFromIndex[3];   // A: grid index space -> world (linear part), rows
  vec4 indexFromWorld[3];   // A^-1, rows
  vec4 envFromWorld[3];     // world -> environment-map frame, rows: the background in the exit direction
  uint maxSteps;            // guard against trapped rays (refractionMaxSteps)
  uint pad1;
  uint pad2;
  uint pad3;
};

struct MarchPush {
  VS_ADDR params;  // MarchParams
};

// In-scatter precompute: one thread per voxel slot.
struct InscatterParams {
  VS_ADDR brickTable;
  VS_ADDR brickCoords;  // ivec4[brick]: brick origin in voxels
  VS_ADDR sigmaT;
  VS_ADDR lscatOut;     // float[slot*3]
  VS_ADDR lights;       // LightSample[lightCount]
  VS_ADDR occupancy;    // uint[] per 4^3 block (VS_OCC_*): the fast path skips blocks without extinction
  ivec4 gridDims;
  ivec4 brickDims;
  uint lightCount;
  uint slotCount;
  float stepIndex;
  float anisotropy;     // Henyey-Greenstein g; used only when the push's viewCount > 0
  VS_ADDR viewers;      // vec4[field]: each viewer's position in index space (view-dependent phase)
  uint fieldStride;     // floats between two viewers' fields in lscatOut (slotCount * 3)
  uint pad1;
  vec4 worldFromIndex[3];  // rows of the grid's linear part: the phase's angle is measured in world space
  VS_ADDR source;       // float[slot*3]: the radiance J the medium sends out (VS_INSCATTER_GATHER only)
  VS_ADDR anisotropyField;  // float[slot]: g per voxel (volume.anisotropy_grid); 0: `anisotropy` everywhere
  // float[3][slot*3]: per colour channel the incident light's first moment, sum
  // of radiance x unit direction toward the light (world), isotropic fields
  // only; 0: not written.
  VS_ADDR momentOut;
  VS_ADDR pad2;
};
// inscatter.comp's mode (specialization constant VS_SC_MODE):
#define VS_INSCATTER_LIGHTS 0  // Lscat from the light samples' transmittance
#define VS_INSCATTER_GATHER 1  // an order of scattering: along each direction, sum T_j alpha_j J(x_j)

// One direction of incident light, already in grid index space.
struct LightSample {
  vec4 dirIndex;  // xyz: direction toward the light in index space (any length);
                  // w: world length per unit of the ray parameter along dirIndex
  vec4 weight;    // rgb: radiance/pdf/N * phase (1/4pi) for env samples, irradiance/4pi for directional
};

// The light loop is split over several dispatches of at most kLightsPerDispatch
// lights each (see DeviceScene::computeInscatter): the first chunk writes Lscat,
// later chunks add to it.
struct InscatterPush {
  VS_ADDR params;
  uint firstLight;
  uint lightCount;
  uint accumulate;  // 0: write, 1: add to the existing value
  uint firstSlot;   // the dispatch covers slots firstSlot.. (one submission's share)
  uint firstView;   // view-dependent phase: the dispatch writes fields firstView .. firstView + viewCount
  uint viewCount;   // 0: isotropic, one field; else at most VS_INSCATTER_VIEWS views
};
#define VS_INSCATTER_VIEWS 8

// Elementwise vector ops (vector_ops.comp): one op per dispatch.
#define VS_VOP_AXPBY 0     // y = alpha*x + beta*y
#define VS_VOP_MUL 1       // y = x ⊙ y
#define VS_VOP_FILL 2      // y = alpha
#define VS_VOP_CLAMP 3     // y = clamp(y, lower, upper)
#define VS_VOP_FREE 4      // z = 0 where point x is held by a bound against gradient y, else 1
#define VS_VOP_INTERIOR 5  // y = 1 where lower < x < upper, else 0

struct VectorOpPush {
  VS_ADDR x;
  VS_ADDR y;
  VS_ADDR z;
  VS_ADDR lower;
  VS_ADDR upper;
  float alpha;
  float beta;
  uint count;
  uint op;
};

// fp32 -> packed halves (pack_half.comp): words[i] = halves (2i, 2i+1) of values,
// rounded to nearest even and saturated at +-65504 (halfBits in common.glsl).
struct PackHalfPush {
  VS_ADDR values;  // float[count]
  VS_ADDR words;   // uint[(count + 1) / 2]
  uint count;
  uint pad0;
};

// Partial reductions (vector_dot.comp): partials[group] = sum over its chunk.
#define VS_DOT_GROUP 256
#define VS_DOT_PER_THREAD 16
#define VS_RED_DOT 0       // sum a*b
#define VS_RED_MAXSTEP 1   // min over i of largest t keeping lower <= a + t b <= upper

struct ReducePush {
  VS_ADDR a;
  VS_ADDR b;
  VS_ADDR lower;
  VS_ADDR upper;
  VS_ADDR partials;
  uint count;
  uint op;
};

// Graph Laplacian over the sparse grid's 6-neighbourhood (laplacian.comp):
// y_i = sum_{j in N(i), j stored} (x_i - x_j), per component, per block.
struct LaplacianPush {
  VS_ADDR brickTable;
  VS_ADDR brickCoords;
  VS_ADDR x;
  VS_ADDR y;
  ivec4 gridDims;
  ivec4 brickDims;
  uint slotCount;
  uint components;  // floats per voxel per block (3 for RGB)
  uint blocks;      // 2 for JOINT
  uint pad0;
};

#ifdef __cplusplus
}  // namespace volstyle::gpu
#endif
#endif
