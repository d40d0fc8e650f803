// Writes the VDB seeds of tests/fuzz/corpus/vdb (not part of the build; run by
// hand when the seeds need to change):
//   g++ -std=c++17 -O1 make_vdb_seeds.cpp -o /tmp/make_vdb_seeds -lopenvdb -ltbb -lImath-3_1 && /tmp/make_vdb_seeds DIR
// Seeds are tiny and not zip/blosc compressed so that mutations reach the grid parser
// rather than the decompressor. Each file is prefixed with the option byte the
// fuzz target reads first (fuzz_vdb.cpp).
#include <openvdb/openvdb.h>
#include <openvdb/tools/LevelSetSphere.h>

#include <cstdio>
#include <fstream>
#include <iterator>
#include <string>

static void write(const std::string& path, openvdb::GridPtrVec grids, unsigned char option) {
  const std::string tmp = path + ".raw";
  openvdb::io::File f(tmp);
  f.setCompression(openvdb::io::COMPRESS_ACTIVE_MASK);  // no zip/blosc; inactive values elided
  f.write(grids);
  f.close();
  std::ifstream in(tmp, std::ios::binary);
  std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  std::ofstream out(path, std::ios::binary);
  out.put(char(option));
  out << bytes;
  std::remove(tmp.c_str());
}

int main(int argc, char** argv) {
  if (argc != 2) return 2;
  const std::string dir = argv[1];
  openvdb::initialize();
  auto density = openvdb::FloatGrid::create(0.0f);
  density->setName("density");
  density->setGridClass(openvdb::GRID_FOG_VOLUME);
  auto acc = density->getAccessor();
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j)
      for (int k = 0; k < 4; ++k) acc.setValue({i, j, k}, 0.25f * float(i + j + k));
  write(dir + "/density_4cubed.vdb", {density}, 0);

  auto albedo = openvdb::Vec3SGrid::create(openvdb::Vec3s(0));
  albedo->setName("albedo");
  albedo->tree().setValue({1, 1, 1}, openvdb::Vec3s(0.5f, 0.6f, 0.7f));
  auto emission = openvdb::FloatGrid::create(0.0f);
  emission->setName("emission");
  emission->tree().setValue({2, 2, 2}, 3.0f);
  write(dir + "/density_albedo_emission.vdb", {density, albedo, emission}, 3);

  auto sphere = openvdb::tools::createLevelSetSphere<openvdb::FloatGrid>(1.0f, openvdb::Vec3f(0), 1.0f, 1.5f);
  sphere->setName("density");
  write(dir + "/levelset_density.vdb", {sphere}, 4);
  return 0;
}
