// Compile-time checks that the C++ view of gpu_layout.h matches GLSL std430.
#include <volstyle/gpu_layout.h>

#include <cstddef>

namespace volstyle::gpu {
static_assert(sizeof(vec4) == 16 && sizeof(ivec4) == 16);
static_assert(offsetof(MarchParams, indexFromCamera) == 96, "12 addresses precede the matrices");
static_assert(offsetof(MarchParams, envFromCamera) == 144);
static_assert(offsetof(MarchParams, constantBackground) == 192);
static_assert(offsetof(MarchParams, gridDims) == 208);
static_assert(offsetof(MarchParams, width) == 240);
static_assert(offsetof(MarchParams, tanHalfFovY) == 256);
static_assert(offsetof(MarchParams, envWidth) == 272);
static_assert(sizeof(MarchParams) == 288 && sizeof(MarchParams) == VS_MARCH_PARAMS_BYTES,
              "std430 size of MarchParams (16-byte aligned)");
static_assert(sizeof(MarchPush) == 8);
static_assert(offsetof(SampleWeightsPush, countOnly) == 24 && sizeof(SampleWeightsPush) == 32);
static_assert(offsetof(GatherPush, cellCount) == 24 && sizeof(GatherPush) == 40);
static_assert(offsetof(CorrectionBlocksPush, gridDims) == 32 && sizeof(CorrectionBlocksPush) == 64);
static_assert(offsetof(RefractionParams, worldFromIndex) == 16 && offsetof(RefractionParams, maxSteps) == 160);
static_assert(sizeof(RefractionParams) == 176);
static_assert(offsetof(InscatterParams, gridDims) == 48);
static_assert(offsetof(InscatterParams, lightCount) == 80);
static_assert(offsetof(InscatterParams, viewers) == 96 && offsetof(InscatterParams, worldFromIndex) == 112);
static_assert(offsetof(InscatterParams, source) == 160 && offsetof(InscatterParams, momentOut) == 176);
static_assert(sizeof(InscatterParams) == 192);
static_assert(sizeof(LightSample) == 32);
static_assert(sizeof(InscatterPush) == 32);
static_assert(offsetof(VectorOpPush, alpha) == 40 && sizeof(VectorOpPush) == 56);
static_assert(offsetof(PackHalfPush, count) == 16 && sizeof(PackHalfPush) == 24);
static_assert(offsetof(ReducePush, count) == 40 && sizeof(ReducePush) == 48);
static_assert(offsetof(LaplacianPush, gridDims) == 32 && offsetof(LaplacianPush, slotCount) == 64);
static_assert(sizeof(LaplacianPush) == 80);
}  // namespace volstyle::gpu
