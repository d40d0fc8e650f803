// Albedo and emission from grids as DCCs write them: Houdini `Cd` (vec3) or
// `Cd.x/.y/.z` (split), Blender `color` / `flame` / `temperature` / `heat`,
// scalar grids, double and half precision. Files are written here with OpenVDB.
#include "shared_data.hpp"

#include "core/errors.hpp"

#include <fmt/format.h>
#include <openvdb/io/File.h>
#include <openvdb/openvdb.h>

#include <cmath>
#include <iostream>
#include <limits>

namespace volstyle::test {
namespace {
namespace fs = std::filesystem;

constexpr int kN = 6;  // active box [0, kN)^3

// A linear ramp per channel: trilinear interpolation reproduces it exactly,
// wherever and at whatever resolution it is sampled. Inside (0, 1) on the
// density's voxels and their ring (world -1 .. kN), so no albedo is clamped.
glm::dvec3 ramp(glm::dvec3 world) {
  return {0.15 + 0.1 * world.x, 0.5 - 0.05 * world.y, 0.2 + 0.03 * world.x + 0.04 * world.z};
}

openvdb::FloatGrid::Ptr densityGrid(double voxel = 1.0) {
  auto g = openvdb::FloatGrid::create(0.0f);
  g->setName("density");
  g->setGridClass(openvdb::GRID_FOG_VOLUME);
  g->setTransform(openvdb::math::Transform::createLinearTransform(voxel));
  auto a = g->getAccessor();
  for (int z = 0; z < kN; ++z)
    for (int y = 0; y < kN; ++y)
      for (int x = 0; x < kN; ++x) a.setValue({x, y, z}, 1.0f);
  return g;
}

// A grid of `ValueT` holding f(world) on a box covering the density's voxels
// and their neighbours, in its own transform (voxel size `voxel`).
template <class GridT, class F>
typename GridT::Ptr fieldGrid(const std::string& name, F f, double voxel = 1.0) {
  auto g = GridT::create(typename GridT::ValueType(0));
  g->setName(name);
  g->setTransform(openvdb::math::Transform::createLinearTransform(voxel));
  auto a = g->getAccessor();
  int lo = int(std::floor(-2.0 / voxel)), hi = int(std::ceil((kN + 1.0) / voxel));
  for (int z = lo; z <= hi; ++z)
    for (int y = lo; y <= hi; ++y)
      for (int x = lo; x <= hi; ++x) a.setValue({x, y, z}, f(glm::dvec3(x, y, z) * voxel));
  return g;
}

template <class VecGridT>
typename VecGridT::Ptr rampGrid(const std::string& name, double voxel = 1.0) {
  using V = typename VecGridT::ValueType;
  using E = typename V::value_type;
  return fieldGrid<VecGridT>(name, [](glm::dvec3 w) {
    glm::dvec3 c = ramp(w);
    return V(E(c.x), E(c.y), E(c.z));
  }, voxel);
}

template <class ScalarGridT>
typename ScalarGridT::Ptr rampComponent(const std::string& name, int axis, double voxel = 1.0) {
  using E = typename ScalarGridT::ValueType;
  return fieldGrid<ScalarGridT>(name, [axis](glm::dvec3 w) { return E(ramp(w)[axis]); }, voxel);
}

fs::path writeFile(const std::string& name, const openvdb::GridPtrVec& grids) {
  openvdb::initialize();
  fs::path f = tempDir() / name;
  openvdb::io::File(f.string()).write(grids);
  return f;
}

glm::dvec3 worldOf(const Medium& m, uint32_t s) {
  return glm::dvec3(m.grid.worldFromGrid() * glm::dvec4(glm::dvec3(m.grid.voxelOfSlot(s)), 1.0));
}

// Max abs difference between a field and expected(world) over the voxels with
// extinction and their 26 neighbours (everything a trilinear render reads).
double maxError(const Medium& m, const VoxelField& field, const std::function<glm::dvec3(glm::dvec3)>& expected) {
  double err = 0.0;
  size_t n = 0;
  for (uint32_t s = 0; s < m.grid.slotCount(); ++s) {
    glm::ivec3 v = m.grid.voxelOfSlot(s);
    bool near = false;
    for (int dz = -1; dz <= 1 && !near; ++dz)
      for (int dy = -1; dy <= 1 && !near; ++dy)
        for (int dx = -1; dx <= 1 && !near; ++dx) {
          uint32_t t = m.grid.slot(v + glm::ivec3(dx, dy, dz));
          near = t != kInvalidSlot && m.sigmaT.at(t) > 0.0f;
        }
    if (!near) continue;
    glm::dvec3 e = expected(worldOf(m, s));
    for (int c = 0; c < 3; ++c) err = std::max(err, std::abs(double(field.at(s, c)) - e[c]));
    ++n;
  }
  EXPECT_EQ(n, size_t((kN + 2) * (kN + 2) * (kN + 2)));
  return err;
}

TEST(ColourGrids, HoudiniCdVec3AsAlbedo) {
  fs::path f = writeFile("houdini_cd.vdb", {densityGrid(), rampGrid<openvdb::Vec3SGrid>("Cd")});
  Medium m = readVdb(f, {.albedoGrid = "Cd"});
  EXPECT_TRUE(m.warnings.empty());
  EXPECT_LT(maxError(m, m.albedo, ramp), 1e-6);
}

TEST(ColourGrids, HoudiniSplitCdFoundByBaseName) {
  fs::path f = writeFile("houdini_cd_split.vdb", {densityGrid(), rampComponent<openvdb::FloatGrid>("Cd.x", 0),
                                                  rampComponent<openvdb::FloatGrid>("Cd.y", 1),
                                                  rampComponent<openvdb::FloatGrid>("Cd.z", 2)});
  Medium m = readVdb(f, {.albedoGrid = "Cd"});
  EXPECT_LT(maxError(m, m.albedo, ramp), 1e-6);
  Medium e = readVdb(f, {.emissionGrid = "Cd"});
  EXPECT_LT(maxError(e, e.emission, ramp), 1e-6) << "the same for emission (RGB, not scaled)";

  auto msg = readError(f, {.albedoGrid = "Cd.y"});
  std::cout << "error: " << msg << "\n";
  EXPECT_NE(msg.find("one component of the vector 'Cd'"), std::string::npos) << msg;
  EXPECT_NE(msg.find("ask for 'Cd'"), std::string::npos) << msg;
}

TEST(ColourGrids, IncompleteSplitVectorIsRefused) {
  fs::path f = writeFile("houdini_cd_xy.vdb", {densityGrid(), rampComponent<openvdb::FloatGrid>("Cd.x", 0),
                                               rampComponent<openvdb::FloatGrid>("Cd.y", 1)});
  auto msg = readError(f, {.albedoGrid = "Cd"});
  std::cout << "error: " << msg << "\n";
  EXPECT_NE(msg.find("only Cd.x, Cd.y exist (Cd.z missing)"), std::string::npos) << msg;
}

TEST(ColourGrids, BlenderColorAndFlameAsEmission) {
  // Blender's smoke cache: vec3 `color`, scalar `flame`, `heat`, `temperature`.
  auto flame = fieldGrid<openvdb::FloatGrid>("flame", [](glm::dvec3 w) { return float(0.2 + 0.1 * w.x + 0.05 * w.z); });
  fs::path f = writeFile("blender_smoke.vdb", {densityGrid(), rampGrid<openvdb::Vec3SGrid>("color"), flame,
                                               rampComponent<openvdb::FloatGrid>("temperature", 0),
                                               rampComponent<openvdb::FloatGrid>("heat", 1)});
  Medium colour = readVdb(f, {.emissionGrid = "color"});
  EXPECT_LT(maxError(colour, colour.emission, ramp), 1e-6) << "vec3 emission is Le as written";

  const glm::vec3 fire(4.0f, 1.5f, 0.25f);
  Medium m = readVdb(f, {.emissionGrid = "flame", .defaultEmission = fire});
  EXPECT_TRUE(m.warnings.empty());
  EXPECT_LT(maxError(m, m.emission, [&](glm::dvec3 w) { return (0.2 + 0.1 * w.x + 0.05 * w.z) * glm::dvec3(fire); }), 1e-5)
      << "a scalar emission grid scales the default emission colour";
  for (const char* scalar : {"temperature", "heat"}) {
    Medium t = readVdb(f, {.emissionGrid = scalar, .defaultEmission = glm::vec3(1.0f)});
    int axis = std::string(scalar) == "temperature" ? 0 : 1;
    EXPECT_LT(maxError(t, t.emission, [&](glm::dvec3 w) { return glm::dvec3(ramp(w)[axis]); }), 1e-6) << scalar;
  }
  Medium black = readVdb(f, {.emissionGrid = "flame"});
  ASSERT_EQ(black.warnings.size(), 1u);
  EXPECT_NE(black.warnings[0].find("nothing will be emitted"), std::string::npos) << black.warnings[0];
}

TEST(ColourGrids, ScalarAlbedoIsGrey) {
  fs::path f = writeFile("grey.vdb", {densityGrid(), rampComponent<openvdb::FloatGrid>("albedo_scalar", 1)});
  Medium m = readVdb(f, {.albedoGrid = "albedo_scalar"});
  EXPECT_LT(maxError(m, m.albedo, [](glm::dvec3 w) { return glm::dvec3(ramp(w)[1]); }), 1e-6);
  // The density itself as albedo (a scalar grid like any other).
  Medium d = readVdb(f, {.albedoGrid = "density"});
  for (uint32_t s = 0; s < d.grid.slotCount(); ++s)
    if (d.sigmaT.at(s) > 0.0f) ASSERT_EQ(d.albedo.at(s, 0), d.sigmaT.at(s));
}

// Colour grids in double and half precision, and at their own (coarser) resolution:
// sampled trilinearly in world space at the density's voxel centres.
TEST(ColourGrids, DoubleHalfAndOtherResolution) {
  auto half = rampGrid<openvdb::Vec3SGrid>("Cd_half");
  half->setSaveFloatAsHalf(true);
  auto halfScalar = rampComponent<openvdb::FloatGrid>("flame_half", 2);
  halfScalar->setSaveFloatAsHalf(true);
  fs::path f = writeFile("precision.vdb",
                         {densityGrid(0.5), rampGrid<openvdb::Vec3DGrid>("Cd_double"), half, halfScalar,
                          rampComponent<openvdb::DoubleGrid>("Cd2.x", 0), rampComponent<openvdb::DoubleGrid>("Cd2.y", 1),
                          rampComponent<openvdb::DoubleGrid>("Cd2.z", 2), rampGrid<openvdb::Vec3SGrid>("Cd_coarse", 1.5)});
  Medium d = readVdb(f, {.albedoGrid = "Cd_double"});
  EXPECT_LT(maxError(d, d.albedo, ramp), 1e-6);
  Medium h = readVdb(f, {.albedoGrid = "Cd_half", .emissionGrid = "flame_half", .defaultEmission = glm::vec3(1.0f)});
  EXPECT_LT(maxError(h, h.albedo, ramp), 1e-3) << "half: 11-bit mantissa";
  EXPECT_GT(maxError(h, h.albedo, ramp), 0.0) << "really stored as half";
  EXPECT_LT(maxError(h, h.emission, [](glm::dvec3 w) { return glm::dvec3(ramp(w)[2]); }), 1e-3);
  Medium s = readVdb(f, {.albedoGrid = "Cd2"});
  EXPECT_LT(maxError(s, s.albedo, ramp), 1e-6) << "double split vector";
  Medium c = readVdb(f, {.albedoGrid = "Cd_coarse"});
  EXPECT_LT(maxError(c, c.albedo, ramp), 1e-5) << "coarser grid, own transform";
}

TEST(ColourGrids, OutOfRangeValuesAreClampedWithAWarning) {
  auto bright = fieldGrid<openvdb::Vec3SGrid>("Cd", [](glm::dvec3 w) { return openvdb::Vec3s(float(w.x * 0.3), -0.5f, 0.5f); });
  auto nan = fieldGrid<openvdb::FloatGrid>("flame", [](glm::dvec3 w) {
    return w.x > 3 ? std::numeric_limits<float>::quiet_NaN() : float(w.x - 1);
  });
  fs::path f = writeFile("out_of_range.vdb", {densityGrid(), bright, nan});
  Medium m = readVdb(f, {.albedoGrid = "Cd", .emissionGrid = "flame", .defaultEmission = glm::vec3(1.0f)});
  ASSERT_EQ(m.warnings.size(), 2u);
  for (const auto& w : m.warnings) std::cout << "warning: " << w << "\n";
  EXPECT_NE(m.warnings[0].find("albedo from the vec3s grid 'Cd'"), std::string::npos) << m.warnings[0];
  EXPECT_NE(m.warnings[0].find("negative"), std::string::npos) << m.warnings[0];
  EXPECT_NE(m.warnings[0].find("above 1"), std::string::npos) << m.warnings[0];
  EXPECT_NE(m.warnings[1].find("non-finite"), std::string::npos) << m.warnings[1];
  for (uint32_t s = 0; s < m.grid.slotCount(); ++s)
    for (int c = 0; c < 3; ++c) {
      ASSERT_GE(m.albedo.at(s, c), 0.0f);
      ASSERT_LE(m.albedo.at(s, c), 1.0f);
      ASSERT_TRUE(std::isfinite(m.emission.at(s, c)) && m.emission.at(s, c) >= 0.0f);
    }
}

TEST(ColourGrids, BadTypesMissingAndAmbiguousNames) {
  auto ints = openvdb::Int32Grid::create(0);
  ints->setName("Cd");
  ints->tree().setValue({0, 0, 0}, 3);
  auto c1 = rampGrid<openvdb::Vec3SGrid>("color");
  auto c2 = rampGrid<openvdb::Vec3SGrid>("color");
  fs::path f = writeFile("bad_colour.vdb", {densityGrid(), ints, c1, c2});
  auto type = readError(f, {.albedoGrid = "Cd"});
  EXPECT_NE(type.find("grid 'Cd' (int32) for the albedo must be a vec3 grid"), std::string::npos) << type;
  auto missing = readError(f, {.emissionGrid = "flame"});
  EXPECT_NE(missing.find("no grid named 'flame' (nor 'flame.x/.y/.z') for the emission"), std::string::npos) << missing;
  EXPECT_NE(missing.find("'color' (vec3s)"), std::string::npos) << missing;
  auto ambiguous = readError(f, {.emissionGrid = "color"});
  EXPECT_NE(ambiguous.find("2 grids are named 'color', the emission is ambiguous"), std::string::npos) << ambiguous;
  Medium picked = readVdb(f, {.emissionGrid = "color#1"});
  EXPECT_LT(maxError(picked, picked.emission, ramp), 1e-6);
}

// Negative and NaN densities in one file: clamped, one warning naming both.
TEST(DensityGrids, NegativeAndNanDensitiesOneWarning) {
  auto g = densityGrid();
  g->tree().setValue({1, 1, 1}, -0.25f);
  g->tree().setValue({2, 1, 1}, std::numeric_limits<float>::quiet_NaN());
  g->tree().setValue({3, 1, 1}, std::numeric_limits<float>::infinity());
  fs::path f = writeFile("negative_nan.vdb", {g});
  Medium m = readVdb(f);
  ASSERT_EQ(m.warnings.size(), 1u);
  std::cout << "warning: " << m.warnings[0] << "\n";
  EXPECT_NE(m.warnings[0].find("3 of 216 active voxels clamped to 0: 1 negative densities (min -0.25) and 2 non-finite"),
            std::string::npos)
      << m.warnings[0];
  EXPECT_EQ(voxelsWithExtinction(m), size_t(kN * kN * kN - 3));
}

// Double and half density grids read as the same extinction; the resampling
// path (maxResolution) works for double grids too.
TEST(DensityGrids, DoubleAndHalfPrecision) {
  auto f = densityGrid();
  auto d = fieldGrid<openvdb::DoubleGrid>("density", [](glm::dvec3 w) { return 0.25 + 0.01 * (w.x + 2 * w.y + 3 * w.z); });
  auto h = fieldGrid<openvdb::FloatGrid>("density", [](glm::dvec3 w) { return float(0.25 + 0.01 * (w.x + 2 * w.y + 3 * w.z)); });
  h->setSaveFloatAsHalf(true);
  fs::path fd = writeFile("density_double.vdb", {d}), fh = writeFile("density_half.vdb", {h});
  Medium md = readVdb(fd, {.densityScale = 2.0}), mh = readVdb(fh, {.densityScale = 2.0});
  ASSERT_EQ(voxelsWithExtinction(md), voxelsWithExtinction(mh));
  double maxRel = 0.0;
  for (uint32_t s = 0; s < md.grid.slotCount(); ++s) {
    if (md.sigmaT.at(s) == 0.0f) continue;
    glm::dvec3 w = worldOf(md, s);
    double expected = 2.0 * (0.25 + 0.01 * (w.x + 2 * w.y + 3 * w.z));
    ASSERT_NEAR(md.sigmaT.at(s), expected, 1e-6 * expected);
    uint32_t t = mh.grid.slot(md.grid.voxelOfSlot(s) + md.grid.indexOrigin() - mh.grid.indexOrigin());
    ASSERT_NE(t, kInvalidSlot);
    maxRel = std::max(maxRel, std::abs(mh.sigmaT.at(t) - expected) / expected);
  }
  EXPECT_LT(maxRel, 1e-3) << "half: 11-bit mantissa";
  EXPECT_GT(maxRel, 1e-7) << "really stored as half";
  Medium coarse = readVdb(fd, {.maxResolution = 4});
  EXPECT_GT(voxelsWithExtinction(coarse), 0u);
  EXPECT_LT(voxelsWithExtinction(coarse), voxelsWithExtinction(md));
}

}  // namespace
}  // namespace volstyle::test
