#include "volume/vdb_io.hpp"

#include "core/errors.hpp"
#include "core/version.hpp"
#include "volume/vdb_preflight.hpp"

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <openvdb/io/File.h>
#include <openvdb/openvdb.h>
#include <openvdb/tools/GridTransformer.h>
#include <openvdb/tools/Interpolation.h>
#include <openvdb/tools/Morphology.h>

#include <algorithm>
#include <charconv>
#include <cmath>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>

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

// A grid's transform as volstyle uses it: a linear map OpenVDB can invert
// with finite entries. OpenVDB reads a ScaleMap's scale as stored, and its
// getAffineMap (which volstyle reads every grid's matrix through) throws an
// ArithmeticError for |det| < 3e-15 (found by fuzz_vdb: a scale of 0). A
// frustum map is read as its affine part (OpenVDB checked that one).
void requireUsableTransform(const fs::path& file, const openvdb::GridBase& g) {
  const openvdb::math::MapBase::ConstPtr map = g.transform().baseMap();
  if (!map->isLinear()) return;
  const double det = map->determinant();
  if (!(std::isfinite(det) && std::abs(det) >= 3.0 * openvdb::math::Tolerance<double>::value()))
    throw InputError(file, fmt::format("grid '{}' has a {} whose voxels have no volume (determinant {}): not a usable "
                                       "transform",
                                       g.getName(), map->type(), det));
  const openvdb::math::Mat4d m = map->getAffineMap()->getMat4();
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j)
      if (!std::isfinite(m(i, j)))
        throw InputError(file, fmt::format("grid '{}' has a {} with a non-finite entry ({} at row {}, column {})",
                                           g.getName(), map->type(), m(i, j), i, j));
}

// The file's grids: every one as metadata (name, type, class, transform, no
// tree) for choosing by name, and a grid's tree read only when a role needs it:
// walked first (preflightVdbTree), then read by a fresh io::File. Fresh,
// because OpenVDB 10 never checks its stream: a grid whose tree claims more
// than its block holds reads on to the end of the file and leaves the stream
// failed, and the next grid's reads then fill nothing (its lengths stay
// uninitialised: fuzz_vdb, a 30 KB file whose third grid's transform type came
// out "2.6 GB long"). A tree volstyle does not load (int, bool, points, ...) is
// never read: its metadata grid says its type.
class VdbGrids {
 public:
  explicit VdbGrids(const fs::path& file) : file_(file) {
    for (VdbGridLayout& l : preflightVdbFile(file)) layouts_.emplace(l.uniqueName, std::move(l));
    openvdb::io::File f(file.string());
    f.open(false);
    // Both walk the file's descriptor map: the same order, getGrids' order.
    for (auto it = f.beginName(); it != f.endName(); ++it) names_.push_back(it.gridName());
    metadata_ = *f.readAllGridMetadata();
    f.close();
    if (names_.size() != metadata_.size())
      throw InputError(file, fmt::format("OpenVDB lists {} grids but reads {}", names_.size(), metadata_.size()));
    full_.resize(metadata_.size());
  }
  const openvdb::GridPtrVec& all() const { return metadata_; }

  // `grid` (one of all()) with its tree, or as it is when its tree is not one
  // volstyle loads (the caller refuses it by its value type).
  openvdb::GridBase::Ptr full(const openvdb::GridBase::Ptr& grid) {
    const size_t i = size_t(std::find(metadata_.begin(), metadata_.end(), grid) - metadata_.begin());
    if (i == metadata_.size()) return grid;
    if (full_[i]) return full_[i];
    const VdbGridLayout& own = layout(names_[i]);
    const VdbGridLayout& tree = own.instanceOf.empty() ? own : layout(own.instanceOf);
    if (!preflightWalksTree(tree)) return grid;
    preflightVdbTree(file_, tree);
    try {
      openvdb::io::File f(file_.string());
      f.open(false);  // no delayed loading: read everything now, while the file is open
      full_[i] = f.readGrid(names_[i]);
      f.close();
    } catch (const std::exception& e) {
      throw InputError(file_, fmt::format("grid '{}' is not readable ({})", names_[i], e.what()));
    }
    requireUsableTransform(file_, *full_[i]);
    return full_[i];
  }

 private:
  const VdbGridLayout& layout(const std::string& uniqueName) const {
    auto it = layouts_.find(uniqueName);
    if (it == layouts_.end())
      throw InputError(file_, fmt::format("OpenVDB names a grid '{}' that the file's descriptors do not", uniqueName));
    return it->second;
  }
  fs::path file_;
  std::map<std::string, VdbGridLayout> layouts_;  // by unique name
  std::vector<std::string> names_;                // unique names, in all()'s order
  openvdb::GridPtrVec metadata_;
  std::vector<openvdb::GridBase::Ptr> full_;      // read trees, by index in all()
};

// ---------------------------------------------------------------------------
// Grid selection by name.

// A grid read as metadata only (VdbGrids::all) is described by the statistics
// OpenVDB writes with it (file_voxel_count, file_bbox_min/max), a full grid by
// its tree.
std::string describeGrid(const openvdb::GridBase& g) {
  openvdb::CoordBBox box = g.evalActiveVoxelBoundingBox();
  openvdb::Index64 voxels = g.activeVoxelCount();
  // getMetadata<T> is null for a missing entry or one of another type (a
  // corrupt file may store anything under these names).
  const auto count = g.getMetadata<openvdb::Int64Metadata>(openvdb::GridBase::META_FILE_VOXEL_COUNT);
  if (voxels == 0 && count) {
    voxels = openvdb::Index64(count->value());
    const auto lo = g.getMetadata<openvdb::Vec3IMetadata>(openvdb::GridBase::META_FILE_BBOX_MIN);
    const auto hi = g.getMetadata<openvdb::Vec3IMetadata>(openvdb::GridBase::META_FILE_BBOX_MAX);
    if (lo && hi) box = openvdb::CoordBBox(openvdb::Coord(lo->value()), openvdb::Coord(hi->value()));
  }
  return fmt::format("{} with {} active voxels in [{}, {}, {}] -> [{}, {}, {}]", g.valueType(), voxels, box.min().x(),
                     box.min().y(), box.min().z(), box.max().x(), box.max().y(), box.max().z());
}

std::string listGrids(const openvdb::GridPtrVec& grids) {
  std::string s;
  for (const auto& g : grids) s += (s.empty() ? "" : ", ") + fmt::format("'{}' ({})", g->getName(), g->valueType());
  return s.empty() ? "none" : s;
}

std::vector<openvdb::GridBase::Ptr> gridsNamed(const openvdb::GridPtrVec& grids, const std::string& name) {
  std::vector<openvdb::GridBase::Ptr> out;
  for (const auto& g : grids)
    if (g->getName() == name) out.push_back(g);
  return out;
}

// "name#N" -> (name, N); anything else -> (request, none).
std::pair<std::string, std::optional<size_t>> splitIndex(const std::string& request) {
  auto hash = request.rfind('#');
  if (hash == std::string::npos || hash + 1 == request.size()) return {request, std::nullopt};
  size_t n = 0;
  const char* first = request.data() + hash + 1;
  const char* last = request.data() + request.size();
  auto [p, ec] = std::from_chars(first, last, n);
  if (ec != std::errc() || p != last) return {request, std::nullopt};
  return {request.substr(0, hash), n};
}

// The grid a request names, or null when no grid has that name. Several grids
// of one name are an error unless the request says which ("name#N").
openvdb::GridBase::Ptr findGrid(const fs::path& file, const openvdb::GridPtrVec& grids, const std::string& request,
                                const std::string& role) {
  auto exact = gridsNamed(grids, request);  // a grid may really be called "a#1"
  if (exact.size() == 1) return exact.front();
  auto [name, index] = exact.empty() ? splitIndex(request) : std::pair{request, std::optional<size_t>{}};
  auto matches = gridsNamed(grids, name);
  if (matches.empty()) return nullptr;
  if (index) {
    if (*index >= matches.size())
      throw InputError(file, fmt::format("the {} grid '{}' asks for grid #{} named '{}', but the file has {} (#0 to #{})",
                                         role, request, *index, name, matches.size(), matches.size() - 1));
    return matches[*index];
  }
  if (matches.size() > 1) {
    std::string c;
    for (size_t i = 0; i < matches.size(); ++i) c += fmt::format("{}'{}#{}': {}", i ? "; " : "", name, i, describeGrid(*matches[i]));
    throw InputError(file, fmt::format("{} grids are named '{}', the {} is ambiguous; pick one by name#index: {}",
                                       matches.size(), name, role, c));
  }
  return matches.front();
}

openvdb::GridBase::Ptr requireGrid(const fs::path& file, const openvdb::GridPtrVec& grids, const std::string& request,
                                   const std::string& role) {
  auto g = findGrid(file, grids, request, role);
  if (!g)
    throw InputError(file, fmt::format("no grid named '{}' for the {} (grids in the file: {})", request, role, listGrids(grids)));
  return g;
}

// ---------------------------------------------------------------------------
// Colour sources: what an albedo or emission grid contributes at a world point.

// Lookups through a value accessor (one per source; the reader is
// single-threaded). A grid in the density's own index space (the same affine
// map, as every DCC writes Cd/heat beside density) is read by index at the
// density's voxel: exact, with no world round trip (0.703 * i / 0.703 is not
// always i, and a trilinear tap at i + 1e-7 would leak into the neighbour).
// Any other grid is sampled trilinearly at the voxel's world position.
template <class GridT>
struct GridSampler {
  GridSampler(typename GridT::ConstPtr g, const glm::dmat4& densityWorldFromIndex)
      : grid(std::move(g)), accessor(grid->getConstAccessor()) {
    const openvdb::math::AffineMap::Ptr affine = grid->transform().baseMap()->getAffineMap();
    indexAligned = grid->transform().isLinear() && affine && toGlm(affine->getMat4()) == densityWorldFromIndex;
  }
  typename GridT::ConstPtr grid;
  typename GridT::ConstAccessor accessor;
  bool indexAligned = false;
  typename GridT::ValueType at(const openvdb::Vec3d& world, const openvdb::Coord& densityIndex) const {
    if (indexAligned) return accessor.getValue(densityIndex);
    const openvdb::Vec3d index = grid->transform().worldToIndex(world);
    // Beyond OpenVDB's int32 index space (or NaN): no voxel is there, only the
    // background. BoxSampler would floor it into an int, which is undefined
    // behaviour (fuzz_vdb: a colour grid whose transform put a density voxel
    // at index -8.8e158).
    constexpr double kIndexLimit = 2.0e9;
    for (int a = 0; a < 3; ++a)
      if (!(std::abs(index[a]) < kIndexLimit)) return grid->background();
    return openvdb::tools::BoxSampler::sample(accessor, index);
  }
};

// What a colour source contributes at a density voxel (its world position and
// its VDB index coordinate).
using Lookup = std::function<glm::dvec3(const openvdb::Vec3d& world, const openvdb::Coord& densityIndex)>;
using ScalarLookup = std::function<double(const openvdb::Vec3d& world, const openvdb::Coord& densityIndex)>;

// A scalar lookup for a float or double grid (half grids load as float), or
// an empty function for any other type.
ScalarLookup scalarLookup(const openvdb::GridBase::Ptr& g, const glm::dmat4& densityWorldFromIndex) {
  if (auto f = openvdb::GridBase::constGrid<openvdb::FloatGrid>(g)) {
    auto s = std::make_shared<GridSampler<openvdb::FloatGrid>>(f, densityWorldFromIndex);
    return [s](const openvdb::Vec3d& w, const openvdb::Coord& i) { return double(s->at(w, i)); };
  }
  if (auto d = openvdb::GridBase::constGrid<openvdb::DoubleGrid>(g)) {
    auto s = std::make_shared<GridSampler<openvdb::DoubleGrid>>(d, densityWorldFromIndex);
    return [s](const openvdb::Vec3d& w, const openvdb::Coord& i) { return s->at(w, i); };
  }
  return {};
}

struct ColourSource {
  Lookup lookup;
  std::string description;  // what was read, for messages ("vec3s grid 'Cd'", ...)
  bool scalar = false;      // one value per voxel (grey albedo / scaled emission colour)
};

// Resolves an albedo/emission request to a lookup:
//  1. a grid of that name: vec3 (float/double) or scalar (float/double/half);
//  2. otherwise `<name>.x/.y/.z`, all three scalar (Houdini's split vectors);
//  3. a request for one component of such a triple is refused (ask for the base name).
ColourSource resolveColour(const fs::path& file, VdbGrids& vdb, const std::string& request,
                           const std::string& role, const glm::dmat4& densityWorldFromIndex) {
  const openvdb::GridPtrVec& grids = vdb.all();
  static const char* kAxes[3] = {".x", ".y", ".z"};
  // A component of a split vector: "Cd.y" with "Cd.x" or "Cd.z" beside it.
  for (const char* axis : kAxes) {
    const std::string suffix(axis);
    if (request.size() > suffix.size() && request.compare(request.size() - suffix.size(), suffix.size(), suffix) == 0) {
      std::string base = request.substr(0, request.size() - suffix.size());
      std::vector<std::string> present;
      for (const char* a : kAxes)
        if (!gridsNamed(grids, base + a).empty()) present.push_back(base + a);
      if (present.size() > 1)
        throw InputError(file, fmt::format("the {} grid '{}' is one component of the vector '{}' (the file has {}); ask "
                                           "for '{}' to read all three as RGB",
                                           role, request, base, fmt::join(present, ", "), base));
    }
  }

  if (auto g = vdb.full(findGrid(file, grids, request, role))) {
    const std::string name = g->getName();
    if (auto v = openvdb::GridBase::constGrid<openvdb::Vec3SGrid>(g)) {
      auto s = std::make_shared<GridSampler<openvdb::Vec3SGrid>>(v, densityWorldFromIndex);
      return {[s](const openvdb::Vec3d& w, const openvdb::Coord& i) {
                auto c = s->at(w, i);
                return glm::dvec3(c.x(), c.y(), c.z());
              },
              fmt::format("vec3s grid '{}'", name), false};
    }
    if (auto v = openvdb::GridBase::constGrid<openvdb::Vec3DGrid>(g)) {
      auto s = std::make_shared<GridSampler<openvdb::Vec3DGrid>>(v, densityWorldFromIndex);
      return {[s](const openvdb::Vec3d& w, const openvdb::Coord& i) {
                auto c = s->at(w, i);
                return glm::dvec3(c.x(), c.y(), c.z());
              },
              fmt::format("vec3d grid '{}'", name), false};
    }
    if (auto f = scalarLookup(g, densityWorldFromIndex))
      return {[f](const openvdb::Vec3d& w, const openvdb::Coord& i) { return glm::dvec3(f(w, i)); }, fmt::format("{} grid '{}'", g->valueType(), name),
              true};
    throw InputError(file, fmt::format("grid '{}' ({}) for the {} must be a vec3 grid (float or double), or a float, "
                                       "double or half scalar grid",
                                       name, g->valueType(), role));
  }

  // No grid of that name: a vector split into .x/.y/.z scalar grids?
  ScalarLookup parts[3];
  std::vector<std::string> present, missing;
  for (int a = 0; a < 3; ++a) {
    auto g = vdb.full(findGrid(file, grids, request + kAxes[a], role));
    if (!g) {
      missing.push_back(request + kAxes[a]);
      continue;
    }
    present.push_back(request + kAxes[a]);
    parts[a] = scalarLookup(g, densityWorldFromIndex);
    if (!parts[a])
      throw InputError(file, fmt::format("grid '{}' ({}) for the {} must be a float, double or half scalar grid",
                                         g->getName(), g->valueType(), role));
  }
  if (present.empty())
    throw InputError(file, fmt::format("no grid named '{}' (nor '{}.x/.y/.z') for the {} (grids in the file: {})", request,
                                       request, role, listGrids(grids)));
  if (!missing.empty())
    throw InputError(file, fmt::format("the {} '{}' is split into component grids but only {} exist ({} missing)", role,
                                       request, fmt::join(present, ", "), fmt::join(missing, ", ")));
  return {[x = parts[0], y = parts[1], z = parts[2]](const openvdb::Vec3d& w, const openvdb::Coord& i) {
            return glm::dvec3(x(w, i), y(w, i), z(w, i));
          },
          fmt::format("scalar grids '{0}.x', '{0}.y', '{0}.z'", request), false};
}

enum class ColourRole { Albedo, Emission };

// Fills `field` (3 components) at every stored voxel from `source`, sampled at
// the voxel centre; clamps to the role's bounds and records one warning per kind.
void loadColour(const fs::path& file, VdbGrids& grids, const std::string& request, ColourRole role,
                const glm::vec3& defaultEmission, Medium& m, VoxelField& field) {
  const char* roleName = role == ColourRole::Albedo ? "albedo" : "emission";
  ColourSource src = resolveColour(file, grids, request, roleName, m.grid.worldFromIndex());
  const bool scaleDefault = role == ColourRole::Emission && src.scalar;
  if (scaleDefault && defaultEmission == glm::vec3(0.0f))
    m.warnings.push_back(fmt::format("{}: emission from the scalar {} scales the default emission colour, which is black "
                                     "(0, 0, 0): nothing will be emitted; set the medium's emission colour",
                                     file.string(), src.description));
  const glm::dmat4 worldFromGrid = m.grid.worldFromGrid();
  size_t nonFinite = 0, belowZero = 0, aboveOne = 0;
  for (uint32_t s = 0; s < m.grid.slotCount(); ++s) {
    const glm::ivec3 local = m.grid.voxelOfSlot(s);
    const glm::ivec3 index = local + m.grid.indexOrigin();
    glm::dvec4 w = worldFromGrid * glm::dvec4(glm::dvec3(local), 1.0);
    glm::dvec3 c = src.lookup(openvdb::Vec3d(w.x, w.y, w.z), openvdb::Coord(index.x, index.y, index.z));
    if (scaleDefault) c *= glm::dvec3(defaultEmission);
    for (int k = 0; k < 3; ++k) {
      double v = c[k];
      if (!std::isfinite(v)) {
        ++nonFinite;
        v = 0.0;
      } else if (v < 0.0) {
        ++belowZero;
        v = 0.0;
      } else if (role == ColourRole::Albedo && v > 1.0) {
        ++aboveOne;
        v = 1.0;
      }
      field.at(s, k) = float(v);
    }
  }
  if (nonFinite + belowZero + aboveOne > 0) {
    std::string what;
    if (belowZero) what += fmt::format("{} negative", belowZero);
    if (aboveOne) what += fmt::format("{}{} above 1", what.empty() ? "" : ", ", aboveOne);
    if (nonFinite) what += fmt::format("{}{} non-finite", what.empty() ? "" : ", ", nonFinite);
    m.warnings.push_back(fmt::format("{}: {} from the {}: {} channel values clamped to [0, {}]", file.string(), roleName,
                                     src.description, what, role == ColourRole::Albedo ? "1" : "inf"));
  }
}

// ---------------------------------------------------------------------------
// The density.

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
      ++negatives;  // simulation and reconstruction undershoot; extinction cannot be negative
      minNegative = std::min(minNegative, v);
      v = 0.0;
    }
    sigma.at(grid.slot(glm::ivec3(c.x() - origin.x, c.y() - origin.y, c.z() - origin.z))) = float(v * opt.densityScale);
  }
  Medium m = Medium::withConstants(std::move(grid), std::move(sigma), opt.defaultAlbedo, opt.defaultEmission);
  if (negatives + nonFinite > 0) {
    std::string what;
    if (negatives) what = fmt::format("{} negative densities (min {:.4g})", negatives, minNegative);
    if (nonFinite) what += fmt::format("{}{} non-finite densities (NaN/Inf)", what.empty() ? "" : " and ", nonFinite);
    m.warnings.push_back(fmt::format("{}: grid '{}': {} of {} active voxels clamped to 0: {}", file.string(),
                                     density.getName(), negatives + nonFinite, active.size(), what));
  }
  return m;
}

// Resamples onto a uniform grid whose longest active-box side has at most
// `maxResolution` voxels (no-op when the grid is already that coarse).
// OpenVDB's resampler decomposes the source-to-target map and throws an
// ArithmeticError for one it cannot decompose ("Inversion of singular 3x3
// matrix"), which requireUsableTransform's determinant check lets through
// (fuzz_vdb, regressions/vdb/uncaught_singular_resample_map-4decf3a9): an InputError
// naming the file instead.
template <class GridT>
typename GridT::Ptr resampleToResolution(const fs::path& file, const GridT& src, int maxResolution) {
  auto bbox = src.evalActiveVoxelBoundingBox();
  openvdb::BBoxd world = src.transform().indexToWorld(bbox);
  double longest = std::max({world.extents().x(), world.extents().y(), world.extents().z()});
  double voxel = longest / maxResolution;
  if (!(voxel > src.voxelSize().x())) return nullptr;
  auto dst = GridT::create(typename GridT::ValueType(0));
  dst->setTransform(openvdb::math::Transform::createLinearTransform(voxel));
  dst->setName(src.getName());
  dst->setGridClass(src.getGridClass());
  try {
    openvdb::tools::resampleToMatch<openvdb::tools::BoxSampler>(src, *dst);
  } catch (const openvdb::Exception& e) {
    throw InputError(file, fmt::format("grid '{}' cannot be resampled to {} voxels on its longest side: its transform "
                                       "is not usable ({})",
                                       src.getName(), maxResolution, e.what()));
  }
  return dst;
}

template <class GridT>
Medium readDensity(const fs::path& file, typename GridT::Ptr density, const VdbReadOptions& opt) {
  if (opt.maxResolution > 0)
    if (auto coarse = resampleToResolution(file, *density, opt.maxResolution)) density = coarse;
  return buildMedium(file, *density, opt);
}

// ---------------------------------------------------------------------------
// The refractive index (optional): dense over the grid box, see refractive_index.hpp.

void loadRefractiveIndex(const fs::path& file, VdbGrids& grids, const std::string& request, Medium& m) {
  auto g = grids.full(requireGrid(file, grids.all(), request, "refractive index"));
  ScalarLookup lookup = scalarLookup(g, m.grid.worldFromIndex());
  if (!lookup)
    throw InputError(file, fmt::format("grid '{}' ({}) for the refractive index must be a float, double or half scalar grid",
                                       g->getName(), g->valueType()));
  const glm::ivec3 dims = m.grid.dims();
  const glm::dmat4 worldFromGrid = m.grid.worldFromGrid();
  RefractiveIndexField field;
  field.dims = dims;
  field.values.resize(size_t(dims.x) * dims.y * dims.z);
  for (int z = 0; z < dims.z; ++z)
    for (int y = 0; y < dims.y; ++y)
      for (int x = 0; x < dims.x; ++x) {
        const glm::ivec3 index = glm::ivec3(x, y, z) + m.grid.indexOrigin();
        const glm::dvec4 w = worldFromGrid * glm::dvec4(x, y, z, 1.0);
        const double n = lookup(openvdb::Vec3d(w.x, w.y, w.z), openvdb::Coord(index.x, index.y, index.z));
        // n <= 0 or NaN has no optics (a ray would stop or reverse): refuse, do not clamp.
        if (!(std::isfinite(n) && n > 0.0))
          throw InputError(file, fmt::format("grid '{}' (refractive index) is {} at voxel [{}, {}, {}]; a refractive index "
                                             "must be finite and > 0 everywhere in the density's box, including the "
                                             "grid's background value ({})",
                                             g->getName(), n, index.x, index.y, index.z,
                                             openvdb::GridBase::constGrid<openvdb::FloatGrid>(g)
                                                 ? fmt::format("{}", openvdb::GridBase::constGrid<openvdb::FloatGrid>(g)->background())
                                                 : std::string("see the grid")));
        field.at({x, y, z}) = float(n);
      }
  m.refractiveIndex = std::move(field);
}

// ---------------------------------------------------------------------------
// The phase's anisotropy g per voxel (optional).

void loadAnisotropy(const fs::path& file, VdbGrids& grids, const std::string& request, Medium& m) {
  auto g = grids.full(requireGrid(file, grids.all(), request, "anisotropy"));
  ScalarLookup lookup = scalarLookup(g, m.grid.worldFromIndex());
  if (!lookup)
    throw InputError(file, fmt::format("grid '{}' ({}) for the anisotropy must be a float, double or half scalar grid "
                                       "(the Henyey-Greenstein g of each voxel)",
                                       g->getName(), g->valueType()));
  const glm::dmat4 worldFromGrid = m.grid.worldFromGrid();
  VoxelField field(m.grid, 1, 0.0f);
  for (uint32_t s = 0; s < m.grid.slotCount(); ++s) {
    const glm::ivec3 local = m.grid.voxelOfSlot(s);
    const glm::ivec3 index = local + m.grid.indexOrigin();
    const glm::dvec4 w = worldFromGrid * glm::dvec4(glm::dvec3(local), 1.0);
    const double v = lookup(openvdb::Vec3d(w.x, w.y, w.z), openvdb::Coord(index.x, index.y, index.z));
    // |g| >= 1 is no phase function (a delta or worse): refuse, do not clamp.
    if (!(std::isfinite(v) && v > -1.0 && v < 1.0))
      throw InputError(file, fmt::format("grid '{}' (anisotropy) is {} at voxel [{}, {}, {}]; the Henyey-Greenstein g "
                                         "must be finite and in (-1, 1) at every voxel of the density",
                                         g->getName(), v, index.x, index.y, index.z));
    field.at(s) = float(v);
  }
  m.anisotropyField = std::move(field);
}

// ---------------------------------------------------------------------------
// Writing.

void describe(openvdb::GridBase& g, const char* meaning, const char* units) {
  g.insertMeta("volstyle:meaning", openvdb::StringMetadata(meaning));
  g.insertMeta("volstyle:units", openvdb::StringMetadata(units));
}

}  // namespace

Medium readVdb(const fs::path& file, const VdbReadOptions& opt) {
  initOpenVdb();
  std::error_code ec;
  if (!fs::exists(file, ec)) throw InputError(file, "file not found");
  if (fs::is_directory(file, ec)) throw InputError(file, "is a directory, not a .vdb file");
  std::optional<VdbGrids> vdb;
  try {
    vdb.emplace(file);  // the structure walk first (vdb_preflight.hpp), then the grids' metadata
  } catch (const InputError&) {
    throw;
  } catch (const std::exception& e) {
    throw InputError(file, fmt::format("not a readable OpenVDB file ({})", e.what()));
  }

  VdbGrids& grids = *vdb;
  auto densityBase = requireGrid(file, grids.all(), opt.densityGrid, "density");
  if (densityBase->getGridClass() == openvdb::GRID_LEVEL_SET)
    throw InputError(file, fmt::format("grid '{}' is a level set, not a fog volume; convert it first "
                                       "(e.g. openvdb::tools::sdfToFogVolume or Houdini's Convert VDB to Fog)",
                                       opt.densityGrid));
  densityBase = grids.full(densityBase);
  if (densityBase->activeVoxelCount() > opt.maxActiveVoxels)
    throw InputError(file, fmt::format("grid '{}' is {}: more than the limit of {} active voxels", opt.densityGrid,
                                       describeGrid(*densityBase), opt.maxActiveVoxels));
  Medium m;
  if (auto g = openvdb::GridBase::grid<openvdb::FloatGrid>(densityBase))
    m = readDensity<openvdb::FloatGrid>(file, g, opt);
  else if (auto d = openvdb::GridBase::grid<openvdb::DoubleGrid>(densityBase))
    m = readDensity<openvdb::DoubleGrid>(file, d, opt);
  else
    throw InputError(file, fmt::format("grid '{}' holds {} values; the density must be a float, double or half scalar grid",
                                       opt.densityGrid, densityBase->valueType()));

  if (opt.albedoGrid) loadColour(file, grids, *opt.albedoGrid, ColourRole::Albedo, opt.defaultEmission, m, m.albedo);
  if (opt.emissionGrid) loadColour(file, grids, *opt.emissionGrid, ColourRole::Emission, opt.defaultEmission, m, m.emission);
  if (opt.refractiveIndexGrid) loadRefractiveIndex(file, grids, *opt.refractiveIndexGrid, m);
  if (opt.anisotropyGrid) loadAnisotropy(file, grids, *opt.anisotropyGrid, m);
  return m;
}

void writeVdb(const fs::path& file, const Medium& medium, const VdbWriteOptions& options) {
  initOpenVdb();
  auto transform = openvdb::math::Transform::createLinearTransform(toVdb(medium.grid.worldFromIndex()));
  const glm::ivec3 o = medium.grid.indexOrigin();
  auto indexOf = [&](uint32_t s) {
    glm::ivec3 v = medium.grid.voxelOfSlot(s) + o;
    return openvdb::Coord(v.x, v.y, v.z);
  };
  auto rgb = [](const VoxelField& f, uint32_t s) { return openvdb::Vec3s(f.at(s, 0), f.at(s, 1), f.at(s, 2)); };

  // Density and sigma_t * Le live where there is extinction.
  auto density = openvdb::FloatGrid::create(0.0f);
  auto emissionSigma = openvdb::Vec3SGrid::create(openvdb::Vec3s(0.0f));
  {
    auto da = density->getAccessor();
    auto sa = emissionSigma->getAccessor();
    for (uint32_t s = 0; s < medium.grid.slotCount(); ++s) {
      float sigma = medium.sigmaT.at(s);
      if (!(sigma > 0.0f)) continue;  // only voxels with extinction are part of the volume
      da.setValue(indexOf(s), sigma);
      sa.setValue(indexOf(s), rgb(medium.emission, s) * sigma);
    }
  }
  // Albedo and Le also on the one-voxel ring (26-neighbourhood) around it: a
  // trilinear lookup in a cell with one dense corner reads all eight corners,
  // and volstyle's own values there are the medium's, not the background 0.
  auto ringTopology = openvdb::MaskGrid::create(false);
  ringTopology->tree().topologyUnion(density->tree());
  openvdb::tools::dilateActiveValues(ringTopology->tree(), 1, openvdb::tools::NN_FACE_EDGE_VERTEX,
                                     openvdb::tools::IGNORE_TILES);
  auto albedo = openvdb::Vec3SGrid::create(openvdb::Vec3s(0.0f));
  auto emission = openvdb::Vec3SGrid::create(openvdb::Vec3s(0.0f));
  {
    auto aa = albedo->getAccessor();
    auto ea = emission->getAccessor();
    for (auto it = ringTopology->tree().cbeginValueOn(); it; ++it) {
      openvdb::Coord c = it.getCoord();
      uint32_t s = medium.grid.slot(glm::ivec3(c.x(), c.y(), c.z()) - o);
      if (s == kInvalidSlot) continue;  // outside the stored bricks: volstyle reads 0 there too
      aa.setValue(c, rgb(medium.albedo, s));
      ea.setValue(c, rgb(medium.emission, s));
    }
  }

  openvdb::GridPtrVec out;
  auto add = [&](openvdb::GridBase::Ptr g, const char* name) {
    g->setName(name);
    g->setTransform(transform->copy());
    g->setGridClass(openvdb::GRID_FOG_VOLUME);
    g->setSaveFloatAsHalf(false);
    out.push_back(g);
  };
  add(density, "density");
  describe(*density, "extinction coefficient sigma_t (density_scale already applied); use at density multiplier 1",
           "per world unit (1/length of the file's world space)");
  if (options.writeAlbedo) {
    albedo->setVectorType(openvdb::VEC_INVARIANT);  // a colour: not transformed with the volume
    add(albedo, "albedo");
    describe(*albedo, "single-scattering albedo rho (RGB), scattering coefficient = rho * sigma_t",
             "dimensionless, 0..1");
  }
  if (options.writeEmission) {
    emission->setVectorType(openvdb::VEC_INVARIANT);
    emissionSigma->setVectorType(openvdb::VEC_INVARIANT);
    add(emission, "emission");
    describe(*emission, "emitted radiance Le (RGB); a voxel emits sigma_t * Le per unit length",
             fmt::format("radiance, scene-linear {}", options.colourSpace).c_str());
    add(emissionSigma, "emission_sigma");
    describe(*emissionSigma,
             "sigma_t * Le (RGB): emitted radiance per unit length, what Blender's Principled Volume Emission Color "
             "expects at Emission Strength 1",
             fmt::format("radiance per world unit, scene-linear {}", options.colourSpace).c_str());
  }

  // The refractive index, when the medium has one: `ior`, background 1, active
  // where n != 1, so reading it back (volume.refractive_index_grid "ior") gives
  // the same dense field and a refracted result renders as it was solved.
  if (!medium.refractiveIndex.empty()) {
    auto ior = openvdb::FloatGrid::create(1.0f);
    auto ia = ior->getAccessor();
    const RefractiveIndexField& n = medium.refractiveIndex;
    for (int z = 0; z < n.dims.z; ++z)
      for (int y = 0; y < n.dims.y; ++y)
        for (int x = 0; x < n.dims.x; ++x)
          if (const float v = n.at({x, y, z}); v != 1.0f) ia.setValue(openvdb::Coord(x + o.x, y + o.y, z + o.z), v);
    add(ior, "ior");
    describe(*ior, "refractive index n: camera rays bend along the ray equation (volstyle: volume.refractive_index_grid)",
             "dimensionless, > 0 (background 1)");
  }

  // The phase's g per voxel, when the medium has one: `anisotropy`, on the
  // albedo's voxels (volume.anisotropy_grid "anisotropy" reads it back).
  if (!medium.anisotropyField.values.empty()) {
    auto phase = openvdb::FloatGrid::create(0.0f);
    auto pa = phase->getAccessor();
    for (auto it = ringTopology->tree().cbeginValueOn(); it; ++it) {
      const openvdb::Coord c = it.getCoord();
      const uint32_t s = medium.grid.slot(glm::ivec3(c.x(), c.y(), c.z()) - o);
      if (s != kInvalidSlot) pa.setValue(c, medium.anisotropyField.at(s));
    }
    add(phase, "anisotropy");
    describe(*phase, "Henyey-Greenstein asymmetry g of the phase function (volstyle: volume.anisotropy_grid)",
             "dimensionless, in (-1, 1)");
  }

  openvdb::MetaMap meta;
  meta.insertMeta("creator", openvdb::StringMetadata(softwareVersion()));
  if (!options.jobId.empty()) meta.insertMeta("volstyle:job_id", openvdb::StringMetadata(options.jobId));
  meta.insertMeta("volstyle:colorspace", openvdb::StringMetadata(options.colourSpace));
  std::string names;
  for (const auto& g : out) names += (names.empty() ? "" : ", ") + g->getName();
  meta.insertMeta("volstyle:grids", openvdb::StringMetadata(names));
  meta.insertMeta("volstyle:conventions",
                  openvdb::StringMetadata("voxel values sit at integer index coordinates (OpenVDB); renderers that "
                                          "sample voxel i at i+0.5 (Cycles) need a -0.5 voxel shift; single scattering, "
                                          "isotropic phase; see jobs/recipes/README.md"));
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
    throw OutputError(file, fmt::format("cannot write OpenVDB file ({}){}", e.what(), writeErrnoText()));
  }
}

}  // namespace volstyle
