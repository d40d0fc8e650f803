#include "jobs/guards/volume_footprint.hpp"

#include "core/errors.hpp"
#include "io/image_preflight.hpp"
#include "volume/vdb_preflight.hpp"

#include <OpenImageIO/imageio.h>
#include <openvdb/io/File.h>
#include <openvdb/openvdb.h>

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <charconv>
#include <cmath>
#include <cstdio>
#include <chrono>
#include <cstdlib>
#include <fstream>
#include <mutex>
#include <unordered_set>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

namespace volstyle::jobs {

namespace {

using u64 = std::uint64_t;
constexpr int kBrick = 8;

// The grid a request ("name" or "name#N") selects, as volume/vdb_io.cpp picks it.
openvdb::GridBase::Ptr pick(const openvdb::GridPtrVec& grids, const std::string& request) {
  std::vector<openvdb::GridBase::Ptr> exact, byName;
  for (const auto& g : grids)
    if (g->getName() == request) exact.push_back(g);
  if (!exact.empty()) return exact.front();
  std::string name = request;
  size_t index = 0;
  if (auto hash = request.rfind('#'); hash != std::string::npos && hash + 1 < request.size()) {
    const char* first = request.data() + hash + 1;
    const char* last = request.data() + request.size();
    auto [p, ec] = std::from_chars(first, last, index);
    if (ec == std::errc() && p == last) name = request.substr(0, hash);
    else index = 0;
  }
  for (const auto& g : grids)
    if (g->getName() == name) byName.push_back(g);
  return index < byName.size() ? byName[index] : nullptr;
}

// Grids a colour request reads: the grid itself, or its .x/.y/.z triple.
std::vector<openvdb::GridBase::Ptr> colourGrids(const openvdb::GridPtrVec& grids, const std::optional<std::string>& request) {
  std::vector<openvdb::GridBase::Ptr> out;
  if (!request) return out;
  if (auto g = pick(grids, *request)) return {g};
  for (const char* c : {".x", ".y", ".z"})
    if (auto g = pick(grids, *request + c)) out.push_back(g);
  return out;
}

// Bytes of a grid's leaf buffers once loaded, its active tiles voxelized.
u64 treeBytes(const openvdb::GridBase& g) {
  const u64 valueBytes = g.isType<openvdb::Vec3SGrid>() ? 12 : g.isType<openvdb::DoubleGrid>() ? 8
                         : g.isType<openvdb::Vec3DGrid>() ? 24 : 4;
  const u64 leafVoxels = 512;
  const u64 leaves = g.baseTree().leafCount();
  const u64 active = g.baseTree().activeVoxelCount();
  const u64 tileVoxels = active > leaves * leafVoxels ? active - leaves * leafVoxels : 0;  // lower bound of tile voxels
  // leaf buffer + masks and node overhead (~100 B per leaf)
  return (leaves + tileVoxels / leafVoxels) * (leafVoxels * valueBytes + 100);
}

template <class GridT>
void densityBricks(const GridT& grid, VolumeFootprint& fp) {
  const openvdb::CoordBBox box = grid.evalActiveVoxelBoundingBox();
  if (box.empty()) return;
  // vdb_io.cpp: grid space starts one voxel below the active box and extends
  // one voxel past it; dims are rounded up to bricks.
  const openvdb::Coord origin = box.min() - openvdb::Coord(1);
  const openvdb::Coord extent = box.dim() + openvdb::Coord(2);
  u64 bd[3];
  for (int a = 0; a < 3; ++a) bd[a] = (u64(extent[a]) + kBrick - 1) / kBrick;
  fp.boxBricks = bd[0] * bd[1] * bd[2];
  {
    const double a = double(bd[0] * kBrick), b = double(bd[1] * kBrick), c = double(bd[2] * kBrick);
    fp.meanChordVoxels = u64(std::ceil(4.0 * a * b * c / (2.0 * (a * b + b * c + c * a))));
  }
  fp.activeVoxels = grid.activeVoxelCount();

  // Bricks touched by a box of index coordinates grown by one voxel.
  std::unordered_set<u64> bricks;
  u64 tileBricks = 0;
  auto brickRange = [&](const openvdb::CoordBBox& b, int a, u64& lo, u64& hi) {
    const long first = long(b.min()[a]) - 1 - origin[a], last = long(b.max()[a]) + 1 - origin[a];
    lo = u64(std::max(0L, first) / kBrick);
    hi = std::min<u64>(bd[a] - 1, u64(std::max(0L, last)) / kBrick);
  };
  for (auto leaf = grid.tree().cbeginLeaf(); leaf; ++leaf) {
    openvdb::CoordBBox b;
    if (!leaf->getValueMask().isOff()) {
      leaf->evalActiveBoundingBox(b, true);
      u64 lo[3], hi[3];
      for (int a = 0; a < 3; ++a) brickRange(b, a, lo[a], hi[a]);
      for (u64 z = lo[2]; z <= hi[2]; ++z)
        for (u64 y = lo[1]; y <= hi[1]; ++y)
          for (u64 x = lo[0]; x <= hi[0]; ++x) bricks.insert(x + bd[0] * (y + bd[1] * z));
    }
  }
  // Active tiles (the loader voxelizes them): every brick of their grown box.
  typename GridT::ValueOnCIter it = grid.cbeginValueOn();
  it.setMaxDepth(GridT::ValueOnCIter::LEAF_DEPTH - 1);
  for (; it; ++it) {
    if (!it.isTileValue()) continue;
    openvdb::CoordBBox b;
    it.getBoundingBox(b);
    u64 lo[3], hi[3];
    for (int a = 0; a < 3; ++a) brickRange(b, a, lo[a], hi[a]);
    tileBricks += (hi[0] - lo[0] + 1) * (hi[1] - lo[1] + 1) * (hi[2] - lo[2] + 1);
  }
  fp.bricks = std::min<u64>(fp.boxBricks, u64(bricks.size()) + tileBricks);
}

void initOpenVdb() {
  static std::once_flag once;
  std::call_once(once, [] { openvdb::initialize(); });
}

}  // namespace

std::optional<VolumeFootprint> readVolumeFootprintInProcess(const JobSpec& spec, bool fullRead) {
  try {
    initOpenVdb();
    preflightVdbFile(spec.volume.file);  // a corrupt structure: the loader says what (InputError below)
    openvdb::io::File file(spec.volume.file.string());
    file.open(/*delayLoad=*/!fullRead);
    const openvdb::GridPtrVec grids = *file.getGrids();
    file.close();
    const openvdb::GridBase::Ptr density = pick(grids, spec.volume.densityGrid);
    if (!density) return std::nullopt;
    VolumeFootprint fp;
    if (auto g = openvdb::gridPtrCast<openvdb::FloatGrid>(density)) densityBricks(*g, fp);
    else if (auto d = openvdb::gridPtrCast<openvdb::DoubleGrid>(density)) densityBricks(*d, fp);
    else return std::nullopt;  // not a scalar density: the loader says so
    // The loader deep-copies the density to voxelize its tiles: twice its tree.
    fp.vdbTreeBytes = 2 * treeBytes(*density);
    for (const auto& g : colourGrids(grids, spec.volume.albedoGrid)) fp.vdbTreeBytes += treeBytes(*g);
    for (const auto& g : colourGrids(grids, spec.volume.emissionGrid)) fp.vdbTreeBytes += treeBytes(*g);
    if (spec.lighting.environment) {
      preflightImageFile(spec.lighting.environment->file);
      if (auto in = OIIO::ImageInput::open(spec.lighting.environment->file.string())) {
        const OIIO::ImageSpec& s = in->spec();
        fp.environmentTexels = u64(std::max(0, s.width)) * u64(std::max(0, s.height));
      }
    }
    return fp;
  } catch (const std::bad_alloc&) {
    throw;  // the probe child reports it: the file asks for more memory than the cap
  } catch (const std::exception& e) {
    spdlog::debug("memory estimate: cannot read the footprint of {}: {}", spec.volume.file.string(), e.what());
    return std::nullopt;
  }
}

namespace {

// Virtual memory this process maps now (the child inherits it).
u64 currentVirtualBytes() {
  std::ifstream statm("/proc/self/statm");
  u64 pages = 0;
  statm >> pages;
  return pages * u64(::sysconf(_SC_PAGESIZE));
}

}  // namespace

FootprintResult readVolumeFootprint(const JobSpec& spec, std::uint64_t memoryBudget) {
  FootprintResult out;
  const u64 budget = memoryBudget ? memoryBudget : defaultHostLimit();
  int fds[2];
  if (::pipe2(fds, O_CLOEXEC) != 0) {
    out.footprint = readVolumeFootprintInProcess(spec);  // cannot sandbox: best effort
    return out;
  }
  const u64 cap = currentVirtualBytes() + budget;
  const pid_t pid = ::fork();
  if (pid == 0) {
    // exec at once: the parent has threads (TBB, heartbeat) that a forked
    // child must not rely on; a fresh image is clean.
    ::close(fds[0]);
    if (::dup2(fds[1], 1) < 0) ::_exit(4);
    struct rlimit rl {rlim_t(cap), rlim_t(cap)};
    ::setrlimit(RLIMIT_AS, &rl);
    const std::string f = spec.volume.file.string(), g = spec.volume.densityGrid,
                      a = spec.volume.albedoGrid.value_or(""), e = spec.volume.emissionGrid.value_or(""),
                      env = spec.lighting.environment ? spec.lighting.environment->file.string() : "";
    const std::string budgetText = std::to_string(budget);
    ::execl("/proc/self/exe", "volstyle", std::string(kFootprintProbeCommand).c_str(), f.c_str(), g.c_str(), a.c_str(),
            e.c_str(), env.c_str(), budgetText.c_str(), (char*)nullptr);
    ::_exit(5);
  }
  ::close(fds[1]);
  if (pid < 0) {
    ::close(fds[0]);
    out.footprint = readVolumeFootprintInProcess(spec);
    return out;
  }
  std::string text;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(120);
  bool timedOut = false;
  for (;;) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now()).count();
    if (left <= 0) {
      timedOut = true;
      break;
    }
    struct pollfd p {fds[0], POLLIN, 0};
    if (::poll(&p, 1, int(std::min<long long>(left, 1000))) <= 0) continue;
    char buf[256];
    const ssize_t n = ::read(fds[0], buf, sizeof buf);
    if (n <= 0) break;  // the child is done
    if (text.size() < 4096) text.append(buf, size_t(n));
  }
  ::close(fds[0]);
  if (timedOut) ::kill(pid, SIGKILL);
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  const std::string file = spec.volume.file.string();
  if (timedOut) {
    out.unreadable = fmt::format("{}: reading the volume took more than 120 s; the file is corrupt or not a VDB", file);
  } else if (WIFSIGNALED(status)) {
    out.unreadable = fmt::format("{}: the VDB reader crashed (signal {}); the file is corrupt", file, WTERMSIG(status));
  } else if (WIFEXITED(status) && WEXITSTATUS(status) == 3) {
    out.unreadable = fmt::format("{}: reading the volume needs more than {} of memory (--max-host-memory) or failed; "
                                 "the file is corrupt or too big for this worker",
                                 file, formatBytes(budget));
  } else if (WIFEXITED(status) && WEXITSTATUS(status) == 0) {
    VolumeFootprint fp;
    if (std::sscanf(text.c_str(), "footprint %lu %lu %lu %lu %lu %lu", &fp.bricks, &fp.boxBricks, &fp.activeVoxels,
                    &fp.vdbTreeBytes, &fp.environmentTexels, &fp.meanChordVoxels) == 6)
      out.footprint = fp;
  }
  return out;
}

int footprintProbeMain(int argc, char** argv) {
  // volstyle __volume-footprint FILE DENSITY_GRID ALBEDO_GRID EMISSION_GRID ENV_FILE BUDGET_BYTES
  if (argc != 8) return 2;
  // The cap counts from this fresh image, not from the parent's mappings (the
  // parent's address space, GBs with a device open, made a 2 GB budget a
  // 2.2 GB RSS).
  const u64 budget = std::strtoull(argv[7], nullptr, 10);
  if (budget > 0) {
    const u64 cap = currentVirtualBytes() + budget;
    struct rlimit rl {rlim_t(cap), rlim_t(cap)};
    ::setrlimit(RLIMIT_AS, &rl);
  }
  JobSpec spec;
  spec.volume.file = argv[2];
  spec.volume.densityGrid = argv[3];
  if (*argv[4]) spec.volume.albedoGrid = argv[4];
  if (*argv[5]) spec.volume.emissionGrid = argv[5];
  if (*argv[6]) spec.lighting.environment = EnvironmentSpec{argv[6]};
  try {
    // The topology first (leaf buffers stay on disk): when the trees' values
    // alone exceed the budget, the full read would only die of it (a valid
    // 221 MB file of 1.4 M one-voxel leaves, reported as corrupt). The
    // topology's footprint then goes back, and the job's estimate refuses it
    // over the memory limit (exit 2), naming the file.
    if (budget > 0)
      if (auto topology = readVolumeFootprintInProcess(spec, /*fullRead=*/false);
          topology && topology->vdbTreeBytes / 2 > budget) {
        std::printf("footprint %lu %lu %lu %lu %lu %lu\n", (unsigned long)topology->bricks,
                    (unsigned long)topology->boxBricks, (unsigned long)topology->activeVoxels,
                    (unsigned long)topology->vdbTreeBytes, (unsigned long)topology->environmentTexels,
                    (unsigned long)topology->meanChordVoxels);
        return std::fflush(stdout) == 0 ? 0 : 4;
      }
    if (auto fp = readVolumeFootprintInProcess(spec, /*fullRead=*/true)) {
      std::printf("footprint %lu %lu %lu %lu %lu %lu\n", (unsigned long)fp->bricks, (unsigned long)fp->boxBricks,
                  (unsigned long)fp->activeVoxels, (unsigned long)fp->vdbTreeBytes, (unsigned long)fp->environmentTexels,
                  (unsigned long)fp->meanChordVoxels);
    } else {
      std::printf("none\n");
    }
  } catch (...) {
    return 3;  // bad_alloc past the cap, and anything else
  }
  return std::fflush(stdout) == 0 ? 0 : 4;
}

}  // namespace volstyle::jobs
