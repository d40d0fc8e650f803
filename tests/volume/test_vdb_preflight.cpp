// The VDB structure walk made before OpenVDB reads a file (vdb_preflight.hpp):
// every real file and every grid, metadata and map type OpenVDB writes passes
// it, and each corruption it exists for is refused naming the file and what is
// wrong — the kinds fuzz_vdb found (a length OpenVDB would allocate before
// reading, a byte read into a bool, counts that would loop past the file).
#include "shared_data.hpp"

#include "core/errors.hpp"
#include "volume/vdb_preflight.hpp"

#include <fmt/format.h>
#include <openvdb/io/File.h>
#include <openvdb/io/Stream.h>
#include <openvdb/openvdb.h>
#include <openvdb/tools/PointIndexGrid.h>

#include <cstring>
#include <fstream>
#include <iterator>

namespace volstyle::test {
namespace {
namespace fs = std::filesystem;

std::string readBytes(const fs::path& file) {
  std::ifstream in(file, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

void writeBytes(const fs::path& file, const std::string& bytes) {
  std::ofstream(file, std::ios::binary | std::ios::trunc) << bytes;
}

template <class T>
std::string bytesOf(const T& v) {
  return std::string(reinterpret_cast<const char*>(&v), sizeof(T));
}

// The one place `pattern` occurs in `bytes` (a test failure otherwise).
size_t uniqueAt(const std::string& bytes, const std::string& pattern) {
  const size_t at = bytes.find(pattern);
  EXPECT_NE(at, std::string::npos) << "pattern not in the file";
  EXPECT_EQ(bytes.find(pattern, at + 1), std::string::npos) << "pattern twice in the file";
  return at;
}

// What preflightVdbFile says of `file`, or a test failure when it accepts it.
std::string preflightError(const fs::path& file) {
  try {
    preflightVdbFile(file);
  } catch (const InputError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find(file.string()), std::string::npos) << what;
    return what;
  }
  ADD_FAILURE() << file << " passed the preflight";
  return {};
}

openvdb::FloatGrid::Ptr smallDensity(const std::string& name = "density") {
  auto g = openvdb::FloatGrid::create(0.0f);
  g->setName(name);
  g->setGridClass(openvdb::GRID_FOG_VOLUME);
  auto a = g->getAccessor();
  for (int i = 0; i < 5; ++i) a.setValue({i, 2 * i, 3}, 0.5f + float(i));
  return g;
}

void write(const fs::path& file, const openvdb::GridPtrVec& grids, const openvdb::MetaMap& meta = {}) {
  openvdb::io::File f(file.string());
  f.write(grids, meta);
  f.close();
}

// A density grid with one active root tile at (8192, 0, 0) holding 1.5: in the
// file, that tile is its origin, its value and then its active flag.
fs::path fileWithRootTile(const fs::path& dir, std::string* tileBytes) {
  auto g = smallDensity();
  g->tree().addTile(3, openvdb::Coord(8192, 0, 0), 1.5f, true);
  const fs::path file = dir / "root_tile.vdb";
  write(file, {g});
  *tileBytes = bytesOf(int32_t(8192)) + bytesOf(int32_t(0)) + bytesOf(int32_t(0)) + bytesOf(1.5f);
  return file;
}

TEST(VdbPreflight, EveryRealFilePasses) {
  const char* files[] = {"arnold_grids_3xdensity.vdb", "gaffer_smoke.vdb", "scivis_hydrogen_posdensity.vdb",
                         "usd_densityAndHeat.vdb", "usd_smoke_000002.vdb", "usd_smoke_000003.vdb"};
  int found = 0;
  for (const char* name : files) {
    const fs::path f = testData(name);
    if (f.empty()) continue;
    ++found;
    EXPECT_NO_THROW(preflightVdbFile(f)) << name;
  }
  EXPECT_EQ(found, int(std::size(files))) << "tests/data is missing real files: the checkout is incomplete";
}

TEST(VdbPreflight, EveryGridMetadataAndMapTypeOpenVdbWritesPasses) {
  openvdb::initialize();
  const fs::path dir = tempDir() / "preflight_types";
  fs::create_directories(dir);
  openvdb::GridPtrVec grids;
  auto add = [&](auto grid, auto value, const std::string& name) {
    grid->setName(name);
    grid->tree().setValue(openvdb::Coord(1, 2, 3), value);
    grid->tree().addTile(3, openvdb::Coord(-4096, 0, 0), value, true);  // a root tile of each value type
    grids.push_back(grid);
  };
  add(openvdb::FloatGrid::create(), 1.5f, "float");
  add(openvdb::DoubleGrid::create(), 2.5, "double");
  add(openvdb::Int32Grid::create(), int32_t(3), "int32");
  add(openvdb::Int64Grid::create(), int64_t(4), "int64");
  add(openvdb::BoolGrid::create(), true, "bool");
  add(openvdb::MaskGrid::create(), true, "mask");
  add(openvdb::Vec3IGrid::create(), openvdb::Vec3i(1, 2, 3), "vec3i");
  add(openvdb::Vec3SGrid::create(), openvdb::Vec3s(1, 2, 3), "vec3s");
  add(openvdb::Vec3DGrid::create(), openvdb::Vec3d(1, 2, 3), "vec3d");
  add(openvdb::tools::PointIndexGrid::create(), openvdb::PointIndex32(7), "point index");
  // Half storage, an instance (a grid sharing the first one's tree), every map type.
  auto half = smallDensity("half");
  half->setSaveFloatAsHalf(true);
  grids.push_back(half);
  auto instance = grids.front()->copyGrid();
  instance->setName("instance of float");
  grids.push_back(instance);
  using namespace openvdb::math;
  const MapBase::Ptr maps[] = {
      std::make_shared<AffineMap>(Mat4d::identity()), std::make_shared<UnitaryMap>(Vec3d(0, 0, 1), 0.3),
      std::make_shared<ScaleMap>(Vec3d(1, 2, 3)),     std::make_shared<UniformScaleMap>(0.5),
      std::make_shared<TranslationMap>(Vec3d(1, 2, 3)),
      std::make_shared<ScaleTranslateMap>(Vec3d(1, 2, 3), Vec3d(4, 5, 6)),
      std::make_shared<UniformScaleTranslateMap>(0.5, Vec3d(4, 5, 6)),
      std::make_shared<NonlinearFrustumMap>(openvdb::BBoxd(Vec3d(0), Vec3d(10)), 0.5, 2.0)};
  int m = 0;
  for (const auto& map : maps) {
    auto g = smallDensity(fmt::format("map {}", m++));
    g->setTransform(std::make_shared<Transform>(map));
    grids.push_back(g);
  }
  // Every metadata type, on the file and on a grid.
  openvdb::MetaMap meta;
  meta.insertMeta("bool", openvdb::BoolMetadata(true));
  meta.insertMeta("double", openvdb::DoubleMetadata(1.0));
  meta.insertMeta("float", openvdb::FloatMetadata(1.0f));
  meta.insertMeta("int32", openvdb::Int32Metadata(1));
  meta.insertMeta("int64", openvdb::Int64Metadata(1));
  meta.insertMeta("string", openvdb::StringMetadata("volstyle"));
  meta.insertMeta("vec2i", openvdb::Vec2IMetadata(openvdb::Vec2i(1, 2)));
  meta.insertMeta("vec2s", openvdb::Vec2SMetadata(openvdb::Vec2s(1, 2)));
  meta.insertMeta("vec2d", openvdb::Vec2DMetadata(openvdb::Vec2d(1, 2)));
  meta.insertMeta("vec3i", openvdb::Vec3IMetadata(openvdb::Vec3i(1, 2, 3)));
  meta.insertMeta("vec3s", openvdb::Vec3SMetadata(openvdb::Vec3s(1, 2, 3)));
  meta.insertMeta("vec3d", openvdb::Vec3DMetadata(openvdb::Vec3d(1, 2, 3)));
  meta.insertMeta("vec4i", openvdb::Vec4IMetadata(openvdb::Vec4i(1, 2, 3, 4)));
  meta.insertMeta("vec4s", openvdb::Vec4SMetadata(openvdb::Vec4s(1, 2, 3, 4)));
  meta.insertMeta("vec4d", openvdb::Vec4DMetadata(openvdb::Vec4d(1, 2, 3, 4)));
  meta.insertMeta("mat4s", openvdb::Mat4SMetadata(openvdb::Mat4s::identity()));
  meta.insertMeta("mat4d", openvdb::Mat4DMetadata(openvdb::Mat4d::identity()));
  for (auto it = meta.beginMeta(); it != meta.endMeta(); ++it) grids.front()->insertMeta("grid " + it->first, *it->second);
  const fs::path file = dir / "all_types.vdb";
  write(file, grids, meta);
  EXPECT_NO_THROW(preflightVdbFile(file));
  // And OpenVDB itself reads all of it: the walk followed the same bytes.
  openvdb::io::File f(file.string());
  f.open(false);
  EXPECT_EQ(f.getGrids()->size(), grids.size());
}

TEST(VdbPreflight, StringLengthBeyondTheFileIsRefusedBeforeOpenVdbAllocatesIt) {
  const fs::path dir = tempDir() / "preflight_string";
  fs::create_directories(dir);
  openvdb::MetaMap meta;
  meta.insertMeta("volstyle:note", openvdb::StringMetadata("a note"));
  write(dir / "ok.vdb", {smallDensity()}, meta);
  std::string bytes = readBytes(dir / "ok.vdb");
  // The value's size field: 6 -> 2.5 GB (OpenVDB would resize the string to it).
  const size_t at = uniqueAt(bytes, "string" + bytesOf(uint32_t(6)) + "a note") + 6;
  std::memcpy(&bytes[at], "\x00\x00\x00\x95", 4);
  writeBytes(dir / "bad.vdb", bytes);
  const std::string e = preflightError(dir / "bad.vdb");
  EXPECT_NE(e.find("metadata 'volstyle:note' of the file (string) claims 2499805184 bytes"), std::string::npos) << e;
}

TEST(VdbPreflight, TransformMapTypeLengthBeyondTheBlockIsRefused) {
  const fs::path dir = tempDir() / "preflight_map";
  fs::create_directories(dir);
  write(dir / "ok.vdb", {smallDensity()});
  std::string bytes = readBytes(dir / "ok.vdb");
  const size_t at = uniqueAt(bytes, bytesOf(uint32_t(15)) + "UniformScaleMap");
  std::memcpy(&bytes[at], "\x4a\x53\x0d\x9e", 4);
  writeBytes(dir / "bad.vdb", bytes);
  const std::string e = preflightError(dir / "bad.vdb");
  EXPECT_NE(e.find("the transform's map type of grid 'density'"), std::string::npos) << e;
  EXPECT_NE(e.find("claims 2651673418 bytes"), std::string::npos) << e;
  // A name of the right length that OpenVDB does not know.
  bytes = readBytes(dir / "ok.vdb");
  bytes.replace(uniqueAt(bytes, "UniformScaleMap"), 15, "UniformScaleMaq");
  writeBytes(dir / "unknown.vdb", bytes);
  const std::string u = preflightError(dir / "unknown.vdb");
  EXPECT_NE(u.find("map type 'UniformScaleMaq', which OpenVDB does not read"), std::string::npos) << u;
}

TEST(VdbPreflight, RootTileActiveFlagThatIsNotABoolIsRefused) {
  // RootNode::readTopology reads the flag straight into a bool: 45 there is
  // undefined behaviour (UBSan, fuzz_vdb's first finding in CI's fixed run).
  const fs::path dir = tempDir() / "preflight_tile";
  fs::create_directories(dir);
  std::string tile;
  const fs::path ok = fileWithRootTile(dir, &tile);
  EXPECT_NO_THROW(preflightVdbFile(ok));
  std::string bytes = readBytes(ok);
  const size_t flag = uniqueAt(bytes, tile) + tile.size();
  ASSERT_EQ(bytes[flag], 1);
  bytes[flag] = 45;
  writeBytes(dir / "bad.vdb", bytes);
  const std::string e = preflightError(dir / "bad.vdb");
  EXPECT_NE(e.find("the active flag of root tile 0 of grid 'density'"), std::string::npos) << e;
  EXPECT_NE(e.find("is 45, not a bool (0 or 1)"), std::string::npos) << e;
}

TEST(VdbPreflight, RootCountsBeyondTheBlockAreRefused) {
  // Counts OpenVDB would loop over (reading nothing once the stream fails).
  const fs::path dir = tempDir() / "preflight_counts";
  fs::create_directories(dir);
  std::string tile;
  std::string bytes = readBytes(fileWithRootTile(dir, &tile));
  // Just before the tile: the tile count (1) and the child count (1).
  const size_t counts = uniqueAt(bytes, bytesOf(uint32_t(1)) + bytesOf(uint32_t(1)) + tile);
  std::memcpy(&bytes[counts], "\xff\xff\xff\x0f", 4);
  writeBytes(dir / "tiles.vdb", bytes);
  const std::string e = preflightError(dir / "tiles.vdb");
  EXPECT_NE(e.find("grid 'density''s root claims 268435455 tiles"), std::string::npos) << e;
}

TEST(VdbPreflight, BoolMetadataThatIsNotABoolIsRefused) {
  const fs::path dir = tempDir() / "preflight_boolmeta";
  fs::create_directories(dir);
  auto g = smallDensity();
  g->insertMeta("volstyle:flag", openvdb::BoolMetadata(true));
  write(dir / "ok.vdb", {g});
  std::string bytes = readBytes(dir / "ok.vdb");
  const size_t value = uniqueAt(bytes, "bool" + bytesOf(uint32_t(1)) + "\x01") + 8;
  bytes[value] = 2;
  writeBytes(dir / "bad.vdb", bytes);
  const std::string e = preflightError(dir / "bad.vdb");
  EXPECT_NE(e.find("metadata 'volstyle:flag' of grid 'density'"), std::string::npos) << e;
  EXPECT_NE(e.find("is 2, not a bool"), std::string::npos) << e;
}

TEST(VdbPreflight, FormatsVolstyleDoesNotReadAreRefusedSayingWhatToDo) {
  const fs::path dir = tempDir() / "preflight_versions";
  fs::create_directories(dir);
  write(dir / "ok.vdb", {smallDensity()});
  std::string bytes = readBytes(dir / "ok.vdb");
  bytes.replace(8, 4, bytesOf(uint32_t(221)));
  writeBytes(dir / "old.vdb", bytes);
  EXPECT_NE(preflightError(dir / "old.vdb").find("format 221, older than the formats volstyle reads (222 to 224"),
            std::string::npos);
  bytes.replace(8, 4, bytesOf(uint32_t(300)));
  writeBytes(dir / "new.vdb", bytes);
  EXPECT_NE(preflightError(dir / "new.vdb").find("format 300, newer than this build's OpenVDB"), std::string::npos);
  // Written to a stream: no grid offsets.
  {
    std::ofstream out(dir / "stream.vdb", std::ios::binary);
    openvdb::io::Stream(out).write(openvdb::GridCPtrVec{smallDensity()});
  }
  EXPECT_NE(preflightError(dir / "stream.vdb").find("written without grid offsets"), std::string::npos);
  // Not a VDB at all: left to OpenVDB ("not a VDB file").
  writeBytes(dir / "text.vdb", "hello");
  EXPECT_NO_THROW(preflightVdbFile(dir / "text.vdb"));
}

TEST(VdbPreflight, ReadVdbRefusesTheCorruptFileNamingIt) {
  // The preflight runs inside readVdb: the job sees the same InputError.
  const fs::path dir = tempDir() / "preflight_readvdb";
  fs::create_directories(dir);
  std::string tile;
  std::string bytes = readBytes(fileWithRootTile(dir, &tile));
  bytes[uniqueAt(bytes, tile) + tile.size()] = 7;
  writeBytes(dir / "bad.vdb", bytes);
  const std::string e = readError(dir / "bad.vdb");
  EXPECT_NE(e.find("is 7, not a bool"), std::string::npos) << e;
}

// Writes `grids` with zip compression of every value (kept only on grids that
// are not fog volumes; no active-mask compression, so that the nodes' mostly
// background values make real zlib chunks) and returns the file's bytes.
std::string writeZipped(const fs::path& file, const openvdb::GridPtrVec& grids) {
  openvdb::io::File f(file.string());
  f.setCompression(openvdb::io::COMPRESS_ZIP);
  f.write(grids);
  f.close();
  return readBytes(file);
}

// Where the file's last zip chunk starts: its int64 size (negative: raw) says
// it runs to the end.
size_t lastChunkAt(const std::string& bytes) {
  for (size_t p = bytes.size() - 9; p > 0; --p) {
    int64_t size;
    std::memcpy(&size, &bytes[p], 8);
    if (size != 0 && size != INT64_MIN && uint64_t(size < 0 ? -size : size) == bytes.size() - p - 8) return p;
  }
  ADD_FAILURE() << "no chunk ends the file";
  return 0;
}

TEST(VdbPreflight, RootChildOriginsMustBeDistinctAndAligned) {
  // RootNode::readTopology keys children by the origin it reads: a repeated
  // origin replaces (and leaks) the child before it (fuzz_vdb, LeakSanitizer).
  const fs::path dir = tempDir() / "preflight_children";
  fs::create_directories(dir);
  auto g = smallDensity();
  g->tree().setValue(openvdb::Coord(4100, 5, 5), 2.0f);  // a second root child, at (4096, 0, 0)
  write(dir / "ok.vdb", {g});
  EXPECT_NO_THROW(readVdb(dir / "ok.vdb"));
  const std::string ok = readBytes(dir / "ok.vdb");
  const std::string second = bytesOf(int32_t(4096)) + bytesOf(int32_t(0)) + bytesOf(int32_t(0));
  // The first occurrence: the topology (the root child's origin) precedes the values.
  const size_t origin = ok.find(second);
  ASSERT_NE(origin, std::string::npos);
  std::string bytes = ok;
  bytes.replace(origin, 12, std::string(12, '\0'));
  writeBytes(dir / "repeated.vdb", bytes);
  EXPECT_NE(readError(dir / "repeated.vdb").find("root child 1 of grid 'density' repeats the origin (0, 0, 0)"),
            std::string::npos);
  bytes = ok;
  bytes.replace(origin, 4, bytesOf(int32_t(4097)));
  writeBytes(dir / "unaligned.vdb", bytes);
  EXPECT_NE(readError(dir / "unaligned.vdb").find("has origin (4097, 0, 0), not a multiple of 4096"), std::string::npos);
}

TEST(VdbPreflight, LeafChunkLargerThanTheGridOrOfTheWrongRawSizeIsRefused) {
  const fs::path dir = tempDir() / "preflight_chunks";
  fs::create_directories(dir);
  auto g = smallDensity();
  g->setGridClass(openvdb::GRID_UNKNOWN);  // zip stays on
  const std::string ok = writeZipped(dir / "ok.vdb", {g});
  EXPECT_NO_THROW(readVdb(dir / "ok.vdb"));
  // The last leaf's chunk claims 1 TB (OpenVDB would allocate it before reading).
  std::string bytes = ok;
  bytes.replace(lastChunkAt(bytes), 8, bytesOf(int64_t(1) << 40));
  writeBytes(dir / "huge.vdb", bytes);
  EXPECT_NE(readError(dir / "huge.vdb").find("the compressed values of a leaf of grid 'density' claim 1099511627776 bytes"),
            std::string::npos);
  // A raw chunk of the wrong size.
  bytes = ok;
  bytes.replace(lastChunkAt(bytes), 8, bytesOf(int64_t(-7)));
  writeBytes(dir / "raw.vdb", bytes);
  EXPECT_NE(readError(dir / "raw.vdb").find("are 7 raw bytes, not"), std::string::npos);
}

TEST(VdbPreflight, BloscChunkWhoseHeaderDisagreesIsRefused) {
  // blosc_decompress_ctx reads and writes the sizes its header gives.
  const fs::path dir = tempDir() / "preflight_blosc";
  fs::create_directories(dir);
  openvdb::io::File f((dir / "ok.vdb").string());
  f.setCompression(openvdb::io::COMPRESS_BLOSC);  // every value: real chunks, the first the root child's
  f.write({smallDensity()});
  f.close();
  EXPECT_NO_THROW(readVdb(dir / "ok.vdb"));
  std::string bytes = readBytes(dir / "ok.vdb");
  // The first chunk of 32768 floats: its int64 size, then a blosc header with
  // nbytes = 131072 at byte 4 and cbytes = the size at byte 12.
  size_t chunk = std::string::npos;
  for (size_t p = 0; p + 24 < bytes.size() && chunk == std::string::npos; ++p) {
    int64_t size;
    uint32_t nbytes, cbytes;
    std::memcpy(&size, &bytes[p], 8);
    std::memcpy(&nbytes, &bytes[p + 12], 4);
    std::memcpy(&cbytes, &bytes[p + 20], 4);
    if (size > 16 && nbytes == 131072 && cbytes == uint64_t(size)) chunk = p;
  }
  ASSERT_NE(chunk, std::string::npos);
  bytes.replace(chunk + 12, 4, bytesOf(uint32_t(1) << 30));  // unpacks to 1 GiB
  writeBytes(dir / "bad.vdb", bytes);
  const std::string e = readError(dir / "bad.vdb");
  EXPECT_NE(e.find("unpacking to 1073741824, not 131072"), std::string::npos) << e;
}

TEST(VdbPreflight, TreesVolstyleDoesNotLoadAreNeverRead) {
  // An int32 grid beside the density: only its descriptor, metadata and
  // transform are read, so a corrupt tree there does not stop the job.
  const fs::path dir = tempDir() / "preflight_unread";
  fs::create_directories(dir);
  auto ids = openvdb::Int32Grid::create(0);
  ids->setName("ids");
  ids->tree().setValue(openvdb::Coord(1, 1, 1), 7);
  std::string bytes = writeZipped(dir / "ok.vdb", {smallDensity(), ids});
  bytes.replace(lastChunkAt(bytes), 8, bytesOf(int64_t(1) << 40));
  writeBytes(dir / "bad_ids.vdb", bytes);
  const Medium m = readVdb(dir / "bad_ids.vdb");
  EXPECT_EQ(voxelsWithExtinction(m), 5u);
  // Asked for as the density, it is refused by its type, still unread.
  EXPECT_NE(readError(dir / "bad_ids.vdb", {.densityGrid = "ids"}).find("holds int32 values"), std::string::npos);
}

TEST(VdbPreflight, SingularTransformIsAnInputError) {
  // A scale of 0 read from the file: OpenVDB's getAffineMap would throw an
  // ArithmeticError (not an InputError) from the loader (fuzz_vdb).
  const fs::path dir = tempDir() / "preflight_singular";
  fs::create_directories(dir);
  auto g = smallDensity();
  g->setTransform(openvdb::math::Transform::createLinearTransform(0.5));  // a UniformScaleMap
  write(dir / "ok.vdb", {g});
  std::string bytes = readBytes(dir / "ok.vdb");
  // UniformScaleMap::read: the scale (three doubles) first.
  const size_t scale = uniqueAt(bytes, bytesOf(uint32_t(15)) + "UniformScaleMap") + 19;
  bytes.replace(scale, 8, bytesOf(0.0));
  writeBytes(dir / "singular.vdb", bytes);
  const std::string e = readError(dir / "singular.vdb");
  EXPECT_NE(e.find("grid 'density' has a UniformScaleMap whose voxels have no volume (determinant 0)"), std::string::npos)
      << e;
}

}  // namespace
}  // namespace volstyle::test
