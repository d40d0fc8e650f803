// How the CPU twin cuts a ray into samples: the double-precision twin of
// shaders/include/volstyle/traversal.glsl (same rules, same order of samples).
//
// A ray segment [t0, t1] (ray parameter t, index-space direction d) becomes a
// sequence of samples (t, dt): the sample's position is o + d t and it stands for
// a piece of length dt of the ray parameter. The march body (T_j alpha_j
// weights, see shaders/ray_march.comp) is the same for every traversal; only
// where the samples sit and how long their pieces are differs:
//  - March: n = ceil(length / stepIndex) equal pieces, midpoint samples.
//  - Exact: Amanatides-Woo over the cells of the basis. Box: cells are voxels
//    [k - 0.5, k + 0.5), one midpoint sample per voxel segment; with a
//    piecewise-constant field T_i alpha_i = T_i (1 - exp(-sigma_i l_i)) is the exact
//    segment integral, so W is exact. Trilinear: cells are [k, k + 1) between voxel
//    centres; each cell segment is split into ceil(length / stepIndex) parts, each
//    with the two Gauss-Legendre nodes (weight 1/2 each). The trilinear field is a
//    cubic along the ray inside a cell, so the optical depth of every part, and T
//    at its ends, is exact; the emission/in-scatter integral inside a part is a
//    2-node product rule whose error falls as the parts shrink.
#pragma once

#include "operators/march_settings.hpp"

#include <glm/glm.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>

namespace volstyle {

// Slab test of a ray against the axis-aligned box [lo, hi]: (tNear, tFar); the
// same formulation as intersectBox in common.glsl.
inline std::pair<double, double> intersectBox(glm::dvec3 o, glm::dvec3 d, glm::dvec3 lo, glm::dvec3 hi) {
  double t0 = -std::numeric_limits<double>::infinity(), t1 = std::numeric_limits<double>::infinity();
  for (int a = 0; a < 3; ++a) {
    double inv = 1.0 / d[a];
    double ta = (lo[a] - o[a]) * inv, tb = (hi[a] - o[a]) * inv;
    t0 = std::max(t0, std::min(ta, tb));
    t1 = std::min(t1, std::max(ta, tb));
  }
  return {t0, t1};
}

// Support of the basis functions of voxels 0..dims-1 in index space (the same as
// basisLo/basisHi in common.glsl): where a ray's samples start and end.
inline std::pair<glm::dvec3, glm::dvec3> basisSupport(Basis b, glm::ivec3 dims) {
  double lo = b == Basis::Box ? -0.5 : -1.0, hi = b == Basis::Box ? -0.5 : 0.0;
  return {glm::dvec3(lo), glm::dvec3(dims) + hi};
}

// Gauss-Legendre nodes on [0, 1] (2 points, weight 1/2 each): exact for cubics.
inline constexpr double kGaussNode0 = 0.21132486540518711775;  // 1/2 - 1/(2 sqrt 3)
inline constexpr double kGaussNode1 = 0.78867513459481288225;  // 1/2 + 1/(2 sqrt 3)

// Calls visit(t, dt) for every sample of the ray o + d t, t in [t0, t1].
// indexPerT = |d| (index-space length per unit of t).
template <class Visit>
void forEachSample(const MarchSettings& s, glm::dvec3 o, glm::dvec3 d, double t0, double t1, double indexPerT,
                   Visit&& visit) {
  if (!(t1 > t0)) return;
  const double stepIndex = s.stepIndex();
  if (s.traversal == Traversal::March) {
    int n = std::max(1, int(std::ceil((t1 - t0) * indexPerT / stepIndex)));
    double dt = (t1 - t0) / n;
    for (int j = 0; j < n; ++j) visit(t0 + (j + 0.5) * dt, dt);
    return;
  }
  // Cell lattice at integers after the shift (box voxels end at half-integers).
  const double shift = s.basis == Basis::Box ? 0.5 : 0.0;
  const glm::dvec3 os = o + shift;
  const glm::dvec3 p = os + d * t0;
  glm::ivec3 bound(0), step(0);
  glm::dvec3 invD(0.0);
  for (int a = 0; a < 3; ++a) {
    if (d[a] > 0) {
      step[a] = 1;
      bound[a] = int(std::floor(p[a])) + 1;
    } else if (d[a] < 0) {
      step[a] = -1;
      bound[a] = int(std::ceil(p[a])) - 1;
    }
    if (step[a] != 0) invD[a] = 1.0 / d[a];
  }
  const double inf = std::numeric_limits<double>::infinity();
  auto crossing = [&](int a) { return step[a] == 0 ? inf : (double(bound[a]) - os[a]) * invD[a]; };
  double t = t0;
  while (t < t1) {
    double c[3] = {crossing(0), crossing(1), crossing(2)};
    int a = (c[0] <= c[1] && c[0] <= c[2]) ? 0 : (c[1] <= c[2] ? 1 : 2);
    double tn = std::min(c[a], t1);
    bound[a] += step[a];
    // A crossing at or before t is a lattice point the start position rounded
    // onto: no segment, just the next boundary on that axis.
    if (!(tn > t)) continue;
    if (s.basis == Basis::Box) {
      visit(0.5 * (t + tn), tn - t);
    } else {
      int parts = std::max(1, int(std::ceil((tn - t) * indexPerT / stepIndex)));
      double h = (tn - t) / parts;
      for (int k = 0; k < parts; ++k) {
        visit(t + (k + kGaussNode0) * h, 0.5 * h);
        visit(t + (k + kGaussNode1) * h, 0.5 * h);
      }
    }
    t = tn;
  }
}

}  // namespace volstyle
