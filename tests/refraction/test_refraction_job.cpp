// Refraction through the job path (spec -> `volstyle run` -> outputs): a VDB with
// an `ior` grid next to its density, rendered and stylized with
// volume.refractive_index_grid; the loader's and the spec's errors name the
// field and the file, with the farm's exit codes.
#include "io/image_io.hpp"
#include "jobs/spec/spec.hpp"
#include "volume/generate.hpp"
#include "volume/vdb_io.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <openvdb/io/File.h>
#include <openvdb/openvdb.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <sys/wait.h>
#include <unistd.h>

namespace {
namespace fs = std::filesystem;
using nlohmann::json;

const std::string kCli = VOLSTYLE_CLI;

fs::path freshDir(const std::string& name) {
  fs::path d = fs::temp_directory_path() / ("volstyle_refract_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

struct CliRun {
  int code;
  std::string err;
};
CliRun run(const fs::path& base, const json& spec, const std::string& name) {
  std::ofstream(base / (name + ".json")) << spec.dump(2);
  const fs::path errFile = base / (name + ".err");
  const std::string cmd = kCli + " run " + (base / (name + ".json")).string() + " --base " + base.string() +
                          " --allow-cpu >/dev/null 2>" + errFile.string();
  const int status = std::system(cmd.c_str());
  std::ifstream in(errFile);
  std::stringstream ss;
  ss << in.rdbuf();
  return {WIFEXITED(status) ? WEXITSTATUS(status) : 128, ss.str()};
}

// cloud.vdb: the generated cloud's density plus index grids in its index space:
// `ior` a lens (n = 1 + 0.4 exp(-r^2/R^2), background 1), `ior_rgb` a vec3 grid,
// `ior_bad` with one voxel at n = -0.5.
void writeCloudWithIndex(const fs::path& file) {
  volstyle::Medium m = volstyle::proceduralCloud(24, 6.0);
  volstyle::writeVdb(file, m);
  openvdb::initialize();
  openvdb::GridPtrVec grids;
  {
    openvdb::io::File f(file.string());
    f.open(false);
    grids = *f.getGrids();
    f.close();
  }
  auto density = openvdb::GridBase::grid<openvdb::FloatGrid>(grids.front());
  for (auto& g : grids)
    if (g->getName() == "density") density = openvdb::GridBase::grid<openvdb::FloatGrid>(g);
  ASSERT_TRUE(density);
  auto lens = openvdb::FloatGrid::create(1.0f);
  lens->setName("ior");
  lens->setTransform(density->transform().copy());
  auto acc = lens->getAccessor();
  for (int z = 0; z < 24; ++z)
    for (int y = 0; y < 24; ++y)
      for (int x = 0; x < 24; ++x) {
        const double r2 = (std::pow(x - 11.5, 2) + std::pow(y - 11.5, 2) + std::pow(z - 11.5, 2)) / 36.0;
        acc.setValue(openvdb::Coord(x, y, z), float(1.0 + 0.4 * std::exp(-r2)));
      }
  auto bad = lens->deepCopy();
  bad->setName("ior_bad");
  bad->getAccessor().setValue(openvdb::Coord(5, 6, 7), -0.5f);
  auto rgb = openvdb::Vec3SGrid::create(openvdb::Vec3s(1.0f));
  rgb->setName("ior_rgb");
  rgb->setTransform(density->transform().copy());
  rgb->getAccessor().setValue(openvdb::Coord(3, 3, 3), openvdb::Vec3s(1.2f));
  grids.push_back(lens);
  grids.push_back(bad);
  grids.push_back(rgb);
  openvdb::io::File out(file.string());
  out.write(grids);
  out.close();
}

json renderSpec(const std::string& id) {
  json j = json::parse(R"({
    "schema_version": "1.0", "task": "render",
    "volume": { "file": "cloud.vdb" },
    "medium": { "emission": [0.4, 0.2, 0.1] },
    "lighting": { "constant_radiance": [0.35, 0.45, 0.65],
                  "directional": [ { "direction": [0.4, 1.0, 0.3], "irradiance": [6.0, 5.6, 5.0] } ],
                  "light_directions": 16 },
    "views": [ { "name": "front",
                 "camera": { "position": [0.0, 0.3, 2.5], "look_at": [0.0, 0.0, 0.0], "fov_y_deg": 40, "resolution": [32, 32] } } ],
    "render": { "steps_per_voxel": 2.0 },
    "outputs": { "renders": ["targets"] }
  })");
  j["job_id"] = id;
  j["outputs"]["directory"] = "out/" + id;
  return j;
}

fs::path onlyExr(const fs::path& dir) {
  for (const auto& e : fs::recursive_directory_iterator(dir))
    if (e.path().extension() == ".exr") return e.path();
  return {};
}

TEST(RefractionJob, RenderAndStylizeWithAnIndexGrid) {
  const fs::path base = freshDir("job");
  writeCloudWithIndex(base / "cloud.vdb");

  json straight = renderSpec("straight");
  json bent = renderSpec("bent");
  bent["volume"]["refractive_index_grid"] = "ior";
  CliRun a = run(base, straight, "straight"), b = run(base, bent, "bent");
  ASSERT_EQ(a.code, 0) << a.err;
  ASSERT_EQ(b.code, 0) << b.err;
  const fs::path fa = onlyExr(base / "out/straight"), fb = onlyExr(base / "out/bent");
  ASSERT_FALSE(fa.empty());
  ASSERT_FALSE(fb.empty());
  const volstyle::ImageRGBA ia = volstyle::readImage(fa), ib = volstyle::readImage(fb);
  ASSERT_EQ(ia.rgba.size(), ib.rgba.size());
  double num = 0, den = 0;
  for (size_t i = 0; i < ia.rgba.size(); ++i) {
    num += std::pow(ia.rgba[i] - ib.rgba[i], 2);
    den += std::pow(ia.rgba[i], 2);
  }
  const double change = std::sqrt(num / den);
  std::cout << "render job: the lens changes the image by " << change << " relative RMS\n";
  EXPECT_GT(change, 0.01) << "the index grid must bend the rays of the job's render";

  // Stylize through the lens: the painting adds a red glow in proportion to the
  // refracted render's opacity (what a constant extra emission gives, seen
  // through the same curved rays); an emission solve must remove most of the
  // error. Alpha 1: every pixel is a constraint of weight 1.
  volstyle::ImageRGBA target = ib;
  for (size_t p = 0; p < target.rgba.size(); p += 4) {
    const float opacity = ib.rgba[p + 3];
    target.rgba[p + 0] += 0.3f * opacity;
    target.rgba[p + 1] += 0.1f * opacity;
    target.rgba[p + 3] = 1.0f;
  }
  target.alpha = volstyle::AlphaAssociation::Premultiplied;
  volstyle::writeExr(base / "paint.exr", target);
  json st = bent;
  st["job_id"] = "stylize";
  st["task"] = "stylize";
  st["outputs"] = {{"directory", "out/stylize"}};
  st["views"][0]["target"] = {{"file", "paint.exr"}};
  st["solve"] = {{"unknowns", "emission"}, {"max_iterations", 4}};
  CliRun s = run(base, st, "stylize");
  ASSERT_EQ(s.code, 0) << s.err;
  std::ifstream rep(base / "out/stylize/report.json");
  const json report = json::parse(rep);
  const double before = report["metrics"]["initial_relative_residual"].get<double>();
  const double after = report["metrics"]["final_relative_residual"].get<double>();
  std::cout << "stylize job through the lens: relative residual " << before << " -> " << after << "\n";
  EXPECT_LT(after, 0.1 * before);

  // The result volume carries the index (grid `ior`): it reads back as the input's field.
  const fs::path result = base / "out/stylize/volume.vdb";
  ASSERT_TRUE(fs::exists(result));
  const volstyle::Medium in = volstyle::readVdb(base / "cloud.vdb", {.refractiveIndexGrid = "ior"});
  const volstyle::Medium outM = volstyle::readVdb(result, {.refractiveIndexGrid = "ior"});
  ASSERT_EQ(in.refractiveIndex.dims, outM.refractiveIndex.dims);
  EXPECT_EQ(in.refractiveIndex.values, outM.refractiveIndex.values);
}

TEST(RefractionJob, ErrorsNameTheFieldAndTheFile) {
  const fs::path base = freshDir("errors");
  writeCloudWithIndex(base / "cloud.vdb");
  struct Case {
    std::string grid;
    int code;
    std::vector<std::string> says;
  };
  for (const Case& c : {Case{"nope", 3, {"cloud.vdb", "'nope'", "refractive index", "ior"}},
                        Case{"ior_rgb", 3, {"cloud.vdb", "'ior_rgb'", "scalar"}},
                        Case{"ior_bad", 3, {"cloud.vdb", "'ior_bad'", "-0.5", "[5, 6, 7]", "> 0"}}}) {
    json spec = renderSpec("err_" + c.grid);
    spec["volume"]["refractive_index_grid"] = c.grid;
    CliRun r = run(base, spec, "err_" + c.grid);
    EXPECT_EQ(r.code, c.code) << r.err;
    for (const auto& s : c.says) EXPECT_NE(r.err.find(s), std::string::npos) << "missing \"" << s << "\" in: " << r.err;
  }
  json exact = renderSpec("exact");
  exact["volume"]["refractive_index_grid"] = "ior";
  exact["render"]["traversal"] = "exact";
  CliRun r = run(base, exact, "exact");
  EXPECT_EQ(r.code, 2) << r.err;
  EXPECT_NE(r.err.find("/render/traversal"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("refractive_index_grid"), std::string::npos) << r.err;
  json empty = renderSpec("empty");
  empty["volume"]["refractive_index_grid"] = "";
  r = run(base, empty, "empty");
  EXPECT_EQ(r.code, 2) << r.err;
  EXPECT_NE(r.err.find("/volume/refractive_index_grid"), std::string::npos) << r.err;
}

TEST(RefractionJob, SpecFieldRoundTrips) {
  json doc = renderSpec("roundtrip");
  doc["volume"]["refractive_index_grid"] = "ior";
  volstyle::jobs::ParseOptions o;
  o.base = "/some/base";
  o.checkFiles = false;
  const auto r1 = volstyle::jobs::parseJobJson(doc, "roundtrip.json", o);
  ASSERT_TRUE(r1.spec) << r1.report.format();
  EXPECT_EQ(r1.spec->volume.refractiveIndexGrid, std::optional<std::string>("ior"));
  const json resolved = volstyle::jobs::toJson(*r1.spec);
  EXPECT_EQ(resolved["volume"]["refractive_index_grid"], "ior");  // the spool keeps it
  const auto r2 = volstyle::jobs::parseJobText(resolved.dump(), "resolved.json", o);
  ASSERT_TRUE(r2.spec) << r2.report.format();
  EXPECT_EQ(*r2.spec, *r1.spec);
  // Absent stays absent (straight rays, the default path).
  const auto plain = volstyle::jobs::parseJobJson(renderSpec("plain"), "plain.json", o);
  ASSERT_TRUE(plain.spec);
  EXPECT_FALSE(plain.spec->volume.refractiveIndexGrid);
  EXPECT_FALSE(volstyle::jobs::toJson(*plain.spec)["volume"].contains("refractive_index_grid"));
}

}  // namespace
