// Load and soak (issue 8 item 7): 3 real `volstyle serve` workers on one spool,
// a few hundred tiny render jobs submitted concurrently by several submitter
// threads (each `volstyle submit` is its own process), workers SIGKILLed at
// random and restarted, lease 2 s. At the end:
//  * every submitted ticket is in done/ or failed/ exactly once, none lost;
//  * new/ and cur/ are empty, tmp/ holds nothing but the clock probes of workers
//    killed within the sweep age; no staging directory is left next to the outputs;
//  * every done ticket's output directory is complete: its result.json names the
//    attempt that the ticket records, every listed output exists with its size,
//    and the EXR reads back;
//  * the one worker that is never killed holds as many file descriptors and (to
//    within a bound) as much memory at the end as after its warm-up.
// Sizes: VOLSTYLE_SOAK_JOBS (default 250), VOLSTYLE_SOAK_SUBMITTERS (4),
// VOLSTYLE_SOAK_KILL_MS (mean ms between kills, 4000), VOLSTYLE_SOAK_SECONDS
// (deadline, 900). The figures are printed as one [  SOAK    ] line.
#include "io/image_io.hpp"
#include "process_helpers.hpp"
#include "tiny_job.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <atomic>
#include <chrono>
#include <cstdlib>
#include <map>
#include <mutex>
#include <random>
#include <set>
#include <thread>

namespace fs = std::filesystem;
using namespace volstyle::faults_test;
using namespace std::chrono_literals;
using nlohmann::json;
using Clock = std::chrono::steady_clock;

namespace {

int envInt(const char* name, int fallback) {
  const char* v = std::getenv(name);
  return v && *v ? std::atoi(v) : fallback;
}

std::vector<std::string> names(const fs::path& dir) {
  std::vector<std::string> out;
  std::error_code ec;
  for (auto it = fs::directory_iterator(dir, ec); !ec && it != fs::directory_iterator(); it.increment(ec))
    out.push_back(it->path().filename().string());
  return out;
}

struct WorkerSlot {
  pid_t pid = -1;
  int generation = 0;
};

}  // namespace

TEST(Soak, ThreeWorkersHundredsOfJobsRandomKills) {
  const int jobs = envInt("VOLSTYLE_SOAK_JOBS", 250);
  const int submitters = std::max(1, envInt("VOLSTYLE_SOAK_SUBMITTERS", 4));
  const int killMeanMs = std::max(50, envInt("VOLSTYLE_SOAK_KILL_MS", 4000));
  const auto deadline = Clock::now() + std::chrono::seconds(envInt("VOLSTYLE_SOAK_SECONDS", 900));
  const auto started = Clock::now();
  ScratchDir dir("soak");
  const fs::path spool = dir / "spool";
  fs::create_directories(dir / "logs");
  writeTinyVolume(dir.path());

  // Workers: slot 0 is never killed (its fds and RSS are measured); 1 and 2 are.
  std::mutex workersMutex;
  std::vector<WorkerSlot> slots(3);
  auto startWorker = [&](int slot) {
    const fs::path log = dir / "logs" / ("worker" + std::to_string(slot) + ".log");
    slots[slot].pid = spawnShell(kCli + " serve --spool " + spool.string() +
                                 " --lease 2 --poll 0.1 --max-attempts 6 --retry-backoff 0 --log-level warn >>" + log.string() + " 2>&1");
    ++slots[slot].generation;
  };
  fs::create_directories(spool);
  {
    std::lock_guard lock(workersMutex);
    for (int s = 0; s < 3; ++s) startWorker(s);
  }
  const pid_t steady = slots[0].pid;

  // Submitters: each runs `volstyle submit` for its share, one process per job.
  std::mutex ticketsMutex;
  std::vector<std::string> tickets;
  std::atomic<int> submitFailures{0};
  std::vector<std::thread> submitThreads;
  for (int s = 0; s < submitters; ++s)
    submitThreads.emplace_back([&, s] {
      for (int i = s; i < jobs; i += submitters) {
        const std::string id = "soak_" + std::to_string(i);
        const fs::path spec = writeJobFile(dir / (id + ".json"), tinyRenderJob(id, dir.path()));
        const fs::path out = dir / "logs" / (id + ".ticket");
        if (runShell(kCli + " submit --spool " + spool.string() + " " + spec.string() + " >" + out.string() +
                     " 2>>" + (dir / "logs" / "submit.log").string()) != 0) {
          ++submitFailures;
          continue;
        }
        std::string t = readFile(out);
        while (!t.empty() && (t.back() == '\n' || t.back() == '\r')) t.pop_back();
        std::lock_guard lock(ticketsMutex);
        tickets.push_back(t);
      }
    });

  // Killer: SIGKILL slot 1 or 2 at random intervals, note whether it held a
  // claim, restart it.
  std::atomic<bool> stopKiller{false};
  std::atomic<int> kills{0}, killsMidJob{0};
  std::thread killer([&] {
    std::mt19937 rng(envInt("VOLSTYLE_SEED", int(std::random_device{}())));
    std::exponential_distribution<double> gap(1.0 / killMeanMs);
    std::uniform_int_distribution<int> pick(1, 2);
    while (!stopKiller.load()) {
      const auto wake = Clock::now() + std::chrono::milliseconds(int(gap(rng)) + 50);
      while (!stopKiller.load() && Clock::now() < wake) std::this_thread::sleep_for(20ms);
      if (stopKiller.load()) break;
      std::lock_guard lock(workersMutex);
      const int slot = pick(rng);
      const pid_t victim = slots[slot].pid;
      bool midJob = false;
      for (const auto& n : names(spool / "cur"))
        if (n.find("@" + std::to_string(victim) + ".") != std::string::npos) midJob = true;
      ::kill(victim, SIGKILL);
      waitExit(victim);
      ++kills;
      if (midJob) ++killsMidJob;
      startWorker(slot);
    }
  });

  // Warm-up reading of the steady worker: once 10% of the jobs (at least 10) are done.
  std::this_thread::sleep_for(1s);
  const long fdLaunch = openFds(steady), rssLaunch = rssKiB(steady);
  long fdWarm = -1, rssWarm = -1;
  for (auto& t : submitThreads) t.join();
  const int submitted = int(tickets.size());
  while (Clock::now() < deadline) {
    const size_t finished = names(spool / "done").size() + names(spool / "failed").size();
    if (fdWarm < 0 && finished >= size_t(std::max(10, jobs / 10))) {
      fdWarm = openFds(steady);
      rssWarm = rssKiB(steady);
    }
    if (finished >= size_t(submitted)) break;
    std::this_thread::sleep_for(100ms);
  }
  stopKiller = true;
  killer.join();
  // The steady worker may be between jobs or in one; sample it idle: wait for it
  // to hold no claim (the queue is empty, so it only polls).
  for (int i = 0; i < 50; ++i) {
    bool busy = false;
    for (const auto& n : names(spool / "cur"))
      if (n.find("@" + std::to_string(steady) + ".") != std::string::npos) busy = true;
    if (!busy) break;
    std::this_thread::sleep_for(100ms);
  }
  std::this_thread::sleep_for(500ms);
  const long fdEnd = openFds(steady), rssEnd = rssKiB(steady);
  const bool steadyAlive = ::kill(steady, 0) == 0;
  {
    std::lock_guard lock(workersMutex);
    for (auto& s : slots) ::kill(s.pid, SIGTERM);
    for (auto& s : slots) waitExit(s.pid);
  }
  const double elapsed = std::chrono::duration<double>(Clock::now() - started).count();
  const auto stoppedAt = fs::file_time_type::clock::now();

  // Accounting: every ticket exactly once in done/ or failed/.
  const auto doneList = names(spool / "done"), failedList = names(spool / "failed");
  const std::set<std::string> done(doneList.begin(), doneList.end()), failed(failedList.begin(), failedList.end());
  const std::set<std::string> submittedSet(tickets.begin(), tickets.end());
  int lost = 0, both = 0, unknown = 0;
  for (const auto& t : submittedSet) {
    const bool d = done.count(t), f = failed.count(t);
    if (!d && !f) ++lost;
    if (d && f) ++both;
  }
  for (const auto& t : done) unknown += !submittedSet.count(t);
  for (const auto& t : failed) unknown += !submittedSet.count(t);
  const auto leftNew = names(spool / "new"), leftCur = names(spool / "cur");
  // tmp/ may still hold the clock probes of workers killed in the last minute:
  // the spool sweeps a dead worker's probe after max(10 leases, 60 s) (jobs/README
  // "Sweeping"). Anything else, or an older probe, is a leftover.
  std::vector<std::string> leftTmp;
  int pendingProbes = 0;
  for (const auto& n : names(spool / "tmp")) {
    std::error_code ec;
    const auto age = stoppedAt - fs::last_write_time(spool / "tmp" / n, ec);
    if (!ec && n.rfind(".clock~", 0) == 0 && age < std::chrono::seconds(65)) ++pendingProbes;
    else leftTmp.push_back(n);
  }

  // Outputs: complete, published by the attempt the ticket records, readable.
  int incomplete = 0, recoveries = 0, reexecuted = 0;
  for (const auto& t : done) {
    const json ticketResult = json::parse(readFile(spool / "done" / t / "result.json"));
    const fs::path outDir = ticketResult.value("output_directory", "");
    const fs::path manifestFile = outDir / "result.json";
    bool ok = fs::exists(manifestFile);
    if (ok) {
      const json m = json::parse(readFile(manifestFile));
      ok = m.value("status", "") == "done" && m.value("claim", "") == ticketResult.value("claim", "?");
      for (const auto& o : m.value("outputs", json::array())) {
        const fs::path p = outDir / o.value("path", "");
        std::error_code ec;
        if (!fs::exists(p) || fs::file_size(p, ec) != o.value("bytes", uint64_t(0))) ok = false;
      }
      try {
        ok = ok && volstyle::readImage(outDir / "views/front.exr").width == 12;
      } catch (const std::exception&) {
        ok = false;
      }
    }
    if (!ok) {
      ++incomplete;
      ADD_FAILURE() << "incomplete output for " << t << " in " << outDir;
    }
    const auto history = ticketResult.value("history", json::array());
    reexecuted += !history.empty();
    for (const auto& h : history) recoveries += h.dump().find("lease_expired") != std::string::npos;
  }
  int staging = 0;
  for (const auto& n : names(dir / "out")) staging += n[0] == '.';

  std::cout << "[  SOAK    ] " << submitted << " jobs from " << submitters << " submitters in " << elapsed
            << " s; 3 workers, " << kills << " SIGKILLs (" << killsMidJob << " mid-job) and restarts; " << done.size()
            << " done, " << failed.size() << " failed, " << lost << " lost, " << both << " in both, " << unknown
            << " unknown; " << reexecuted << " tickets ran more than once (" << recoveries
            << " lease recoveries); left: new " << leftNew.size() << ", cur " << leftCur.size() << ", tmp "
            << leftTmp.size() << " (+" << pendingProbes << " clock probes of recently killed workers), staging " << staging << "; incomplete outputs " << incomplete << "\n";
  std::cout << "[  SOAK    ] steady worker pid " << steady << ": fds launch " << fdLaunch << ", warm " << fdWarm
            << ", end " << fdEnd << "; VmRSS launch " << rssLaunch / 1024.0 << " MiB, warm " << rssWarm / 1024.0
            << " MiB, end " << rssEnd / 1024.0 << " MiB\n";

  EXPECT_EQ(submitFailures.load(), 0);
  EXPECT_EQ(submitted, jobs);
  EXPECT_EQ(lost, 0);
  EXPECT_EQ(both, 0);
  EXPECT_EQ(unknown, 0);
  EXPECT_EQ(done.size() + failed.size(), size_t(submitted));
  EXPECT_TRUE(leftNew.empty());
  EXPECT_TRUE(leftCur.empty());
  EXPECT_TRUE(leftTmp.empty()) << (leftTmp.empty() ? "" : leftTmp.front());
  EXPECT_EQ(staging, 0);
  EXPECT_EQ(incomplete, 0);
  EXPECT_GT(kills.load(), 0);
  EXPECT_TRUE(steadyAlive);
  ASSERT_GT(fdWarm, 0);
  // Same descriptors when idle at the end as after the warm-up (the heartbeat
  // file is opened and closed per beat, so one may be in flight).
  EXPECT_LE(fdEnd, fdWarm + 1);
  // No growth beyond allocator noise: a leak of 100 KiB per job over the ~jobs/3
  // this worker runs after its warm-up would exceed 16 MiB at the default size.
  EXPECT_LE(rssEnd - rssWarm, 16 * 1024) << "RSS grew from " << rssWarm << " to " << rssEnd << " KiB";
  if (HasFailure()) dir.keep();
}
