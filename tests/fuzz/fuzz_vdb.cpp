// Fuzz target: VDB loading (engine/volume vdb_io readVdb) from a temp file,
// through OpenVDB. The first byte picks the read options (colour grids named
// or not, resampling), the rest is the file.
// Contract: readVdb returns a medium with a non-empty grid or throws
// volstyle::InputError naming the file; any other exception is a finding (it
// would reach the farm as exit 1 instead of 3).
#include "core/errors.hpp"
#include "fuzz_support.hpp"
#include "volume/vdb_io.hpp"

using namespace volstyle;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 1) return 0;
  const uint8_t mode = data[0];
  const auto file = fuzz::writeInput(data + 1, size - 1, ".vdb");
  VdbReadOptions opt;
  // readVdb's own limit, lowered from 2^31: a flipped byte in a tile's value
  // mask activates millions of voxels (the first finding of the fixed-seed CI
  // run: one byte, 289 s under ASan and coverage, past the 10 s timeout). The
  // voxel paths past the check are the same for a 32^3 grid (2^15 voxels).
  // Measured before readVdb read only the named grids: 46 executions/s at
  // 2^15 against 15/s at 2^18; after it, CI's 20 000 runs take about 55 s.
  opt.maxActiveVoxels = uint64_t(1) << 15;
  if (mode & 1) opt.albedoGrid = "albedo";
  if (mode & 2) opt.emissionGrid = "emission";
  if (mode & 4) opt.maxResolution = 8;
  if (mode & 8) opt.densityGrid = "density#0";
  try {
    const Medium m = readVdb(file, opt);
    const auto d = m.grid.dims();
    if (d.x <= 0 || d.y <= 0 || d.z <= 0) fuzz::violated("readVdb accepted an empty grid");
  } catch (const InputError&) {
  }
  return 0;
}
