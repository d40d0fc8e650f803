// Integration tests against real Slurm daemons on this machine (munged,
// slurmctld, slurmd on localhost; tests/farm/slurm_cluster.hpp), driving the
// real `volstyle submit --slurm` and `volstyle run`:
//
//  * JobArray: 9 tasks of tiny jobs. Renders complete; a stylize task told to
//    stop before its time limit (SIGUSR1 to the batch shell, what
//    --signal=B:USR1@lead delivers) stops at an iteration boundary and is
//    requeued, then completes; a stylize task cancelled mid-run (scancel)
//    ends CANCELLED with nothing published; a spec broken after submission
//    ends FAILED with exit 2 and no requeue; a task whose input vanished
//    exits 3, is requeued once (--max-requeues 1) and then FAILED.
//  * FrameRange: one frame job over 8 frames of a generated animated volume
//    (`volstyle demo`'s smoke sequence, one VDB per frame) runs as an 8-task
//    array, every frame publishes its own output directory.
//
// Both print the array's task states. Skipped only when slurm-wlm/munge are
// not installed; when daemons cannot start the test FAILS with their logs.
// Runtime: JobArray about 60 s, FrameRange about 25 s (2-core lavapipe).
#include <gtest/gtest.h>

#include <signal.h>

#include <chrono>
#include <fstream>
#include <random>
#include <regex>
#include <set>
#include <sstream>
#include <thread>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "slurm_cluster.hpp"
#include "volume/generate.hpp"
#include "volume/vdb_io.hpp"

namespace fs = std::filesystem;
using json = nlohmann::json;
using namespace std::chrono_literals;
using volstyle::testing::CommandResult;
using volstyle::testing::runCommand;
using volstyle::testing::SlurmCluster;
using volstyle::testing::TaskState;

namespace {

const std::string kVolstyle = VOLSTYLE_BINARY;

std::string readText(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

void writeJson(const fs::path& p, const json& j) { std::ofstream(p) << j.dump(2) << "\n"; }

json readJson(const fs::path& p) { return json::parse(readText(p)); }

// A small cloud, different per seed (the frames of the animated volume differ by seed).
void writeCloud(const fs::path& file, int n, uint64_t seed) {
  volstyle::Medium m = volstyle::proceduralCloud(n, 9.0, seed);
  m.setConstantAlbedo(glm::vec3(0.85f));
  fs::create_directories(file.parent_path());
  volstyle::writeVdb(file, m, {.metadata = {{"volstyle_generator", "tests/farm"}}});
}

json camera(double x, double y, double z, int res) {
  return {{"position", {x, y, z}}, {"look_at", {0, 0, 0}}, {"fov_y_deg", 40}, {"resolution", {res, res}}};
}

json lighting(double r, double g, double b) {
  return {{"constant_radiance", {0.35, 0.45, 0.65}},
          {"directional", {{{"direction", {0.4, 1.0, 0.3}}, {"irradiance", {r, g, b}}}}},
          {"light_directions", 16}};
}

json renderJob(const std::string& id, const std::string& volume, const fs::path& out, int res = 24) {
  return {{"schema_version", "1.0"},
          {"job_id", id},
          {"task", "render"},
          {"volume", {{"file", volume}, {"up_axis", "y"}}},
          {"lighting", lighting(6, 5.6, 5)},
          {"views", {{{"name", "front"}, {"camera", camera(0, 0.3, 2.5, res)}}}},
          {"outputs", {{"directory", out.string()}, {"renders", {"targets"}}}}};
}

// A stylize job long enough (a few hundred iterations, ~10 s here) to be
// signalled while it solves.
json longStylizeJob(const std::string& id, const fs::path& targets, const fs::path& out) {
  return {{"schema_version", "1.0"},
          {"job_id", id},
          {"task", "stylize"},
          {"volume", {{"file", "cloud.vdb"}, {"up_axis", "y"}}},
          {"medium", {{"albedo", {0.85, 0.85, 0.85}}}},
          {"lighting", lighting(6, 5.6, 5)},
          {"views",
           {{{"name", "front"},
             {"camera", camera(0, 0.3, 2.5, 48)},
             {"target", {{"file", (targets / "views/front.exr").string()}}}},
            {{"name", "side"},
             {"camera", camera(2.35, 0.45, 0.85, 48)},
             {"target", {{"file", (targets / "views/side.exr").string()}}}}}},
          {"solve", {{"unknowns", "emission+albedo"}, {"max_iterations", 400}, {"tolerance", 0}}},
          {"outputs", {{"directory", out.string()}, {"renders", {"targets", "volume"}}}}};
}

fs::path freshDir(const std::string& name) {
  std::random_device rd;
  fs::path d = fs::temp_directory_path() / fmt::format("volstyle_farm_{}_{:08x}", name, rd());
  fs::create_directories(d);
  return d;
}

bool terminal(const std::string& state) {
  for (const char* s : {"COMPLETED", "FAILED", "CANCELLED", "TIMEOUT", "OUT_OF_MEMORY", "NODE_FAIL", "BOOT_FAIL",
                        "DEADLINE", "PREEMPTED"})
    if (state == s) return true;
  return false;
}

std::map<long, TaskState> byTask(const std::vector<TaskState>& v) {
  std::map<long, TaskState> m;
  for (const auto& t : v)
    if (t.arrayTaskId.find_first_not_of("0123456789") == std::string::npos && !t.arrayTaskId.empty())
      m[std::stol(t.arrayTaskId)] = t;
  return m;
}

// Waits until every one of `n` tasks has a terminal state (or `limit` passes).
std::map<long, TaskState> waitForAll(const SlurmCluster& c, const std::string& id, size_t n, std::chrono::seconds limit) {
  const auto until = std::chrono::steady_clock::now() + limit;
  std::map<long, TaskState> m;
  while (std::chrono::steady_clock::now() < until) {
    auto all = c.tasks(id);
    m = byTask(all);
    bool done = m.size() == n && all.size() == n;
    for (const auto& [k, t] : m) done = done && terminal(t.state);
    if (done) return m;
    std::this_thread::sleep_for(1s);
  }
  return m;
}

std::string stateTable(const std::string& arrayId, const std::map<long, TaskState>& m,
                       const std::map<long, std::string>& labels) {
  std::string s = fmt::format("Slurm array {}:\n  {:<6} {:<22} {:<10} {:<8} {}\n", arrayId, "task", "job", "state",
                              "exit", "restarts");
  for (const auto& [k, t] : m)
    s += fmt::format("  {:<6} {:<22} {:<10} {:<8} {}\n", k, labels.count(k) ? labels.at(k) : "", t.state, t.exitCode,
                     t.restarts);
  return s;
}

// Polls `file` until a line "ALF_PROGRESS n%" with n >= percent appears.
bool waitForProgress(const fs::path& file, int percent, std::chrono::seconds limit) {
  const std::regex re("ALF_PROGRESS ([0-9]+)%");
  const auto until = std::chrono::steady_clock::now() + limit;
  while (std::chrono::steady_clock::now() < until) {
    const std::string text = readText(file);
    for (auto it = std::sregex_iterator(text.begin(), text.end(), re); it != std::sregex_iterator(); ++it)
      if (std::stoi((*it)[1]) >= percent) return true;
    std::this_thread::sleep_for(200ms);
  }
  return false;
}

// Staging directories left next to an output directory (".<name>.partial~...").
std::vector<std::string> leftovers(const fs::path& outDir) {
  std::vector<std::string> v;
  if (!fs::exists(outDir.parent_path())) return v;
  for (const auto& e : fs::directory_iterator(outDir.parent_path()))
    if (e.path().filename().string().find(".partial~") != std::string::npos) v.push_back(e.path().string());
  return v;
}

class SlurmClusterTest : public ::testing::Test {
 protected:
  void SetUp() override {
    if (auto missing = SlurmCluster::missingPackages()) GTEST_SKIP() << "Slurm integration test skipped: " << *missing;
    work_ = freshDir("cluster");
    try {
      cluster_ = std::make_unique<SlurmCluster>(work_);
    } catch (const std::exception& e) {
      FAIL() << "could not start the Slurm daemons:\n" << e.what();
    }
  }
  void TearDown() override {
    cluster_.reset();  // stops the daemons, also after a failure
    if (!HasFailure() && !work_.empty()) fs::remove_all(work_);
    else if (!work_.empty()) std::cerr << "kept " << work_ << " for inspection\n";
  }

  // `volstyle submit --slurm` with this cluster's SLURM_CONF; returns the array job id.
  std::string submit(std::vector<std::string> args) {
    std::vector<std::string> argv{kVolstyle, "submit", "--slurm"};
    argv.insert(argv.end(), args.begin(), args.end());
    CommandResult r = runCommand(argv, cluster_->env());
    EXPECT_EQ(r.status, 0) << r.err;
    std::string id = r.out.substr(0, r.out.find('\n'));
    EXPECT_FALSE(id.empty()) << r.out << r.err;
    return id;
  }

  fs::path work_;
  std::unique_ptr<SlurmCluster> cluster_;
};

}  // namespace

TEST_F(SlurmClusterTest, JobArray) {
  ASSERT_TRUE(cluster_);
  const fs::path data = work_ / "data";
  writeCloud(data / "cloud.vdb", 16, 7);
  writeCloud(data / "vanishing.vdb", 16, 8);
  // Painted targets: the same cloud rendered under a warmer key light.
  json targetJob = renderJob("targets", "cloud.vdb", data / "targets", 48);
  targetJob["lighting"] = lighting(9, 5, 3);
  targetJob["views"].push_back({{"name", "side"}, {"camera", camera(2.35, 0.45, 0.85, 48)}});
  writeJson(data / "targets.json", targetJob);
  CommandResult t = runCommand({kVolstyle, "run", (data / "targets.json").string(), "--base", data.string(),
                                "--progress", "none"});
  ASSERT_EQ(t.status, 0) << t.err;

  // Task order = array index: the two long stylize tasks first, so they start at once.
  const fs::path out = work_ / "out";
  std::vector<std::string> specs;
  std::map<long, std::string> labels;
  auto add = [&](const std::string& id, const json& j) {
    writeJson(data / (id + ".json"), j);
    specs.push_back((data / (id + ".json")).string());
    labels[long(specs.size())] = id;
  };
  add("stylize_stop", longStylizeJob("stylize_stop", data / "targets", out / "stylize_stop"));
  add("stylize_cancel", longStylizeJob("stylize_cancel", data / "targets", out / "stylize_cancel"));
  for (int i = 1; i <= 5; ++i) add(fmt::format("render_{}", i), renderJob(fmt::format("render_{}", i), "cloud.vdb", out / fmt::format("render_{}", i)));
  add("broken_spec", renderJob("broken_spec", "cloud.vdb", out / "broken_spec"));
  add("missing_input", renderJob("missing_input", "vanishing.vdb", out / "missing_input"));

  const fs::path sub = work_ / "submission";
  std::vector<std::string> args{"--base", data.string(), "--slurm-dir", sub.string(), "--job-name", "farmtest",
                                "--max-requeues", "1", "--time", "10", "--sbatch-option=--hold"};
  args.insert(args.end(), specs.begin(), specs.end());
  const std::string id = submit(args);
  ASSERT_FALSE(id.empty());
  // While held: break one resolved spec and remove one input, as if changed on
  // the shared file system after submission.
  std::ofstream(sub / "jobs/0008_broken_spec.json") << "{ \"schema_version\": \"1.0\", \"job_id\": \"broken_spec\", ";
  fs::remove(data / "vanishing.vdb");
  ASSERT_EQ(cluster_->client({"scontrol", "release", id}).status, 0);

  const auto logOf = [&](long task, const char* ext) {
    return sub / "logs" / fmt::format("farmtest_{}_{}.{}", id, task, ext);
  };
  // Both long tasks are solving: cancel one (scancel: Slurm sends SIGTERM to
  // every process of the task), and stop the other the way
  // --signal=B:USR1@lead does before the time limit: slurmstepd sends SIGUSR1
  // to the batch shell alone. The test does that itself with kill(2) on the
  // shell's pid (from its log), because Slurm's own timing of that signal
  // has a resolution of up to a minute, and `scancel --batch --signal=USR1`
  // retries (and so signals the requeued attempt again) while the task is in
  // transition.
  ASSERT_TRUE(waitForProgress(logOf(2, "out"), 30, 90s)) << readText(logOf(2, "err"));
  EXPECT_EQ(cluster_->client({"scancel", id + "_2"}).status, 0);
  ASSERT_TRUE(waitForProgress(logOf(1, "out"), 30, 90s)) << readText(logOf(1, "err"));
  std::smatch pid;
  const std::string firstLog = readText(logOf(1, "err"));
  ASSERT_TRUE(std::regex_search(firstLog, pid, std::regex("batch shell pid ([0-9]+)"))) << firstLog;
  ASSERT_EQ(::kill(std::stoi(pid[1]), SIGUSR1), 0);

  auto m = waitForAll(*cluster_, id, specs.size(), 150s);
  std::cout << stateTable(id, m, labels);
  ASSERT_EQ(m.size(), specs.size()) << cluster_->logTails();

  // Stopped before its time limit: requeued once, then completed and published.
  EXPECT_EQ(m[1].state, "COMPLETED");
  EXPECT_EQ(m[1].restarts, 1);
  const std::string stopLog = readText(logOf(1, "err"));
  EXPECT_NE(stopLog.find("SIGUSR1: asking volstyle to stop at the next iteration boundary"), std::string::npos) << stopLog;
  EXPECT_NE(stopLog.find("requeueing " + id + "_1"), std::string::npos) << stopLog;
  EXPECT_NE(stopLog.find("task 1: attempt 2"), std::string::npos) << stopLog;
  ASSERT_TRUE(fs::exists(out / "stylize_stop/result.json")) << stopLog;
  EXPECT_EQ(readJson(out / "stylize_stop/result.json")["status"], "done");
  EXPECT_TRUE(fs::exists(out / "stylize_stop/volume.vdb"));

  // Cancelled mid-run: CANCELLED, nothing published, no staging directory left.
  EXPECT_EQ(m[2].state, "CANCELLED");
  EXPECT_EQ(m[2].restarts, 0);
  EXPECT_NE(readText(logOf(2, "err")).find("not requeued (cancelled or out of time)"), std::string::npos)
      << readText(logOf(2, "err"));
  EXPECT_FALSE(fs::exists(out / "stylize_cancel/result.json"));
  EXPECT_TRUE(leftovers(out / "stylize_cancel").empty()) << fmt::format("{}", fmt::join(leftovers(out / "stylize_cancel"), ", "));

  for (long k = 3; k <= 7; ++k) {
    EXPECT_EQ(m[k].state, "COMPLETED") << labels[k] << "\n" << readText(logOf(k, "err"));
    EXPECT_EQ(m[k].exitCode, "0:0");
    const fs::path o = out / labels[k];
    ASSERT_TRUE(fs::exists(o / "result.json")) << labels[k];
    EXPECT_EQ(readJson(o / "result.json")["status"], "done");
    EXPECT_TRUE(fs::exists(o / "views/front.exr"));
    EXPECT_NE(readText(logOf(k, "out")).find("ALF_PROGRESS 100%"), std::string::npos);
  }
  // Invalid spec: FAILED with exit 2, never requeued.
  EXPECT_EQ(m[8].state, "FAILED");
  EXPECT_EQ(m[8].exitCode, "2:0");
  EXPECT_EQ(m[8].restarts, 0);
  EXPECT_NE(readText(logOf(8, "err")).find("FAILED, not requeued"), std::string::npos) << readText(logOf(8, "err"));
  // Missing input: exit 3, requeued once (the limit), then FAILED with exit 3.
  EXPECT_EQ(m[9].state, "FAILED");
  EXPECT_EQ(m[9].exitCode, "3:0");
  EXPECT_EQ(m[9].restarts, 1);
  EXPECT_FALSE(fs::exists(out / "missing_input/result.json"));
}

TEST_F(SlurmClusterTest, FrameRange) {
  ASSERT_TRUE(cluster_);
  // An animated volume: `volstyle demo` writes the frame job's smoke
  // sequence (a drifting, pulsing plume), one VDB per frame.
  const fs::path data = work_ / "data";
  fs::create_directories(data);
  const fs::path out = work_ / "out/anim";
  json job = renderJob("anim", "anim/smoke.####.vdb", out);
  job["frames"] = "1-8";
  writeJson(data / "anim.json", job);
  CommandResult demo = runCommand({kVolstyle, "demo", "--job", (data / "anim.json").string(), "--base", data.string(),
                                   "--resolution", "16"});
  ASSERT_EQ(demo.status, 0) << demo.out << demo.err;
  for (int f = 1; f <= 8; ++f) ASSERT_TRUE(fs::exists(data / fmt::format("anim/smoke.{:04}.vdb", f))) << demo.out;

  const fs::path sub = work_ / "submission";
  const std::string id = submit({"--base", data.string(), "--slurm-dir", sub.string(), (data / "anim.json").string()});
  ASSERT_FALSE(id.empty());
  // The script asks for --array=1-8: the array indices are the frames.
  EXPECT_NE(readText(sub / "volstyle.sbatch").find("#SBATCH --array=1-8\n"), std::string::npos);
  std::string expectedTasks;
  for (int f = 1; f <= 8; ++f) expectedTasks += fmt::format("{}\t{}\t{}\n", f, (sub / "jobs/0001_anim.json").string(), f);
  const std::string taskList = readText(sub / "tasks.tsv");
  EXPECT_EQ(taskList.substr(taskList.find('\n') + 1), expectedTasks);

  auto m = waitForAll(*cluster_, id, 8, 120s);
  std::map<long, std::string> labels;
  for (int f = 1; f <= 8; ++f) labels[f] = fmt::format("anim frame {}", f);
  std::cout << stateTable(id, m, labels);
  ASSERT_EQ(m.size(), 8u) << cluster_->logTails();
  std::set<std::string> volumes;
  for (int f = 1; f <= 8; ++f) {
    const fs::path log = sub / "logs" / fmt::format("anim_{}_{}.err", id, f);
    EXPECT_EQ(m[f].state, "COMPLETED") << "frame " << f << "\n" << readText(log);
    EXPECT_EQ(m[f].exitCode, "0:0");
    EXPECT_NE(readText(log).find(fmt::format("--frame={}", f)), std::string::npos) << readText(log);
    const fs::path o = out / fmt::format("{:04}", f);
    ASSERT_TRUE(fs::exists(o / "result.json")) << o;
    const json r = readJson(o / "result.json");
    EXPECT_EQ(r["status"], "done");
    EXPECT_TRUE(fs::exists(o / "views/front.exr"));
    volumes.insert(r["spec"]["volume"]["file"].get<std::string>());
  }
  EXPECT_EQ(volumes.size(), 8u) << "each frame must have rendered its own VDB";
}
