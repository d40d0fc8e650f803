// Setting up curved rays for a scene: the geometry the CPU twin traces with
// (refraction.hpp) and the parameter block the device reads (refraction.glsl).
#pragma once

#include "operators/march_settings.hpp"
#include "operators/refraction.hpp"
#include "scene/lighting.hpp"
#include "volume/medium.hpp"

#include <volstyle/gpu_layout.h>

#include <optional>

namespace volstyle {

// The medium's refraction, or nullopt when it has no refractive-index field
// (straight rays, the default path). Throws SettingError for traversal "exact"
// (a straight cell walk) and for a field that does not cover the grid box.
// The geometry points into `medium`, which must outlive it.
std::optional<RefractionGeometry> refractionGeometry(const Medium& medium, const MarchSettings& settings);
// The same for a grid and a field (null: the geometry only, for the device's parameters).
RefractionGeometry refractionGeometry(const SparseGrid& grid, const MarchSettings& settings,
                                      const RefractiveIndexField* field);

// The device's parameter block; `indexAddress` is the buffer of the dense field.
gpu::RefractionParams refractionParams(const RefractionGeometry& g, const EnvironmentMap& env, uint64_t indexAddress);

}  // namespace volstyle
