// The optional refractive-index field n(x) of a medium (issue 7 item 4): one
// float per voxel of the grid's whole box, DENSE, in grid space (voxel centres at
// integers, x fastest), because n matters along the whole curved path of a ray,
// also where the sparse grid stores no brick (a glass sphere need not hold any
// extinction). Cost: 4 bytes per voxel of the box.
//
// Between voxel centres n is the trilinear interpolant of the voxel values;
// beyond the outermost centres it is clamped to the boundary value (constant
// along the clamped axis). The gradient is the ANALYTIC gradient of that
// interpolant (zero along a clamped axis), not a finite difference: exact for a
// linear field, and one set of 8 reads gives both n and ∇n.
#pragma once

#include <glm/glm.hpp>

#include <vector>

namespace volstyle {

struct RefractiveIndexField {
  glm::ivec3 dims{0};        // = the grid's dims (voxels); all zero when the medium has no field
  std::vector<float> values;  // values[x + dims.x * (y + dims.y * z)], every one finite and > 0

  bool empty() const { return values.empty(); }
  float at(glm::ivec3 v) const { return values[size_t(v.x) + size_t(dims.x) * (size_t(v.y) + size_t(dims.y) * v.z)]; }
  float& at(glm::ivec3 v) { return values[size_t(v.x) + size_t(dims.x) * (size_t(v.y) + size_t(dims.y) * v.z)]; }

  // n and ∇n (grid units) at grid-space point p, in double: the CPU twin of
  // refractIndexAndGradient in shaders/include/volstyle/refraction.glsl.
  double sample(glm::dvec3 p, glm::dvec3& gradient) const;
};

// A field of `dims` filled with n(p) evaluated at every voxel centre (tests, generators).
template <class F>
RefractiveIndexField refractiveIndexFrom(glm::ivec3 dims, F&& n) {
  RefractiveIndexField f;
  f.dims = dims;
  f.values.resize(size_t(dims.x) * dims.y * dims.z);
  for (int z = 0; z < dims.z; ++z)
    for (int y = 0; y < dims.y; ++y)
      for (int x = 0; x < dims.x; ++x) f.at({x, y, z}) = float(n(glm::dvec3(x, y, z)));
  return f;
}

}  // namespace volstyle
