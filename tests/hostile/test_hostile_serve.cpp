// The hostile corpus through a real `volstyle serve` process (issue 8 item 1):
// every committed bad job (tests/hostile/corpus, expectations in
// tests/hostile/expectations.json) plus the ones generated here (non-UTF-8
// bytes and file names, deep nesting) is dropped into a fresh spool; one
// worker drains it; each ticket must end in the expected place with the
// expected exit code and a message naming the field / file, a valid job
// queued after all of them must complete (the worker kept serving), and
// nothing may appear outside the output root.
// Runtime: ~1-2 min on 2-core lavapipe (tiny volumes; most cases end before
// any device work).
#include "hostile_fixture.hpp"

#include "jobs/service/spool.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <sys/stat.h>
#include <utime.h>

#include <chrono>
#include <fstream>
#include <map>
#include <set>
#include <thread>

namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using namespace volstyle::hostile;

const std::string kCli = VOLSTYLE_CLI;
const fs::path kHostileDir = VOLSTYLE_HOSTILE_DIR;

struct Expectation {
  std::string place;  // done | failed
  int exit = 0;
  std::vector<std::string> contains;
  std::string job;    // ticket job id
};

json readJson(const fs::path& f) {
  std::ifstream in(f);
  return json::parse(in);
}

// Drop a spec file into new/ as a TD would (mv), aged so that the worker adopts it at once.
void dropAged(const fs::path& spool, const std::string& fileName, const std::string& text, int ageSeconds) {
  const fs::path tmp = spool / "tmp" / (".drop-" + std::to_string(std::hash<std::string>{}(fileName)));
  writeText(tmp, text);
  const auto when = std::chrono::system_clock::now() - std::chrono::seconds(ageSeconds);
  const time_t t = std::chrono::system_clock::to_time_t(when);
  struct utimbuf times {t, t};
  ::utime(tmp.c_str(), &times);
  fs::rename(tmp, spool / "new" / fileName);
}

// The one ticket in done/ or failed/ of `job`; "" if none (several: the first).
std::pair<std::string, fs::path> findTicket(const fs::path& spool, const std::string& job, std::set<std::string>& used) {
  for (const char* place : {"done", "failed"})
    for (const auto& e : fs::directory_iterator(spool / place)) {
      const std::string n = e.path().filename().string();
      if (n.rfind(job + "+", 0) == 0 && !used.count(n)) {
        used.insert(n);
        return {place, e.path()};
      }
    }
  return {"", {}};
}

TEST(HostileServe, EveryCaseEndsWithAClearErrorAndTheWorkerKeepsServing) {
  const HostileWorld w = HostileWorld::create("serve");
  volstyle::jobs::Spool spool(w.spool);

  std::map<std::string, Expectation> expect;
  std::map<std::string, std::string> texts;  // drop file name -> text
  {
    const json table = readJson(kHostileDir / "expectations.json");
    for (auto it = table.begin(); it != table.end(); ++it) {
      Expectation e;
      e.place = it.value()["place"];
      e.exit = it.value()["exit"];
      for (const auto& c : it.value()["contains"]) e.contains.push_back(c);
      e.job = sanitizedJobId(it.value().value("job", it.key()));
      expect[it.key()] = e;
      std::ifstream in(kHostileDir / "corpus" / (it.key() + ".json"), std::ios::binary);
      std::stringstream ss;
      ss << in.rdbuf();
      texts[it.key() + ".json"] = ss.str();
    }
  }
  const size_t committed = expect.size();
  // Generated here: what cannot be committed sensibly.
  {
    std::string bad = tinyRenderJob("nonutf8_bytes");
    bad.replace(bad.find("data/cloud.vdb"), 14, "data/\xff\xfe\xc3.vdb");
    texts["nonutf8_bytes.json"] = bad;
    expect["nonutf8_bytes"] = {"failed", 2, {"spec.json", "UTF-8"}, "nonutf8_bytes"};

    texts["caf\xe9_nonutf8_name.json"] = tinyRenderJob("nonutf8_name");
    expect["nonutf8_name"] = {"done", 0, {}, "nonutf8_name"};

    std::string deep = tinyRenderJob("deep_nesting");
    deep.insert(deep.size() - 1, ", \"frame\": " + std::string(100000, '[') + std::string(100000, ']'));
    texts["deep_nesting.json"] = deep;
    expect["deep_nesting"] = {"failed", 2, {"spec.json", "nest"}, "deep_nesting"};
  }
  const std::string sentinel = "zz_valid_after_all";
  const std::string sentinelText = texts.at(sentinel + ".json");
  texts.erase(sentinel + ".json");
  for (const auto& [file, text] : texts) dropAged(w.spool, file, text, 60);

  // A ticket claimed by a live worker elsewhere, writing out/busy: the corpus
  // case dup_inflight names the same directory and must be refused.
  const volstyle::jobs::WorkerId other{volstyle::jobs::WorkerId::forThisProcess()};
  spool.registerWorker(other, std::chrono::hours(1));
  const std::string busyTicket = "busy_job+20240101T000000000Z-00000000";
  const fs::path busyClaim = w.spool / "cur" / (busyTicket + "~a1~" + other.str());
  fs::create_directories(busyClaim);
  writeText(busyClaim / "spec.json", json{{"job_id", "busy_job"}, {"outputs", {{"directory", (w.out / "busy").string()}}}}.dump());

  // Published outputs (as a finished job leaves them): the corpus's nest_*
  // cases ask for directories inside and around them.
  for (const fs::path& published : {w.out / "published", w.out / "around", w.out / "around" / "inner"}) {
    fs::create_directories(published);
    writeText(published / "result.json", "{}\n");
  }
  const auto outsideBefore = HostileWorld::listTree(w.outside);
  const size_t tickets = texts.size() + 1;
  const fs::path log = w.root / "serve.log";
  // The sentinel is dropped fresh while the worker runs: adopted after the
  // 2 s minimum age, so it is claimed after every corpus ticket.
  std::thread late([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    dropAged(w.spool, sentinel + ".json", sentinelText, 0);
  });
  const auto t0 = std::chrono::steady_clock::now();
  const auto [rc, peakRss] = runShellPeakRss("cd " + w.root.string() + " && timeout 900 " + kCli + " serve --spool " + w.spool.string() +
                          " --base " + w.root.string() + " --input-root " + w.data.string() + " --output-root " +
                          w.out.string() + " --max-host-memory 4G --max-attempts 1 --poll 0.05 --lease 30 --max-jobs " +
                          std::to_string(tickets) + " > " + log.string() + " 2>&1");
  late.join();
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  fs::remove_all(busyClaim);
  spool.unregisterWorker(other);
  EXPECT_EQ(rc, 0) << "serve did not exit cleanly; see " << log;

  // Every outcome.
  expect[sentinel].job = sentinel;
  std::set<std::string> used;
  std::map<int, int> byExit;
  int matched = 0;
  for (const auto& [name, e] : expect) {
    const auto [place, dir] = findTicket(w.spool, e.job, used);
    if (place.empty()) {
      ADD_FAILURE() << name << ": no ticket in done/ or failed/";
      continue;
    }
    const json r = readJson(dir / "result.json");
    const std::string message = r.value("message", "");
    const int code = r.value("exit_code", -1);
    ++byExit[code];
    bool ok = place == e.place && code == e.exit;
    EXPECT_EQ(place, e.place) << name << ": " << message;
    EXPECT_EQ(code, e.exit) << name << ": " << message;
    for (const auto& c : e.contains) {
      const bool has = message.find(c) != std::string::npos;
      ok = ok && has;
      EXPECT_TRUE(has) << name << ": message lacks \"" << c << "\": " << message;
    }
    if (e.place == "done") {
      const fs::path outDir = r.value("output_directory", "");
      EXPECT_TRUE(fs::exists(outDir / "result.json")) << name;
    }
    matched += ok;
    std::printf("  %-34s %-6s exit %d  %.150s\n", name.c_str(), place.c_str(), code, message.c_str());
  }
  std::printf("hostile corpus: %zu committed + %zu generated cases + 1 valid sentinel; %d as expected; exit codes:",
              committed - 1, expect.size() - committed, matched);
  for (const auto& [code, n] : byExit) std::printf(" %d x%d", code, n);
  std::printf("; serve ran %.1f s, peak RSS of any process %.0f MiB (--max-host-memory 4G)\n", seconds,
              peakRss / 1048576.0);
  EXPECT_LT(peakRss, 4L << 30) << "a reader or the worker went over the memory limit";

  // The worker kept serving: the sentinel, queued last, is done.
  EXPECT_TRUE(fs::exists(w.out / sentinel / "result.json"));
  // Duplicate job ids: both tickets done, one output directory, published whole by the one that finished last.
  {
    std::vector<json> dups;
    for (const auto& e : fs::directory_iterator(w.spool / "done"))
      if (e.path().filename().string().rfind("dup_job+", 0) == 0) dups.push_back(readJson(e.path() / "result.json"));
    ASSERT_EQ(dups.size(), 2u);
    const json published = readJson(w.out / "dup_job" / "result.json");
    const json& last = dups[0]["timings"]["finished_at"].get<std::string>() > dups[1]["timings"]["finished_at"].get<std::string>()
                           ? dups[0] : dups[1];
    EXPECT_EQ(published["ticket"], last["ticket"]);
  }
  // Nothing lost: the outputs published before serve are all still there.
  for (const fs::path& published : {w.out / "published", w.out / "around", w.out / "around" / "inner"})
    EXPECT_TRUE(fs::exists(published / "result.json")) << published;
  EXPECT_FALSE(fs::exists(w.out / "published" / "keepme"));
  // Nothing escaped: outside/ unchanged, no output outside out/, nothing written into the spool's new/.
  EXPECT_EQ(HostileWorld::listTree(w.outside), outsideBefore);
  EXPECT_FALSE(fs::exists("/tmp/volstyle_hostile_evil_output"));
  EXPECT_FALSE(fs::exists(w.spool / "new" / "evil"));
  EXPECT_TRUE(fs::is_empty(w.spool / "new")) << "tickets left queued";
  EXPECT_TRUE(fs::is_empty(w.spool / "cur")) << "tickets left claimed";
  for (const auto& p : HostileWorld::listTree(w.out))
    EXPECT_EQ(p.find(".partial~"), std::string::npos) << "staging directory left: " << p;
  EXPECT_FALSE(fs::exists(w.out / "busy")) << "the refused duplicate created its output directory";
}

}  // namespace
