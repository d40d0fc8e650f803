#include "operators/refraction_setup.hpp"

#include "core/errors.hpp"

#include <fmt/format.h>

namespace volstyle {

namespace {
gpu::vec4 row(const glm::dmat3& m, int r) { return {float(m[0][r]), float(m[1][r]), float(m[2][r]), 0.0f}; }
}  // namespace

RefractionGeometry refractionGeometry(const SparseGrid& grid, const MarchSettings& settings,
                                      const RefractiveIndexField* field) {
  if (settings.traversal != Traversal::March)
    throw SettingError(fmt::format("render.traversal: refraction (a refractive-index grid) needs \"march\"; \"{}\" walks "
                                   "straight cells and cannot follow a curved ray",
                                   name(settings.traversal)));
  const glm::ivec3 dims = grid.dims();
  if (field && (field->dims != dims || field->values.size() != size_t(dims.x) * dims.y * dims.z))
    throw SettingError(fmt::format("refractive index field of {}x{}x{} voxels does not cover the grid box {}x{}x{}",
                                   field->dims.x, field->dims.y, field->dims.z, dims.x, dims.y, dims.z));
  RefractionGeometry g;
  g.field = field;
  g.worldFromGrid = glm::dmat3(grid.worldFromGrid());
  g.gridFromWorld = glm::inverse(g.worldFromGrid);
  const double lo = settings.basis == Basis::Box ? -0.5 : -1.0, hi = settings.basis == Basis::Box ? -0.5 : 0.0;
  g.lo = glm::dvec3(lo);
  g.hi = glm::dvec3(dims) + hi;
  g.maxSteps = refractionMaxSteps(g.lo, g.hi, settings.stepIndex());
  return g;
}

std::optional<RefractionGeometry> refractionGeometry(const Medium& medium, const MarchSettings& settings) {
  if (medium.refractiveIndex.empty()) return std::nullopt;
  return refractionGeometry(medium.grid, settings, &medium.refractiveIndex);
}

gpu::RefractionParams refractionParams(const RefractionGeometry& g, const EnvironmentMap& env, uint64_t indexAddress) {
  gpu::RefractionParams p{};
  p.index = indexAddress;
  for (int r = 0; r < 3; ++r) {
    p.worldFromIndex[r] = row(g.worldFromGrid, r);
    p.indexFromWorld[r] = row(g.gridFromWorld, r);
    p.envFromWorld[r] = row(env.mapFromWorld(), r);
  }
  p.maxSteps = uint32_t(g.maxSteps);
  return p;
}

}  // namespace volstyle
