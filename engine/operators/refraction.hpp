// Curved camera rays through a medium with a refractive-index field (issue 7
// item 4; paper §5.1: "arbitrary integration curves c of known geometry ... the
// Euler forward scheme of [Ihrke et al. 2007]"). The double-precision twin of
// shaders/include/volstyle/refraction.glsl: same steps, same samples, same order.
//
// The ray equation d/ds (n dx/ds) = ∇n (s = world arc length) is integrated with
// the momentum v = n dx/ds as the state (Ihrke et al. 2007), forward Euler:
//   x_{i+1} = x_i + h u_i,  u_i = A⁻¹ v_i / n(x_i)   (x in grid space, A = worldFromGrid)
//   v_{i+1} = v_i + h A⁻ᵀ ∇n(x_i)                      (v in world space, ∇n in grid units)
// so any affine voxel-to-world map (non-uniform voxels too) bends rays as the
// world-space equation says. h is the straight march's step (the world length of
// one march step of this ray, ceil(length / stepIndex) steps over the straight
// span), so a constant n gives exactly the straight march's samples up to
// rounding. Each step is one sample at the midpoint of its chord, standing for
// the chord's world length |v| h / n (the quadrature of the straight march, on the
// polyline); the step that leaves the basis support is cut at the exit.
//
// Where rays bend, and where not:
//  - the ray is straight until it enters the support box of the basis and after
//    it leaves (n is clamped to its boundary value beyond the voxel centres: no
//    Snell refraction at the box faces; let n reach 1 on the border to model an
//    object in air);
//  - only camera rays bend; the in-scatter field's shadow rays stay straight (see
//    RefractionGeometry below and docs/DESIGN.md "Refraction");
//  - the background (environment) is looked up in the exit direction.
// The path depends on n only, not on the unknowns, so W stays linear and the
// adjoint marches the same path: Wᵀ is still W's exact transpose.
#pragma once

#include "volume/refractive_index.hpp"

#include <glm/glm.hpp>

#include <algorithm>
#include <cmath>

namespace volstyle {

// What a curved ray needs of the scene; the same for every ray.
struct RefractionGeometry {
  const RefractiveIndexField* field = nullptr;
  glm::dmat3 worldFromGrid{1.0};  // A (linear part)
  glm::dmat3 gridFromWorld{1.0};  // A⁻¹
  glm::dvec3 lo{0.0}, hi{0.0};    // basis support box, grid space (the march's box)
  int maxSteps = 0;               // guard against rays trapped by a waveguide-like field
};

// maxSteps for a support box: four box diagonals' worth of march steps. A ray
// still inside after that many steps stops there (its remaining samples are lost).
inline int refractionMaxSteps(glm::dvec3 lo, glm::dvec3 hi, double stepIndex) {
  return 16 + int(std::ceil(4.0 * glm::length(hi - lo) / stepIndex));
}

// Fraction s in [0, 1] of the chord x -> xe still inside [lo, hi] (x inside).
inline double chordInsideFraction(glm::dvec3 x, glm::dvec3 xe, glm::dvec3 lo, glm::dvec3 hi) {
  double s = 1.0;
  for (int a = 0; a < 3; ++a) {
    if (xe[a] > hi[a]) s = std::min(s, (hi[a] - x[a]) / (xe[a] - x[a]));
    if (xe[a] < lo[a]) s = std::min(s, (lo[a] - x[a]) / (xe[a] - x[a]));
  }
  return std::clamp(s, 0.0, 1.0);
}

struct RefractedExit {
  glm::dvec3 position{0.0};   // grid space, where the ray left (or stopped)
  glm::dvec3 directionWorld{0.0};  // unit
  int steps = 0;
  bool trapped = false;        // stopped by maxSteps
};

// Traces the curved ray entering at grid point x0 with world unit direction u0
// and step h (world length); visit(p, ds) per sample (p grid space, ds world
// length) returns false to stop the ray early (transmittance cut-off).
template <class Visit>
RefractedExit traceRefractedRay(const RefractionGeometry& g, glm::dvec3 x0, glm::dvec3 u0, double h, Visit&& visit) {
  glm::dvec3 x = x0, grad;
  glm::dvec3 v = g.field->sample(x, grad) * u0;
  RefractedExit out;
  for (; out.steps < g.maxSteps; ++out.steps) {
    const double n = g.field->sample(x, grad);
    const glm::dvec3 u = g.gridFromWorld * v / n;
    const glm::dvec3 xe = x + h * u;
    const double s = chordInsideFraction(x, xe, g.lo, g.hi);
    const double hs = h * s;
    bool go = true;
    if (hs > 0.0) go = visit(x + 0.5 * hs * u, hs * glm::length(v) / n);
    v += hs * (glm::transpose(g.gridFromWorld) * grad);
    x += hs * u;
    if (s < 1.0 || !go) break;
  }
  out.trapped = out.steps == g.maxSteps;
  out.position = x;
  out.directionWorld = glm::normalize(v);
  return out;
}

}  // namespace volstyle
