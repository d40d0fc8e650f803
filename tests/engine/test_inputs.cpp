// Bad input: each case gives a one-line error naming the file and the problem
// (the library's InputError) and, through the CLI, a non-zero exit code.
#include "device_fixture.hpp"
#include "vdb_read_error.hpp"

#include "core/errors.hpp"
#include "volume/vdb_io.hpp"

#include <fmt/format.h>
#include <openvdb/openvdb.h>
#include <openvdb/tools/LevelSetSphere.h>

#include <array>
#include <set>
#include <cstdio>
#include <fstream>

namespace volstyle::test {
namespace {
namespace fs = std::filesystem;

fs::path tempDir() {
  fs::path d = fs::temp_directory_path() / ("volstyle_inputs_" + std::to_string(::getpid()));
  fs::create_directories(d);
  return d;
}

std::string readError(const fs::path& file, const VdbReadOptions& opt = {}) { return readVdbError(file, opt); }

TEST(VdbInput, MissingFile) {
  EXPECT_NE(readError("/nonexistent/cloud.vdb").find("file not found"), std::string::npos);
}

TEST(VdbInput, MissingGridListsTheGridsPresent) {
  VOLSTYLE_REQUIRE_TEST_DATA(f, "usd_densityAndHeat.vdb");
  auto msg = readError(f, {.densityGrid = "smoke"});
  EXPECT_NE(msg.find("no grid named 'smoke'"), std::string::npos) << msg;
  EXPECT_NE(msg.find("'heat'"), std::string::npos) << msg;
}

TEST(VdbInput, AmbiguousGridNameListsCandidates) {
  VOLSTYLE_REQUIRE_TEST_DATA(f, "arnold_grids_3xdensity.vdb");
  auto msg = readError(f);
  EXPECT_NE(msg.find("3 grids are named 'density'"), std::string::npos) << msg;
}

TEST(VdbInput, LevelSetIsRefused) {
  openvdb::initialize();
  auto sdf = openvdb::tools::createLevelSetSphere<openvdb::FloatGrid>(1.0f, openvdb::Vec3f(0), 0.1f);
  sdf->setName("density");
  fs::path f = tempDir() / "sphere_sdf.vdb";
  openvdb::io::File(f.string()).write({sdf});
  EXPECT_NE(readError(f).find("level set"), std::string::npos);
}

TEST(VdbInput, CorruptFileIsRefused) {
  fs::path f = tempDir() / "corrupt.vdb";
  {
    std::ofstream o(f, std::ios::binary);
    o << "this is not an OpenVDB file, just bytes\x01\x02\x03";
  }
  EXPECT_NE(readError(f).find("not a readable OpenVDB file"), std::string::npos);
}

TEST(VdbInput, TruncatedRealFileIsRefused) {
  VOLSTYLE_REQUIRE_TEST_DATA(src, "usd_smoke_000002.vdb");
  fs::path f = tempDir() / "truncated.vdb";
  std::ifstream in(src, std::ios::binary);
  std::string bytes((std::istreambuf_iterator<char>(in)), {});
  std::ofstream(f, std::ios::binary).write(bytes.data(), std::streamsize(bytes.size() / 2));
  // The structure walk (vdb_preflight.hpp) finds it before OpenVDB reads a tree.
  const std::string e = readError(f);
  EXPECT_NE(e.find("corrupt VDB file: grid 'density' claims to lie at bytes"), std::string::npos) << e;
  EXPECT_NE(e.find(fmt::format("the end of the file ({})", bytes.size() / 2)), std::string::npos) << e;
}

TEST(VdbInput, NonScalarDensityIsRefused) {
  openvdb::initialize();
  auto v = openvdb::Vec3SGrid::create();
  v->tree().setValue(openvdb::Coord(0), openvdb::Vec3s(1));
  v->setName("density");
  fs::path f = tempDir() / "vector_density.vdb";
  openvdb::io::File(f.string()).write({v});
  EXPECT_NE(readError(f).find("must be a float, double or half scalar grid"), std::string::npos);
}

TEST(VdbInput, NegativeDensitiesAreClampedWithAWarning) {
  VOLSTYLE_REQUIRE_TEST_DATA(f, "scivis_hydrogen_posdensity.vdb");
  Medium m = readVdb(f, {.densityGrid = "posdensity"});
  ASSERT_GE(m.warnings.size(), 1u);
  EXPECT_NE(m.warnings[0].find("negative densities"), std::string::npos);
  for (const auto& w : m.warnings) std::cout << "warning: " << w << "\n";
  for (float s : m.sigmaT.values) ASSERT_GE(s, 0.0f);
}

// The CLI turns the same errors into one stderr line and exit code 3.
struct CliResult {
  int exitCode;
  std::string stderrText;
};
CliResult runCli(const std::string& args) {
  fs::path err = tempDir() / "stderr.txt";
  std::string cmd = std::string(VOLSTYLE_CLI) + " " + args + " >/dev/null 2>" + err.string();
  int status = std::system(cmd.c_str());
  std::ifstream in(err);
  std::string text((std::istreambuf_iterator<char>(in)), {});
  return {WEXITSTATUS(status), text};
}

TEST(CliInput, MissingVolumeExitsWithInputCode) {
  auto r = runCli("render /nonexistent/cloud.vdb -o /tmp/never.exr");
  EXPECT_EQ(r.exitCode, 3);
  EXPECT_EQ(std::count(r.stderrText.begin(), r.stderrText.end(), '\n'), 1) << r.stderrText;
  EXPECT_NE(r.stderrText.find("/nonexistent/cloud.vdb: file not found"), std::string::npos) << r.stderrText;
}

TEST(CliInput, CorruptVolumeExitsWithInputCode) {
  fs::path f = tempDir() / "corrupt_cli.vdb";
  std::ofstream(f) << "garbage";
  auto r = runCli("render " + f.string());
  EXPECT_EQ(r.exitCode, 3);
  EXPECT_NE(r.stderrText.find("not a readable OpenVDB file"), std::string::npos) << r.stderrText;
}

TEST(CliInput, MissingGridExitsWithInputCode) {
  VOLSTYLE_REQUIRE_TEST_DATA(f, "usd_densityAndHeat.vdb");
  auto r = runCli("render " + f.string() + " --grid nope");
  EXPECT_EQ(r.exitCode, 3);
  EXPECT_NE(r.stderrText.find("no grid named 'nope'"), std::string::npos) << r.stderrText;
}

TEST(CliInput, BadOptionExitsWithSpecCode) {
  auto r = runCli("render x.vdb --basis cubic");
  EXPECT_EQ(r.exitCode, 2);
}

}  // namespace
}  // namespace volstyle::test

namespace volstyle::test {
namespace {

// writeVdb -> readVdb keeps the topology, values and the index-to-world transform
// (non-uniform voxel sizes included), and writes the documented grids.
TEST(VdbOutput, RoundTripKeepsValuesAndTransform) {
  VOLSTYLE_REQUIRE_TEST_DATA(src, "usd_smoke_000002.vdb");  // voxels 0.1326 x 0.1329 x 0.1317
  Medium m = readVdb(src);
  for (uint32_t s = 0; s < m.grid.slotCount(); ++s) {
    glm::ivec3 v = m.grid.voxelOfSlot(s);
    for (int c = 0; c < 3; ++c) {
      m.albedo.at(s, c) = 0.1f * c + 0.001f * float(v.x % 7);
      m.emission.at(s, c) = 0.5f + 0.01f * float(v.y % 5) + c;
    }
  }
  fs::path f = tempDir() / "roundtrip.vdb";
  writeVdb(f, m, {.metadata = {{"volstyle_job_id", "roundtrip"}}});
  Medium back = readVdb(f, {.albedoGrid = "albedo", .emissionGrid = "emission"});
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j) EXPECT_NEAR(back.grid.worldFromIndex()[i][j], m.grid.worldFromIndex()[i][j], 1e-12);
  size_t compared = 0;
  for (uint32_t s = 0; s < m.grid.slotCount(); ++s) {
    if (m.sigmaT.at(s) <= 0) continue;
    glm::ivec3 index = m.grid.voxelOfSlot(s) + m.grid.indexOrigin();
    uint32_t t = back.grid.slot(index - back.grid.indexOrigin());
    ASSERT_NE(t, kInvalidSlot);
    EXPECT_EQ(back.sigmaT.at(t), m.sigmaT.at(s));
    for (int c = 0; c < 3; ++c) {
      EXPECT_NEAR(back.albedo.at(t, c), m.albedo.at(s, c), 1e-6);
      EXPECT_NEAR(back.emission.at(t, c), m.emission.at(s, c), 1e-6);
    }
    ++compared;
  }
  EXPECT_GT(compared, 1000u);
  // The documented grids, as OpenVDB's own reader sees them.
  openvdb::io::File file(f.string());
  file.open();
  std::set<std::string> names;
  for (auto it = file.beginName(); it != file.endName(); ++it) names.insert(it.gridName());
  EXPECT_EQ(names, (std::set<std::string>{"density", "albedo", "emission", "emission_sigma"}));
  EXPECT_EQ(file.readGridMetadata("density")->getGridClass(), openvdb::GRID_FOG_VOLUME);
  EXPECT_EQ(file.getMetadata()->metaValue<std::string>("volstyle_job_id"), "roundtrip");
}

}  // namespace
}  // namespace volstyle::test

namespace volstyle::test {
namespace {

// Double grids and float grids stored as half precision (saveFloatAsHalf, as
// Houdini writes with 16-bit VDBs) read as the same extinction, within half's precision.
TEST(VdbInput, DoubleAndHalfPrecisionGrids) {
  openvdb::initialize();
  auto f = openvdb::FloatGrid::create(0.0f);
  auto d = openvdb::DoubleGrid::create(0.0);
  for (int z = 0; z < 12; ++z)
    for (int y = 0; y < 10; ++y)
      for (int x = 0; x < 9; ++x) {
        float v = 0.25f + 0.01f * float(x + 2 * y + 3 * z);
        f->tree().setValue(openvdb::Coord(x, y, z), v);
        d->tree().setValue(openvdb::Coord(x, y, z), double(v));
      }
  for (auto g : {openvdb::GridBase::Ptr(f), openvdb::GridBase::Ptr(d)}) {
    g->setName("density");
    g->setGridClass(openvdb::GRID_FOG_VOLUME);
  }
  fs::path half = tempDir() / "half.vdb", dbl = tempDir() / "double.vdb";
  f->setSaveFloatAsHalf(true);
  openvdb::io::File(half.string()).write({f});
  openvdb::io::File(dbl.string()).write({d});
  Medium mh = readVdb(half, {.densityScale = 2.0}), md = readVdb(dbl, {.densityScale = 2.0});
  size_t n = 0;
  for (uint32_t s = 0; s < md.grid.slotCount(); ++s) {
    glm::ivec3 index = md.grid.voxelOfSlot(s) + md.grid.indexOrigin();
    if (md.sigmaT.at(s) == 0.0f) continue;
    float expected = 2.0f * (0.25f + 0.01f * float(index.x + 2 * index.y + 3 * index.z));
    EXPECT_FLOAT_EQ(md.sigmaT.at(s), expected);
    uint32_t t = mh.grid.slot(index - mh.grid.indexOrigin());
    ASSERT_NE(t, kInvalidSlot);
    EXPECT_NEAR(mh.sigmaT.at(t), expected, 2e-3 * expected);  // half: 11-bit mantissa
    ++n;
  }
  EXPECT_EQ(n, size_t(9 * 10 * 12));
}

}  // namespace
}  // namespace volstyle::test
