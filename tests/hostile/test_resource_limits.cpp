// Resource limits through the real binary (issue 8 item 3):
//  * the memory estimate against measured peaks (process RSS, Vulkan buffer
//    peak) for three job sizes, ratios printed;
//  * the wall-clock limit stops a long solve and fails it (exit 1);
//  * disk full (RLIMIT_FSIZE: writes fail with EFBIG) while writing results:
//    nothing is published, the ticket is requeued, and a later attempt
//    without the limit publishes it.
// Runtime: ~1 min on 2-core lavapipe.
#include "hostile_fixture.hpp"

#include "io/image_io.hpp"
#include "jobs/service/exit_codes.hpp"
#include "jobs/service/spool.hpp"
#include "volume/generate.hpp"
#include "volume/vdb_io.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <signal.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <fstream>

namespace {

// Under AddressSanitizer the measured peak RSS is not the program's: the
// shadow memory, redzones and the freed-memory quarantine (256 MiB by default)
// roughly triple it (0.35 ratios measured), so the host estimate cannot be
// compared with it there; the device figures are unaffected and still checked.
#if defined(__SANITIZE_ADDRESS__)
constexpr bool kRssInflatedByAsan = true;
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
constexpr bool kRssInflatedByAsan = true;
#else
constexpr bool kRssInflatedByAsan = false;
#endif
#else
constexpr bool kRssInflatedByAsan = false;
#endif

namespace fs = std::filesystem;
using nlohmann::json;
using namespace volstyle::hostile;

const std::string kCli = VOLSTYLE_CLI;

json readJson(const fs::path& f) {
  std::ifstream in(f);
  return json::parse(in);
}


std::string stylizeJob(const std::string& id, const std::string& volume, int pixels, int iterations,
                       const std::string& solveExtra = "") {
  return "{\"schema_version\": \"1.0\", \"job_id\": \"" + id + "\", \"task\": \"stylize\", \"volume\": {\"file\": \"" +
         volume + "\"}, \"lighting\": {\"light_directions\": 16}, \"views\": [{\"name\": \"front\", \"camera\": "
         "{\"position\": [0, 0, 3], \"look_at\": [0, 0, 0], \"fov_y_deg\": 40, \"resolution\": [" +
         std::to_string(pixels) + ", " + std::to_string(pixels) + "]}, \"target\": {\"file\": \"data/target_" +
         std::to_string(pixels) + ".exr\"}, \"weight\": \"none\"}], \"solve\": {\"unknowns\": \"emission+albedo\", "
         "\"max_iterations\": " + std::to_string(iterations) + solveExtra +
         "}, \"outputs\": {\"renders\": [\"targets\", \"volume\", \"novel\"], \"novel_views\": {\"count\": 2}}}";
}

void writeTarget(const fs::path& f, int pixels) {
  volstyle::ImageRGBA t;
  t.width = t.height = pixels;
  t.rgba.assign(size_t(pixels) * pixels * 4, 0.3f);
  volstyle::writeExr(f, t);
}

TEST(ResourceLimits, EstimateIsCloseToMeasuredPeaks) {
  const HostileWorld w = HostileWorld::create("estimate");
  struct Case {
    int voxels, pixels;
  };
  const std::vector<Case> cases{{24, 48}, {48, 96}, {80, 160}};
  std::printf("  %-12s %12s %12s %7s   %12s %12s %7s\n", "job", "host+dev est", "peak RSS", "ratio", "device est",
              "device peak", "ratio");
  for (const auto& c : cases) {
    const std::string id = "size_" + std::to_string(c.voxels);
    volstyle::writeVdb(w.data / (id + ".vdb"), volstyle::proceduralCloud(c.voxels, 6.0));
    writeTarget(w.data / ("target_" + std::to_string(c.pixels) + ".exr"), c.pixels);
    writeText(w.root / (id + ".json"), stylizeJob(id, "data/" + id + ".vdb", c.pixels, 3));
    ASSERT_EQ(runShell("cd " + w.root.string() + " && " + kCli + " run " + id + ".json --base " + w.root.string() +
                       " --progress none --log-level warn 2>" + (w.root / (id + ".log")).string()),
              0)
        << id;
    const json m = readJson(w.root / "out" / id / "result.json")["metrics"];
    ASSERT_TRUE(m.contains("memory_estimate")) << m.dump();
    const double hostEst = m["memory_estimate"]["host_bytes"].get<double>();
    const double devEst = m["memory_estimate"]["device_bytes"].get<double>();
    const double rss = m["memory_measured"]["peak_rss_bytes"].get<double>();
    const double devPeak = m["memory_measured"]["device_peak_bytes"].get<double>();
    const double hostRatio = (hostEst + devEst) / rss, devRatio = devEst / devPeak;
    std::printf("  %-12s %9.1f MiB %9.1f MiB %7.2f   %9.1f MiB %9.1f MiB %7.2f\n", id.c_str(), (hostEst + devEst) / 1048576,
                rss / 1048576, hostRatio, devEst / 1048576, devPeak / 1048576, devRatio);
    // An estimate that refuses jobs must not be far below reality (it would
    // let an OOM through) nor far above (it would refuse jobs that fit).
    if (!kRssInflatedByAsan) {
      EXPECT_GT(hostRatio, 0.8) << id;
      EXPECT_LT(hostRatio, 2.0) << id;
    }
    EXPECT_GT(devRatio, 0.9) << id;
    EXPECT_LT(devRatio, 2.0) << id;
  }
  if (kRssInflatedByAsan)
    std::printf("  host ratio not checked: built with AddressSanitizer, whose shadow memory and quarantine "
                "inflate the peak RSS (device ratios checked)\n");
}

// Submits `jobJson` as jobs/<jobId>.json, runs `serve --once --max-seconds 1`
// and checks the job ended failed (exit 1) with the limit's message and
// published nothing, well before serve's hard exit.
void expectStoppedByTheWallClockLimit(const HostileWorld& w, const std::string& jobId, const std::string& jobJson) {
  volstyle::jobs::Spool spool(w.spool);
  fs::create_directories(w.root / "jobs");
  const fs::path job = w.root / "jobs" / (jobId + ".json");
  writeText(job, jobJson);
  ASSERT_EQ(runShell(kCli + " submit --log-level warn --spool " + w.spool.string() + " --base " + w.root.string() + " " +
                     job.string() + " >/dev/null"),
            0);
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_EQ(runShell(kCli + " serve --once --poll 0.05 --max-seconds 1 --log-level warn --spool " + w.spool.string() +
                     " 2>" + (w.root / "serve.log").string()),
            0);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const auto failed = HostileWorld::listTree(w.spool / "failed");
  ASSERT_FALSE(failed.empty()) << jobId << ": the job was not failed";
  const json r = readJson(w.spool / "failed" / failed.front() / "result.json");
  std::printf("  wall-clock (%s): serve took %.1f s with --max-seconds 1: %s\n", jobId.c_str(), seconds,
              r["message"].get<std::string>().c_str());
  EXPECT_EQ(r["exit_code"], 1);
  EXPECT_NE(r["message"].get<std::string>().find("wall-clock limit of 1 s (--max-seconds)"), std::string::npos);
  EXPECT_LT(seconds, 60.0);
  EXPECT_FALSE(fs::exists(w.out / jobId));
}

TEST(ResourceLimits, WallClockLimitStopsALongSolveAndFailsIt) {
  const HostileWorld w = HostileWorld::create("wallclock");
  // 128^2: long by construction. At 32^2 the solve can reach the solver's
  // stagnation stop (~110 iterations) in under the 1 s limit on a fast run, and
  // the job then completes before the limit is seen.
  writeTarget(w.data / "target_128.exr", 128);
  expectStoppedByTheWallClockLimit(w, "long_solve",
                                   stylizeJob("long_solve", "data/cloud.vdb", 128, 100000, ", \"tolerance\": 0"));
}

// A render job has no solver iterations: the limit is honoured before each
// camera it renders, so it ends failed with the limit's message rather than at
// the hard exit 30 s later, which would leave no result at all (the lease would
// recover the ticket).
TEST(ResourceLimits, WallClockLimitStopsARenderJobBetweenPhases) {
  const HostileWorld w = HostileWorld::create("wallclock_render");
  // One 512^2 view, then 24 novel views of the same size: many times the 1 s limit.
  expectStoppedByTheWallClockLimit(
      w, "long_render",
      tinyRenderJob("long_render", 512,
                    ", \"outputs\": {\"renders\": [\"targets\", \"novel\"], \"novel_views\": {\"count\": 24}}"));
}

// 65 536 light directions: the in-scatter field alone is minutes on lavapipe.
// It was one device submission that no stop reached: serve hit the hard exit
// 30 s after the limit and the ticket's last word was "lease expired". Cut
// into short submissions, the stop lands within one of them.
TEST(ResourceLimits, WallClockLimitStopsALongInScatterBetweenSubmissions) {
  const HostileWorld w = HostileWorld::create("wallclock_inscatter");
  std::string job = tinyRenderJob("long_inscatter", 32);
  job.replace(job.find("\"light_directions\": 16"), 22, "\"light_directions\": 65536");
  const auto t0 = std::chrono::steady_clock::now();
  expectStoppedByTheWallClockLimit(w, "long_inscatter", job);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  // 1 s limit + the stop within one submission (~0.4 s) + process start,
  // probe and device set-up; the hard exit would come 30 s after the limit.
  EXPECT_LT(seconds, 20.0) << "the stop did not reach the in-scatter's submissions";
}

// 100 000 directional lights: the same in-scatter length from the other
// side (one light sample each), and a 5 MB spec.
TEST(ResourceLimits, WallClockLimitStopsAHundredThousandDirectionalLights) {
  const HostileWorld w = HostileWorld::create("wallclock_directional");
  std::string lights = "\"directional\": [";
  for (int i = 0; i < 100000; ++i)
    lights += std::string(i ? ", " : "") + "{\"direction\": [0, 0, 1], \"irradiance\": [1e-5, 1e-5, 1e-5]}";
  lights += "]";
  std::string job = tinyRenderJob("many_lights", 32);
  job.replace(job.find("\"light_directions\": 16"), 22, "\"light_directions\": 16, " + lights);
  const auto t0 = std::chrono::steady_clock::now();
  expectStoppedByTheWallClockLimit(w, "many_lights", job);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_LT(seconds, 20.0) << "the stop did not reach the in-scatter's submissions";
}

// serve as a child whose writes above `maxFileBytes` fail (EFBIG), as on a full disk.
int serveWithFileSizeLimit(const fs::path& spool, rlim_t maxFileBytes, const fs::path& log) {
  const pid_t pid = ::fork();
  if (pid == 0) {
    struct rlimit rl {maxFileBytes, maxFileBytes};
    ::setrlimit(RLIMIT_FSIZE, &rl);
    ::signal(SIGXFSZ, SIG_IGN);
    const std::string cmd = "exec " + kCli + " serve --max-jobs 1 --poll 0.05 --log-level info --spool " +
                            spool.string() + " > " + log.string() + " 2>&1";
    ::execl("/bin/sh", "sh", "-c", cmd.c_str(), (char*)nullptr);
    ::_exit(127);
  }
  int status = 0;
  ::waitpid(pid, &status, 0);
  return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
}

TEST(ResourceLimits, DiskFullWhileWritingResultsPublishesNothingAndRequeues) {
  const HostileWorld w = HostileWorld::create("diskfull");
  fs::create_directories(w.root / "jobs");
  writeText(w.root / "jobs/full.json",
            tinyRenderJob("disk_full", 160, ", \"outputs\": {\"renders\": [\"targets\", \"novel\"], \"novel_views\": {\"count\": 2}}"));
  volstyle::jobs::Spool spool(w.spool);
  ASSERT_EQ(runShell(kCli + " submit --log-level warn --spool " + w.spool.string() + " --base " + w.root.string() + " " +
                     (w.root / "jobs/full.json").string() + " >/dev/null"),
            0);
  // 48 KiB: the spool's own small files fit, the renders (~400 KB EXRs) do not.
  EXPECT_EQ(serveWithFileSizeLimit(w.spool, 48 * 1024, w.root / "serve_full.log"), 0);
  const auto queued = HostileWorld::listTree(w.spool / "new");
  ASSERT_EQ(queued.size() >= 1, true) << "the ticket was not requeued";
  const std::string entry = queued.front().substr(0, queued.front().find('/'));
  EXPECT_NE(entry.find("~a1"), std::string::npos) << entry;  // one counted attempt
  const json history = readJson(w.spool / "new" / entry / "history.json");
  ASSERT_FALSE(history.empty());
  const std::string message = history.back()["message"];
  std::printf("  disk full: requeued as %s: %s\n", entry.c_str(), message.c_str());
  // Retryable: exit 1 (a failed write is an OutputError, not a missing input), naming the file it could not write.
  EXPECT_EQ(history.back()["exit_code"].get<int>(), 1) << history.back().dump();
  EXPECT_NE(message.find("cannot write"), std::string::npos) << message;
  EXPECT_NE(message.find("(File too large)"), std::string::npos) << "the system's reason (EFBIG): " << message;
  EXPECT_FALSE(fs::exists(w.out / "disk_full")) << "a partial output was published";
  for (const auto& p : HostileWorld::listTree(w.out)) EXPECT_EQ(p.find(".partial~"), std::string::npos) << p;
  for (const auto& p : HostileWorld::listTree(w.root / "out")) EXPECT_EQ(p.find("disk_full"), std::string::npos) << p;

  // Space again: the retry publishes.
  EXPECT_EQ(runShell(kCli + " serve --once --poll 0.05 --retry-backoff 0 --log-level warn --spool " + w.spool.string() +
                     " 2>" + (w.root / "serve_ok.log").string()),
            0);
  EXPECT_TRUE(fs::exists(w.out / "disk_full" / "result.json"));
}

}  // namespace
