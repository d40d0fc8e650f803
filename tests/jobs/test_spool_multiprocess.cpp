// Several worker processes on one spool, one of them SIGKILLed mid-job:
// every job must end exactly once in done/ or failed/, every published output
// must be complete, nothing may remain in cur/ after the lease.

#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <fmt/format.h>

#include <fstream>
#include <map>
#include <set>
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
using volstyle::jobs::test::readText;
using volstyle::jobs::test::TempDir;

namespace {

constexpr int kIterations = 10;

// A real small executor: writes its output line by line (so a killed attempt
// leaves a partial file in its staging directory), sleeps a little per
// iteration, honours the stop flag. Jobs named bad* fail for good; jobs named
// flaky* fail on their first execution (tracked with a marker file).
JobOutcome fileExecutor(const JobSpec& spec, const fs::path& out, ProgressSink& progress, const std::atomic<bool>& stop,
                        const fs::path& markers) {
  if (spec.jobId.rfind("bad", 0) == 0) return JobOutcome::failed(ExitCode::InvalidSpec, "rejected by the test executor");
  if (spec.jobId.rfind("flaky", 0) == 0) {
    const fs::path marker = markers / spec.jobId;
    if (!fs::exists(marker)) {
      std::ofstream(marker) << "failed once\n";
      return JobOutcome::retry(ExitCode::NoDevice, "device lost (first attempt)");
    }
  }
  {
    std::ofstream(markers / "executions.log", std::ios::app) << spec.jobId << " " << ::getpid() << "\n";
  }
  std::ofstream f(out / "result.txt");
  for (int i = 0; i < kIterations; ++i) {
    if (stop.load()) return JobOutcome::retry(ExitCode::Failure, "stopped");
    f << "iteration " << i << "\n" << std::flush;
    progress.update(double(i + 1) / kIterations);
    std::this_thread::sleep_for(15ms);
  }
  f << "complete " << spec.jobId << "\n";
  f.close();
  JobOutcome o = JobOutcome::done("ok", json{{"iterations", kIterations}});
  o.device = fmt::format("test pid {}", ::getpid());
  return o;
}

std::vector<std::string> entries(const fs::path& dir) {
  std::vector<std::string> out;
  for (const auto& e : fs::directory_iterator(dir))
    if (e.path().filename().string()[0] != '.') out.push_back(e.path().filename().string());
  return out;
}

}  // namespace

TEST(SpoolMultiProcess, WorkersSurviveASigkilledPeer) {
  TempDir tmp("volstyle_mp");
  volstyle::jobs::test::makeInputFixture(tmp.path());
  const fs::path spoolDir = tmp / "spool";
  const fs::path markers = tmp / "markers";
  fs::create_directories(markers);
  Spool spool(spoolDir);

  constexpr int kWorkers = 4;
  constexpr int kGood = 30, kBad = 3, kFlaky = 3;
  const auto lease = 1000ms;
  std::map<std::string, std::string> kindOf;  // ticket -> good/bad/flaky
  auto submit = [&](const std::string& id, const std::string& kind) {
    const json j = volstyle::jobs::test::renderJob(id, tmp.path(), tmp / ("out/" + id));
    kindOf[spool.submit(j, id)] = kind;
  };
  for (int i = 0; i < kGood; ++i) submit(fmt::format("good{:02}", i), "good");
  for (int i = 0; i < kBad; ++i) submit(fmt::format("bad{:02}", i), "bad");
  for (int i = 0; i < kFlaky; ++i) submit(fmt::format("flaky{:02}", i), "flaky");
  const std::size_t total = kindOf.size();

  std::fflush(nullptr);
  std::vector<pid_t> pids;
  for (int w = 0; w < kWorkers; ++w) {
    const pid_t pid = ::fork();
    ASSERT_GE(pid, 0);
    if (pid == 0) {
      setupLogging(spdlog::level::err);
      WorkerOptions wo;
      wo.spool = spoolDir;
      wo.lease = lease;
      wo.heartbeatInterval = 100ms;
      wo.pollInterval = 50ms;
      wo.maxAttempts = 3;
      wo.once = true;
      wo.sameHostLiveness = false;  // exercise the lease, not the local pid check
      wo.progress = ProgressStyle::None;
      std::atomic<bool> stop{false};
      int rc = 0;
      try {
        runWorker(
            wo, [&](const JobSpec& s, const fs::path& o, ProgressSink& p, const std::atomic<bool>& st) {
              return fileExecutor(s, o, p, st, markers);
            },
            stop);
      } catch (...) {
        rc = 1;
      }
      std::fflush(nullptr);
      ::_exit(rc);
    }
    pids.push_back(pid);
  }

  // Kill one worker in the middle of a job: it holds a claim and its staging
  // directory already has a partial output.
  pid_t victim = -1;
  std::string victimTicket;
  const auto deadline = std::chrono::steady_clock::now() + 10s;
  while (victim < 0 && std::chrono::steady_clock::now() < deadline) {
    for (const auto& n : entries(spoolDir / "cur")) {
      auto e = EntryName::parse(n);
      if (!e || !e->owner || e->recoverer || e->ticket.rfind("good", 0) != 0) continue;
      const fs::path staging =
          stagingDirFor(tmp / ("out/" + e->jobId()), e->claimName());
      std::error_code ec;
      if (fs::file_size(staging / "result.txt", ec) > 20 && !ec &&
          std::find(pids.begin(), pids.end(), static_cast<pid_t>(e->owner->pid)) != pids.end()) {
        victim = static_cast<pid_t>(e->owner->pid);
        victimTicket = e->ticket;
        break;
      }
    }
    std::this_thread::sleep_for(2ms);
  }
  ASSERT_GT(victim, 0) << "no worker was caught mid-job";
  ASSERT_EQ(::kill(victim, SIGKILL), 0);
  int status = 0;
  ASSERT_EQ(::waitpid(victim, &status, 0), victim);
  EXPECT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL);
  const auto killedAt = std::chrono::steady_clock::now();

  // The survivors drain the spool (--once waits until nothing is queued or claimed).
  const auto exitDeadline = std::chrono::steady_clock::now() + 20s;
  for (pid_t pid : pids) {
    if (pid == victim) continue;
    int st = 0;
    while (::waitpid(pid, &st, WNOHANG) == 0) {
      if (std::chrono::steady_clock::now() > exitDeadline) {
        for (pid_t p : pids)
          if (p != victim) ::kill(p, SIGKILL);
        FAIL() << "workers did not finish in time";
      }
      std::this_thread::sleep_for(10ms);
    }
    EXPECT_TRUE(WIFEXITED(st) && WEXITSTATUS(st) == 0) << "worker " << pid;
  }
  const double recoverySeconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - killedAt).count();

  // Nothing left queued or claimed.
  EXPECT_TRUE(entries(spoolDir / "new").empty());
  EXPECT_TRUE(entries(spoolDir / "cur").empty());
  EXPECT_TRUE(entries(spoolDir / "tmp").empty());

  // Every ticket exactly once in done/ or failed/.
  const auto done = entries(spoolDir / "done");
  const auto failed = entries(spoolDir / "failed");
  std::multiset<std::string> seen(done.begin(), done.end());
  seen.insert(failed.begin(), failed.end());
  EXPECT_EQ(seen.size(), total);
  for (const auto& [ticket, kind] : kindOf) EXPECT_EQ(seen.count(ticket), 1u) << ticket;

  int recoveredAfterLease = 0;
  for (const auto& t : done) {
    SCOPED_TRACE(t);
    EXPECT_NE(kindOf[t], "bad");
    const json r = readJsonFile(spoolDir / "done" / t / "result.json");
    EXPECT_TRUE(validateResultManifest(r).empty());
    const fs::path out = r["output_directory"].get<std::string>();
    // The published directory is this ticket's, complete and readable.
    const json published = readJsonFile(out / "result.json");
    EXPECT_EQ(published["claim"], r["claim"]);
    const std::string content = readText(out / "result.txt");
    std::string expected;
    for (int i = 0; i < kIterations; ++i) expected += fmt::format("iteration {}\n", i);
    expected += "complete " + r["job_id"].get<std::string>() + "\n";
    EXPECT_EQ(content, expected);
    ASSERT_EQ(published["outputs"].size(), 1u);
    EXPECT_EQ(published["outputs"][0]["bytes"], content.size());
    for (const auto& h : r.value("history", json::array()))
      if (h["outcome"] == "lease_expired") ++recoveredAfterLease;
    if (kindOf[t] == "flaky") {
      EXPECT_EQ(r["attempt"], 2);
    }
  }
  for (const auto& t : failed) {
    SCOPED_TRACE(t);
    EXPECT_EQ(kindOf[t], "bad");
    const json r = readJsonFile(spoolDir / "failed" / t / "result.json");
    EXPECT_EQ(r["exit_code"], 2);
    EXPECT_EQ(r["attempt"], 1);
  }
  EXPECT_EQ(done.size(), static_cast<std::size_t>(kGood + kFlaky));
  EXPECT_EQ(failed.size(), static_cast<std::size_t>(kBad));
  // The killed job was recovered after the lease and finished by another worker.
  EXPECT_EQ(recoveredAfterLease, 1);
  EXPECT_TRUE(std::find(done.begin(), done.end(), victimTicket) != done.end());
  EXPECT_GE(recoverySeconds, std::chrono::duration<double>(lease).count() * 0.5);
  // No staging, revoked or replaced directories left next to the outputs.
  for (const auto& e : fs::directory_iterator(tmp / "out"))
    EXPECT_NE(e.path().filename().string()[0], '.') << e.path();
  // At-least-once execution: the killed attempt ran (partially) too.
  std::size_t executions = 0;
  {
    std::ifstream log(markers / "executions.log");
    for (std::string line; std::getline(log, line);) ++executions;
  }
  EXPECT_GE(executions, done.size() + 1);

  std::printf("[  SPOOL   ] %zu jobs, %d workers, 1 SIGKILLed mid-job: %zu done, %zu failed, %d recovered after the "
              "%.1fs lease, %zu executions, %zu left in new/, %zu in cur/ (drained %.1fs after the kill)\n",
              total, kWorkers, done.size(), failed.size(), recoveredAfterLease,
              std::chrono::duration<double>(lease).count(), executions, entries(spoolDir / "new").size(),
              entries(spoolDir / "cur").size(), recoverySeconds);
}
