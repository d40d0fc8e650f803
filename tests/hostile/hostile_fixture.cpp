#include "hostile_fixture.hpp"
#include <sys/resource.h>

#include "io/image_io.hpp"
#include "volume/generate.hpp"
#include "volume/vdb_io.hpp"

#include <OpenImageIO/imageio.h>
#include <openvdb/openvdb.h>
#include <openvdb/tools/LevelSetSphere.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <fstream>
#include <limits>
#include <sstream>
#include <stdexcept>

namespace volstyle::hostile {

namespace {



ImageRGBA flatImage(int w, int h, float value) {
  ImageRGBA img;
  img.width = w;
  img.height = h;
  img.rgba.assign(size_t(w) * h * 4, value);
  for (size_t p = 0; p < size_t(w) * h; ++p) img.rgba[p * 4 + 3] = 1.0f;
  return img;
}

void writeGrids(const fs::path& f, openvdb::GridPtrVec grids) {
  openvdb::io::File file(f.string());
  file.write(grids);
  file.close();
}

// A fog-volume float grid "density" spanning world [-1, 1]^3 with `n` voxels a side.
openvdb::FloatGrid::Ptr fogGrid(int n, const std::string& name = "density") {
  auto g = openvdb::FloatGrid::create(0.0f);
  g->setName(name);
  g->setGridClass(openvdb::GRID_FOG_VOLUME);
  auto xf = openvdb::math::Transform::createLinearTransform(2.0 / n);
  xf->postTranslate(openvdb::Vec3d(-1.0 + 1.0 / n));
  g->setTransform(xf);
  return g;
}

// The shared data's real files when present (truncated copies of them are the
// interesting case), else the ones this world generated.
fs::path realOr(const char* name, const fs::path& fallback) {
#ifdef VOLSTYLE_TEST_DATA
  const fs::path real = fs::path(VOLSTYLE_TEST_DATA) / name;
  if (fs::exists(real)) return real;
#endif
  return fallback;
}

}  // namespace

std::string sanitizedJobId(const std::string& id) {
  std::string s = id;
  for (char& c : s)
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '.' || c == '_' || c == '-')) c = '_';
  if (!s.empty() && s.front() == '.') s.front() = '_';
  if (s.empty()) s = "job";
  if (s.size() > 128) s.resize(128);
  return s;
}

int runShell(const std::string& command) {
  const int status = std::system(command.c_str());
  if (WIFEXITED(status)) return WEXITSTATUS(status);
  if (WIFSIGNALED(status)) return 128 + WTERMSIG(status);
  return -1;
}

std::string tinyRenderJob(const std::string& jobId, int pixels, const std::string& extra) {
  return "{\"schema_version\": \"1.0\", \"job_id\": \"" + jobId +
         "\", \"task\": \"render\", \"volume\": {\"file\": \"data/cloud.vdb\"}, \"lighting\": {\"light_directions\": 16},"
         " \"views\": [{\"name\": \"front\", \"camera\": {\"position\": [0, 0, 3], \"look_at\": [0, 0, 0], \"fov_y_deg\": 40,"
         " \"resolution\": [" +
         std::to_string(pixels) + ", " + std::to_string(pixels) + "]}}]" + extra + "}";
}

void writeText(const fs::path& f, const std::string& text) {
  fs::create_directories(f.parent_path());
  std::ofstream out(f, std::ios::binary);
  out << text;
  if (!out) throw std::runtime_error("cannot write " + f.string());
}

std::string readText(const fs::path& f) {
  std::ifstream in(f, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::pair<int, long> runShellPeakRss(const std::string& command) {
  int fds[2];
  if (::pipe(fds) != 0) return {-1, 0};
  const pid_t pid = ::fork();
  if (pid == 0) {
    ::close(fds[0]);
    const int rc = runShell(command);
    struct rusage ru {};
    ::getrusage(RUSAGE_CHILDREN, &ru);  // the largest descendant, grandchildren included
    const long kb = ru.ru_maxrss;
    [[maybe_unused]] const ssize_t n = ::write(fds[1], &kb, sizeof kb);
    ::_exit(rc);
  }
  ::close(fds[1]);
  long kb = 0;
  [[maybe_unused]] const ssize_t n = ::read(fds[0], &kb, sizeof kb);
  ::close(fds[0]);
  int status = 0;
  ::waitpid(pid, &status, 0);
  return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, kb * 1024};
}

std::vector<std::string> HostileWorld::listTree(const fs::path& dir) {
  std::vector<std::string> out;
  std::error_code ec;
  for (auto it = fs::recursive_directory_iterator(dir, fs::directory_options::none, ec);
       !ec && it != fs::recursive_directory_iterator(); it.increment(ec))
    out.push_back(fs::relative(it->path(), dir).string());
  std::sort(out.begin(), out.end());
  return out;
}

HostileWorld HostileWorld::create(const std::string& name) {
  openvdb::initialize();
  HostileWorld w;
  w.root = fs::temp_directory_path() / ("volstyle_hostile_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(w.root);
  w.data = w.root / "data";
  w.outside = w.root / "outside";
  w.out = w.root / "out";
  w.spool = w.root / "spool";
  for (const auto& d : {w.data, w.outside, w.out}) fs::create_directories(d);

  // Valid inputs.
  writeVdb(w.data / "cloud.vdb", proceduralCloud(16, 6.0));
  writeExr(w.data / "target.exr", flatImage(32, 32, 0.4f));
  writeExr(w.data / "target_64.exr", flatImage(64, 64, 0.4f));
  writeExr(w.data / "weight.exr", flatImage(32, 32, 1.0f));
  {
    ImageRGBA env = flatImage(16, 8, 0.8f);
    writeExr(w.data / "env.exr", env);
  }
  // Outside the roots: what escapes try to reach.
  fs::copy_file(w.data / "cloud.vdb", w.outside / "secret.vdb");
  fs::copy_file(w.data / "target.exr", w.outside / "secret.exr");
  fs::copy_file(w.data / "env.exr", w.outside / "env.hdr");
  fs::create_directory_symlink("../outside", w.out / "escape");
  fs::create_symlink("../outside/secret.vdb", w.data / "link_secret.vdb");
  fs::create_directory_symlink("../outside", w.data / "dirlink");
  fs::create_symlink("../outside/secret.exr", w.data / "link_weight.exr");
  if (::mkfifo((w.data / "fifo.vdb").c_str(), 0644) != 0) throw std::runtime_error("mkfifo failed");

  // Broken VDBs.
  const std::string cloud = readText(w.data / "cloud.vdb");
  const std::string real = readText(realOr("usd_smoke_000002.vdb", w.data / "cloud.vdb"));
  writeText(w.data / "truncated_real.vdb", real.substr(0, real.size() / 2));
  writeText(w.data / "truncated_header.vdb", cloud.substr(0, 40));
  {
    std::string c = cloud;
    for (size_t i = c.size() / 3; i < c.size() * 2 / 3; ++i) c[i] = char(0xA5 ^ (i & 0xFF));
    writeText(w.data / "corrupt.vdb", c);
  }
  writeText(w.data / "text.vdb", "this is not a VDB file\n");
  writeText(w.data / "empty.vdb", "");
  {
    auto v = openvdb::Vec3SGrid::create(openvdb::Vec3s(0));
    v->setName("density");
    v->tree().setValue(openvdb::Coord(1, 2, 3), openvdb::Vec3s(1, 1, 1));
    writeGrids(w.data / "vec3_density.vdb", {v});
  }
  {
    auto ls = openvdb::tools::createLevelSetSphere<openvdb::FloatGrid>(0.8f, openvdb::Vec3f(0), 0.1f);
    ls->setName("density");
    writeGrids(w.data / "level_set.vdb", {ls});
  }
  writeGrids(w.data / "empty_grid.vdb", {fogGrid(16)});
  {
    auto a = fogGrid(16), b = fogGrid(16);
    a->tree().setValue(openvdb::Coord(8, 8, 8), 1.0f);
    b->tree().setValue(openvdb::Coord(4, 4, 4), 1.0f);
    writeGrids(w.data / "two_densities.vdb", {a, b});
  }
  {
    auto g = fogGrid(16);
    auto acc = g->getAccessor();
    for (int z = 4; z < 12; ++z)
      for (int y = 4; y < 12; ++y)
        for (int x = 4; x < 12; ++x) acc.setValue(openvdb::Coord(x, y, z), 3.0f);
    acc.setValue(openvdb::Coord(6, 6, 6), std::numeric_limits<float>::quiet_NaN());
    acc.setValue(openvdb::Coord(7, 6, 6), std::numeric_limits<float>::infinity());
    acc.setValue(openvdb::Coord(8, 6, 6), -5.0f);
    writeGrids(w.data / "nan_density.vdb", {g});
  }
  {
    // 16384^3 active voxels as tiles: a small file, 4.4e12 voxels once voxelized.
    auto g = fogGrid(16384);
    g->tree().fill(openvdb::CoordBBox(openvdb::Coord(0), openvdb::Coord(16383)), 1.0f, true);
    writeGrids(w.data / "huge_tile.vdb", {g});
  }

  // Broken images.
  const std::string exr = readText(w.data / "target.exr");
  writeText(w.data / "truncated.exr", exr.substr(0, exr.size() * 6 / 10));
  writeText(w.data / "garbage.exr", std::string("v/1\x01", 4) + std::string(2000, '\x7f'));
  {
    const fs::path hdrSource = realOr("rooftop_small.hdr", w.data / "env.exr");
    const std::string hdr = readText(hdrSource);
    writeText(w.data / "truncated.hdr", hdr.substr(0, hdr.size() / 3));
  }
  // A Radiance header that claims a gigantic image (an allocation bomb) with almost no pixels.
  writeText(w.data / "garbage.hdr", "#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y 999999999 +X 999999999\n\x02\x02\x00\x10garbage");
  {
    ImageRGBA t = flatImage(32, 32, 0.4f);
    t.rgba[0] = std::numeric_limits<float>::quiet_NaN();
    t.rgba[4 * 33 + 1] = std::numeric_limits<float>::infinity();
    t.rgba[4 * 100 + 3] = -std::numeric_limits<float>::infinity();
    writeExr(w.data / "nan_target.exr", t);
    ImageRGBA e = flatImage(16, 8, 0.8f);
    e.rgba[5] = std::numeric_limits<float>::quiet_NaN();
    e.rgba[4 * 20] = std::numeric_limits<float>::infinity();
    writeExr(w.data / "nan_env.exr", e);
  }
  return w;
}

}  // namespace volstyle::hostile
