#include "volume/refractive_index.hpp"

#include <algorithm>
#include <cmath>

namespace volstyle {

double RefractiveIndexField::sample(glm::dvec3 p, glm::dvec3& gradient) const {
  // Per axis: the cell [i0, i0 + 1] holding the clamped coordinate, the fraction
  // in it, and whether p lies inside the centres' range (else dn/dp = 0 there).
  glm::ivec3 i0;
  glm::dvec3 f, inside;
  for (int a = 0; a < 3; ++a) {
    const double hi = double(dims[a] - 1);
    const double q = std::clamp(p[a], 0.0, hi);
    i0[a] = std::min(int(std::floor(q)), dims[a] - 2);  // dims >= 8: a cell always exists
    f[a] = q - i0[a];
    inside[a] = (p[a] > 0.0 && p[a] < hi) ? 1.0 : 0.0;
  }
  double n = 0.0;
  glm::dvec3 g(0.0);
  for (int c = 0; c < 8; ++c) {
    const glm::ivec3 o(c & 1, (c >> 1) & 1, (c >> 2) & 1);
    const double v = at(i0 + o);
    const glm::dvec3 w(o.x ? f.x : 1 - f.x, o.y ? f.y : 1 - f.y, o.z ? f.z : 1 - f.z);
    const glm::dvec3 dw(o.x ? 1.0 : -1.0, o.y ? 1.0 : -1.0, o.z ? 1.0 : -1.0);
    n += w.x * w.y * w.z * v;
    g += v * glm::dvec3(dw.x * w.y * w.z, w.x * dw.y * w.z, w.x * w.y * dw.z);
  }
  gradient = g * inside;
  return n;
}

}  // namespace volstyle
