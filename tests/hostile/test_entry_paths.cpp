// The hostile tickets of the spool, through the other entry paths of a real
// binary: `validate`, `run` and `submit` refuse what `serve` refuses (long
// strings without crashing, reserved job ids, nested outputs), `submit`
// prints the ticket alone, `run` honours SIGTERM during a long in-scatter,
// and a VDB whose trees exceed the memory limit is refused over the limit.
#include "hostile_fixture.hpp"

#include "jobs/guards/volume_footprint.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <openvdb/openvdb.h>
#include <signal.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <fstream>
#include <sstream>
#include <thread>
#include <utility>
#include <vector>

namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using namespace volstyle::hostile;

const std::string kCli = VOLSTYLE_CLI;

std::string withJobId(std::string job, const std::string& from, const std::string& to) {
  const std::string key = "\"job_id\": \"" + from + "\"";
  job.replace(job.find(key), key.size(), "\"job_id\": \"" + to + "\"");
  return job;
}

// A dense fog box of n^3 voxels of density 1 over world [-1, 1]^3.
void writeDenseBox(const fs::path& f, int n) {
  openvdb::initialize();
  auto g = openvdb::FloatGrid::create(0.0f);
  g->setName("density");
  g->setGridClass(openvdb::GRID_FOG_VOLUME);
  auto xf = openvdb::math::Transform::createLinearTransform(2.0 / n);
  xf->postTranslate(openvdb::Vec3d(-1.0 + 1.0 / n));
  g->setTransform(xf);
  g->denseFill(openvdb::CoordBBox(openvdb::Coord(0), openvdb::Coord(n - 1)), 1.0f, true);
  openvdb::io::File file(f.string());
  file.write({g});
  file.close();
}

}  // namespace

TEST(EntryPaths, ValidateRunAndSubmitRefuseALongJobIdWithoutCrashing) {
  const HostileWorld w = HostileWorld::create("entry_long");
  const fs::path job = w.root / "long.json";
  writeText(job, withJobId(tinyRenderJob("long"), "long", std::string(50000, 'a')));
  for (const std::string& cmd : std::vector<std::string>{"validate", "run", "submit --spool " + w.spool.string()}) {
    SCOPED_TRACE(cmd);
    const fs::path log = w.root / "log.txt";
    const int rc = runShell("cd " + w.root.string() + " && " + kCli + " " + cmd + " " + job.string() + " >" +
                            log.string() + " 2>&1");
    const std::string text = readText(log);
    EXPECT_EQ(rc, 2) << "exit 139 was the stack overflow in std::regex\n" << text.substr(0, 2000);
    EXPECT_NE(text.find("/job_id"), std::string::npos) << text.substr(0, 2000);
    EXPECT_NE(text.find("at most 128"), std::string::npos) << text.substr(0, 2000);
    EXPECT_LT(text.size(), 20000u) << "messages quote a bounded prefix of the value";
  }
  EXPECT_FALSE(fs::exists(w.spool / "new") && !fs::is_empty(w.spool / "new")) << "nothing was enqueued";
}

TEST(EntryPaths, SubmitPrintsTheTicketAloneOnStdout) {
  // A spec with a warning (the camera inside the volume) on a terminal:
  // stdout, as `ticket=$(volstyle submit ...)` captures it, is the ticket.
  const HostileWorld w = HostileWorld::create("entry_submit");
  std::string jobText = tinyRenderJob("warns");
  jobText.replace(jobText.find("[0, 0, 3]"), 9, "[0, 0, 0.3]");
  const fs::path job = w.root / "warns.json";
  writeText(job, jobText);
  const fs::path out = w.root / "stdout.txt", err = w.root / "stderr.txt";
  const std::string submit = kCli + " submit --spool " + w.spool.string() + " --base " + w.root.string() + " " +
                             job.string() + " >" + out.string();
  // Under `script` stderr is a terminal (coloured logs); else a file.
  const bool pty = runShell("command -v script >/dev/null 2>&1") == 0;
  // script reads its stdin: give it an empty one (CI runs without standard input).
  const int rc = pty ? runShell("script -qec '" + submit + "' /dev/null </dev/null >" + err.string() + " 2>&1")
                     : runShell(submit + " 2>" + err.string());
  ASSERT_EQ(rc, 0) << readText(err);
  EXPECT_NE(readText(err).find("inside the volume"), std::string::npos) << "the warning goes to stderr: " << readText(err);
  const std::string text = readText(out);
  ASSERT_FALSE(text.empty());
  EXPECT_EQ(text.find('\x1b'), std::string::npos) << "no colour codes on stdout: " << text;
  EXPECT_EQ(text.find('\n'), text.size() - 1) << "one line: " << text;
  const std::string ticket = text.substr(0, text.size() - 1);
  EXPECT_EQ(ticket.rfind("warns+", 0), 0u) << text;
  EXPECT_TRUE(fs::is_directory(w.spool / "new" / (ticket + "~a0"))) << ticket;
}

TEST(EntryPaths, RunRefusesADotsOnlyJobIdBeforeAnyWork) {
  const HostileWorld w = HostileWorld::create("entry_dot");
  const fs::path job = w.root / "dot.json";
  writeText(job, withJobId(tinyRenderJob("dot"), "dot", "."));
  const fs::path log = w.root / "log.txt";
  const int rc = runShell("cd " + w.root.string() + " && " + kCli + " run " + job.string() + " >" + log.string() + " 2>&1");
  EXPECT_EQ(rc, 2) << readText(log);
  EXPECT_NE(readText(log).find("reserved"), std::string::npos) << readText(log);
  EXPECT_FALSE(fs::exists(w.root / "out" / "result.json")) << "published onto the output root";
}

TEST(EntryPaths, RunRefusesAnOutputInsideOrAroundAPublishedOneAndLosesNothing) {
  const HostileWorld w = HostileWorld::create("entry_nested");
  const fs::path outer = w.out / "shot", inner = w.out / "shot" / "keepme";
  auto run = [&](const std::string& id, const fs::path& outDir, const fs::path& log) {
    const fs::path job = w.root / (id + ".json");
    writeText(job, tinyRenderJob(id, 16, ", \"outputs\": {\"directory\": \"" + outDir.string() + "\", \"renders\": [\"targets\"]}"));
    return runShell("cd " + w.root.string() + " && " + kCli + " run " + job.string() + " >" + log.string() + " 2>&1");
  };
  ASSERT_EQ(run("outer", outer, w.root / "a.log"), 0) << readText(w.root / "a.log");
  // Inside: refused before any work, naming both directories.
  EXPECT_EQ(run("inner", inner, w.root / "b.log"), 2) << readText(w.root / "b.log");
  const std::string b = readText(w.root / "b.log");
  EXPECT_NE(b.find("lies inside the published output directory " + outer.string()), std::string::npos) << b;
  EXPECT_FALSE(fs::exists(inner));
  // Around: an output placed inside by hand (as B would have been) is never replaced with its parent.
  fs::create_directories(inner);
  writeText(inner / "result.json", "{}\n");
  EXPECT_EQ(run("outer", outer, w.root / "c.log"), 2) << readText(w.root / "c.log");
  EXPECT_NE(readText(w.root / "c.log").find("holds the published output directory " + inner.string()), std::string::npos)
      << readText(w.root / "c.log");
  EXPECT_TRUE(fs::exists(inner / "result.json")) << "the inner output survived";
  EXPECT_TRUE(fs::exists(outer / "result.json")) << "the outer output survived";
}

TEST(EntryPaths, RunHonoursSigtermWithinFiveSecondsDuringALongInScatter) {
  const HostileWorld w = HostileWorld::create("entry_sigterm");
  writeDenseBox(w.data / "box48.vdb", 48);
  std::string jobText = tinyRenderJob("sigterm");
  jobText.replace(jobText.find("\"light_directions\": 16"), 22, "\"light_directions\": 65536");
  jobText.replace(jobText.find("data/cloud.vdb"), 14, "data/box48.vdb");
  const fs::path job = w.root / "sigterm.json";
  writeText(job, jobText);
  const fs::path log = w.root / "run.log";
  const pid_t pid = ::fork();
  if (pid == 0) {
    const std::string cmd = "cd " + w.root.string() + " && exec " + kCli + " run " + job.string() + " --progress none > " +
                            log.string() + " 2>&1";
    ::execl("/bin/sh", "sh", "-c", cmd.c_str(), (char*)nullptr);
    ::_exit(127);
  }
  // Into the in-scatter: 110 592 voxels x 65 536 directions is minutes of work.
  std::this_thread::sleep_for(std::chrono::seconds(4));
  const auto t0 = std::chrono::steady_clock::now();
  ASSERT_EQ(::kill(pid, SIGTERM), 0);
  int status = 0;
  pid_t done = 0;
  while ((done = ::waitpid(pid, &status, WNOHANG)) == 0 && std::chrono::steady_clock::now() - t0 < std::chrono::seconds(60))
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (done == 0) {
    ::kill(pid, SIGKILL);
    ::waitpid(pid, &status, 0);
  }
  const std::string text = readText(log);
  std::printf("  SIGTERM during a 65 536-direction in-scatter: run exited %.2f s later\n", seconds);
  ASSERT_NE(done, 0) << "run ignored SIGTERM for 60 s\n" << text;
  EXPECT_LT(seconds, 5.0) << text;
  ASSERT_TRUE(WIFEXITED(status)) << text;
  EXPECT_EQ(WEXITSTATUS(status), 1) << text;
  EXPECT_FALSE(fs::exists(w.out / "sigterm")) << "nothing published";
  EXPECT_FALSE(fs::exists(w.root / "out" / "sigterm")) << "nothing published";
}

TEST(EntryPaths, AVolumeWhoseTreesExceedTheMemoryLimitIsRefusedOverTheLimitNotAsCorrupt) {
  // A valid file of one active voxel in each of 200 000 leaves: ~450 MB of
  // leaf buffers once read, a few MB on disk. The probe used to read it whole
  // under the cap, die of std::bad_alloc and call the file corrupt (exit 3).
  const HostileWorld w = HostileWorld::create("entry_sparse_leaves");
  // Written by a child: the grid's ~450 MB would stay in this process's RSS
  // and be counted again in every child forked from it below.
  if (const pid_t writer = ::fork(); writer == 0) {
    openvdb::initialize();
    auto g = openvdb::FloatGrid::create(0.0f);
    g->setName("density");
    g->setGridClass(openvdb::GRID_FOG_VOLUME);
    auto acc = g->getAccessor();
    for (int i = 0; i < 200000; ++i) acc.setValue(openvdb::Coord(8 * (i % 100), 8 * ((i / 100) % 100), 8 * (i / 10000)), 1.0f);
    openvdb::io::File file((w.data / "sparse_leaves.vdb").string());
    file.write({g});
    file.close();
    ::_exit(0);
  } else {
    int status = 0;
    ::waitpid(writer, &status, 0);
    ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0);
  }
  std::string jobText = tinyRenderJob("sparse");
  jobText.replace(jobText.find("data/cloud.vdb"), 14, "data/sparse_leaves.vdb");
  const fs::path job = w.root / "sparse.json";
  writeText(job, jobText);
  const fs::path log = w.root / "run.log";
  const auto [rc, peakRss] = runShellPeakRss("cd " + w.root.string() + " && " + kCli + " run --max-host-memory 300M " +
                                             job.string() + " --progress none >" + log.string() + " 2>&1");
  const std::string text = readText(log);
  // For comparison, the probe reading the file whole (an unlimited budget), as it did before.
  const auto [probeRc, fullReadRss] =
      runShellPeakRss(kCli + " " + std::string(volstyle::jobs::kFootprintProbeCommand) + " " +
                      (w.data / "sparse_leaves.vdb").string() + " density '' '' '' 1000000000000 >/dev/null 2>&1");
  std::printf("  200 000 one-voxel leaves under --max-host-memory 300M: exit %d, peak RSS of any process %.0f MiB "
              "(the probe reading it whole: exit %d, %.0f MiB)\n",
              rc, peakRss / 1048576.0, probeRc, fullReadRss / 1048576.0);
  EXPECT_EQ(rc, 2) << text;
  EXPECT_LT(peakRss, 300L << 20) << "the memory limit held for no reader";
  EXPECT_NE(text.find("sparse_leaves.vdb"), std::string::npos) << text;
  EXPECT_NE(text.find("--max-host-memory"), std::string::npos) << text;
  EXPECT_EQ(text.find("corrupt"), std::string::npos) << text;
}
