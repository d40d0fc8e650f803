#include "volume/vdb_io.hpp"

#include "core/errors.hpp"

#include <fmt/format.h>
#include <openvdb/io/File.h>
#include <openvdb/openvdb.h>
#include <openvdb/tools/GridTransformer.h>
#include <openvdb/tools/Interpolation.h>

#include <filesystem>
#include <mutex>

namespace volstyle {
namespace fs = std::filesystem;

namespace {

void initOpenVdb() {
  static std::once_flag once;
  std::call_once(once, [] { openvdb::initialize(); });
}

glm::dmat4 toGlm(const openvdb::math::Mat4d& m) {
  // OpenVDB uses row vectors (world = index * M); glm uses column vectors with
  // m[col][row]. The two storages coincide element for element.
  glm::dmat4 g;
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j) g[i][j] = m(i, j);
  return g;
}

openvdb::math::Mat4d toVdb(const glm::dmat4& g) {
  openvdb::math::Mat4d m;
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j) m(i, j) = g[i][j];
  return m;
}

// A colour grid (vec3 or scalar) sampled at a world position, trilinearly.
struct ColourSource {
  openvdb::GridBase::ConstPtr grid;
  glm::vec3 at(const openvdb::Vec3d& world) const {
    if (auto v = openvdb::GridBase::constGrid<openvdb::Vec3SGrid>(grid)) {
      openvdb::tools::GridSampler<openvdb::Vec3SGrid, openvdb::tools::BoxSampler> s(*v);
      auto c = s.wsSample(world);
      return {c.x(), c.y(), c.z()};
    }
    if (auto f = openvdb::GridBase::constGrid<openvdb::FloatGrid>(grid)) {
      openvdb::tools::GridSampler<openvdb::FloatGrid, openvdb::tools::BoxSampler> s(*f);
      float c = s.wsSample(world);
      return glm::vec3(c);
    }
    return glm::vec3(0.0f);
  }
};

std::string listGrids(const openvdb::GridPtrVec& grids) {
  std::string s;
  for (const auto& g : grids) s += (s.empty() ? "" : ", ") + fmt::format("'{}' ({})", g->getName(), g->valueType());
  return s.empty() ? "none" : s;
}

openvdb::GridBase::Ptr findUnique(const fs::path& file, const openvdb::GridPtrVec& grids, const std::string& name,
                                  const std::string& role) {
  std::vector<openvdb::GridBase::Ptr> matches;
  for (const auto& g : grids)
    if (g->getName() == name) matches.push_back(g);
  if (matches.empty())
    throw InputError(file, fmt::format("no grid named '{}' for the {} (grids in the file: {})", name, role, listGrids(grids)));
  if (matches.size() > 1) {
    std::string c;
    for (size_t i = 0; i < matches.size(); ++i)
      c += fmt::format("{}#{} {} with {} active voxels", i ? "; " : "", i, matches[i]->valueType(), matches[i]->activeVoxelCount());
    throw InputError(file, fmt::format("{} grids are named '{}', the {} is ambiguous: {}", matches.size(), name, role, c));
  }
  return matches.front();
}

template <class GridT>
Medium buildMedium(const fs::path& file, const GridT& density, const VdbReadOptions& opt) {
  auto bbox = density.evalActiveVoxelBoundingBox();
  if (density.activeVoxelCount() == 0 || bbox.empty())
    throw InputError(file, fmt::format("grid '{}' has no active voxels", density.getName()));

  // Grid space: one voxel of margin on each side for the dilation.
  glm::ivec3 origin(bbox.min().x() - 1, bbox.min().y() - 1, bbox.min().z() - 1);
  glm::ivec3 extent(bbox.dim().x() + 2, bbox.dim().y() + 2, bbox.dim().z() + 2);
  glm::dmat4 worldFromIndex = toGlm(density.transform().baseMap()->getAffineMap()->getMat4());

  auto expanded = density.deepCopy();
  auto& tree = expanded->tree();
  tree.voxelizeActiveTiles();
  std::vector<glm::ivec3> active;
  active.reserve(tree.activeVoxelCount());
  for (auto it = tree.cbeginValueOn(); it; ++it) {
    auto c = it.getCoord();
    active.emplace_back(c.x() - origin.x, c.y() - origin.y, c.z() - origin.z);
  }
  SparseGrid grid = opt.dense ? SparseGrid::dense(origin, extent, worldFromIndex)
                              : SparseGrid::fromActiveVoxels(origin, extent, worldFromIndex, active);

  VoxelField sigma(grid, 1, 0.0f);
  size_t negatives = 0, nonFinite = 0;
  double minNegative = 0.0;
  for (auto it = tree.cbeginValueOn(); it; ++it) {
    auto c = it.getCoord();
    double v = double(*it);
    if (!std::isfinite(v)) {
      ++nonFinite;  // NaN/Inf would poison every ray through the voxel
      v = 0.0;
    } else if (v < 0.0) {
      ++negatives;
      minNegative = std::min(minNegative, v);
      v = 0.0;
    }
    sigma.at(grid.slot(glm::ivec3(c.x() - origin.x, c.y() - origin.y, c.z() - origin.z))) = float(v * opt.densityScale);
  }
  Medium m = Medium::withConstants(std::move(grid), std::move(sigma), opt.defaultAlbedo, opt.defaultEmission);
  if (negatives > 0)
    m.warnings.push_back(fmt::format("{}: grid '{}': {} negative densities (min {:.4g}) clamped to 0", file.string(),
                                     density.getName(), negatives, minNegative));
  if (nonFinite > 0)
    m.warnings.push_back(fmt::format("{}: grid '{}': {} non-finite densities (NaN/Inf) set to 0", file.string(),
                                     density.getName(), nonFinite));
  return m;
}

}  // namespace

Medium readVdb(const fs::path& file, const VdbReadOptions& opt) {
  initOpenVdb();
  std::error_code ec;
  if (!fs::exists(file, ec)) throw InputError(file, "file not found");
  if (fs::is_directory(file, ec)) throw InputError(file, "is a directory, not a .vdb file");
  openvdb::GridPtrVec grids;
  try {
    openvdb::io::File f(file.string());
    f.open(false);  // no delayed loading: read everything now, while the file is open
    grids = *f.getGrids();
    f.close();
  } catch (const std::exception& e) {
    throw InputError(file, fmt::format("not a readable OpenVDB file ({})", e.what()));
  }

  auto densityBase = findUnique(file, grids, opt.densityGrid, "density");
  if (densityBase->getGridClass() == openvdb::GRID_LEVEL_SET)
    throw InputError(file, fmt::format("grid '{}' is a level set, not a fog volume; convert it first "
                                       "(e.g. openvdb::tools::sdfToFogVolume or Houdini's Convert VDB to Fog)",
                                       opt.densityGrid));
  if (opt.maxResolution > 0) {
    // Resample onto a uniform grid with voxel = longest world side / maxResolution.
    auto src = openvdb::GridBase::grid<openvdb::FloatGrid>(densityBase);
    if (!src) throw InputError(file, "resampling needs a float density grid");
    auto bbox = src->evalActiveVoxelBoundingBox();
    openvdb::BBoxd world = src->transform().indexToWorld(bbox);
    double longest = std::max({world.extents().x(), world.extents().y(), world.extents().z()});
    double voxel = longest / opt.maxResolution;
    if (voxel > src->voxelSize().x()) {
      auto dst = openvdb::FloatGrid::create(0.0f);
      dst->setTransform(openvdb::math::Transform::createLinearTransform(voxel));
      dst->setName(src->getName());
      dst->setGridClass(src->getGridClass());
      openvdb::tools::resampleToMatch<openvdb::tools::BoxSampler>(*src, *dst);
      densityBase = dst;
    }
  }
  Medium m;
  if (auto g = openvdb::GridBase::grid<openvdb::FloatGrid>(densityBase))
    m = buildMedium(file, *g, opt);
  else if (auto d = openvdb::GridBase::grid<openvdb::DoubleGrid>(densityBase))
    m = buildMedium(file, *d, opt);
  else
    throw InputError(file, fmt::format("grid '{}' holds {} values; the density must be a float, double or half scalar grid",
                                       opt.densityGrid, densityBase->valueType()));

  auto loadColour = [&](const std::optional<std::string>& name, const char* role, VoxelField& field) {
    if (!name) return;
    auto g = findUnique(file, grids, *name, role);
    if (!openvdb::GridBase::grid<openvdb::Vec3SGrid>(g) && !openvdb::GridBase::grid<openvdb::FloatGrid>(g))
      throw InputError(file, fmt::format("grid '{}' ({}) for the {} must be a vec3s or float grid", *name, g->valueType(), role));
    ColourSource src{g};
    glm::dmat4 worldFromGrid = m.grid.worldFromGrid();
    for (uint32_t s = 0; s < m.grid.slotCount(); ++s) {
      glm::dvec4 w = worldFromGrid * glm::dvec4(glm::dvec3(m.grid.voxelOfSlot(s)), 1.0);
      glm::vec3 c = src.at(openvdb::Vec3d(w.x, w.y, w.z));
      for (int k = 0; k < 3; ++k) field.at(s, k) = c[k];
    }
  };
  loadColour(opt.albedoGrid, "albedo", m.albedo);
  loadColour(opt.emissionGrid, "emission", m.emission);
  return m;
}

void writeVdb(const fs::path& file, const Medium& medium, const VdbWriteOptions& options) {
  initOpenVdb();
  auto transform = openvdb::math::Transform::createLinearTransform(toVdb(medium.grid.worldFromIndex()));
  const glm::ivec3 o = medium.grid.indexOrigin();

  auto density = openvdb::FloatGrid::create(0.0f);
  auto albedo = openvdb::Vec3SGrid::create(openvdb::Vec3s(0.0f));
  auto emission = openvdb::Vec3SGrid::create(openvdb::Vec3s(0.0f));
  auto emissionSigma = openvdb::Vec3SGrid::create(openvdb::Vec3s(0.0f));
  auto da = density->getAccessor();
  auto aa = albedo->getAccessor();
  auto ea = emission->getAccessor();
  auto sa = emissionSigma->getAccessor();
  for (uint32_t s = 0; s < medium.grid.slotCount(); ++s) {
    float sigma = medium.sigmaT.at(s);
    if (sigma <= 0.0f) continue;  // only voxels with extinction are part of the volume
    glm::ivec3 v = medium.grid.voxelOfSlot(s) + o;
    openvdb::Coord c(v.x, v.y, v.z);
    da.setValue(c, sigma);
    openvdb::Vec3s rho(medium.albedo.at(s, 0), medium.albedo.at(s, 1), medium.albedo.at(s, 2));
    openvdb::Vec3s le(medium.emission.at(s, 0), medium.emission.at(s, 1), medium.emission.at(s, 2));
    aa.setValue(c, rho);
    ea.setValue(c, le);
    sa.setValue(c, le * sigma);
  }
  openvdb::GridPtrVec out;
  auto add = [&](openvdb::GridBase::Ptr g, const char* name, const char* meaning) {
    g->setName(name);
    g->setTransform(transform->copy());
    g->setGridClass(openvdb::GRID_FOG_VOLUME);
    g->insertMeta("volstyle_meaning", openvdb::StringMetadata(meaning));
    out.push_back(g);
  };
  add(density, "density", "extinction sigma_t per world unit (density_scale applied)");
  if (options.writeAlbedo) add(albedo, "albedo", "single-scattering albedo rho (RGB, 0..1)");
  if (options.writeEmission) {
    emission->setVectorType(openvdb::VEC_INVARIANT);
    emissionSigma->setVectorType(openvdb::VEC_INVARIANT);
    add(emission, "emission", "emitted radiance Le (RGB, scene-linear); emitted power per length is sigma_t*Le");
    add(emissionSigma, "emission_sigma", "sigma_t * Le: Blender Principled Volume emission (strength 1)");
  }
  albedo->setVectorType(openvdb::VEC_INVARIANT);

  openvdb::MetaMap meta;
  meta.insertMeta("creator", openvdb::StringMetadata("volstyle"));
  for (const auto& [k, v] : options.metadata) meta.insertMeta(k, openvdb::StringMetadata(v));

  fs::path tmp = file;
  tmp += ".tmp";
  try {
    openvdb::io::File f(tmp.string());
    f.write(out, meta);
    f.close();
    fs::rename(tmp, file);
  } catch (const std::exception& e) {
    std::error_code ec;
    fs::remove(tmp, ec);
    throw InputError(file, fmt::format("cannot write OpenVDB file ({})", e.what()));
  }
}

}  // namespace volstyle
