// Settings and enums shared by the device operators and their CPU twin.
#pragma once

#include "operators/storage_precision.hpp"

#include <volstyle/gpu_layout.h>

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

namespace volstyle {

// Which linear system W describes (DESIGN.md "The model").
enum class Linearisation {
  Emission = VS_MODE_EMISSION,      // unknown Le (RGB per voxel)
  Albedo = VS_MODE_ALBEDO,          // unknown rho (RGB per voxel)
  Joint = VS_MODE_JOINT,            // unknown [Le ; rho], two stacked RGB blocks
  Extinction = VS_MODE_EXTINCTION,  // unknown sigma_t per channel; W x = optical depth
};
const char* name(Linearisation l);
Linearisation parseLinearisation(const std::string& s);  // "emission", "albedo", "emission+albedo", "extinction"
inline int unknownBlocks(Linearisation l) { return l == Linearisation::Joint ? 2 : 1; }

enum class Basis { Trilinear = VS_BASIS_TRILINEAR, Box = VS_BASIS_BOX };
Basis parseBasis(const std::string& s);  // "trilinear" | "box"

// How a ray is cut into samples (engine/operators/traversal.hpp, shaders/include/volstyle/traversal.glsl).
//  March: n equal steps of at most stepIndex, one midpoint sample each.
//  Exact: Amanatides-Woo over the basis cells (box: voxels; trilinear: the cells
//    between 8 voxel centres). Box: one sample per voxel segment, exact for the
//    piecewise-constant field. Trilinear: each cell segment split into
//    ceil(length / stepIndex) parts with 2-point Gauss-Legendre nodes, so the
//    optical depth (a cubic along the ray) and hence T at every sub-segment end is
//    exact; only the radiance integral inside a part keeps a quadrature error.
enum class Traversal { March = VS_TRAVERSAL_MARCH, Exact = VS_TRAVERSAL_EXACT };
const char* name(Traversal t);
Traversal parseTraversal(const std::string& s);  // "march" | "exact"

struct MarchSettings {
  double stepsPerVoxel = 2.0;     // ray-march samples per voxel length (index space)
  Basis basis = Basis::Trilinear;
  Traversal traversal = Traversal::March;
  double minTransmittance = 0.0;  // stop a ray once T falls below (0 = never)
  // The reference path of ray_march.comp: every sample marched, one atomic add per
  // basis weight and channel in Wᵀ. Kept for the benchmark (speed-ups are measured
  // against it in the same run) and for tests; both paths compute the same W.
  bool naive = false;
  // fp32 or fp16 storage per field group (storage_precision.hpp). DeviceScene stores
  // its fields as these say; RayOperator and CpuTwin read them accordingly.
  StoragePrecision storage;
  // Fast path: 64-bit field loads (VS_SC_WIDE_LOADS; same values, fewer loads on
  // lavapipe). Off only to measure what the lever buys (volstyle_bench_kernels).
  bool wideLoads = true;
  // Fast path: fp32 fields and unknowns read through uniform texel buffers (the
  // *_texels shader variants, operators/texel_views.hpp; same values; on lavapipe
  // a texel fetch is one SIMD gather, a buffer load a loop over the lanes). Used
  // where TexelViews::available says the device and the scene allow it; off only
  // to measure what the lever buys (volstyle_bench_kernels' fastbuf path).
  bool texelLoads = true;
  // Fast path, march traversal, straight rays, emission/albedo/joint: Wᵀ as a
  // gather over basis cells (operators/adjoint_gather.hpp; the transpose of the
  // same W, summed in another order) instead of the march's atomic scatter. Off
  // only to measure what it buys (volstyle_bench_kernels' fastsct path).
  bool gatherAdjoint = true;
  // Ray-march samples per voxel of the shadow rays that build the in-scatter
  // field; 0 = the camera rays' stepsPerVoxel. The field is most of a job's
  // samples (slots x light directions x shadow samples) and only needs each
  // shadow ray's optical depth, so render.auto may march it coarser than the
  // camera rays when its own error estimate allows (auto_settings.hpp).
  double shadowStepsPerVoxel = 0.0;
  double stepIndex() const { return 1.0 / stepsPerVoxel; }
  // Shadow rays under exact traversal: the optical depth is integrated exactly
  // with one part per cell, so more parts would cost and change nothing (no
  // cell segment is longer than sqrt 3 < 2) and shadowStepsPerVoxel does not apply.
  double shadowStepIndex() const {
    if (traversal == Traversal::Exact) return std::max(2.0, stepIndex());
    return shadowStepsPerVoxel > 0 ? 1.0 / shadowStepsPerVoxel : stepIndex();
  }
};

// Specialisation constants of the ray-march shaders (ray_march.comp's variants and
// adjoint_gather.comp, which reads MODE, BASIS and PRECISION) in constant_id order
// (gpu_layout.h VS_SC_*). `mode`: VS_MODE_*; `readsHalfUnknown`: whether the
// shader reads fp16 unknowns (the forward W only: Wᵀ writes fp32 and the
// sample-weight passes read fp32 or nothing); `refracts`: curved camera rays.
std::vector<int32_t> marchSpecConstants(const MarchSettings& settings, int mode, bool readsHalfUnknown, bool refracts);

// Residual (pixel) vectors hold 4 floats per pixel: RGB and, for full renders,
// the transmittance; views are concatenated in order.
inline constexpr int kPixelComponents = 4;

}  // namespace volstyle
