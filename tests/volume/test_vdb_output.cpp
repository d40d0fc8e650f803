// The VDB volstyle writes is what DCCs expect: standard grid names and types,
// fog volumes with background 0, the medium's transform, file and grid
// metadata; it reads back with the documented grids; OpenVDB's own vdb_print
// lists it; a DCC's trilinear lookup of albedo/emission matches volstyle's.
#include "shared_data.hpp"

#include "core/errors.hpp"
#include "core/version.hpp"
#include "volume/generate.hpp"

#include <fmt/format.h>
#include <openvdb/io/File.h>
#include <openvdb/openvdb.h>
#include <openvdb/tools/Interpolation.h>

#include <cstdio>
#include <iostream>
#include <random>
#include <set>

namespace volstyle::test {
namespace {
namespace fs = std::filesystem;

// The bundled example's cloud with albedo and emission that vary per voxel
// (also on the empty voxels next to the cloud, as after a stylization).
Medium stylizedCloud() {
  Medium m = proceduralCloud(40, 6.0, 11);
  for (uint32_t s = 0; s < m.grid.slotCount(); ++s) {
    glm::vec3 v(m.grid.voxelOfSlot(s));
    m.albedo.at(s, 0) = 0.2f + 0.015f * v.x;
    m.albedo.at(s, 1) = 0.9f - 0.01f * v.y;
    m.albedo.at(s, 2) = 0.5f + 0.4f * std::sin(0.3f * v.z);
    m.emission.at(s, 0) = 0.1f * v.y;
    m.emission.at(s, 1) = 0.05f * v.x;
    m.emission.at(s, 2) = 1.0f + 0.02f * v.z;
  }
  return m;
}

struct WrittenFile {
  fs::path path;
  Medium medium;
};

const WrittenFile& written() {
  static WrittenFile w = [] {
    WrittenFile f{tempDir() / "stylized.vdb", stylizedCloud()};
    writeVdb(f.path, f.medium, {.metadata = {{"volstyle:unknowns", "emission+albedo"}}, .jobId = "shot010_cloud"});
    return f;
  }();
  return w;
}

openvdb::GridBase::Ptr readGrid(openvdb::io::File& file, const std::string& name) {
  auto g = file.readGrid(name);
  EXPECT_TRUE(g) << name;
  return g;
}

TEST(VdbOutput, DocumentedGridsTypesClassesAndMetadata) {
  const auto& w = written();
  openvdb::initialize();
  openvdb::io::File file(w.path.string());
  file.open();
  std::set<std::string> names;  // OpenVDB lists names sorted
  for (auto it = file.beginName(); it != file.endName(); ++it) names.insert(it.gridName());
  EXPECT_EQ(names, (std::set<std::string>{"density", "albedo", "emission", "emission_sigma"}));

  auto meta = file.getMetadata();
  EXPECT_EQ(meta->metaValue<std::string>("creator"), softwareVersion());
  EXPECT_EQ(meta->metaValue<std::string>("volstyle:job_id"), "shot010_cloud");
  EXPECT_EQ(meta->metaValue<std::string>("volstyle:colorspace"), "lin_rec709");
  EXPECT_EQ(meta->metaValue<std::string>("volstyle:grids"), "density, albedo, emission, emission_sigma");
  EXPECT_EQ(meta->metaValue<std::string>("volstyle:unknowns"), "emission+albedo") << "extra metadata as given";
  EXPECT_NE(meta->metaValue<std::string>("volstyle:conventions").find("-0.5 voxel shift"), std::string::npos);

  const glm::dmat4& worldFromIndex = w.medium.grid.worldFromIndex();
  for (const auto& name : names) {
    auto g = readGrid(file, name);
    EXPECT_EQ(g->getGridClass(), openvdb::GRID_FOG_VOLUME) << name;
    EXPECT_FALSE(g->metaValue<std::string>("volstyle:meaning").empty()) << name;
    EXPECT_FALSE(g->metaValue<std::string>("volstyle:units").empty()) << name;
    auto m = g->transform().baseMap()->getAffineMap()->getMat4();
    for (int i = 0; i < 4; ++i)
      for (int j = 0; j < 4; ++j) EXPECT_NEAR(m(i, j), worldFromIndex[i][j], 1e-15) << name << " transform";
    if (name == "density") {
      auto f = openvdb::gridPtrCast<openvdb::FloatGrid>(g);
      ASSERT_TRUE(f) << "density is a float grid";
      EXPECT_EQ(f->background(), 0.0f);
      EXPECT_EQ(f->activeVoxelCount(), voxelsWithExtinction(w.medium));
      EXPECT_NE(g->metaValue<std::string>("volstyle:units").find("per world unit"), std::string::npos);
    } else {
      auto v = openvdb::gridPtrCast<openvdb::Vec3SGrid>(g);
      ASSERT_TRUE(v) << name << " is a vec3s grid";
      EXPECT_EQ(v->background(), openvdb::Vec3s(0.0f));
      EXPECT_EQ(g->getVectorType(), openvdb::VEC_INVARIANT) << name << ": a colour, not a direction";
    }
  }
  EXPECT_NE(readGrid(file, "emission")->metaValue<std::string>("volstyle:units").find("lin_rec709"), std::string::npos);
}

// Reading the written file with the documented grids gives back the medium:
// sigma_t exactly, albedo and Le where they matter (extinction and its ring),
// emission_sigma = sigma_t * Le.
TEST(VdbOutput, ReadsBackWithTheDocumentedGrids) {
  const auto& w = written();
  Medium back = readVdb(w.path, {.albedoGrid = "albedo", .emissionGrid = "emission"});
  EXPECT_TRUE(back.warnings.empty());
  const Medium& m = w.medium;
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j) EXPECT_NEAR(back.grid.worldFromIndex()[i][j], m.grid.worldFromIndex()[i][j], 1e-15);
  size_t compared = 0, ring = 0;
  for (uint32_t s = 0; s < m.grid.slotCount(); ++s) {
    glm::ivec3 local = m.grid.voxelOfSlot(s);
    bool nearExtinction = false;
    for (int dz = -1; dz <= 1; ++dz)
      for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx) {
          uint32_t t = m.grid.slot(local + glm::ivec3(dx, dy, dz));
          nearExtinction = nearExtinction || (t != kInvalidSlot && m.sigmaT.at(t) > 0.0f);
        }
    if (!nearExtinction) continue;
    uint32_t t = back.grid.slot(local + m.grid.indexOrigin() - back.grid.indexOrigin());
    ASSERT_NE(t, kInvalidSlot);
    ASSERT_EQ(back.sigmaT.at(t), m.sigmaT.at(s));
    for (int c = 0; c < 3; ++c) {
      ASSERT_NEAR(back.albedo.at(t, c), m.albedo.at(s, c), 1e-6);
      ASSERT_NEAR(back.emission.at(t, c), m.emission.at(s, c), 1e-6);
    }
    ++compared;
    if (m.sigmaT.at(s) == 0.0f) ++ring;
  }
  EXPECT_GT(compared, 5000u);
  EXPECT_GT(ring, 1000u) << "the ring around the extinction is written too";

  openvdb::io::File file(w.path.string());
  file.open();
  auto es = openvdb::gridPtrCast<openvdb::Vec3SGrid>(file.readGrid("emission_sigma"));
  size_t n = 0;
  for (auto it = es->cbeginValueOn(); it; ++it, ++n) {
    auto c = it.getCoord();
    uint32_t s = m.grid.slot(glm::ivec3(c.x(), c.y(), c.z()) - m.grid.indexOrigin());
    ASSERT_NE(s, kInvalidSlot);
    for (int k = 0; k < 3; ++k) ASSERT_FLOAT_EQ((*it)[k], m.sigmaT.at(s) * m.emission.at(s, k));
  }
  EXPECT_EQ(n, voxelsWithExtinction(m));
}

// A DCC interpolates the albedo grid trilinearly and multiplies by the
// interpolated density; at every point with extinction that must equal
// volstyle's trilinear albedo, including cells whose corners are empty.
TEST(VdbOutput, DccTrilinearLookupMatchesVolstyle) {
  const auto& w = written();
  const Medium& m = w.medium;
  openvdb::io::File file(w.path.string());
  file.open();
  auto albedo = openvdb::gridPtrCast<openvdb::Vec3SGrid>(file.readGrid("albedo"));
  auto density = openvdb::gridPtrCast<openvdb::FloatGrid>(file.readGrid("density"));
  openvdb::tools::GridSampler<openvdb::Vec3SGrid, openvdb::tools::BoxSampler> albedoAt(*albedo);
  openvdb::tools::GridSampler<openvdb::FloatGrid, openvdb::tools::BoxSampler> densityAt(*density);
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  size_t edgeCells = 0, points = 0;
  double maxErr = 0.0;
  while (points < 20000) {
    const double pz = u(rng), py = u(rng), px = u(rng);  // GCC's order, sequenced (see generate.cpp)
    glm::dvec3 p = glm::dvec3(px, py, pz) * glm::dvec3(m.grid.dims() - 1);  // grid space
    glm::ivec3 v0(glm::floor(p));
    glm::dvec3 f = p - glm::dvec3(v0);
    double sigma = 0.0;
    glm::dvec3 rho(0.0);
    bool emptyCorner = false;
    for (int c = 0; c < 8; ++c) {
      glm::ivec3 o(c & 1, (c >> 1) & 1, (c >> 2) & 1);
      double wt = (o.x ? f.x : 1 - f.x) * (o.y ? f.y : 1 - f.y) * (o.z ? f.z : 1 - f.z);
      uint32_t s = m.grid.slot(v0 + o);
      if (s == kInvalidSlot) {
        emptyCorner = true;
        continue;
      }
      sigma += wt * m.sigmaT.at(s);
      emptyCorner = emptyCorner || m.sigmaT.at(s) == 0.0f;
      rho += wt * glm::dvec3(m.albedo.at(s, 0), m.albedo.at(s, 1), m.albedo.at(s, 2));
    }
    if (sigma <= 0.0) continue;
    ++points;
    if (emptyCorner) ++edgeCells;
    glm::dvec3 world(m.grid.worldFromGrid() * glm::dvec4(p, 1.0));
    openvdb::Vec3d ws(world.x, world.y, world.z);
    ASSERT_NEAR(densityAt.wsSample(ws), sigma, 1e-4 * std::max(1.0, sigma));
    auto a = albedoAt.wsSample(ws);
    for (int c = 0; c < 3; ++c) maxErr = std::max(maxErr, std::abs(double(a[c]) - rho[c]));
  }
  std::cout << fmt::format("{} points with extinction ({} in cells with an empty corner): max albedo difference {:.3g}\n",
                           points, edgeCells, maxErr);
  EXPECT_GT(edgeCells, 500u);
  EXPECT_LT(maxErr, 1e-5);
}

TEST(VdbOutput, AlbedoAndEmissionCanBeLeftOut) {
  Medium m = homogeneousBox(8, 2.0, 0.25);
  fs::path f = tempDir() / "density_only.vdb";
  writeVdb(f, m, {.writeAlbedo = false, .writeEmission = false});
  openvdb::io::File file(f.string());
  file.open();
  std::set<std::string> names;
  for (auto it = file.beginName(); it != file.endName(); ++it) names.insert(it.gridName());
  EXPECT_EQ(names, std::set<std::string>{"density"});
  EXPECT_EQ(file.getMetadata()->metaValue<std::string>("volstyle:grids"), "density");
  EXPECT_EQ(file.getMetadata()->metaValue<std::string>("creator"), softwareVersion());
}

TEST(VdbOutput, UnwritableDestinationIsAnOutputErrorAndLeavesNothing) {
  Medium m = homogeneousBox(4, 1.0);
  fs::path f = tempDir() / "no_such_dir" / "volume.vdb";
  try {
    writeVdb(f, m);
    ADD_FAILURE() << "no error";
  } catch (const OutputError& e) {
    EXPECT_NE(std::string(e.what()).find("cannot write OpenVDB file"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(f));
  EXPECT_FALSE(fs::exists(fs::path(f) += ".tmp"));
}

// OpenVDB's own tool lists the documented grids and types.
TEST(VdbOutput, VdbPrintListsTheGrids) {
  if (!fs::exists(VOLSTYLE_VDB_PRINT))
    GTEST_SKIP() << VOLSTYLE_VDB_PRINT << " not found (Debian package libopenvdb-tools): skipping";
  const auto& w = written();
  std::string cmd = fmt::format("{} -l -m '{}' 2>&1", VOLSTYLE_VDB_PRINT, w.path.string());
  FILE* p = ::popen(cmd.c_str(), "r");
  ASSERT_TRUE(p);
  std::string out;
  char buf[4096];
  while (size_t n = std::fread(buf, 1, sizeof buf, p)) out.append(buf, n);
  int status = ::pclose(p);
  EXPECT_EQ(status, 0) << out;
  std::cout << out.substr(0, 600) << "...\n";
  for (const char* want : {"Name: density", "Name: albedo", "Name: emission", "Name: emission_sigma",
                           "Tree_float_5_4_3", "Tree_vec3s_5_4_3", "class: fog volume", "vector_type: invariant",
                           "volstyle:meaning", "Background value: 0"})
    EXPECT_NE(out.find(want), std::string::npos) << "vdb_print shows " << want;
  std::string count = std::to_string(voxelsWithExtinction(w.medium));  // vdb_print groups thousands: 12,345
  for (int i = int(count.size()) - 3; i > 0; i -= 3) count.insert(size_t(i), ",");
  EXPECT_NE(out.find("Number of active voxels:       " + count),
            std::string::npos)
      << out.substr(0, 800);
}

}  // namespace
}  // namespace volstyle::test
