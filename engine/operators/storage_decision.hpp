// "Is 16-bit storage OK for this scene?" — decided per field group before any
// device work, from the fields' own statistics (storage_precision.hpp's rule).
// A field that fails keeps fp32 and the decision says why in plain words; volstyle
// never refuses a job over it (fp16 is a request for speed and memory, fp32 is
// always correct), so the safest behaviour is the fallback, field by field.
#pragma once

#include "operators/march_settings.hpp"
#include "operators/storage_precision.hpp"
#include "scene/lighting.hpp"
#include "volume/medium.hpp"

#include <string>
#include <vector>

namespace volstyle {

struct StorageDecision {
  StoragePrecision storage;            // what will be stored
  std::vector<std::string> fallbacks;  // one plain-words line per field group kept at fp32, with the reason
};

// What is known of the scene before the solve besides the medium: an upper bound
// on the in-scatter field (the sum of all light weights: T <= 1) and the largest
// painted target value (0: no targets, a render job).
struct StorageScene {
  double inscatterUpperBound = 0.0;
  double targetMax = 0.0;
  Linearisation unknowns = Linearisation::Joint;
  bool solves = true;  // false for a render job: no unknown vector to store
};

// Headroom the unknowns get over the painted targets: emission has to exceed the
// target radiance where the medium is thin (Le (1 - T) = L), so fp16 unknowns are
// refused when the targets come within this factor of 65504.
inline constexpr double kUnknownHeadroom = 16.0;

// The bound StorageScene::inscatterUpperBound wants: the brightest environment
// pixel plus every directional light's irradiance / 4π (T <= 1, phase <= 1/4π).
double inscatterUpperBound(const EnvironmentMap& env, const std::vector<DirectionalLight>& lights);

// `requested` fp32: all fp32, no fallbacks. fp16: every group that passes is fp16.
StorageDecision decideStoragePrecision(const Medium& medium, Precision requested, const StorageScene& scene);

}  // namespace volstyle
