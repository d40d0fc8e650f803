// Spool protocol unit tests: submit, claim, heartbeat, recovery of stale
// claims, attempts, publication, adoption of dropped files, status.

#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <thread>

#include <fmt/format.h>

#include "jobs/service/durable_fs.hpp"
#include "jobs/service/result.hpp"
#include "jobs/service/crash_note.hpp"
#include "jobs/service/spool.hpp"
#include "test_helpers.hpp"

namespace fs = std::filesystem;
using nlohmann::json;
using namespace volstyle::jobs;
using namespace std::chrono_literals;
using volstyle::jobs::test::readJsonFile;
using volstyle::jobs::test::TempDir;

namespace {

std::vector<std::string> names(const fs::path& dir) {
  std::vector<std::string> out;
  for (const auto& e : fs::directory_iterator(dir))
    if (e.path().filename().string()[0] != '.') out.push_back(e.path().filename().string());
  std::sort(out.begin(), out.end());
  return out;
}

std::vector<std::string> hidden(const fs::path& dir) {
  std::vector<std::string> out;
  if (!fs::exists(dir)) return out;
  for (const auto& e : fs::directory_iterator(dir))
    if (e.path().filename().string()[0] == '.') out.push_back(e.path().filename().string());
  return out;
}

// A worker on this host whose process is certainly dead (forked, exited, reaped).
WorkerId deadLocalWorker() {
  const pid_t child = ::fork();
  if (child == 0) ::_exit(0);
  ::waitpid(child, nullptr, 0);
  return WorkerId{volstyle::jobs::durable::hostName(), child, "dead"};
}

WorkerId fakeWorker(const std::string& host, long pid) { return WorkerId{host, pid, "f00d"}; }

json doneManifest(const Claim& c) {
  ManifestInfo info;
  info.jobId = c.jobId();
  info.done = true;
  info.exitCode = 0;
  info.startedAt = info.finishedAt = std::chrono::system_clock::now();
  info.outputDirectory = c.outputDir();
  info.outputs = listOutputs(c.stagingDir());
  info.spec = c.spec();
  return makeResultManifest(info);
}

json failedManifest(const Claim& c, int code, const std::string& msg) {
  ManifestInfo info;
  info.jobId = c.jobId();
  info.exitCode = code;
  info.message = msg;
  info.startedAt = info.finishedAt = std::chrono::system_clock::now();
  info.spec = c.spec();
  return makeResultManifest(info);
}

class SpoolTest : public ::testing::Test {
 protected:
  void SetUp() override { volstyle::jobs::test::makeInputFixture(tmp.path()); }
  json job(const std::string& id) { return volstyle::jobs::test::renderJob(id, tmp.path(), tmp / ("out/" + id)); }
  TempDir tmp{"volstyle_spool"};
  fs::path root() const { return tmp / "spool"; }
};

}  // namespace

TEST(SpoolNames, RoundTrip) {
  const WorkerId w{"node12.farm.example", 4312, "9fa3c1"};
  EXPECT_EQ(w.str(), "node12.farm.example@4312.9fa3c1");
  EXPECT_EQ(WorkerId::parse(w.str()), w);
  EXPECT_FALSE(WorkerId::parse("nohost"));
  EXPECT_FALSE(WorkerId::parse("host@pid.x"));
  EntryName e{"cloud.v2_a-b+20241212T190103123Z-3f9a1c2e", 2, w, WorkerId{"other", 7, "aa"}};
  const auto back = EntryName::parse(e.str());
  ASSERT_TRUE(back);
  EXPECT_EQ(back->ticket, e.ticket);
  EXPECT_EQ(back->attempts, 2);
  EXPECT_EQ(back->owner, w);
  EXPECT_EQ(back->recoverer, (WorkerId{"other", 7, "aa"}));
  EXPECT_EQ(back->jobId(), "cloud.v2_a-b");
  EXPECT_EQ(back->claimName(), "cloud.v2_a-b+20241212T190103123Z-3f9a1c2e~a2~" + w.str());
  EXPECT_FALSE(EntryName::parse("no_plus~a0"));
  EXPECT_FALSE(EntryName::parse("a+b~x0"));
  EXPECT_FALSE(EntryName::parse("a+b"));
}

TEST_F(SpoolTest, SubmitClaimPublish) {
  Spool spool(root());
  for (const char* d : {"tmp", "new", "cur", "done", "failed", "hb"}) EXPECT_TRUE(fs::is_directory(root() / d)) << d;
  const std::string ticket = spool.submit(job("shot010"), "shot010");
  EXPECT_EQ(ticket.rfind("shot010+", 0), 0u);
  EXPECT_EQ(names(root() / "new"), std::vector<std::string>{ticket + "~a0"});
  EXPECT_TRUE(names(root() / "tmp").empty());
  EXPECT_EQ(readJsonFile(root() / "new" / (ticket + "~a0") / "spec.json")["job_id"], "shot010");
  EXPECT_FALSE(spool.idle());

  const WorkerId me = WorkerId::forThisProcess();
  spool.registerWorker(me, 60s);
  auto claim = spool.claimNext(me);
  ASSERT_TRUE(claim);
  EXPECT_FALSE(spool.claimNext(me));  // queue empty now
  EXPECT_EQ(claim->ticket(), ticket);
  EXPECT_EQ(claim->attempt(), 1);
  EXPECT_EQ(names(root() / "cur"), std::vector<std::string>{ticket + "~a1~" + me.str()});
  EXPECT_TRUE(names(root() / "new").empty());
  EXPECT_TRUE(claim->specError().empty());
  EXPECT_EQ(claim->outputDir(), tmp / "out/shot010");
  ASSERT_FALSE(claim->stagingDir().empty());
  EXPECT_TRUE(fs::is_directory(claim->stagingDir()));
  EXPECT_EQ(claim->stagingDir().parent_path(), tmp / "out");
  EXPECT_TRUE(claim->submittedAt().has_value());
  EXPECT_TRUE(claim->stillOwned());

  volstyle::jobs::test::writeText(claim->stagingDir() / "renders/novel_000.exr", "pixels");
  EXPECT_FALSE(fs::exists(claim->outputDir()));  // nothing visible before publication
  const json manifest = doneManifest(*claim);
  ASSERT_EQ(claim->publishDone(manifest), Claim::Result::Ok);

  EXPECT_TRUE(names(root() / "cur").empty());
  EXPECT_EQ(names(root() / "done"), std::vector<std::string>{ticket});
  EXPECT_FALSE(fs::exists(claim->stagingDir()));
  EXPECT_TRUE(hidden(tmp / "out").empty());
  const json published = readJsonFile(claim->outputDir() / "result.json");
  EXPECT_EQ(published["claim"], claim->entry().claimName());
  EXPECT_EQ(published["ticket"], ticket);
  EXPECT_EQ(published["outputs"][0]["path"], "renders/novel_000.exr");
  EXPECT_EQ(published["outputs"][0]["bytes"], 6);
  EXPECT_TRUE(validateResultManifest(published).empty());
  EXPECT_EQ(readJsonFile(root() / "done" / ticket / "result.json"), published);
  EXPECT_TRUE(spool.idle());
  spool.unregisterWorker(me);
  EXPECT_TRUE(names(root() / "hb").empty());
}

TEST_F(SpoolTest, PublishReplacesAnEarlierResult) {
  Spool spool(root());
  const WorkerId me = WorkerId::forThisProcess();
  spool.registerWorker(me, 60s);
  for (int run = 0; run < 2; ++run) {
    spool.submit(job("rerun"), "rerun");
    auto claim = spool.claimNext(me);
    ASSERT_TRUE(claim);
    volstyle::jobs::test::writeText(claim->stagingDir() / fmt::format("run{}.txt", run), "x");
    ASSERT_EQ(claim->publishDone(doneManifest(*claim)), Claim::Result::Ok);
  }
  EXPECT_EQ(names(tmp / "out/rerun"), (std::vector<std::string>{"result.json", "run1.txt"}));
  EXPECT_TRUE(hidden(tmp / "out").empty()) << "no staging or replaced directories left";
  EXPECT_EQ(names(root() / "done").size(), 2u);
}

TEST_F(SpoolTest, FailAndAttempts) {
  Spool spool(root());
  const WorkerId me = WorkerId::forThisProcess();
  spool.registerWorker(me, 60s);
  const std::string bad = spool.submit(job("bad"), "bad");
  auto c = spool.claimNext(me);
  ASSERT_TRUE(c);
  EXPECT_EQ(c->finishFailed(failedManifest(*c, 2, "invalid spec")), Claim::Result::Ok);
  EXPECT_EQ(names(root() / "failed"), std::vector<std::string>{bad});
  const json r = readJsonFile(root() / "failed" / bad / "result.json");
  EXPECT_EQ(r["status"], "failed");
  EXPECT_EQ(r["exit_code"], 2);
  EXPECT_EQ(r["exit_name"], "invalid_spec");
  EXPECT_TRUE(validateResultManifest(r).empty());
  EXPECT_FALSE(fs::exists(c->stagingDir()));

  // Retryable failures: counted attempts up to maxAttempts, then failed/.
  const std::string flaky = spool.submit(job("flaky"), "flaky");
  for (int attempt = 1; attempt <= 3; ++attempt) {
    auto claim = spool.claimNext(me);
    ASSERT_TRUE(claim);
    EXPECT_EQ(claim->attempt(), attempt);
    const json entry{{"attempt", attempt}, {"outcome", "retry"}, {"message", "device lost"}};
    const auto res = claim->requeue(true, 3, failedManifest(*claim, 4, "gave up"), entry);
    if (attempt < 3) {
      EXPECT_EQ(res, Claim::RequeueResult::Requeued);
      EXPECT_EQ(names(root() / "new"), std::vector<std::string>{fmt::format("{}~a{}", flaky, attempt)});
    } else {
      EXPECT_EQ(res, Claim::RequeueResult::Failed);
    }
  }
  const json h = readJsonFile(root() / "failed" / flaky / "history.json");
  EXPECT_EQ(h.size(), 3u);
  EXPECT_EQ(readJsonFile(root() / "failed" / flaky / "result.json")["exit_code"], 4);

  // An abandoned attempt (worker stopped) does not count.
  const std::string stopped = spool.submit(job("stopped"), "stopped");
  auto s = spool.claimNext(me);
  ASSERT_TRUE(s);
  EXPECT_EQ(s->requeue(false, 1, json::object(), json{{"outcome", "abandoned"}}), Claim::RequeueResult::Requeued);
  EXPECT_EQ(names(root() / "new"), std::vector<std::string>{stopped + "~a0"});
  auto again = spool.claimNext(me);
  ASSERT_TRUE(again);
  EXPECT_EQ(again->attempt(), 1);
  EXPECT_EQ(again->history().size(), 1u);
}

TEST_F(SpoolTest, HeartbeatKeepsAClaimAlive) {
  Spool spool(root());
  const WorkerId owner = fakeWorker("otherhost", 11);
  const WorkerId me = WorkerId::forThisProcess();
  spool.registerWorker(owner, 150ms);
  spool.submit(job("alive"), "alive");
  auto claim = spool.claimNext(owner);
  ASSERT_TRUE(claim);
  Spool::RecoveryOptions ro;
  ro.lease = 150ms;
  for (int i = 0; i < 10; ++i) {
    std::this_thread::sleep_for(40ms);
    ASSERT_TRUE(spool.heartbeat(owner));
    EXPECT_TRUE(spool.recoverStale(me, ro).empty());
  }
  EXPECT_TRUE(claim->stillOwned());
  const SpoolStatus st = spool.status(150ms);
  ASSERT_EQ(st.running.size(), 1u);
  EXPECT_EQ(st.running[0].owner, owner);
  EXPECT_FALSE(st.running[0].stale);
  EXPECT_NE(st.format().find("on otherhost pid 11"), std::string::npos) << st.format();
}

TEST_F(SpoolTest, StaleClaimIsRequeuedAndOwnerCannotPublish) {
  Spool spool(root());
  const WorkerId owner = fakeWorker("otherhost", 12);
  const WorkerId me = WorkerId::forThisProcess();
  // Leases long enough that "not stale yet" holds on a loaded machine.
  spool.registerWorker(owner, 2s);
  const std::string ticket = spool.submit(job("stale"), "stale");
  auto claim = spool.claimNext(owner);
  ASSERT_TRUE(claim);
  volstyle::jobs::test::writeText(claim->stagingDir() / "partial.txt", "half");

  Spool::RecoveryOptions ro;
  ro.lease = 2s;
  EXPECT_TRUE(spool.recoverStale(me, ro).empty()) << "not stale yet";
  std::this_thread::sleep_for(2500ms);
  EXPECT_TRUE(spool.status(2s).running.at(0).stale);
  const auto events = spool.recoverStale(me, ro);
  ASSERT_EQ(events.size(), 1u);
  EXPECT_EQ(events[0].kind, SpoolEvent::Kind::Requeued);
  EXPECT_EQ(names(root() / "new"), std::vector<std::string>{ticket + "~a1"});
  EXPECT_TRUE(names(root() / "cur").empty());
  EXPECT_FALSE(fs::exists(claim->stagingDir())) << "the owner's staging directory is revoked";
  EXPECT_TRUE(hidden(tmp / "out").empty());

  // The owner wakes up (it was only stalled) and tries to finish: refused.
  EXPECT_FALSE(claim->stillOwned());
  EXPECT_EQ(claim->publishDone(doneManifest(*claim)), Claim::Result::LostClaim);
  EXPECT_FALSE(fs::exists(claim->outputDir()));
  EXPECT_EQ(claim->finishFailed(failedManifest(*claim, 1, "x")), Claim::Result::LostClaim);
  EXPECT_EQ(claim->requeue(true, 3, json::object(), json::object()), Claim::RequeueResult::LostClaim);
  EXPECT_TRUE(names(root() / "failed").empty());

  // The next attempt runs and publishes; its history records the lost one.
  auto next = spool.claimNext(me);
  ASSERT_TRUE(next);
  EXPECT_EQ(next->attempt(), 2);
  ASSERT_EQ(next->history().size(), 1u);
  EXPECT_EQ(next->history()[0]["outcome"], "lease_expired");
  ASSERT_EQ(next->publishDone(doneManifest(*next)), Claim::Result::Ok);
  EXPECT_EQ(names(root() / "done"), std::vector<std::string>{ticket});
}

TEST_F(SpoolTest, StaleClaimThatHadPublishedIsCompleted) {
  Spool spool(root());
  const WorkerId owner = fakeWorker("otherhost", 13);
  const WorkerId me = WorkerId::forThisProcess();
  spool.registerWorker(owner, 100ms);
  const std::string ticket = spool.submit(job("published"), "published");
  auto claim = spool.claimNext(owner);
  ASSERT_TRUE(claim);
  volstyle::jobs::test::writeText(claim->stagingDir() / "out.txt", "complete");
  // The owner published (the rename) and died before moving the ticket to done/.
  json manifest = doneManifest(*claim);
  manifest["claim"] = claim->entry().claimName();
  ASSERT_EQ(publishStagedDirectory(claim->stagingDir(), claim->outputDir(), manifest, "t"), PublishResult::Published);
  std::this_thread::sleep_for(250ms);
  Spool::RecoveryOptions ro;
  ro.lease = 100ms;
  const auto events = spool.recoverStale(me, ro);
  ASSERT_EQ(events.size(), 1u);
  EXPECT_EQ(events[0].kind, SpoolEvent::Kind::Completed);
  EXPECT_EQ(names(root() / "done"), std::vector<std::string>{ticket});
  EXPECT_TRUE(names(root() / "new").empty()) << "not executed a second time";
  EXPECT_EQ(volstyle::jobs::test::readText(claim->outputDir() / "out.txt"), "complete");
}

TEST_F(SpoolTest, StaleClaimOutOfAttemptsFails) {
  Spool spool(root());
  const WorkerId owner = fakeWorker("otherhost", 14);
  const WorkerId me = WorkerId::forThisProcess();
  spool.registerWorker(owner, 50ms);
  const std::string ticket = spool.submit(job("crashy"), "crashy");
  ASSERT_TRUE(spool.claimNext(owner));
  std::this_thread::sleep_for(150ms);
  Spool::RecoveryOptions ro;
  ro.lease = 50ms;
  ro.maxAttempts = 1;
  const auto events = spool.recoverStale(me, ro);
  ASSERT_EQ(events.size(), 1u);
  EXPECT_EQ(events[0].kind, SpoolEvent::Kind::Failed);
  const json r = readJsonFile(root() / "failed" / ticket / "result.json");
  EXPECT_NE(r["message"].get<std::string>().find("lease expired on attempt 1"), std::string::npos);
  EXPECT_TRUE(validateResultManifest(r).empty());
}

TEST_F(SpoolTest, ConcurrentRecoverersRecoverOnce) {
  Spool spool(root());
  const WorkerId owner = fakeWorker("otherhost", 15);
  spool.registerWorker(owner, 50ms);
  for (int i = 0; i < 6; ++i) spool.submit(job(fmt::format("j{}", i)), fmt::format("j{}", i));
  for (int i = 0; i < 6; ++i) ASSERT_TRUE(spool.claimNext(owner));
  std::this_thread::sleep_for(150ms);
  std::atomic<int> total{0};
  std::vector<std::thread> threads;
  for (int t = 0; t < 4; ++t)
    threads.emplace_back([&, t] {
      Spool s(root());
      Spool::RecoveryOptions ro;
      ro.lease = 50ms;
      total += static_cast<int>(s.recoverStale(WorkerId{"recoverer", 100 + t, "ab"}, ro).size());
    });
  for (auto& th : threads) th.join();
  EXPECT_EQ(total.load(), 6);
  EXPECT_EQ(names(root() / "new").size(), 6u);
  EXPECT_TRUE(names(root() / "cur").empty());
}

TEST_F(SpoolTest, DeadLocalOwnerIsRecoveredWithoutWaitingForTheLease) {
  Spool spool(root());
  const WorkerId dead = deadLocalWorker();
  spool.registerWorker(dead, 3600s);
  spool.submit(job("orphan"), "orphan");
  ASSERT_TRUE(spool.claimNext(dead));
  Spool::RecoveryOptions ro;
  ro.lease = 3600s;
  ro.sameHostLiveness = false;
  EXPECT_TRUE(spool.recoverStale(WorkerId::forThisProcess(), ro).empty());
  ro.sameHostLiveness = true;
  EXPECT_EQ(spool.recoverStale(WorkerId::forThisProcess(), ro).size(), 1u);
}

TEST_F(SpoolTest, DroppedFilesAreAdopted) {
  Spool spool(root());
  const WorkerId me = WorkerId::forThisProcess();
  // A TD drops a spec with relative paths straight into new/ ...
  json raw = json::parse(volstyle::jobs::test::readText(fs::path(VOLSTYLE_JOBS_CORPUS_DIR) / "valid_render_novel_only.json"));
  volstyle::jobs::test::writeText(root() / "new/turntable.json", raw.dump());
  volstyle::jobs::test::writeText(root() / "new/garbage.json", "{ not json");
  // ... too young to be touched (it may still be being copied).
  const auto resolve = [&](const json& r) {
    json out = r;
    out["volume"]["file"] = (tmp / r["volume"]["file"].get<std::string>()).string();
    return out;
  };
  EXPECT_TRUE(spool.adoptDropped(me, resolve, 10s).empty());
  EXPECT_EQ(spool.status(60s).queued.size(), 2u);
  EXPECT_TRUE(spool.status(60s).queued[0].dropped);
  const auto events = spool.adoptDropped(me, resolve, 0ms);
  ASSERT_EQ(events.size(), 2u);
  const auto queued = names(root() / "new");
  ASSERT_EQ(queued.size(), 2u);
  for (const auto& n : queued) EXPECT_TRUE(EntryName::parse(n)) << n;
  EXPECT_TRUE(names(root() / "tmp").empty());
  spool.registerWorker(me, 60s);
  int parsedOk = 0, broken = 0;
  while (auto c = spool.claimNext(me)) {
    if (c->specError().empty()) {
      ++parsedOk;
      EXPECT_EQ(c->jobId(), "turntable");
      EXPECT_EQ(c->spec()["volume"]["file"], (tmp / "cloud.vdb").string());
    } else {
      ++broken;
      EXPECT_NE(c->specError().find("invalid JSON"), std::string::npos);
    }
    c->finishFailed(failedManifest(*c, 2, "test"));
  }
  EXPECT_EQ(parsedOk, 1);
  EXPECT_EQ(broken, 1);
}

TEST_F(SpoolTest, RequeuedTicketsWaitTheirBackoff) {
  Spool spool(root());
  const WorkerId me = WorkerId::forThisProcess();
  spool.registerWorker(me, 60s);
  const std::string flaky = spool.submit(job("flaky"), "flaky");
  auto first = spool.claimNext(me, 1h);
  ASSERT_TRUE(first) << "a ticket never attempted is claimed at once";
  ASSERT_EQ(first->requeue(true, 3, json::object(), json{{"attempt", 1}, {"outcome", "retry"}}),
            Claim::RequeueResult::Requeued);
  EXPECT_FALSE(spool.claimNext(me, 1h)) << "requeued a moment ago: still backing off";
  EXPECT_FALSE(spool.idle()) << "a backing-off ticket keeps --once serving";
  auto second = spool.claimNext(me, 0ms);
  ASSERT_TRUE(second) << "no backoff: at once";
  EXPECT_EQ(second->attempt(), 2);
  ASSERT_EQ(second->requeue(true, 3, json::object(), json{{"attempt", 2}, {"outcome", "retry"}}),
            Claim::RequeueResult::Requeued);
  // Attempt 2 waits twice the base: 50 ms base -> 100 ms.
  std::this_thread::sleep_for(60ms);
  EXPECT_FALSE(spool.claimNext(me, 50ms)) << "the wait doubles per attempt";
  std::this_thread::sleep_for(200ms);
  EXPECT_TRUE(spool.claimNext(me, 50ms));
}

TEST_F(SpoolTest, AClaimWithACrashNoteFailsAtOnceNamingTheSignal) {
  Spool spool(root());
  const WorkerId dead = deadLocalWorker();
  spool.registerWorker(dead, 3600s);
  const std::string poison = spool.submit(job("poison"), "poison");
  auto c = spool.claimNext(dead);
  ASSERT_TRUE(c);
  // What the dying worker's signal handler writes (jobs/service/crash_note.cpp).
  volstyle::jobs::test::writeText(c->path() / volstyle::jobs::kCrashNoteFile, "signal 11 (SIGSEGV)\n");
  Spool::RecoveryOptions ro;
  ro.lease = 3600s;
  ro.maxAttempts = 5;  // attempts left: a plain lease expiry would requeue it
  const auto events = spool.recoverStale(WorkerId::forThisProcess(), ro);
  ASSERT_EQ(events.size(), 1u);
  EXPECT_EQ(events[0].kind, SpoolEvent::Kind::Failed);
  const json r = readJsonFile(root() / "failed" / poison / "result.json");
  EXPECT_EQ(r["exit_code"], 1);
  EXPECT_NE(r["message"].get<std::string>().find("killed its worker"), std::string::npos) << r.dump(2);
  EXPECT_NE(r["message"].get<std::string>().find("signal 11 (SIGSEGV)"), std::string::npos) << r.dump(2);
  const json h = readJsonFile(root() / "failed" / poison / "history.json");
  EXPECT_EQ(h.back()["outcome"], "worker_crashed");
}

TEST_F(SpoolTest, ADroppedSpecWithDuplicateKeysIsRefusedOnClaim) {
  Spool spool(root());
  const WorkerId me = WorkerId::forThisProcess();
  volstyle::jobs::test::writeText(root() / "new/dup.json",
                                  R"({"schema_version": "1.0", "job_id": "dup", "task": "render", "task": "stylize"})");
  const auto resolve = [](const json& r) { return r; };
  ASSERT_EQ(spool.adoptDropped(me, resolve, 0ms).size(), 1u);
  spool.registerWorker(me, 60s);
  auto c = spool.claimNext(me);
  ASSERT_TRUE(c);
  EXPECT_NE(c->specError().find("duplicate field /task"), std::string::npos) << c->specError();
  c->finishFailed(failedManifest(*c, 2, c->specError()));
}

TEST_F(SpoolTest, StatusListsEveryState) {
  Spool spool(root());
  const WorkerId me = WorkerId::forThisProcess();
  spool.registerWorker(me, 60s);
  spool.submit(job("a"), "a");
  spool.submit(job("b"), "b");
  spool.submit(job("c"), "c");
  auto c1 = spool.claimNext(me);
  c1->publishDone(doneManifest(*c1));
  auto c2 = spool.claimNext(me);
  c2->finishFailed(failedManifest(*c2, 3, "missing input: cloud.vdb"));
  auto c3 = spool.claimNext(me);  // running
  spool.submit(job("d"), "d");
  const SpoolStatus s = spool.status(60s);
  EXPECT_EQ(s.queued.size(), 1u);
  EXPECT_EQ(s.running.size(), 1u);
  EXPECT_EQ(s.doneTotal, 1u);
  EXPECT_EQ(s.failedTotal, 1u);
  EXPECT_EQ(s.failed[0].exitCode, 3);
  EXPECT_EQ(s.done[0].outputDirectory, (tmp / "out/a").string());
  const json j = s.toJson();
  EXPECT_EQ(j["counts"]["queued"], 1);
  EXPECT_EQ(j["running"][0]["owner"]["pid"], me.pid);
  const std::string text = s.format();
  EXPECT_NE(text.find("1 queued, 1 running, 1 done, 1 failed"), std::string::npos) << text;
  EXPECT_NE(text.find("missing_input"), std::string::npos) << text;
}
