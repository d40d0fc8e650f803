// End to end through the real `volstyle` binary and the real engine:
//  - the bundled example (demo + run) produces the documented outputs and a
//    result manifest that validates against its schema;
//  - several `serve` workers on one spool run real (tiny) jobs, one worker is
//    SIGKILLed mid-job and restarted, a bad job fails without stopping anyone,
//    and every job ends exactly once in done/ or failed/ with complete outputs.
#include "io/image_io.hpp"
#include "volume/vdb_io.hpp"
#include "jobs/service/result.hpp"

#include <algorithm>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <chrono>
#include <cmath>
#include <csignal>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <set>
#include <sys/wait.h>
#include <thread>
#include <unistd.h>

namespace {
namespace fs = std::filesystem;
using namespace std::chrono_literals;

const std::string kCli = VOLSTYLE_CLI;
const fs::path kRepo = VOLSTYLE_REPO;

fs::path freshDir(const std::string& name) {
  fs::path d = fs::temp_directory_path() / ("volstyle_e2e_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

int run(const std::string& args) {
  int status = std::system((kCli + " " + args).c_str());
  return WIFEXITED(status) ? WEXITSTATUS(status) : 128;
}

pid_t spawnWorker(const fs::path& spool, const fs::path& log) {
  pid_t pid = fork();
  if (pid == 0) {
    std::string cmd = kCli + " serve --spool " + spool.string() + " --lease 2 --poll 0.2 --once --max-attempts 2 --retry-backoff 0 >>" +
                      log.string() + " 2>&1";
    execl("/bin/sh", "sh", "-c", ("exec " + cmd).c_str(), (char*)nullptr);
    _exit(127);
  }
  return pid;
}

nlohmann::json readJson(const fs::path& f) {
  std::ifstream in(f);
  return nlohmann::json::parse(in);
}

TEST(EndToEnd, BundledExampleProducesTheDocumentedOutputs) {
  fs::path base = freshDir("example");
  ASSERT_EQ(run("demo --job " + (kRepo / "jobs/examples/stylize_cloud.json").string() + " --base " + base.string() +
                " --resolution 24 >/dev/null"),
            0);
  ASSERT_EQ(run("run " + (kRepo / "jobs/examples/stylize_cloud.json").string() + " --base " + base.string() +
                " >/dev/null 2>" + (base / "log.txt").string()),
            0);
  fs::path out = base / "out/demo_cloud_stylize";
  for (const char* f : {"volume.vdb", "views/front_original.exr", "views/front_result.exr", "views/side_result.exr",
                        "views/front_result.png", "novel/novel_00.exr", "contact_sheet.png", "convergence.png",
                        "turntable.png", "turntable.gif", "cameras.json", "report.json", "result.json"})
    EXPECT_TRUE(fs::exists(out / f)) << f;
  auto manifest = readJson(out / "result.json");
  auto problems = volstyle::jobs::validateResultManifest(manifest);
  EXPECT_TRUE(problems.empty()) << (problems.empty() ? "" : problems.front());
  EXPECT_EQ(manifest["status"], "done");
  auto report = readJson(out / "report.json");
  EXPECT_GT(report["metrics"]["iterations"].get<int>(), 0);
  EXPECT_LT(report["metrics"]["final_relative_residual"].get<double>(), report["metrics"]["initial_relative_residual"].get<double>());
  auto img = volstyle::readImage(out / "views/front_result.exr");
  EXPECT_EQ(img.width, 192);
  // Every EXR says what it holds: colour space, job, and its camera.
  EXPECT_EQ(img.metadata.colourSpace, report["colour"]["scene_linear"].get<std::string>());
  EXPECT_EQ(img.metadata.strings["volstyle:job_id"], "demo_cloud_stylize");
  EXPECT_TRUE(img.metadata.matrices.count("worldToCamera") && img.metadata.matrices.count("worldToNDC"));
  EXPECT_EQ(report["views"].size(), 2u);
  EXPECT_LT(report["views"][0]["weighted_relative_rms"].get<double>(),
            report["views"][0]["original_weighted_relative_rms"].get<double>());
  EXPECT_GT(report["solver_log"].back()["seconds_elapsed"].get<double>(), 0.0);
  // The phase table: every phase named and timed, in order, adding up to the
  // job's time (less writing the report itself); stylize's own inside it.
  double phaseSum = 0.0, stylizeSeconds = 0.0, innerSum = 0.0;
  std::vector<std::string> names;
  for (const auto& p : report["phases"]["job"]) {
    names.push_back(p["phase"].get<std::string>());
    EXPECT_GE(p["seconds"].get<double>(), 0.0) << names.back();
    phaseSum += p["seconds"].get<double>();
    if (names.back() == "stylize") stylizeSeconds = p["seconds"].get<double>();
  }
  for (const char* phase : {"read volume, lighting, colour config", "device start",
                            "settings (render.auto) and cameras", "stylize", "novel views and turntable", "volume"})
    EXPECT_NE(std::find(names.begin(), names.end(), phase), names.end()) << phase;
  const double total = report["metrics"]["seconds_total"].get<double>();
  EXPECT_LE(phaseSum, total * 1.0001);
  EXPECT_GE(phaseSum, 0.9 * total);
  for (const auto& p : report["phases"]["within"]) innerSum += p["seconds"].get<double>();
  EXPECT_GT(innerSum, 0.0);
  EXPECT_LE(innerSum, stylizeSeconds * 1.0001);
  EXPECT_GE(innerSum, 0.9 * stylizeSeconds);

  // The same job with DCC cameras: "front" from the painted EXR's own
  // worldToCamera/worldToNDC (the demo writes them, as a DCC render would), "side"
  // as a film back. Same cameras, so the first solver record must agree.
  auto spec = readJson(kRepo / "jobs/examples/stylize_cloud.json");
  spec["job_id"] = "demo_cloud_dcc_cameras";
  spec["outputs"]["directory"] = "out/dcc_cameras";
  spec["outputs"]["renders"] = {"targets"};
  spec["solve"]["max_iterations"] = 2;
  spec["views"][0]["camera"] = {{"from_exr", "demo/front_painted.exr"}};
  auto& side = spec["views"][1]["camera"];
  side.erase("fov_y_deg");
  side["focal_length"] = 50.0;  // fov_y 40 deg at 192x192: aperture = 2 * 50 * tan(20 deg)
  side["horizontal_aperture"] = 100.0 * std::tan(20.0 * M_PI / 180.0);
  std::ofstream(base / "dcc.json") << spec.dump(2);
  ASSERT_EQ(run("run " + (base / "dcc.json").string() + " --base " + base.string() + " >/dev/null 2>" +
                (base / "log_dcc.txt").string()),
            0);
  auto dcc = readJson(base / "out/dcc_cameras/report.json");
  const double r0 = report["solver_log"][0]["residual_norm"].get<double>();
  EXPECT_NEAR(dcc["solver_log"][0]["residual_norm"].get<double>(), r0, 1e-4 * r0);

  // render.solve_refinement 2: the solve and the result volume on a grid half
  // the voxel size, over the same box, with more voxels than the input.
  auto refined = readJson(kRepo / "jobs/examples/stylize_cloud.json");
  refined["job_id"] = "demo_cloud_refined";
  refined["outputs"]["directory"] = "out/refined";
  refined["outputs"]["renders"] = {"targets", "volume"};
  refined["solve"]["max_iterations"] = 2;
  refined["solve"]["explain_residual"] = "never";
  refined["render"]["solve_refinement"] = 2;
  std::ofstream(base / "refined.json") << refined.dump(2);
  ASSERT_EQ(run("run " + (base / "refined.json").string() + " --base " + base.string() + " >/dev/null 2>" +
                (base / "log_refined.txt").string()),
            0);
  const volstyle::Medium input = volstyle::readVdb(base / "demo/cloud.vdb", {});
  const volstyle::Medium result = volstyle::readVdb(base / "out/refined/volume.vdb", {});
  auto voxelSize = [](const volstyle::Medium& m) { return glm::length(glm::dvec3(m.grid.worldFromIndex()[0])); };
  EXPECT_NEAR(voxelSize(result), 0.5 * voxelSize(input), 1e-6 * voxelSize(input));
  size_t inputVoxels = 0, resultVoxels = 0;
  for (float v : input.sigmaT.values) inputVoxels += v > 0;
  for (float v : result.sigmaT.values) resultVoxels += v > 0;
  EXPECT_GT(resultVoxels, 4 * inputVoxels);
  auto refinedReport = readJson(base / "out/refined/report.json");
  EXPECT_EQ(refinedReport["settings"]["knobs"]["solve_coarsening"]["value"], 1);
  EXPECT_LT(refinedReport["metrics"]["final_target_residual"].get<double>(),
            refinedReport["metrics"]["initial_target_residual"].get<double>());
}

TEST(EndToEnd, WorkersOnOneSpoolSurviveAKillAndABadJob) {
  fs::path base = freshDir("spool");
  fs::path spool = base / "spool";
  // Data: the render example's cloud, small.
  ASSERT_EQ(run("demo --job " + (kRepo / "jobs/examples/render_cloud.json").string() + " --base " + base.string() +
                " --resolution 20 >/dev/null"),
            0);
  auto tmpl = readJson(kRepo / "jobs/examples/render_cloud.json");
  tmpl["views"][0]["camera"]["resolution"] = {48, 48};
  tmpl["lighting"]["light_directions"] = 16;
  tmpl["outputs"]["novel_views"]["count"] = 2;
  const int jobs = 8;
  for (int i = 0; i < jobs; ++i) {
    auto j = tmpl;
    j["job_id"] = "tiny_" + std::to_string(i);
    j["outputs"]["directory"] = "out/tiny_" + std::to_string(i);
    fs::path f = base / ("tiny_" + std::to_string(i) + ".json");
    std::ofstream(f) << j.dump(2);
    ASSERT_EQ(run("submit --spool " + spool.string() + " --base " + base.string() + " " + f.string() + " >/dev/null 2>&1"), 0);
  }
  // A job whose volume vanishes after submission: fails (missing input) after its attempts.
  {
    auto j = tmpl;
    j["job_id"] = "bad_volume";
    j["volume"]["file"] = "demo/gone.vdb";
    j["outputs"]["directory"] = "out/bad_volume";
    fs::path f = base / "bad.json";
    std::ofstream(f) << j.dump(2);
    ASSERT_EQ(run("submit --allow-missing-inputs --spool " + spool.string() + " --base " + base.string() + " " + f.string() +
                  " >/dev/null 2>&1"),
              0);
  }
  fs::path log = base / "workers.log";
  std::vector<pid_t> workers = {spawnWorker(spool, log), spawnWorker(spool, log), spawnWorker(spool, log)};
  // Kill the first worker seen holding a claim (mid-job), then start a replacement.
  bool killed = false;
  for (int t = 0; t < 600 && !killed; ++t) {
    std::this_thread::sleep_for(50ms);
    for (const auto& e : fs::directory_iterator(spool / "cur")) {
      std::string name = e.path().filename().string();
      for (pid_t w : workers)
        if (!killed && name.find("@" + std::to_string(w) + ".") != std::string::npos) {
          ::kill(w, SIGKILL);
          killed = true;
        }
      if (killed) break;
    }
  }
  workers.push_back(spawnWorker(spool, log));
  for (pid_t w : workers) {
    int status = 0;
    ::waitpid(w, &status, 0);
  }
  std::set<std::string> done, failed;
  for (const auto& e : fs::directory_iterator(spool / "done")) done.insert(e.path().filename().string());
  for (const auto& e : fs::directory_iterator(spool / "failed")) failed.insert(e.path().filename().string());
  size_t leftovers = std::distance(fs::directory_iterator(spool / "cur"), fs::directory_iterator()) +
                     std::distance(fs::directory_iterator(spool / "new"), fs::directory_iterator());
  std::cout << "[  SPOOL   ] real engine: " << jobs + 1 << " jobs, 4 workers (1 SIGKILLed " << (killed ? "mid-job" : "never")
            << "): " << done.size() << " done, " << failed.size() << " failed, " << leftovers << " left in new/ + cur/\n";
  EXPECT_TRUE(killed);
  EXPECT_EQ(done.size(), size_t(jobs));
  EXPECT_EQ(failed.size(), 1u);
  EXPECT_EQ(leftovers, 0u);
  for (int i = 0; i < jobs; ++i) {
    fs::path out = base / ("out/tiny_" + std::to_string(i));
    ASSERT_TRUE(fs::exists(out / "result.json")) << out;
    auto m = readJson(out / "result.json");
    EXPECT_EQ(m["status"], "done");
    EXPECT_TRUE(volstyle::jobs::validateResultManifest(m).empty());
    auto img = volstyle::readImage(out / "views/front.exr");  // complete and readable
    EXPECT_EQ(img.width, 48);
  }
  EXPECT_FALSE(fs::exists(base / "out/bad_volume/result.json"));
}

// A ground-truth start stays at the ground truth (the solve used to chase
// its own model error). A render job with fine fixed settings (4 steps per
// voxel, 1024 light directions: "the production render") renders two views
// of the cloud with albedo 0.7; an albedo-only stylize job of those renders,
// started from that same albedo with render.auto on, chooses cheaper
// settings of its own, within render.accuracy of the whole render: the
// targets match within that error, so it takes no step and writes the albedo
// back unchanged. The same job with render.auto off (coarse fixed settings)
// has no model error to stop at and moves the albedo to fit the settings'
// difference.
TEST(EndToEnd, AGroundTruthStartStaysAtTheTruthWithAutoOn) {
  fs::path base = freshDir("truth");
  ASSERT_EQ(run("demo --job " + (kRepo / "jobs/examples/render_cloud.json").string() + " --base " + base.string() +
                " --resolution 24 >/dev/null"),
            0);
  nlohmann::json render = readJson(kRepo / "jobs/examples/render_cloud.json");
  render["job_id"] = "truth_render";
  render["medium"] = {{"albedo", {0.7, 0.7, 0.7}}};
  render["render"] = {{"auto", false}, {"steps_per_voxel", 4}};
  render["lighting"]["light_directions"] = 1024;
  render["views"] = nlohmann::json::array(
      {{{"name", "front"},
        {"camera", {{"position", {0.0, 0.3, 2.5}}, {"look_at", {0, 0, 0}}, {"fov_y_deg", 40}, {"resolution", {48, 48}}}}},
       {{"name", "side"},
        {"camera", {{"position", {2.35, 0.45, 0.85}}, {"look_at", {0, 0, 0}}, {"fov_y_deg", 40}, {"resolution", {48, 48}}}}}});
  render["outputs"] = {{"directory", "out/truth_render"}, {"renders", {"targets"}}};
  std::ofstream(base / "render.json") << render.dump(2);
  ASSERT_EQ(run("run " + (base / "render.json").string() + " --base " + base.string() + " >/dev/null 2>&1"), 0);

  auto stylizeJob = [&](const std::string& id, bool automatic) {
    nlohmann::json j = render;
    j["job_id"] = id;
    j["task"] = "stylize";
    for (auto& v : j["views"]) {
      v["target"] = {{"file", "out/truth_render/views/" + v["name"].get<std::string>() + ".exr"}};
      v["weight"] = "none";
    }
    j["solve"] = {{"unknowns", "albedo"}, {"max_iterations", 30}};
    if (automatic) {
      j["render"] = nlohmann::json::object();  // render.auto chooses everything
      j["lighting"].erase("light_directions");
    } else {
      j["render"] = {{"auto", false}, {"steps_per_voxel", 0.75}};
      j["lighting"]["light_directions"] = 32;
    }
    j["outputs"] = {{"directory", "out/" + id}, {"renders", {"volume"}}};
    std::ofstream(base / (id + ".json")) << j.dump(2);
    EXPECT_EQ(run("run " + (base / (id + ".json")).string() + " --base " + base.string() + " >/dev/null 2>&1"), 0);
    const nlohmann::json metrics = readJson(base / "out" / id / "result.json")["metrics"];
    volstyle::VdbReadOptions o;
    o.albedoGrid = "albedo";
    const volstyle::Medium m = volstyle::readVdb(base / "out" / id / "volume.vdb", o);
    // RMS of the albedo's change over the voxels with extinction, relative to 0.7.
    double sum2 = 0;
    size_t n = 0;
    for (uint32_t i = 0; i < m.grid.slotCount(); ++i)
      if (m.sigmaT.at(i) > 0)
        for (int c = 0; c < 3; ++c, ++n) sum2 += std::pow(double(m.albedo.at(i, c)) - 0.7, 2);
    return std::make_pair(metrics, n ? std::sqrt(sum2 / double(n)) / 0.7 : 0.0);
  };
  const double accuracy = 0.01;  // render.accuracy's default
  const auto [autoMetrics, autoChange] = stylizeJob("truth_auto", true);
  const auto [fixedMetrics, fixedChange] = stylizeJob("truth_fixed", false);
  std::cout << "[  TRUTH   ] render.auto on: " << autoMetrics["iterations"] << " iterations, relative residual "
            << autoMetrics["initial_relative_residual"] << " -> " << autoMetrics["final_relative_residual"]
            << " (stop at " << autoMetrics["model_error_relative"] << " of the painted part, " << accuracy
            << " of the render), RMS albedo change " << autoChange
            << "; auto off (coarser fixed settings): " << fixedMetrics["iterations"] << " iterations, RMS albedo change "
            << fixedChange << "\n";
  EXPECT_EQ(autoMetrics["matched_within_model_error"], true);
  EXPECT_EQ(autoMetrics["iterations"], 0);
  EXPECT_LE(autoMetrics["initial_relative_residual"].get<double>(), autoMetrics["model_error_relative"].get<double>());
  EXPECT_LT(autoChange, 1e-6);
  EXPECT_GT(fixedChange, 2 * accuracy) << "without a model error to stop at, the solve fits the settings' difference";
}

// render.scattering "auto" models what the scene shows: the demo cloud
// (albedo 0.85) gets multiple scattering, the same volume as a thin dark smoke
// (density scale 0.05, albedo 0.2) keeps single scattering, each with its
// reason in the log and report.json; "multiple" doubles the cloud's own light.
TEST(EndToEnd, AutoScatteringModelsWhatTheSceneShows) {
  fs::path base = freshDir("scattering");
  ASSERT_EQ(run("demo --job " + (kRepo / "jobs/examples/render_cloud.json").string() + " --base " + base.string() +
                " --resolution 24 >/dev/null"),
            0);
  auto renderJob = [&](const std::string& id, const std::string& scattering, double densityScale, double albedo) {
    nlohmann::json j = readJson(kRepo / "jobs/examples/render_cloud.json");
    j["job_id"] = id;
    j["volume"]["density_scale"] = densityScale;
    j["medium"] = {{"albedo", {albedo, albedo, albedo}}};
    if (!scattering.empty()) j["render"] = {{"scattering", scattering}};  // none given: the default
    j["views"][0]["camera"]["resolution"] = {32, 32};
    j["outputs"] = {{"directory", "out/" + id}, {"renders", {"targets"}}};
    std::ofstream(base / (id + ".json")) << j.dump(2);
    EXPECT_EQ(run("run " + (base / (id + ".json")).string() + " --base " + base.string() + " >/dev/null 2>&1"), 0);
    return readJson(base / "out" / id / "report.json")["scattering"];
  };
  const nlohmann::json cloud = renderJob("cloud_auto", "auto", 1.0, 0.85);
  const nlohmann::json thin = renderJob("thin_default", "", 0.05, 0.2);  // the default is auto
  // No albedo (a fire's emission only): nothing scatters, the bound says so before any transport.
  const nlohmann::json fire = renderJob("fire_default", "", 1.0, 0.0);
  std::cout << "[ SCATTER  ] cloud: " << cloud["chosen"] << " (" << cloud["reason"] << ")\n[ SCATTER  ] thin smoke: "
            << thin["chosen"] << " (" << thin["reason"] << ")\n[ SCATTER  ] no albedo: " << fire["chosen"] << " ("
            << fire["reason"] << ")\n";
  EXPECT_EQ(cloud["chosen"], "multiple");
  EXPECT_GT(cloud["orders"].get<int>(), 2);
  EXPECT_GT(cloud["estimate"]["bound"].get<double>(), 0.01);
  EXPECT_EQ(thin["mode"], "auto");
  EXPECT_EQ(thin["chosen"], "single");
  EXPECT_LE(thin["estimate"]["render_change"].get<double>(), 0.01);
  EXPECT_FALSE(thin.contains("orders"));
  EXPECT_EQ(fire["mode"], "auto");
  EXPECT_EQ(fire["chosen"], "single");
  EXPECT_EQ(fire["estimate"]["bound"].get<double>(), 0.0);
  EXPECT_FALSE(fire["estimate"].contains("render_change"));  // no transport was needed to decide

  // The cloud's own light (the render minus the background it lets through),
  // mean RGB over the view and summed.
  auto ownLight = [&](const std::string& id) {
    const volstyle::ImageRGBA img = volstyle::readImage(base / "out" / id / "views/front.exr");
    const double bg[3] = {0.35, 0.45, 0.65};
    const size_t n = img.rgba.size() / 4;
    double mean[3] = {0, 0, 0};
    for (size_t p = 0; p < n; ++p)
      for (int c = 0; c < 3; ++c) mean[c] += (img.rgba[p * 4 + c] - (1.0 - img.rgba[p * 4 + 3]) * bg[c]) / double(n);
    std::printf("[ SCATTER  ] %s: the cloud's own light, mean RGB %.4f %.4f %.4f\n", id.c_str(), mean[0], mean[1],
                mean[2]);
    return mean[0] + mean[1] + mean[2];
  };
  renderJob("cloud_single", "single", 1.0, 0.85);
  const double ratio = ownLight("cloud_auto") / ownLight("cloud_single");
  std::cout << "[ SCATTER  ] cloud's own light, multiple / single: " << ratio << "\n";
  EXPECT_GT(ratio, 1.5);
  EXPECT_LT(ratio, 3.0);
}

// volume.anisotropy_grid through the real binary: a g grid read, reported and
// modelled (the render differs from the isotropic one); a grid of the wrong
// type exits 3 naming the grid and the file. (Written back with a stylized
// volume: AnisotropyGrid.RoundTripsThroughVdbAndBadGridsAreRefused.)
TEST(EndToEnd, AnisotropyGridIsReadReportedAndRefusedWhenItIsNotScalar) {
  fs::path base = freshDir("anisotropy_grid");
  ASSERT_EQ(run("demo --job " + (kRepo / "jobs/examples/render_cloud.json").string() + " --base " + base.string() +
                " --resolution 16 >/dev/null"),
            0);
  volstyle::Medium m = volstyle::readVdb(base / "demo/cloud.vdb");
  m.anisotropyField = volstyle::VoxelField(m.grid, 1, 0.0f);
  for (uint32_t s = 0; s < m.grid.slotCount(); ++s) m.anisotropyField.at(s) = m.grid.voxelOfSlot(s).x % 2 ? 0.8f : 0.2f;
  volstyle::writeVdb(base / "phase.vdb", m);
  auto job = [&](const std::string& id, const std::string& grid) {
    nlohmann::json j = readJson(kRepo / "jobs/examples/render_cloud.json");
    j["job_id"] = id;
    j["volume"]["file"] = "phase.vdb";
    if (!grid.empty()) j["volume"]["anisotropy_grid"] = grid;
    j["render"] = {{"scattering", "single"}};
    j["views"][0]["camera"]["resolution"] = {24, 24};
    j["outputs"] = {{"directory", "out/" + id}, {"renders", {"targets", "volume"}}};
    std::ofstream(base / (id + ".json")) << j.dump(2);
    return run("run " + (base / (id + ".json")).string() + " --base " + base.string() + " >" +
               (base / (id + ".log")).string() + " 2>&1");
  };
  ASSERT_EQ(job("graded", "anisotropy"), 0);
  ASSERT_EQ(job("isotropic", ""), 0);
  const nlohmann::json phase = readJson(base / "out/graded/report.json")["phase"];
  std::cout << "[ PHASE    ] " << phase.dump() << "\n";
  EXPECT_EQ(phase["function"], "henyey-greenstein");
  EXPECT_EQ(phase["anisotropy_grid"], "anisotropy");
  EXPECT_NEAR(phase["anisotropy_range"][0].get<double>(), 0.2, 1e-6);
  EXPECT_NEAR(phase["anisotropy_range"][1].get<double>(), 0.8, 1e-6);
  const volstyle::ImageRGBA graded = volstyle::readImage(base / "out/graded/views/front.exr");
  const volstyle::ImageRGBA iso = volstyle::readImage(base / "out/isotropic/views/front.exr");
  double d2 = 0, n2 = 0;
  for (size_t i = 0; i < graded.rgba.size(); ++i) {
    d2 += (graded.rgba[i] - iso.rgba[i]) * (graded.rgba[i] - iso.rgba[i]);
    n2 += iso.rgba[i] * iso.rgba[i];
  }
  std::cout << "[ PHASE    ] graded g vs isotropic: relative RMS " << std::sqrt(d2 / n2) << "\n";
  EXPECT_GT(std::sqrt(d2 / n2), 0.01);

  EXPECT_EQ(job("wrong_type", "albedo"), 3);
  std::ifstream in(base / "wrong_type.log");
  const std::string text((std::istreambuf_iterator<char>(in)), {});
  std::cout << text.substr(text.size() > 600 ? text.size() - 600 : 0);
  EXPECT_NE(text.find("grid 'albedo' (vec3s) for the anisotropy must be a float, double or half scalar grid"),
            std::string::npos);
  EXPECT_NE(text.find("phase.vdb"), std::string::npos);
}

// The engine-backed semantic checks of validate: image size vs camera
// resolution, and a camera that faces away from the volume.
TEST(EndToEnd, ValidateChecksImageSizesAndCamerasAgainstTheVolume) {
  fs::path base = freshDir("validate");
  ASSERT_EQ(run("demo --job " + (kRepo / "jobs/examples/stylize_cloud.json").string() + " --base " + base.string() +
                " --resolution 16 >/dev/null"),
            0);
  auto spec = readJson(kRepo / "jobs/examples/stylize_cloud.json");
  spec["views"][0]["camera"]["resolution"] = {100, 80};            // the painting is 192x192
  spec["views"][1]["camera"]["look_at"] = {6.0, 0.9, 2.0};         // looks away from the cloud
  fs::path f = base / "broken.json";
  std::ofstream(f) << spec.dump(2);
  fs::path err = base / "err.txt";
  int rc = run("validate " + f.string() + " --base " + base.string() + " >" + err.string() + " 2>&1");
  std::ifstream in(err);
  std::string text((std::istreambuf_iterator<char>(in)), {});
  std::cout << text;
  EXPECT_EQ(rc, 2);
  EXPECT_NE(text.find("/views/0/target/file: image is 192x192 pixels but /views/0/camera/resolution is [100, 80]"),
            std::string::npos);
  EXPECT_NE(text.find("/views/1/camera"), std::string::npos);
}

}  // namespace

namespace {

// render.precision "fp16" through the real binary: a field half would break keeps
// fp32 and the job says so in plain words (log, report warnings, storage_precision),
// the rest is stored as fp16, and the job still succeeds. ~10 s.
TEST(EndToEnd, Fp16JobKeepsFp32WhereHalfWouldBreakAndSaysSo) {
  fs::path base = freshDir("fp16");
  ASSERT_EQ(run("demo --job " + (kRepo / "jobs/examples/render_cloud.json").string() + " --base " + base.string() +
                " --resolution 24 >/dev/null"),
            0);
  auto spec = readJson(kRepo / "jobs/examples/render_cloud.json");
  spec["views"][0]["camera"]["resolution"] = {48, 48};
  spec["outputs"]["renders"] = {"targets"};
  spec["render"]["precision"] = "fp16";

  // Ordinary scene: everything fp16, nothing to say.
  spec["job_id"] = "fp16_ok";
  spec["outputs"]["directory"] = "out/fp16_ok";
  std::ofstream(base / "ok.json") << spec.dump(2);
  ASSERT_EQ(run("run " + (base / "ok.json").string() + " --base " + base.string() + " >/dev/null 2>" +
                (base / "log_ok.txt").string()),
            0);
  auto ok = readJson(base / "out/fp16_ok/report.json");
  EXPECT_EQ(ok["storage_precision"]["sigma_t"], "fp16");
  EXPECT_EQ(ok["storage_precision"]["inscatter"], "fp16");
  EXPECT_TRUE(ok["storage_precision"]["fallbacks"].empty());

  // Extinction of 1e7 per world unit: beyond 65504, so sigma_t keeps fp32.
  spec["job_id"] = "fp16_dense";
  spec["outputs"]["directory"] = "out/fp16_dense";
  spec["volume"]["density_scale"] = 1e7;
  std::ofstream(base / "dense.json") << spec.dump(2);
  ASSERT_EQ(run("run " + (base / "dense.json").string() + " --base " + base.string() + " >/dev/null 2>" +
                (base / "log_dense.txt").string()),
            0);
  auto dense = readJson(base / "out/fp16_dense/report.json");
  EXPECT_EQ(dense["storage_precision"]["requested"], "fp16");
  EXPECT_EQ(dense["storage_precision"]["sigma_t"], "fp32");
  EXPECT_EQ(dense["storage_precision"]["emission"], "fp16");
  ASSERT_EQ(dense["storage_precision"]["fallbacks"].size(), 1u);
  const std::string why = dense["storage_precision"]["fallbacks"][0];
  EXPECT_NE(why.find("fp16 storage refused for sigma_t"), std::string::npos) << why;
  EXPECT_NE(why.find("exceed 65504"), std::string::npos) << why;
  bool warned = false;
  for (const auto& w : dense["warnings"]) warned = warned || w.get<std::string>() == why;
  EXPECT_TRUE(warned) << "the fallback is a report warning";
  std::ifstream logIn(base / "log_dense.txt");
  const std::string log((std::istreambuf_iterator<char>(logIn)), std::istreambuf_iterator<char>());
  EXPECT_NE(log.find(why), std::string::npos) << "the fallback is in the log:\n" << log;
}

}  // namespace
