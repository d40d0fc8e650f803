// The frame-sequence example through the `volstyle` binary: demo, frames,
// validate (missing frames), run --frame (one frame published, others not),
// a frame outside the range (exit 2), every frame of a per-frame-target job,
// and the device choice in the run log and in `volstyle devices`
// (CUDA_VISIBLE_DEVICES="" = no GPU: lavapipe only when allowed, else exit 4).
#include <gtest/gtest.h>

#include <sys/wait.h>

#include <chrono>
#include <cstdio>
#include <fstream>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "../jobs/test_helpers.hpp"

namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using volstyle::jobs::test::readJsonFile;
using volstyle::jobs::test::readText;
using volstyle::jobs::test::TempDir;
using volstyle::jobs::test::writeText;

struct CliResult {
  int code = -1;
  std::string out;  // stdout and stderr together
  double seconds = 0;
};

// Runs `volstyle ARGS` with `env` prefixed (e.g. "CUDA_VISIBLE_DEVICES= ").
CliResult volstyle(const std::string& args, const std::string& env = "") {
  const std::string cmd = env + " " + std::string(VOLSTYLE_CLI) + " " + args + " 2>&1";
  const auto t0 = std::chrono::steady_clock::now();
  CliResult r;
  FILE* p = ::popen(cmd.c_str(), "r");
  if (!p) return r;
  char buf[4096];
  while (std::size_t n = std::fread(buf, 1, sizeof buf, p)) r.out.append(buf, n);
  const int status = ::pclose(p);
  r.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return r;
}

const std::string kExample = std::string(VOLSTYLE_REPO) + "/jobs/examples/stylize_smoke_sequence.json";
// The test runs leave the farm's own environment out of it.
const std::string kNoFarm = "env -u CUDA_VISIBLE_DEVICES -u SLURM_STEP_GPUS -u SLURM_JOB_GPUS -u _CONDOR_AssignedGPUs";
const std::string kNoGpu = "env -u SLURM_STEP_GPUS -u SLURM_JOB_GPUS -u _CONDOR_AssignedGPUs CUDA_VISIBLE_DEVICES=";

std::vector<std::string> frameDirs(const fs::path& dir) {
  std::vector<std::string> out;
  if (!fs::exists(dir)) return out;
  for (const auto& e : fs::directory_iterator(dir))
    if (e.is_directory() && e.path().filename().string().front() != '.') out.push_back(e.path().filename().string());
  std::sort(out.begin(), out.end());
  return out;
}

TEST(FramesCli, SequenceExampleRunsOneFrameAsItsOwnTask) {
  TempDir base("volstyle_frames_cli");
  const std::string b = " --base " + base.path().string();

  CliResult demo = volstyle("demo --job " + kExample + b, kNoFarm);
  ASSERT_EQ(demo.code, 0) << demo.out;
  for (int f = 1; f <= 15; f += 2)
    EXPECT_TRUE(fs::exists(base / fmt::format("demo/smoke_seq/smoke.{:04d}.vdb", f))) << f << "\n" << demo.out;
  EXPECT_FALSE(fs::exists(base / "demo/smoke_seq/smoke.0002.vdb"));
  EXPECT_TRUE(fs::exists(base / "demo/smoke_seq/look_front.exr"));  // one shared painted look per view
  EXPECT_TRUE(fs::exists(base / "demo/smoke_seq/look_side.exr"));
  // The smoke moves: consecutive frames are different volumes.
  EXPECT_NE(readText(base / "demo/smoke_seq/smoke.0001.vdb"), readText(base / "demo/smoke_seq/smoke.0003.vdb"));

  CliResult frames = volstyle("frames " + kExample + b);
  EXPECT_EQ(frames.code, 0);
  EXPECT_EQ(frames.out, "1\n3\n5\n7\n9\n11\n13\n15\n");
  CliResult array = volstyle("frames " + kExample + b + " --slurm-array");
  EXPECT_EQ(array.out, "1,3,5,7,9,11,13,15\n");

  CliResult ok = volstyle("validate " + kExample + b);
  EXPECT_EQ(ok.code, 0) << ok.out;
  fs::rename(base / "demo/smoke_seq/smoke.0007.vdb", base / "smoke7.bak");
  fs::rename(base / "demo/smoke_seq/smoke.0009.vdb", base / "smoke9.bak");
  CliResult missing = volstyle("validate " + kExample + b);
  EXPECT_EQ(missing.code, 3) << missing.out;
  EXPECT_NE(missing.out.find("/volume/file: frames 7, 9 missing: smoke.0007.vdb, smoke.0009.vdb"), std::string::npos)
      << missing.out;
  fs::rename(base / "smoke7.bak", base / "demo/smoke_seq/smoke.0007.vdb");
  fs::rename(base / "smoke9.bak", base / "demo/smoke_seq/smoke.0009.vdb");

  // A spool gets one ticket per frame, each the job of its frame.
  CliResult submit = volstyle("submit --spool " + (base / "spool").string() + " " + kExample + b);
  ASSERT_EQ(submit.code, 0) << submit.out;
  std::vector<int> queued;
  for (const auto& e : fs::directory_iterator(base / "spool/new")) {
    const json s = readJsonFile(e.path() / "spec.json");
    queued.push_back(s["frame"].get<int>());
    EXPECT_FALSE(s.contains("frames"));
    EXPECT_EQ(s["volume"]["file"], (base / fmt::format("demo/smoke_seq/smoke.{:04d}.vdb", queued.back())).string());
    EXPECT_EQ(s["outputs"]["directory"], (base / fmt::format("out/demo_smoke_sequence/{:04d}", queued.back())).string());
  }
  std::sort(queued.begin(), queued.end());
  EXPECT_EQ(queued, (std::vector<int>{1, 3, 5, 7, 9, 11, 13, 15}));
  // serve --no-cpu-fallback on a node given no GPU: every frame's ticket fails with exit 4 (no device).
  CliResult serve = volstyle("serve --spool " + (base / "spool").string() +
                                 " --once --max-attempts 1 --no-cpu-fallback --progress none",
                             kNoGpu);
  EXPECT_EQ(serve.code, 0) << serve.out;
  std::vector<int> failedFrames;
  for (const auto& e : fs::directory_iterator(base / "spool/failed")) {
    const json m = readJsonFile(e.path() / "result.json");
    EXPECT_EQ(m["exit_code"], 4) << m.dump(2);
    failedFrames.push_back(m["frame"].get<int>());
  }
  std::sort(failedFrames.begin(), failedFrames.end());
  EXPECT_EQ(failedFrames, queued) << serve.out;
  EXPECT_NE(serve.out.find("CPU fallback is not allowed"), std::string::npos) << serve.out;
  // A frame job dropped into new/ as one file cannot publish one directory per frame: exit 2, says why.
  fs::create_directories(base / "spool2/new");
  fs::copy_file(kExample, base / "spool2/new/seq.json");
  fs::last_write_time(base / "spool2/new/seq.json", fs::file_time_type::clock::now() - std::chrono::seconds(30));
  CliResult dropped = volstyle("serve --spool " + (base / "spool2").string() + " --once --progress none" + b, kNoFarm);
  EXPECT_EQ(dropped.code, 0) << dropped.out;
  int droppedFailed = 0;
  for (const auto& e : fs::directory_iterator(base / "spool2/failed")) {
    const json m = readJsonFile(e.path() / "result.json");
    EXPECT_EQ(m["exit_code"], 2);
    EXPECT_NE(m["message"].get<std::string>().find("enqueues one ticket per frame"), std::string::npos) << m["message"];
    ++droppedFailed;
  }
  EXPECT_EQ(droppedFailed, 1) << dropped.out;

  CliResult notInRange = volstyle("run " + kExample + b + " --frame 4 --progress none", kNoFarm);
  EXPECT_EQ(notInRange.code, 2) << notInRange.out;
  EXPECT_NE(notInRange.out.find("frame 4 is not in its frames \"1-16x2\""), std::string::npos) << notInRange.out;

  const fs::path out = base / "out/demo_smoke_sequence";
  CliResult one = volstyle("run " + kExample + b + " --frame 5 --progress none", kNoFarm);
  ASSERT_EQ(one.code, 0) << one.out;
  std::cout << "run --frame 5: " << one.seconds << " s\n";
  EXPECT_EQ(frameDirs(out), std::vector<std::string>{"0005"});
  const json result = readJsonFile(out / "0005/result.json");
  EXPECT_EQ(result["frame"], 5);
  EXPECT_EQ(result["spec"]["volume"]["file"], (base / "demo/smoke_seq/smoke.0005.vdb").string());
  EXPECT_FALSE(result["spec"].contains("frames"));
  const json report = readJsonFile(out / "0005/report.json");
  EXPECT_EQ(report["frame"], 5);
  EXPECT_FALSE(report["device"]["why"].get<std::string>().empty());
  EXPECT_NE(one.out.find("job demo_smoke_sequence: frame 5 of \"1-16x2\""), std::string::npos) << one.out;
  EXPECT_NE(one.out.find("device "), std::string::npos) << one.out;

  // Rerun of one frame on a node that was given no GPU: lavapipe, because the job allows it, and the log says so.
  const auto firstPublish = fs::last_write_time(out / "0005/result.json");
  CliResult again = volstyle("run " + kExample + b + " --frame 5 --progress none", kNoGpu);
  ASSERT_EQ(again.code, 0) << again.out;
  std::cout << again.out;
  EXPECT_NE(again.out.find("farm assignment CUDA_VISIBLE_DEVICES=\"\" gives this task no GPU; falling back to the CPU "
                           "device"),
            std::string::npos)
      << again.out;
  EXPECT_EQ(frameDirs(out), std::vector<std::string>{"0005"});  // only that frame republished
  EXPECT_NE(fs::last_write_time(out / "0005/result.json"), firstPublish);

  // The same without CPU fallback: no usable device, exit 4, nothing published.
  CliResult denied = volstyle("run " + kExample + b + " --frame 3 --progress none --no-cpu-fallback", kNoGpu);
  EXPECT_EQ(denied.code, 4) << denied.out;
  EXPECT_NE(denied.out.find("CPU fallback is not allowed"), std::string::npos) << denied.out;
  EXPECT_EQ(frameDirs(out), std::vector<std::string>{"0005"});

  CliResult devices = volstyle("devices", kNoGpu);
  EXPECT_EQ(devices.code, 0) << devices.out;
  EXPECT_NE(devices.out.find("farm GPU assignment: CUDA_VISIBLE_DEVICES="), std::string::npos) << devices.out;
  EXPECT_NE(devices.out.find("gives this task no GPU; falling back to the CPU device"), std::string::npos) << devices.out;
  CliResult devicesDenied = volstyle("devices --no-cpu-fallback", kNoGpu);
  EXPECT_NE(devicesDenied.out.find("cannot run here (exit 4)"), std::string::npos) << devicesDenied.out;
}

TEST(FramesCli, PerFrameTargetsAndEveryFrameInOrder) {
  TempDir base("volstyle_frames_cli");
  const std::string b = " --base " + base.path().string();
  json job = readJsonFile(kExample);
  job["job_id"] = "per_frame";
  job["frames"] = "2-3";
  job["views"] = json::array({job["views"][0]});
  job["views"][0]["target"]["file"] = "demo/pf/front.$F4.exr";
  job["views"][0]["camera"]["resolution"] = {48, 48};
  job["volume"]["file"] = "demo/pf/smoke.%04d.vdb";
  job["solve"]["max_iterations"] = 3;
  job["outputs"] = {{"directory", "renders/per_frame.####"}, {"renders", {"volume"}}};
  const fs::path spec = base / "per_frame.json";
  writeText(spec, job.dump(2));

  CliResult demo = volstyle("demo --job " + spec.string() + b, kNoFarm);
  ASSERT_EQ(demo.code, 0) << demo.out;
  EXPECT_TRUE(fs::exists(base / "demo/pf/front.0002.exr")) << demo.out;
  EXPECT_TRUE(fs::exists(base / "demo/pf/front.0003.exr")) << demo.out;
  EXPECT_NE(readText(base / "demo/pf/front.0002.exr"), readText(base / "demo/pf/front.0003.exr"));

  CliResult all = volstyle("run " + spec.string() + b + " --progress none", kNoFarm);
  ASSERT_EQ(all.code, 0) << all.out;
  std::cout << "run (2 frames): " << all.seconds << " s\n";
  EXPECT_LT(all.out.find("frame 2 (1 of 2)"), all.out.find("frame 3 (2 of 2)")) << all.out;
  for (int f : {2, 3}) {
    const fs::path dir = base / fmt::format("renders/per_frame.{:04d}", f);
    ASSERT_TRUE(fs::exists(dir / "result.json")) << dir;
    EXPECT_EQ(readJsonFile(dir / "result.json")["frame"], f);
    EXPECT_TRUE(fs::exists(dir / "volume.vdb"));
  }
}

TEST(FramesCli, FrameFlagOnAJobWithoutFramesIsInvalid) {
  TempDir base("volstyle_frames_cli");
  const std::string cloud = std::string(VOLSTYLE_REPO) + "/jobs/examples/render_cloud.json";
  CliResult r = volstyle("run " + cloud + " --base " + base.path().string() + " --frame 1 --progress none", kNoFarm);
  // The spec is checked first (its VDB is missing here: exit 3), so give it one.
  if (r.code == 3) {
    ASSERT_EQ(volstyle("demo --job " + cloud + " --base " + base.path().string() + " --resolution 16", kNoFarm).code, 0);
    r = volstyle("run " + cloud + " --base " + base.path().string() + " --frame 1 --progress none", kNoFarm);
  }
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("--frame 1 given, but the job has no \"frames\" range"), std::string::npos) << r.out;
  CliResult frames = volstyle("frames " + cloud + " --base " + base.path().string());
  EXPECT_EQ(frames.code, 0);
  EXPECT_NE(frames.out.find("not a frame job"), std::string::npos) << frames.out;
}

}  // namespace
