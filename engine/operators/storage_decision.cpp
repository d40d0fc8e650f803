#include "operators/storage_decision.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>

namespace volstyle {

double inscatterUpperBound(const EnvironmentMap& env, const std::vector<DirectionalLight>& lights) {
  double envMax = 0.0;
  if (env.isConstant()) {
    const glm::vec3 c = env.constantRadiance();
    envMax = std::max({double(c.r), double(c.g), double(c.b)});
  } else {
    for (const auto& p : env.pixels()) envMax = std::max({envMax, double(p.r), double(p.g), double(p.b)});
  }
  double directional = 0.0;
  for (const auto& l : lights) directional += std::max({l.irradiance.x, l.irradiance.y, l.irradiance.z}) / (4.0 * M_PI);
  return envMax + directional;
}

namespace {
// Applies the rule to one field; on failure records why and keeps fp32.
void decide(Precision& group, const char* what, std::span<const float> values, std::vector<std::string>& fallbacks) {
  const HalfVerdict v = halfStorageVerdict(measureHalfStorage(values));
  if (v.ok) return;
  group = Precision::Fp32;
  fallbacks.push_back(fmt::format("fp16 storage refused for {}: {}; it is stored as fp32", what, v.reason));
}

// A bound the field may reach (not measurable before the device computes it).
void decideBound(Precision& group, const char* what, double bound, const std::string& why,
                 std::vector<std::string>& fallbacks) {
  if (bound <= kHalfMax) return;
  group = Precision::Fp32;
  fallbacks.push_back(fmt::format("fp16 storage refused for {}: {}, above 65504, the largest half; it is stored as fp32",
                                  what, why));
}
}  // namespace

StorageDecision decideStoragePrecision(const Medium& medium, Precision requested, const StorageScene& scene) {
  StorageDecision d;
  d.storage = StoragePrecision::uniform(requested);
  if (requested == Precision::Fp32) return d;
  StoragePrecision& s = d.storage;
  {
    const HalfVerdict v = halfStorageVerdict(measureExtinctionHalfStorage(medium));
    if (!v.ok) {
      s.sigmaT = Precision::Fp32;
      d.fallbacks.push_back(fmt::format("fp16 storage refused for sigma_t (extinction): {}; it is stored as fp32", v.reason));
    }
  }
  decide(s.emission, "emission", medium.emission.values, d.fallbacks);
  decide(s.albedo, "albedo", medium.albedo.values, d.fallbacks);
  decideBound(s.lscat, "the in-scatter field", scene.inscatterUpperBound,
              fmt::format("the lights add up to {:.4g}", scene.inscatterUpperBound), d.fallbacks);
  if (!scene.solves) return d;
  // The unknowns start from the medium's own field and move toward the targets.
  const size_t before = d.fallbacks.size();
  switch (scene.unknowns) {
    case Linearisation::Emission: decide(s.unknown, "the unknowns (emission)", medium.emission.values, d.fallbacks); break;
    case Linearisation::Albedo: decide(s.unknown, "the unknowns (albedo)", medium.albedo.values, d.fallbacks); break;
    case Linearisation::Joint:
      decide(s.unknown, "the unknowns (emission)", medium.emission.values, d.fallbacks);
      if (s.unknown == Precision::Fp16) decide(s.unknown, "the unknowns (albedo)", medium.albedo.values, d.fallbacks);
      break;
    case Linearisation::Extinction:
      // The unknowns start as sigma_t: they inherit its verdict.
      if (s.sigmaT == Precision::Fp32) {
        s.unknown = Precision::Fp32;
        d.fallbacks.push_back("fp16 storage refused for the unknowns (extinction): they start as sigma_t (above); they "
                              "are stored as fp32");
      }
      break;
  }
  if (d.fallbacks.size() == before && scene.unknowns != Linearisation::Albedo)
    decideBound(s.unknown, "the unknowns", scene.targetMax * kUnknownHeadroom,
                fmt::format("the painted targets reach {:.4g}, and the solve may need {:g} times that",
                            scene.targetMax, kUnknownHeadroom),
                d.fallbacks);
  return d;
}

}  // namespace volstyle
