// Device faults (issue 8 item 6), provoked through the VOLSTYLE_INJECT_FAULT
// test seam (engine/vk/fault_injection.hpp) because lavapipe never loses its
// device, never runs out of memory on a tiny job and always has float atomics.
// Policy under test (jobs/run/runner.cpp): device lost and out of device memory are
// device faults, exit 4 (retry, preferably on another node); a device without
// float atomics is unusable, exit 4 as for no device. Each error is one clear
// line; nothing is published; a `serve` worker keeps serving after the fault.
#include "process_helpers.hpp"
#include "tiny_job.hpp"
#include "vk/fault_injection.hpp"
#include "core/errors.hpp"

#include <vulkan/vulkan.hpp>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <filesystem>

namespace fs = std::filesystem;
using namespace volstyle::faults_test;
using nlohmann::json;

namespace {

struct RunResult {
  int exitCode;
  std::string log;
};

RunResult runWithFault(const ScratchDir& dir, const std::string& fault, const std::string& jobId) {
  const fs::path job = writeJobFile(dir / (jobId + ".json"), tinyRenderJob(jobId, dir.path()));
  const fs::path log = dir / (jobId + ".log");
  const int rc = runShell("env VOLSTYLE_INJECT_FAULT='" + fault + "' " + kCli + " run " + job.string() +
                          " --progress none >" + log.string() + " 2>&1");
  return {rc, readFile(log)};
}

std::vector<fs::path> ticketsIn(const fs::path& dir) {
  std::vector<fs::path> out;
  for (const auto& e : fs::directory_iterator(dir)) out.push_back(e.path());
  return out;
}

// Submits a tiny render job per id to `spool`, in order; false if one was refused.
bool submitTinyJobs(const ScratchDir& dir, const fs::path& spool, std::initializer_list<const char*> ids) {
  for (const char* id : ids) {
    const fs::path f = writeJobFile(dir / (std::string(id) + ".json"), tinyRenderJob(id, dir.path()));
    if (runShell(kCli + " submit --spool " + spool.string() + " " + f.string() + " >/dev/null 2>&1") != 0) return false;
  }
  return true;
}

}  // namespace

TEST(FaultInjection, ParsesTheDocumentedForms) {
  using namespace volstyle::vk::faults;
  const auto f = parse("device_lost@3,out_of_device_memory@1,no_float_atomics,crash@2");
  ASSERT_EQ(f.size(), 4u);
  EXPECT_EQ(f[3].kind, Kind::Crash);
  EXPECT_EQ(f[3].at, 2u);
  EXPECT_EQ(f[0].kind, Kind::DeviceLost);
  EXPECT_EQ(f[0].at, 3u);
  EXPECT_EQ(f[1].kind, Kind::OutOfDeviceMemory);
  EXPECT_EQ(f[1].at, 1u);
  EXPECT_EQ(f[2].kind, Kind::NoFloatAtomics);
  EXPECT_TRUE(parse("").empty());
  for (const char* bad : {"device_lost", "device_lost@0", "device_lost@x", "device_lost@3x", "gpu_on_fire@1",
                          "no_float_atomics@2", "crash", "crash@0"}) {
    try {
      parse(bad);
      ADD_FAILURE() << bad << " was accepted";
    } catch (const volstyle::SettingError& e) {
      EXPECT_NE(std::string(e.what()).find("VOLSTYLE_INJECT_FAULT"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(bad), std::string::npos) << e.what();
    }
  }
}

TEST(FaultInjection, FiresOnceAtTheNthEvent) {
  using namespace volstyle::vk::faults;
  setForTesting({{Kind::DeviceLost, 2}});
  EXPECT_NO_THROW(beforeSubmit());
  EXPECT_THROW(beforeSubmit(), ::vk::DeviceLostError);
  EXPECT_NO_THROW(beforeSubmit());
  EXPECT_NO_THROW(beforeAllocate());
  setForTesting({});
  EXPECT_FALSE(hideFloatAtomics());
}

TEST(DeviceFaults, RunWithoutFaultSucceeds) {  // the control: the same job, no injection
  ScratchDir dir("faults_control");
  const RunResult r = runWithFault(dir, "", "control");
  EXPECT_EQ(r.exitCode, 0) << r.log;
  EXPECT_TRUE(fs::exists(dir / "out/control/result.json")) << r.log;
}

TEST(DeviceFaults, DeviceLostMidJobExitsFourAndPublishesNothing) {
  ScratchDir dir("faults_lost");
  // The second (last) submission of this job: the in-scatter set-up ran, the render is lost.
  const RunResult r = runWithFault(dir, "device_lost@2", "lost");
  EXPECT_EQ(r.exitCode, 4) << r.log;
  EXPECT_NE(r.log.find("Vulkan device lost on"), std::string::npos) << r.log;
  EXPECT_NE(r.log.find("retry on another device"), std::string::npos) << r.log;
  EXPECT_FALSE(fs::exists(dir / "out/lost")) << "a failed job must publish nothing";
  for (const auto& e : fs::directory_iterator(dir / "out"))
    ADD_FAILURE() << "left behind: " << e.path();  // no staging directory either
}

TEST(DeviceFaults, OutOfDeviceMemoryExitsFourNamingTheBuffer) {
  ScratchDir dir("faults_oom");
  const RunResult r = runWithFault(dir, "out_of_device_memory@2", "oom");
  EXPECT_EQ(r.exitCode, 4) << r.log;
  EXPECT_NE(r.log.find("out of device memory allocating"), std::string::npos) << r.log;
  EXPECT_NE(r.log.find(" for '"), std::string::npos) << "names the buffer: " << r.log;
  EXPECT_FALSE(fs::exists(dir / "out/oom"));
}

TEST(DeviceFaults, MissingFloatAtomicsMeansNoUsableDevice) {
  ScratchDir dir("faults_atomics");
  const RunResult r = runWithFault(dir, "no_float_atomics", "atomics");
  EXPECT_EQ(r.exitCode, 4) << r.log;
  EXPECT_NE(r.log.find("shaderBufferFloat32AtomicAdd not supported"), std::string::npos) << r.log;
  EXPECT_NE(r.log.find("no usable"), std::string::npos) << r.log;
}

TEST(DeviceFaults, MalformedInjectionIsASettingError) {
  ScratchDir dir("faults_bad_env");
  const RunResult r = runWithFault(dir, "gpu_on_fire@1", "bad_env");
  EXPECT_EQ(r.exitCode, 2) << r.log;
  EXPECT_NE(r.log.find("VOLSTYLE_INJECT_FAULT: unknown fault 'gpu_on_fire'"), std::string::npos) << r.log;
}

// A worker that loses its device in the first job requeues it (exit 4 in the
// ticket's history), stays alive, and finishes both jobs.
TEST(DeviceFaults, ServeSurvivesDeviceLossAndRetries) {
  ScratchDir dir("faults_serve_lost");
  const fs::path spool = dir / "spool";
  ASSERT_TRUE(submitTinyJobs(dir, spool, {"first", "second"}));
  const fs::path log = dir / "serve.log";
  const int rc = runShell("env VOLSTYLE_INJECT_FAULT=device_lost@1 " + kCli + " serve --spool " + spool.string() +
                          " --once --poll 0.1 --max-attempts 3 --retry-backoff 0.2 >" + log.string() + " 2>&1");
  const std::string text = readFile(log);
  EXPECT_EQ(rc, 0) << text;
  EXPECT_TRUE(ticketsIn(spool / "failed").empty()) << text;
  const auto done = ticketsIn(spool / "done");
  ASSERT_EQ(done.size(), 2u) << text;
  int retried = 0;
  for (const auto& t : done) {
    const json m = json::parse(readFile(t / "result.json"));
    EXPECT_EQ(m["status"], "done");
    for (const auto& h : m.value("history", json::array())) {
      if (h.value("exit_code", -1) != 4) continue;
      ++retried;
      EXPECT_NE(h.dump().find("Vulkan device lost"), std::string::npos) << h.dump();
    }
  }
  EXPECT_EQ(retried, 1) << "exactly one attempt met the injected device loss\n" << text;
  EXPECT_TRUE(fs::exists(dir / "out/first/result.json"));
  EXPECT_TRUE(fs::exists(dir / "out/second/result.json"));
}

// Out of device memory on every attempt: the ticket fails after --max-attempts
// with exit 4 and the reason; the worker goes on to the next job.
// The spool after two tickets of which one failed: exactly one in failed/,
// one in done/; `failedResult` is the failed one's result.json.
namespace {
void oneFailedOneDone(const fs::path& spool, const std::string& log, json& failedResult) {
  const auto failed = ticketsIn(spool / "failed");
  const auto done = ticketsIn(spool / "done");
  ASSERT_EQ(failed.size(), 1u) << log;
  ASSERT_EQ(done.size(), 1u) << log;
  failedResult = json::parse(readFile(failed[0] / "result.json"));
}
}  // namespace

TEST(DeviceFaults, ServeFailsATicketThatRunsOutOfMemoryOnEveryAttempt) {
  ScratchDir dir("faults_serve_oom");
  const fs::path spool = dir / "spool";
  ASSERT_TRUE(submitTinyJobs(dir, spool, {"hungry", "modest"}));
  // The first allocation of the worker fails; with --max-attempts 1 the ticket
  // claimed first fails at once (exit 4 recorded) and the other one runs.
  const fs::path log = dir / "serve.log";
  const int rc = runShell("env VOLSTYLE_INJECT_FAULT=out_of_device_memory@1 " + kCli + " serve --spool " +
                          spool.string() + " --once --poll 0.1 --max-attempts 1 --retry-backoff 0 >" + log.string() + " 2>&1");
  const std::string text = readFile(log);
  EXPECT_EQ(rc, 0) << text;
  json m;
  ASSERT_NO_FATAL_FAILURE(oneFailedOneDone(spool, text, m));
  EXPECT_EQ(m["status"], "failed");
  EXPECT_EQ(m["exit_code"], 4);
  EXPECT_NE(m.value("message", "").find("out of device memory"), std::string::npos) << m.dump(2);
}

// A ticket that kills its worker (SIGSEGV mid-job, as a driver or parser crash
// would) fails after that one death, naming the signal; the next worker does
// not run it again and goes on to the next ticket.
TEST(DeviceFaults, ATicketThatKillsItsWorkerFailsNamingTheSignalAndIsNotRetried) {
  ScratchDir dir("faults_serve_crash");
  const fs::path spool = dir / "spool";
  ASSERT_TRUE(submitTinyJobs(dir, spool, {"poison", "healthy"}));
  // The first worker dies on its first queue submission (the ticket claimed first).
  const fs::path log1 = dir / "serve1.log";
  const int rc1 = runShell("env VOLSTYLE_INJECT_FAULT=crash@1 " + kCli + " serve --spool " + spool.string() +
                           " --once --poll 0.1 --max-attempts 3 --retry-backoff 0.2 >" + log1.string() + " 2>&1");
  EXPECT_NE(rc1, 0) << "the injected crash must kill the first worker\n" << readFile(log1);
  ASSERT_EQ(ticketsIn(spool / "cur").size(), 1u) << "the crashed claim stays claimed\n" << readFile(log1);
  EXPECT_TRUE(fs::exists(ticketsIn(spool / "cur")[0] / "crashed")) << "the dying worker leaves its crash note";
  // A healthy worker on the same host recovers it at once (the owner's pid is gone).
  const fs::path log2 = dir / "serve2.log";
  const int rc2 = runShell(kCli + " serve --spool " + spool.string() + " --once --poll 0.1 --max-attempts 3 --retry-backoff 0.2 >" +
                           log2.string() + " 2>&1");
  const std::string text = readFile(log2);
  EXPECT_EQ(rc2, 0) << text;
  json m;
  ASSERT_NO_FATAL_FAILURE(oneFailedOneDone(spool, text, m));
  EXPECT_EQ(m["status"], "failed");
  EXPECT_EQ(m["exit_code"], 1);
  const std::string message = m.value("message", "");
  EXPECT_NE(message.find("killed its worker"), std::string::npos) << message;
  EXPECT_NE(message.find("signal 11 (SIGSEGV)"), std::string::npos) << message;
  EXPECT_NE(message.find("not retried"), std::string::npos) << message;
  EXPECT_EQ(m["attempt"], 1) << "one death, no second attempt: " << m.dump(2);
}
