// The phase function: Henyey–Greenstein with asymmetry g (Blender's Principled
// Volume "Anisotropy", Arnold's and Karma's g): g > 0 scatters forward, 0 is
// isotropic. The in-scatter field folds the isotropic 1/(4pi) into each light
// sample's weight, so the anisotropic field multiplies it by hgOverIsotropic.
// shaders/include/volstyle/common.glsl has the same formula in float.
#pragma once

#include <glm/glm.hpp>

#include <cmath>
#include <vector>

namespace volstyle {

// 4pi p_HG(cos theta) = (1 - g²) / (1 + g² - 2 g cos theta)^(3/2); its mean over
// the sphere is 1. cos theta = dot(toward the light, the camera ray's direction):
// 1 when the camera looks through the voxel into the light.
inline double hgOverIsotropic(double g, double cosTheta) {
  const double d = 1.0 + g * g - 2.0 * g * cosTheta;
  return (1.0 - g * g) / (d * std::sqrt(d));
}

// The phase lobe of light scattered out of an incident field (one colour
// channel) known by its radiance and first moment (Σ radiance × unit direction
// toward the light): a Henyey-Greenstein lobe with the scattered light's exact
// first moment, mean cosine g |moment| / radiance along the moment (the phase's
// Funk-Hecke factor for band 1 is g). Returned as that mean-cosine vector;
// exact for one directional light, an approximation where the field spreads
// (docs/DESIGN.md "Multiple scattering").
inline glm::dvec3 orderLobe(double g, glm::dvec3 moment, double radiance) {
  if (!(radiance > 0.0) || g == 0.0) return glm::dvec3(0.0);
  const glm::dvec3 mu = g * moment / radiance;
  const double h = glm::length(mu), cap = std::abs(g);  // |moment| <= radiance, up to rounding
  return h > cap ? mu * (cap / h) : mu;
}

// What a lobe of mean-cosine vector mu sends toward a receiver seen along
// `direction` (unit, world: as the in-scatter kernel's towardLight · rayDir),
// relative to isotropic: 1 for a lobe of no length.
inline double lobeFactor(glm::dvec3 mu, glm::dvec3 direction) {
  const double h = glm::length(mu);
  return h > 1e-6 ? hgOverIsotropic(h, glm::dot(mu / h, direction)) : 1.0;
}

// A source sent through its lobes toward one direction: per slot and channel
// J × 4π p_HG(|μ|, μ̂ · towardLight), where towardLight (world, unit) points
// from the receiving voxel to the source, μ = `lobe` (planes R, G, B of 3 per
// slot). The orders' gather evaluates it per direction (DeviceScene::
// gatherScattered, CpuTwin::gatherScattered), so that each sample reads one
// interpolated source as an isotropic gather does.
template <class In, class Out>
void sendThroughLobes(const std::vector<In>& source, const std::vector<In>& lobe, glm::dvec3 towardLight,
                      std::vector<Out>& out) {
  const size_t n = source.size();
  out.resize(n);
  for (size_t i = 0; i < n; ++i) {
    const size_t p = (i % 3) * n + (i / 3) * 3;  // entry i = slot × 3 + channel: plane channel, the slot's 3
    out[i] = Out(double(source[i]) * lobeFactor(glm::dvec3(lobe[p], lobe[p + 1], lobe[p + 2]), towardLight));
  }
}

// Whether g is a usable asymmetry: finite and inside (-1, 1).
inline bool validAnisotropy(double g) { return std::isfinite(g) && g > -1.0 && g < 1.0; }

}  // namespace volstyle
