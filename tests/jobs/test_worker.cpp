// `run` (one job in the foreground) and the serve loop in-process: exit codes,
// atomic publication, a bad job never stops the worker, clean stop.

#include <gtest/gtest.h>

#include <fmt/format.h>

#include <fstream>
#include <thread>

#include "jobs/service/result.hpp"
#include "jobs/service/spool.hpp"
#include "jobs/service/worker.hpp"
#include "test_helpers.hpp"

namespace fs = std::filesystem;
using nlohmann::json;
using namespace volstyle::jobs;
using namespace std::chrono_literals;
using volstyle::jobs::test::readJsonFile;
using volstyle::jobs::test::TempDir;

namespace {

const bool kQuietLogs = (setupLogging(spdlog::level::warn), true);

// Behaviour keyed on the job id, so one executor serves every test.
JobOutcome testExecutor(const JobSpec& spec, const fs::path& out, ProgressSink& progress, const std::atomic<bool>& stop) {
  const std::string& id = spec.jobId;
  if (id.rfind("throws", 0) == 0) throw std::runtime_error("engine exploded");
  if (id.rfind("nodevice", 0) == 0) return JobOutcome::retry(ExitCode::NoDevice, "no Vulkan device");
  if (id.rfind("deterministic", 0) == 0) return JobOutcome::failed(ExitCode::Failure, "solver diverged");
  const int iterations = id.rfind("slow", 0) == 0 ? 200 : 5;
  std::ofstream log(out / "iterations.txt");
  for (int i = 0; i < iterations; ++i) {
    if (stop.load()) return JobOutcome::retry(ExitCode::Failure, "stopped at iteration " + std::to_string(i));
    log << "iteration " << i << "\n" << std::flush;
    progress.update(double(i + 1) / iterations, fmt::format("iteration {}/{}", i + 1, iterations));
    std::this_thread::sleep_for(5ms);
  }
  std::ofstream(out / "volume.vdb") << "stylized " << id << "\n";
  JobOutcome o = JobOutcome::done("converged", json{{"iterations", iterations}});
  o.device = "test device";
  return o;
}

class WorkerTest : public ::testing::Test {
 protected:
  void SetUp() override { volstyle::jobs::test::makeInputFixture(tmp.path()); }
  fs::path writeJob(const std::string& id, json changes = json::object()) {
    json j = volstyle::jobs::test::renderJob(id, tmp.path(), tmp / ("out/" + id));
    j.merge_patch(changes);
    const fs::path p = tmp / (id + ".json");
    volstyle::jobs::test::writeText(p, j.dump(2));
    return p;
  }
  int run(const fs::path& job, const std::atomic<bool>& stop, std::optional<fs::path> out = std::nullopt) {
    RunOptions ro;
    ro.jobFile = job;
    ro.base = tmp.path();
    ro.outDir = out;
    ro.progress = ProgressStyle::None;
    return runJobOnce(ro, testExecutor, stop);
  }
  std::vector<std::string> hiddenIn(const fs::path& dir) {
    std::vector<std::string> out;
    if (fs::exists(dir))
      for (const auto& e : fs::directory_iterator(dir))
        if (e.path().filename().string()[0] == '.') out.push_back(e.path().filename().string());
    return out;
  }
  TempDir tmp{"volstyle_worker"};
  std::atomic<bool> noStop{false};
};

}  // namespace

TEST_F(WorkerTest, RunPublishesAtomicallyWithManifestLast) {
  ASSERT_EQ(run(writeJob("shot"), noStop), 0);
  const fs::path out = tmp / "out/shot";
  EXPECT_TRUE(fs::exists(out / "volume.vdb"));
  const json m = readJsonFile(out / "result.json");
  EXPECT_TRUE(validateResultManifest(m).empty()) << m.dump(2);
  EXPECT_EQ(m["status"], "done");
  EXPECT_EQ(m["device"], "test device");
  EXPECT_EQ(m["metrics"]["iterations"], 5);
  EXPECT_EQ(m["output_directory"], out.string());
  EXPECT_EQ(m["outputs"].size(), 2u);
  EXPECT_EQ(m["spec"]["outputs"]["directory"], out.string());
  EXPECT_EQ(m["software"]["name"], "volstyle");
  EXPECT_TRUE(hiddenIn(tmp / "out").empty());
  // Running again replaces the directory as a whole.
  ASSERT_EQ(run(writeJob("shot"), noStop), 0);
  EXPECT_TRUE(hiddenIn(tmp / "out").empty());
  // --out overrides outputs.directory.
  ASSERT_EQ(run(writeJob("shot"), noStop, tmp / "elsewhere"), 0);
  EXPECT_EQ(readJsonFile(tmp / "elsewhere/result.json")["output_directory"], (tmp / "elsewhere").string());
}

TEST_F(WorkerTest, RunExitCodes) {
  EXPECT_EQ(run(writeJob("bad", json{{"task", "stylise"}}), noStop), 2);
  EXPECT_EQ(run(writeJob("missing", json{{"volume", {{"file", "nope.vdb"}}}}), noStop), 3);
  EXPECT_EQ(run(writeJob("nodevice"), noStop), 4);
  EXPECT_EQ(run(writeJob("deterministic"), noStop), 1);
  EXPECT_EQ(run(writeJob("throws"), noStop), 1);
  EXPECT_EQ(run(tmp / "no_such_job.json", noStop), 3);
  for (const char* id : {"bad", "missing", "nodevice", "deterministic", "throws"})
    EXPECT_FALSE(fs::exists(tmp / "out" / id)) << id << ": nothing published on failure";
  EXPECT_TRUE(hiddenIn(tmp / "out").empty()) << "no staging directory left behind";
}

TEST_F(WorkerTest, RunStopsCleanlyOnSignalFlag) {
  std::atomic<bool> stop{false};
  std::thread stopper([&] {
    std::this_thread::sleep_for(100ms);
    stop = true;
  });
  const int code = run(writeJob("slow_job"), stop);
  stopper.join();
  EXPECT_EQ(code, 1);
  EXPECT_FALSE(fs::exists(tmp / "out/slow_job"));
  EXPECT_TRUE(hiddenIn(tmp / "out").empty());
}

TEST_F(WorkerTest, ABadJobNeverStopsTheWorker) {
  Spool spool(tmp / "spool");
  auto submit = [&](const std::string& id, json changes = json::object()) {
    json j = volstyle::jobs::test::renderJob(id, tmp.path(), tmp / ("out/" + id));
    j.merge_patch(changes);
    return spool.submit(j, id);
  };
  const std::string good1 = submit("good1");
  const std::string invalid = submit("invalid", json{{"task", "paint"}});        // exit 2, no retry
  const std::string missing = submit("missing", json{{"volume", {{"file", (tmp / "gone.vdb").string()}}}});  // 3, retried
  const std::string throws = submit("throws");                                  // exit 1, retried
  const std::string nodevice = submit("nodevice");                              // exit 4, retried
  const std::string deterministic = submit("deterministic");                    // Failed: no retry
  const std::string good2 = submit("good2");
  volstyle::jobs::test::writeText(tmp / "spool/new/garbage.json", "{{{");

  WorkerOptions wo;
  wo.spool = tmp / "spool";
  wo.base = tmp.path();
  wo.lease = 5s;
  wo.pollInterval = 10ms;
  wo.dropMinAge = 0ms;
  wo.maxAttempts = 2;
  wo.once = true;
  wo.progress = ProgressStyle::None;
  const WorkerStats st = runWorker(wo, testExecutor, noStop);
  EXPECT_EQ(st.done, 2);
  EXPECT_EQ(st.failed, 6);
  EXPECT_EQ(st.requeued, 3);  // missing, throws, nodevice: first attempts
  EXPECT_EQ(st.adopted, 1);
  EXPECT_TRUE(spool.idle());

  for (const auto& t : {good1, good2}) {
    EXPECT_TRUE(fs::exists(tmp / "spool/done" / t)) << t;
    EXPECT_TRUE(validateResultManifest(readJsonFile(tmp / "spool/done" / t / "result.json")).empty());
  }
  auto failed = [&](const std::string& t) { return readJsonFile(tmp / "spool/failed" / t / "result.json"); };
  EXPECT_EQ(failed(invalid)["exit_code"], 2);
  EXPECT_EQ(failed(invalid)["attempt"], 1);
  EXPECT_EQ(failed(missing)["exit_code"], 3);
  EXPECT_EQ(failed(missing)["attempt"], 2);
  EXPECT_EQ(failed(throws)["exit_code"], 1);
  EXPECT_NE(failed(throws)["message"].get<std::string>().find("engine exploded"), std::string::npos);
  EXPECT_EQ(failed(nodevice)["exit_code"], 4);
  EXPECT_EQ(failed(nodevice)["history"].size(), 2u);
  EXPECT_EQ(failed(deterministic)["attempt"], 1);
  for (const auto& e : fs::directory_iterator(tmp / "spool/failed"))
    EXPECT_TRUE(validateResultManifest(readJsonFile(e.path() / "result.json")).empty()) << e.path();
  EXPECT_EQ(std::distance(fs::directory_iterator(tmp / "spool/failed"), fs::directory_iterator()), 6);
  EXPECT_TRUE(hiddenIn(tmp / "out").empty());
}

TEST_F(WorkerTest, StopRequeuesWithoutCountingTheAttempt) {
  Spool spool(tmp / "spool");
  const std::string t = spool.submit(volstyle::jobs::test::renderJob("slow_one", tmp.path(), tmp / "out/slow_one"), "slow_one");
  std::atomic<bool> stop{false};
  std::thread stopper([&] {
    std::this_thread::sleep_for(200ms);
    stop = true;
  });
  WorkerOptions wo;
  wo.spool = tmp / "spool";
  wo.pollInterval = 10ms;
  wo.progress = ProgressStyle::None;
  const WorkerStats st = runWorker(wo, testExecutor, stop);
  stopper.join();
  EXPECT_EQ(st.abandoned, 1);
  const std::vector<std::string> expected{t + "~a0"};
  std::vector<std::string> queued;
  for (const auto& e : fs::directory_iterator(tmp / "spool/new")) queued.push_back(e.path().filename().string());
  EXPECT_EQ(queued, expected);
  EXPECT_TRUE(hiddenIn(tmp / "out").empty());
  EXPECT_FALSE(fs::exists(tmp / "out/slow_one"));
  EXPECT_TRUE(fs::is_empty(tmp / "spool/hb")) << "the worker unregistered";
  const json h = readJsonFile(tmp / "spool/new" / (t + "~a0") / "history.json");
  EXPECT_EQ(h[0]["outcome"], "abandoned");
}

TEST_F(WorkerTest, MaxJobs) {
  Spool spool(tmp / "spool");
  for (int i = 0; i < 3; ++i) {
    const std::string id = fmt::format("job{}", i);
    spool.submit(volstyle::jobs::test::renderJob(id, tmp.path(), tmp / ("out/" + id)), id);
  }
  WorkerOptions wo;
  wo.spool = tmp / "spool";
  wo.pollInterval = 10ms;
  wo.maxJobs = 2;
  wo.progress = ProgressStyle::None;
  const WorkerStats st = runWorker(wo, testExecutor, noStop);
  EXPECT_EQ(st.done, 2);
  EXPECT_EQ(spool.status(60s).queued.size(), 1u);
}

TEST_F(WorkerTest, PublicationNeverReplacesForeignDirectories) {
  const fs::path finalDir = tmp / "user_renders";
  volstyle::jobs::test::writeText(finalDir / "precious.exr", "do not delete");
  const fs::path staging = stagingDirFor(finalDir, "t");
  fs::create_directories(staging);
  volstyle::jobs::test::writeText(staging / "out.txt", "x");
  EXPECT_FALSE(isReplaceableOutput(finalDir));
  EXPECT_THROW(publishStagedDirectory(staging, finalDir, json{{"claim", "t"}}, "t"), std::runtime_error);
  EXPECT_EQ(volstyle::jobs::test::readText(finalDir / "precious.exr"), "do not delete");
  // An earlier volstyle result (it has result.json) is replaced as a whole.
  fs::remove(finalDir / "precious.exr");
  volstyle::jobs::test::writeText(finalDir / "result.json", "{}");
  volstyle::jobs::test::writeText(finalDir / "old.txt", "old");
  EXPECT_EQ(publishStagedDirectory(staging, finalDir, json{{"claim", "t"}}, "t"), PublishResult::Published);
  EXPECT_FALSE(fs::exists(finalDir / "old.txt"));
  EXPECT_TRUE(fs::exists(finalDir / "out.txt"));
  EXPECT_EQ(volstyle::jobs::test::readJsonFile(finalDir / "result.json")["claim"], "t");
  EXPECT_TRUE(hiddenIn(tmp.path()).empty());
}
