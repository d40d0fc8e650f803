#include "volume/resample.hpp"

#include <glm/gtc/matrix_transform.hpp>

#include <array>
#include <cmath>
#include <stdexcept>

namespace volstyle {

namespace {
// Coarse grid-local position of a fine grid-local point (coarse local = J + 1).
glm::dvec3 coarseLocalOf(glm::dvec3 fineLocal, int f) { return (fineLocal - 0.5 * (f - 1)) / double(f) + 1.0; }

// visit(slot, w) for each stored corner of the trilinear cell around the
// grid-local point p that has a positive weight.
template <class Visit>
void forEachTrilinearTap(const SparseGrid& g, glm::dvec3 p, Visit&& visit) {
  const glm::dvec3 fl = glm::floor(p);
  const glm::ivec3 v0(fl);
  const glm::dvec3 t = p - fl;
  for (int corner = 0; corner < 8; ++corner) {
    const glm::ivec3 o(corner & 1, (corner >> 1) & 1, (corner >> 2) & 1);
    const double w = (o.x ? t.x : 1 - t.x) * (o.y ? t.y : 1 - t.y) * (o.z ? t.z : 1 - t.z);
    if (w <= 0) continue;
    const uint32_t s = g.slot(v0 + o);
    if (s != kInvalidSlot) visit(s, w);
  }
}
}  // namespace

Medium coarsenMedium(const Medium& fine, int f) {
  if (f < 1) throw std::invalid_argument("coarsening factor must be >= 1");
  if (f == 1) return fine;
  const SparseGrid& g = fine.grid;
  const glm::ivec3 coarseBox = (g.dims() + (f - 1)) / f;  // coarse voxels J in [0, coarseBox)
  glm::dmat4 worldFromCoarseIndex = g.worldFromGrid() *
                                    glm::translate(glm::dmat4(1.0), glm::dvec3(0.5 * (f - 1))) *
                                    glm::scale(glm::dmat4(1.0), glm::dvec3(double(f)));
  // Sums per coarse voxel (dense over the coarse box; a coarse grid is small).
  const size_t n = size_t(coarseBox.x) * coarseBox.y * coarseBox.z;
  std::vector<double> sigma(n, 0.0), sw(n, 0.0), rho(n * 3, 0.0), le(n * 3, 0.0), rhoPlain(n * 3, 0.0),
      lePlain(n * 3, 0.0);
  std::vector<int> count(n, 0);
  auto idx = [&](glm::ivec3 J) { return (size_t(J.z) * coarseBox.y + J.y) * coarseBox.x + J.x; };
  for (uint32_t s = 0; s < g.slotCount(); ++s) {
    const glm::ivec3 v = g.voxelOfSlot(s);
    const size_t k = idx(v / f);
    const double sg = fine.sigmaT.at(s);
    sigma[k] += sg;
    count[k] += 1;
    for (int c = 0; c < 3; ++c) {
      rho[k * 3 + c] += sg * fine.albedo.at(s, c);
      le[k * 3 + c] += sg * fine.emission.at(s, c);
      rhoPlain[k * 3 + c] += fine.albedo.at(s, c);
      lePlain[k * 3 + c] += fine.emission.at(s, c);
    }
  }
  std::vector<glm::ivec3> active;
  for (int z = 0; z < coarseBox.z; ++z)
    for (int y = 0; y < coarseBox.y; ++y)
      for (int x = 0; x < coarseBox.x; ++x)
        if (sigma[idx({x, y, z})] > 0) active.push_back(glm::ivec3(x, y, z) + 1);
  Medium m;
  m.grid = SparseGrid::fromActiveVoxels(glm::ivec3(-1), coarseBox + 2, worldFromCoarseIndex, active);
  m.sigmaT = VoxelField(m.grid, 1, 0.0f);
  m.albedo = VoxelField(m.grid, 3, 0.0f);
  m.emission = VoxelField(m.grid, 3, 0.0f);
  const double cellVoxels = double(f) * f * f;
  for (uint32_t s = 0; s < m.grid.slotCount(); ++s) {
    const glm::ivec3 J = m.grid.voxelOfSlot(s) - 1;
    if (glm::any(glm::lessThan(J, glm::ivec3(0))) || glm::any(glm::greaterThanEqual(J, coarseBox))) continue;
    const size_t k = idx(J);
    if (count[k] == 0) continue;
    m.sigmaT.at(s) = float(sigma[k] / cellVoxels);
    for (int c = 0; c < 3; ++c) {
      m.albedo.at(s, c) = float(sigma[k] > 0 ? rho[k * 3 + c] / sigma[k] : rhoPlain[k * 3 + c] / count[k]);
      m.emission.at(s, c) = float(sigma[k] > 0 ? le[k * 3 + c] / sigma[k] : lePlain[k * 3 + c] / count[k]);
    }
  }
  m.warnings = fine.warnings;
  m.anisotropy = fine.anisotropy;
  if (!fine.anisotropyField.values.empty()) {
    // g weighted by extinction (where the light scatters), plain where there is none.
    std::vector<double> gw(n, 0.0), gPlain(n, 0.0);
    for (uint32_t s = 0; s < g.slotCount(); ++s) {
      const size_t k = idx(g.voxelOfSlot(s) / f);
      gw[k] += double(fine.sigmaT.at(s)) * fine.anisotropyField.at(s);
      gPlain[k] += fine.anisotropyField.at(s);
    }
    m.anisotropyField = VoxelField(m.grid, 1, 0.0f);
    for (uint32_t s = 0; s < m.grid.slotCount(); ++s) {
      const glm::ivec3 J = m.grid.voxelOfSlot(s) - 1;
      if (glm::any(glm::lessThan(J, glm::ivec3(0))) || glm::any(glm::greaterThanEqual(J, coarseBox))) continue;
      const size_t k = idx(J);
      if (count[k] > 0) m.anisotropyField.at(s) = float(sigma[k] > 0 ? gw[k] / sigma[k] : gPlain[k] / count[k]);
    }
  }
  return m;
}

VoxelField upsampleField(const SparseGrid& coarse, const VoxelField& cf, const SparseGrid& fine, int f, Basis basis) {
  VoxelField out(fine, cf.components, 0.0f);
  for (uint32_t s = 0; s < fine.slotCount(); ++s) {
    const glm::dvec3 p = coarseLocalOf(glm::dvec3(fine.voxelOfSlot(s)), f);
    if (basis == Basis::Box) {
      const uint32_t cs = coarse.slot(glm::ivec3(glm::floor(p + 0.5)));
      if (cs != kInvalidSlot)
        for (int c = 0; c < cf.components; ++c) out.at(s, c) = cf.at(cs, c);
      continue;
    }
    double wsum = 0;
    std::vector<double> acc(cf.components, 0.0);
    forEachTrilinearTap(coarse, p, [&](uint32_t cs, double w) {
      wsum += w;
      for (int c = 0; c < cf.components; ++c) acc[c] += w * cf.at(cs, c);
    });
    if (wsum > 0)
      for (int c = 0; c < cf.components; ++c) out.at(s, c) = float(acc[c] / wsum);
  }
  return out;
}

Medium refineMedium(const Medium& coarse, int f) {
  if (f < 1) throw std::invalid_argument("refinement factor must be >= 1");
  if (f == 1) return coarse;
  const SparseGrid& g = coarse.grid;
  const glm::dmat4 worldFromFineIndex = g.worldFromGrid() *
                                        glm::translate(glm::dmat4(1.0), glm::dvec3(0.5 / f - 0.5)) *
                                        glm::scale(glm::dmat4(1.0), glm::dvec3(1.0 / f));
  // The input's fields at a grid-local point, trilinear, unstored taps 0.
  auto sampleAt = [&](glm::dvec3 p, float out[7]) {
    double acc[7] = {0, 0, 0, 0, 0, 0, 0};
    forEachTrilinearTap(g, p, [&](uint32_t s, double w) {
      acc[0] += w * coarse.sigmaT.at(s);
      for (int c = 0; c < 3; ++c) {
        acc[1 + c] += w * coarse.albedo.at(s, c);
        acc[4 + c] += w * coarse.emission.at(s, c);
      }
    });
    for (int c = 0; c < 7; ++c) out[c] = float(acc[c]);
  };
  std::vector<glm::ivec3> active;
  std::vector<std::array<float, 7>> values;
  for (uint32_t s = 0; s < g.slotCount(); ++s) {
    const glm::ivec3 J = g.voxelOfSlot(s);
    for (int kz = 0; kz < f; ++kz)
      for (int ky = 0; ky < f; ++ky)
        for (int kx = 0; kx < f; ++kx) {
          const glm::ivec3 i = J * f + glm::ivec3(kx, ky, kz);
          std::array<float, 7> v;
          sampleAt((glm::dvec3(i) + 0.5) / double(f) - 0.5, v.data());
          if (!(v[0] > 0.0f)) continue;
          active.push_back(i);
          values.push_back(v);
        }
  }
  Medium m;
  m.grid = SparseGrid::fromActiveVoxels(glm::ivec3(0), g.dims() * f, worldFromFineIndex, active);
  m.sigmaT = VoxelField(m.grid, 1, 0.0f);
  m.albedo = VoxelField(m.grid, 3, 0.0f);
  m.emission = VoxelField(m.grid, 3, 0.0f);
  for (size_t n = 0; n < active.size(); ++n) {
    const uint32_t s = m.grid.slot(active[n]);
    m.sigmaT.at(s) = values[n][0];
    for (int c = 0; c < 3; ++c) {
      m.albedo.at(s, c) = values[n][1 + c];
      m.emission.at(s, c) = values[n][4 + c];
    }
  }
  m.warnings = coarse.warnings;
  m.anisotropy = coarse.anisotropy;
  if (!coarse.anisotropyField.values.empty()) {
    // g is intensive: trilinear over the stored taps, renormalised.
    m.anisotropyField = VoxelField(m.grid, 1, 0.0f);
    for (size_t n = 0; n < active.size(); ++n) {
      double acc = 0.0, wsum = 0.0;
      forEachTrilinearTap(g, (glm::dvec3(active[n]) + 0.5) / double(f) - 0.5, [&](uint32_t s, double w) {
        acc += w * coarse.anisotropyField.at(s);
        wsum += w;
      });
      m.anisotropyField.at(m.grid.slot(active[n])) = wsum > 0 ? float(acc / wsum) : 0.0f;
    }
  }
  return m;
}

}  // namespace volstyle
