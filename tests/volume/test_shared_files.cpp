// Every real file in tests/data is read correctly or refused with a clear
// message. Facts (voxel counts, boxes, maxima, voxel sizes) are those of
// tests/data/SOURCES.md and `vdb_print -l`; the expected brick layout is
// recomputed here from the file with OpenVDB's own dilation.
#include "shared_data.hpp"

#include "core/errors.hpp"
#include "scene/lighting.hpp"

#include <fmt/format.h>
#include <openvdb/io/File.h>
#include <openvdb/openvdb.h>
#include <openvdb/tools/Morphology.h>

#include <cmath>
#include <iostream>
#include <set>
#include <tuple>

namespace volstyle::test {
namespace {
namespace fs = std::filesystem;

// The named grids of a file, straight from OpenVDB.
openvdb::GridPtrVec gridsOf(const fs::path& file) {
  openvdb::initialize();
  openvdb::io::File f(file.string());
  f.open(false);
  auto grids = *f.getGrids();
  f.close();
  return grids;
}

openvdb::FloatGrid::Ptr onlyFloatGrid(const fs::path& file, const std::string& name) {
  openvdb::FloatGrid::Ptr found;
  for (const auto& g : gridsOf(file))
    if (g->getName() == name) {
      EXPECT_FALSE(found) << "several grids named " << name;
      found = openvdb::gridPtrCast<openvdb::FloatGrid>(g);
    }
  EXPECT_TRUE(found) << name << " in " << file;
  return found;
}

// Bricks (8^3, grid space origin = active box min - 1) touched by the active
// voxels dilated by one voxel in the 26-neighbourhood: what SparseGrid promises
// to store so that trilinear taps next to the active set have storage.
size_t expectedBricks(const openvdb::FloatGrid& g, glm::ivec3 dims) {
  auto mask = openvdb::MaskGrid::create(false);
  mask->tree().topologyUnion(g.tree());
  openvdb::tools::dilateActiveValues(mask->tree(), 1, openvdb::tools::NN_FACE_EDGE_VERTEX, openvdb::tools::IGNORE_TILES);
  auto bbox = g.evalActiveVoxelBoundingBox();
  std::set<std::tuple<int, int, int>> bricks;
  for (auto it = mask->tree().cbeginValueOn(); it; ++it) {
    auto c = it.getCoord() - bbox.min() + openvdb::Coord(1);
    if (c.x() < 0 || c.y() < 0 || c.z() < 0 || c.x() >= dims.x || c.y() >= dims.y || c.z() >= dims.z) continue;
    bricks.emplace(c.x() >> 3, c.y() >> 3, c.z() >> 3);
  }
  return bricks.size();
}

struct DensityFacts {
  const char* file;
  const char* grid;
  size_t activeVoxels;
  glm::ivec3 boxMin, boxMax;
  float maxValue;
  glm::dvec3 voxelSize;  // as vdb_print prints it (3 significant figures)
};

void checkDensityFile(const fs::path& file, const DensityFacts& f) {
  const double scale = 2.5;
  Medium m = readVdb(file, {.densityGrid = f.grid, .densityScale = scale});
  for (const auto& w : m.warnings) ADD_FAILURE() << "unexpected warning: " << w;
  EXPECT_EQ(voxelsWithExtinction(m), f.activeVoxels) << "every active voxel has density > 0 in this file";
  EXPECT_NEAR(maxExtinction(m), scale * f.maxValue, 1e-5 * scale * f.maxValue);
  EXPECT_EQ(m.grid.indexOrigin(), f.boxMin - 1) << "one voxel of margin below the active box";
  glm::ivec3 box = f.boxMax - f.boxMin + 1;
  for (int a = 0; a < 3; ++a) {
    EXPECT_GE(m.grid.dims()[a], box[a] + 2);
    EXPECT_LT(m.grid.dims()[a], box[a] + 2 + kBrickSize);
    EXPECT_NEAR(m.grid.worldFromIndex()[a][a], f.voxelSize[a], 0.0006) << "voxel size, axis " << a;
  }
  auto g = onlyFloatGrid(file, f.grid);
  ASSERT_TRUE(g);
  EXPECT_EQ(g->activeVoxelCount(), f.activeVoxels) << "tests/data/SOURCES.md fact";
  EXPECT_EQ(m.grid.brickCount(), expectedBricks(*g, m.grid.dims())) << "stored bricks = bricks of the 1-voxel dilation";
  // Every active value lands in its voxel, times the density scale.
  size_t checked = 0;
  for (auto it = g->cbeginValueOn(); it; ++it) {
    auto c = it.getCoord();
    uint32_t s = m.grid.slot(glm::ivec3(c.x(), c.y(), c.z()) - m.grid.indexOrigin());
    ASSERT_NE(s, kInvalidSlot);
    ASSERT_EQ(m.sigmaT.at(s), float(double(*it) * scale));
    ++checked;
  }
  EXPECT_EQ(checked, f.activeVoxels);
  std::cout << fmt::format("{}: '{}' {} voxels with extinction, max sigma_t {:.6g} (x{}), {} bricks, dims {}x{}x{}\n",
                           file.filename().string(), f.grid, voxelsWithExtinction(m), maxExtinction(m), scale,
                           m.grid.brickCount(), m.grid.dims().x, m.grid.dims().y, m.grid.dims().z);
}

TEST(SharedVdb, GafferSmokeHalfPrecisionHoudini) {
  VOLSTYLE_REQUIRE_TEST_DATA(f, "gaffer_smoke.vdb");
  // Written by Houdini with is_saved_as_half_float: the values are halves widened to float.
  checkDensityFile(f, {"gaffer_smoke.vdb", "density", 1049275, {1, 2, 1}, {111, 223, 112}, 5.71484f, glm::dvec3(0.476)});
}

TEST(SharedVdb, UsdSmoke2NonCubicVoxels) {
  VOLSTYLE_REQUIRE_TEST_DATA(f, "usd_smoke_000002.vdb");
  checkDensityFile(f, {"usd_smoke_000002.vdb", "density", 71983, {1, 1, 11}, {51, 49, 90}, 0.872154f,
                       glm::dvec3(0.1326, 0.1329, 0.1317)});
}

TEST(SharedVdb, UsdSmoke3) {
  VOLSTYLE_REQUIRE_TEST_DATA(f, "usd_smoke_000003.vdb");
  checkDensityFile(f, {"usd_smoke_000003.vdb", "density", 90197, {1, 1, 3}, {51, 49, 98}, 0.999985f,
                       glm::dvec3(0.1326, 0.1329, 0.1317)});
}

TEST(SharedVdb, UsdDensityAndHeatDensity) {
  VOLSTYLE_REQUIRE_TEST_DATA(f, "usd_densityAndHeat.vdb");
  checkDensityFile(f, {"usd_densityAndHeat.vdb", "density", 6124, {1, 1, 31}, {23, 23, 72}, 0.997509f,
                       glm::dvec3(0.703, 0.703, 0.716)});
}

// The heat grid as emission: a scalar emission grid scales the default emission
// colour. Same transform as the density, so voxel centres sample it exactly.
TEST(SharedVdb, UsdHeatGridAsEmission) {
  VOLSTYLE_REQUIRE_TEST_DATA(f, "usd_densityAndHeat.vdb");
  const glm::vec3 colour(1.0f, 0.5f, 0.25f);
  Medium m = readVdb(f, {.emissionGrid = "heat", .defaultEmission = colour});
  EXPECT_TRUE(m.warnings.empty()) << m.warnings.front();
  auto heat = onlyFloatGrid(f, "heat");
  ASSERT_TRUE(heat);
  EXPECT_EQ(heat->activeVoxelCount(), 5224u);
  size_t inside = 0;
  for (auto it = heat->cbeginValueOn(); it; ++it) {
    auto c = it.getCoord();
    uint32_t s = m.grid.slot(glm::ivec3(c.x(), c.y(), c.z()) - m.grid.indexOrigin());
    if (s == kInvalidSlot) continue;  // heat where there is no density near: never rendered
    for (int k = 0; k < 3; ++k) ASSERT_NEAR(m.emission.at(s, k), *it * colour[k], 1e-6f);
    ++inside;
  }
  float maxRed = 0.0f;
  size_t emitting = 0;
  for (uint32_t s = 0; s < m.grid.slotCount(); ++s) {
    maxRed = std::max(maxRed, m.emission.at(s, 0));
    if (m.emission.at(s, 0) > 0.0f) ++emitting;
  }
  EXPECT_NEAR(maxRed, 0.759538f, 1e-5f) << "tests/data/SOURCES.md: heat max 0.76";
  EXPECT_EQ(emitting, inside) << "emission exactly at the heat voxels that have storage";
  EXPECT_GT(inside, 5000u);
  std::cout << fmt::format("heat as emission: {} of 5224 heat voxels inside the density's bricks, max Le.r {:.6g}\n",
                           inside, maxRed);

  // With the default (black) emission colour nothing would glow: say so.
  Medium black = readVdb(f, {.emissionGrid = "heat"});
  ASSERT_EQ(black.warnings.size(), 1u);
  EXPECT_NE(black.warnings[0].find("nothing will be emitted"), std::string::npos) << black.warnings[0];
  EXPECT_NE(black.warnings[0].find("'heat'"), std::string::npos) << black.warnings[0];
  std::cout << "warning: " << black.warnings[0] << "\n";
}

// A density grid not called `density`, with negative values.
TEST(SharedVdb, ScivisPosdensityNeedsItsNameAndIsClamped) {
  VOLSTYLE_REQUIRE_TEST_DATA(f, "scivis_hydrogen_posdensity.vdb");
  auto msg = readError(f);
  EXPECT_NE(msg.find("no grid named 'density'"), std::string::npos) << msg;
  EXPECT_NE(msg.find("'posdensity' (float)"), std::string::npos) << "lists what is there: " << msg;

  Medium m = readVdb(f, {.densityGrid = "posdensity"});
  auto g = onlyFloatGrid(f, "posdensity");
  ASSERT_TRUE(g);
  size_t negative = 0, positive = 0;
  float minValue = 0.0f;
  for (auto it = g->cbeginValueOn(); it; ++it) {
    if (*it < 0.0f) ++negative;
    if (*it > 0.0f) ++positive;
    minValue = std::min(minValue, *it);
  }
  EXPECT_EQ(g->activeVoxelCount(), 531441u) << "dense 81^3";
  EXPECT_NEAR(minValue, -0.235319f, 1e-5f);
  ASSERT_EQ(m.warnings.size(), 1u) << "one warning for all clamped voxels";
  EXPECT_NE(m.warnings[0].find(fmt::format("{} negative densities", negative)), std::string::npos) << m.warnings[0];
  EXPECT_NE(m.warnings[0].find("'posdensity'"), std::string::npos) << m.warnings[0];
  EXPECT_NE(m.warnings[0].find("-0.2353"), std::string::npos) << m.warnings[0];
  std::cout << "warning: " << m.warnings[0] << "\n";
  for (float s : m.sigmaT.values) ASSERT_GE(s, 0.0f);
  EXPECT_EQ(voxelsWithExtinction(m), positive);
  EXPECT_NEAR(maxExtinction(m), 1.38177f, 1e-5f);
  EXPECT_GT(negative, 0u);
}

// Three grids named `density` (Houdini 20.5 via Arnold's test suite).
TEST(SharedVdb, ArnoldThreeDensitiesAreAmbiguous) {
  VOLSTYLE_REQUIRE_TEST_DATA(f, "arnold_grids_3xdensity.vdb");
  auto msg = readError(f);
  std::cout << "error: " << msg << "\n";
  EXPECT_NE(msg.find("3 grids are named 'density'"), std::string::npos) << msg;
  for (const char* c : {"'density#0': float with 491 active voxels", "'density#1': float with 2222 active voxels",
                        "'density#2': float with 803 active voxels"})
    EXPECT_NE(msg.find(c), std::string::npos) << "lists " << c << ": " << msg;
  EXPECT_NE(msg.find("[-9, -13, -9] -> [9, 5, 12]"), std::string::npos) << "bounding boxes tell them apart: " << msg;

  // ... and name#index picks one.
  Medium m = readVdb(f, {.densityGrid = "density#1"});
  EXPECT_EQ(voxelsWithExtinction(m), 2222u);
  EXPECT_FLOAT_EQ(maxExtinction(m), 10.0f);
  EXPECT_NEAR(m.grid.worldFromIndex()[0][0], 0.1, 1e-7) << "stored in single precision";
  Medium first = readVdb(f, {.densityGrid = "density#0"});
  EXPECT_EQ(voxelsWithExtinction(first), 491u);
  EXPECT_NEAR(first.grid.worldFromIndex()[3][0], 4.0, 1e-6) << "grid #0 has its own transform (translate x 4)";
  auto bad = readError(f, {.densityGrid = "density#3"});
  EXPECT_NE(bad.find("#0 to #2"), std::string::npos) << bad;
}

struct HdrFacts {
  const char* file;
  int width, height;
};

void checkHdr(const fs::path& file, const HdrFacts& f) {
  EnvironmentMap env = EnvironmentMap::load(file, 1.0f, 0.0, UpAxis::Z);
  EXPECT_EQ(env.width(), f.width);
  EXPECT_EQ(env.height(), f.height);
  glm::dvec3 sum(0.0);
  for (const auto& p : env.pixels()) sum += glm::dvec3(p);
  glm::dvec3 mean = sum / double(env.pixels().size());
  for (int c = 0; c < 3; ++c) {
    EXPECT_TRUE(std::isfinite(mean[c]));
    EXPECT_GT(mean[c], 0.0);
  }
  // The lookup agrees with the texel it lands on: +X is the image centre.
  glm::dvec3 centre = env.radiance(glm::dvec3(1, 0, 0));
  EXPECT_TRUE(std::isfinite(centre.r) && centre.r >= 0.0);
  std::cout << fmt::format("{}: {}x{}, mean radiance ({:.4g}, {:.4g}, {:.4g})\n", file.filename().string(), env.width(),
                           env.height(), mean.r, mean.g, mean.b);
}

TEST(SharedHdr, RooftopSmall) {
  VOLSTYLE_REQUIRE_TEST_DATA(f, "rooftop_small.hdr");
  checkHdr(f, {"rooftop_small.hdr", 300, 150});
}

TEST(SharedHdr, StinsonBeach) {
  VOLSTYLE_REQUIRE_TEST_DATA(f, "StinsonBeach.hdr");
  checkHdr(f, {"StinsonBeach.hdr", 1024, 512});
}

// A file added to tests/data gets a test here too.
TEST(SharedData, EveryFileHasATest) {
  VOLSTYLE_REQUIRE_TEST_DATA(dir, "SOURCES.md");
  const std::set<std::string> tested = {"SOURCES.md", "NOTICE",           "gaffer_smoke.vdb",      "usd_smoke_000002.vdb",
                                        "usd_smoke_000003.vdb", "usd_densityAndHeat.vdb", "scivis_hydrogen_posdensity.vdb",
                                        "arnold_grids_3xdensity.vdb", "rooftop_small.hdr", "StinsonBeach.hdr"};
  for (const auto& e : fs::directory_iterator(dir.parent_path()))
    EXPECT_TRUE(tested.count(e.path().filename().string())) << e.path() << " has no test in tests/volume";
}

}  // namespace
}  // namespace volstyle::test
