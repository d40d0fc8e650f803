// Unit tests of the Slurm array generation (jobs/farm/slurm.hpp) and of the batch
// script's behaviour, run under bash with a fake `volstyle` and a fake
// `scontrol` (no daemons): exit-code mapping, requeue limit, signal
// forwarding, task lookup. About 5 s.
#include <gtest/gtest.h>

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <fstream>
#include <random>
#include <sstream>
#include <thread>

#include <fmt/format.h>

#include "engine/core/errors.hpp"
#include "jobs/farm/slurm.hpp"
#include "jobs/farm/slurm_submit.hpp"
#include "slurm_cluster.hpp"

namespace fs = std::filesystem;
using namespace volstyle::jobs::slurm;
using volstyle::testing::runCommand;
using namespace std::chrono_literals;

namespace {

fs::path freshDir(const std::string& name) {
  std::random_device rd;
  fs::path d = fs::temp_directory_path() / fmt::format("volstyle_farm_{}_{:08x}", name, rd());
  fs::create_directories(d);
  return d;
}

std::string readText(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

void writeExecutable(const fs::path& p, const std::string& text) {
  std::ofstream(p) << text;
  fs::permissions(p, fs::perms::owner_all);
}

}  // namespace

TEST(SlurmArraySpec, CompressesRangesAndSteps) {
  EXPECT_EQ(arraySpec({1, 2, 3, 4, 5, 6, 7, 8}), "1-8");
  EXPECT_EQ(arraySpec({8, 1, 2, 3, 4, 5, 6, 7}), "1-8");
  std::vector<long> odd;
  for (long f = 1; f <= 99; f += 2) odd.push_back(f);
  EXPECT_EQ(arraySpec(odd), "1-99:2");
  EXPECT_EQ(arraySpec({3, 7, 10, 11, 12}), "3,7,10-12");
  EXPECT_EQ(arraySpec({5}), "5");
  EXPECT_EQ(arraySpec({0, 1}), "0-1");
  EXPECT_EQ(arraySpec({1, 5}), "1,5");
  EXPECT_THROW(arraySpec({}), volstyle::SettingError);
  EXPECT_THROW(arraySpec({-1, 2}), volstyle::SettingError);
}

TEST(SlurmArraySpec, RoundTripsThroughExpansion) {
  std::mt19937 g(3);
  for (int trial = 0; trial < 200; ++trial) {
    std::vector<long> v;
    const int n = 1 + int(g() % 40);
    for (int i = 0; i < n; ++i) v.push_back(long(g() % 120));
    std::sort(v.begin(), v.end());
    v.erase(std::unique(v.begin(), v.end()), v.end());
    const std::string spec = arraySpec(v);
    EXPECT_EQ(expandArraySpec(spec), v) << spec;
  }
  EXPECT_THROW(expandArraySpec("1-"), volstyle::SettingError);
  EXPECT_THROW(expandArraySpec("5-2"), volstyle::SettingError);
  EXPECT_THROW(expandArraySpec("1-9:0"), volstyle::SettingError);
}

TEST(SlurmTasks, FramesAreIndicesWhenSlurmAllowsThem) {
  auto t = tasksForFrames("/s/job.json", {1, 3, 5, 7});
  ASSERT_EQ(t.size(), 4u);
  EXPECT_EQ(t[2].index, 5);
  EXPECT_EQ(t[2].frame, 5);
  std::vector<long> idx;
  for (auto& x : t) idx.push_back(x.index);
  EXPECT_EQ(arraySpec(idx), "1-7:2");
  // VFX frame numbers start at 1001: past MaxArraySize-1, so tasks are 1..N.
  auto big = tasksForFrames("/s/job.json", {1001, 1002, 1003});
  EXPECT_EQ(big[0].index, 1);
  EXPECT_EQ(big[2].index, 3);
  EXPECT_EQ(big[2].frame, 1003);
  EXPECT_THROW(tasksForFrames("/s/job.json", {}), volstyle::SettingError);
  EXPECT_THROW(tasksForFrames("/s/job.json", {1, 1}), volstyle::SettingError);
}

TEST(SlurmTasks, PlanOverSeveralJobsNumbersEveryJobAndFrame) {
  std::vector<PlannedJob> jobs{{"a", {}, {}}, {"b/c", {}, {10, 11}}};
  auto t = planTasks(jobs, "/sub");
  ASSERT_EQ(t.size(), 3u);
  EXPECT_EQ(t[0], (ArrayTask{1, "/sub/jobs/0001_a.json", std::nullopt}));
  EXPECT_EQ(t[1], (ArrayTask{2, "/sub/jobs/0002_b_c.json", 10}));
  EXPECT_EQ(t[2], (ArrayTask{3, "/sub/jobs/0002_b_c.json", 11}));
}

TEST(SlurmTasks, TaskListRoundTrips) {
  std::vector<ArrayTask> t{{1, "/a b/it's.json", std::nullopt}, {7, "/x.json", 7}};
  EXPECT_EQ(parseTaskList(taskListText(t), "tasks.tsv"), t);
  EXPECT_THROW(taskListText({{1, "/a\tb.json", std::nullopt}}), volstyle::SettingError);
  try {
    parseTaskList("1\t/a.json\t\n2 /b.json\n", "tasks.tsv");
    FAIL() << "malformed line accepted";
  } catch (const volstyle::SettingError& e) {
    EXPECT_NE(std::string(e.what()).find("tasks.tsv: line 2"), std::string::npos) << e.what();
  }
}

TEST(SlurmOptions, ValidationNamesTheOption) {
  ArrayOptions o;
  o.volstyle = "/usr/bin/volstyle";
  o.taskList = "/s/tasks.tsv";
  o.logDir = "/s/logs";
  EXPECT_NO_THROW(validate(o));
  auto expectError = [&](ArrayOptions bad, const std::string& needle) {
    try {
      validate(bad);
      ADD_FAILURE() << "accepted; expected an error about " << needle;
    } catch (const volstyle::SettingError& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  };
  auto bad = o;
  bad.timeLimit = "1 hour";
  expectError(bad, "--time");
  bad = o;
  bad.logDir = "logs";
  expectError(bad, "--log-dir");
  bad = o;
  bad.maxRequeues = -1;
  expectError(bad, "--max-requeues");
  bad = o;
  bad.partition = "a b";
  expectError(bad, "--partition");
  bad = o;
  bad.extraDirectives = {"constraint=x"};
  expectError(bad, "--sbatch");
  for (const char* ok : {"30", "30:00", "1:30:00", "2-0", "2-12:00", "2-12:00:00", "UNLIMITED"})
    EXPECT_TRUE(isValidTimeLimit(ok)) << ok;
  for (const char* no : {"", "1:2:3:4", "x", "1-", "-5"}) EXPECT_FALSE(isValidTimeLimit(no)) << no;
}

TEST(SlurmScript, HasTheDirectivesAsked) {
  ArrayOptions o;
  o.jobName = "shot010";
  o.volstyle = "/opt/volstyle/bin/volstyle";
  o.taskList = "/farm/sub/tasks.tsv";
  o.logDir = "/farm/sub/logs";
  o.partition = "cpu";
  o.timeLimit = "1:00:00";
  o.signalLeadSeconds = 90;
  o.maxParallel = 4;
  o.gres = "gpu:1";
  o.extraDirectives = {"--constraint=vulkan"};
  const std::string s = batchScript(tasksForFrames("/farm/sub/jobs/0001_shot010.json", {1, 2, 3, 4, 5, 6, 7, 8}), o);
  for (const char* line :
       {"#!/bin/bash\n", "#SBATCH --job-name=shot010\n", "#SBATCH --array=1-8%4\n",
        "#SBATCH --output=/farm/sub/logs/%x_%A_%a.out\n", "#SBATCH --error=/farm/sub/logs/%x_%A_%a.err\n",
        "#SBATCH --signal=B:USR1@90\n", "#SBATCH --partition=cpu\n", "#SBATCH --time=1:00:00\n",
        "#SBATCH --gres=gpu:1\n", "#SBATCH --constraint=vulkan\n", "#SBATCH --requeue\n",
        "VOLSTYLE='/opt/volstyle/bin/volstyle'\n", "TASKS='/farm/sub/tasks.tsv'\n"})
    EXPECT_NE(s.find(line), std::string::npos) << "missing: " << line;
  o.signalLeadSeconds = 0;
  EXPECT_EQ(batchScript(tasksForJobs({"/a.json"}), o).find("#SBATCH --signal"), std::string::npos);
}

// The generated script, run by bash with SLURM_* set by hand, a fake volstyle
// (records its arguments and signals, exits as told) and a fake scontrol
// (records the requeue).
class ScriptBehaviour : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = freshDir("script");
    fs::create_directories(dir_ / "bin");
    writeExecutable(dir_ / "bin/volstyle", R"SH(#!/bin/bash
printf '%s\n' "$@" > "$FAKE_DIR/args"
n=0
# Like volstyle: the first SIGTERM stops at the next "iteration" (exit 1), a second exits at once (143).
trap 'n=$((n+1)); echo TERM >> "$FAKE_DIR/signals"; if [ $n -ge 2 ]; then exit 143; fi; stop=1' TERM
stop=0
for i in $(seq 1 $((${FAKE_SECONDS:-0} * 20))); do
  [ $stop -eq 1 ] && { sleep 0.1; exit 1; }
  sleep 0.05
done
exit ${FAKE_RC:-0}
)SH");
    writeExecutable(dir_ / "bin/scontrol", "#!/bin/bash\necho \"$@\" >> \"$FAKE_DIR/scontrol\"\nexit 0\n");
    ArrayOptions o;
    o.volstyle = dir_ / "bin/volstyle";
    o.taskList = dir_ / "tasks.tsv";
    o.logDir = dir_ / "logs";
    o.maxRequeues = 2;
    tasks_ = {{1, dir_ / "job one.json", std::nullopt}, {5, dir_ / "frames.json", 5}};
    std::ofstream(o.taskList) << taskListText(tasks_);
    std::ofstream(dir_ / "job.sbatch") << batchScript(tasks_, o);
  }
  void TearDown() override { fs::remove_all(dir_); }

  std::map<std::string, std::string> env(int task, int restarts, int rc, int seconds = 0) const {
    return {{"PATH", (dir_ / "bin").string() + ":/usr/bin:/bin"},
            {"FAKE_DIR", dir_.string()},
            {"FAKE_RC", std::to_string(rc)},
            {"FAKE_SECONDS", std::to_string(seconds)},
            {"SLURM_ARRAY_TASK_ID", std::to_string(task)},
            {"SLURM_ARRAY_JOB_ID", "77"},
            {"SLURM_JOB_ID", "80"},
            {"SLURM_RESTART_COUNT", std::to_string(restarts)}};
  }
  volstyle::testing::CommandResult run(int task, int restarts, int rc) {
    fs::remove(dir_ / "scontrol");
    return runCommand({"/bin/bash", (dir_ / "job.sbatch").string()}, env(task, restarts, rc));
  }
  bool requeued() const { return fs::exists(dir_ / "scontrol"); }

  // Starts the script in the background, sends `sig` to bash once volstyle
  // runs, returns bash's exit status.
  int runAndSignal(int sig, int rc = 0) {
    fs::remove(dir_ / "scontrol");
    fs::remove(dir_ / "signals");
    fs::remove(dir_ / "args");
    const pid_t pid = ::fork();
    if (pid == 0) {
      for (const auto& [k, v] : env(1, 0, rc, 4)) ::setenv(k.c_str(), v.c_str(), 1);
      ::execl("/bin/bash", "bash", (dir_ / "job.sbatch").c_str(), static_cast<char*>(nullptr));
      ::_exit(127);
    }
    for (int i = 0; i < 100 && !fs::exists(dir_ / "args"); ++i) std::this_thread::sleep_for(50ms);
    std::this_thread::sleep_for(200ms);
    ::kill(pid, sig);
    int st = 0;
    ::waitpid(pid, &st, 0);
    return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
  }

  fs::path dir_;
  std::vector<ArrayTask> tasks_;
};

TEST_F(ScriptBehaviour, ExitCodesMapToCompleteFailOrRequeue) {
  for (int rc : {0, 1, 2, 3, 4, 137})
    for (int restarts : {0, 1, 2}) {
      auto r = run(1, restarts, rc);
      EXPECT_EQ(r.status, rc) << "rc " << rc << " restarts " << restarts << "\n" << r.err;
      const Disposition d = dispositionFor(rc, restarts, 2);
      EXPECT_EQ(requeued(), d == Disposition::Requeue) << "rc " << rc << " restarts " << restarts << "\n" << r.err;
      if (requeued()) EXPECT_EQ(readText(dir_ / "scontrol"), "requeue 77_1\n");
    }
  EXPECT_EQ(dispositionFor(0, 0, 2), Disposition::Complete);
  EXPECT_EQ(dispositionFor(2, 0, 2), Disposition::Fail);
  EXPECT_EQ(dispositionFor(3, 2, 2), Disposition::Fail);
}

TEST_F(ScriptBehaviour, RunsTheTasksJobAndFrame) {
  auto r = run(1, 0, 0);
  EXPECT_EQ(r.status, 0) << r.err;
  EXPECT_EQ(readText(dir_ / "args"), "run\n" + (dir_ / "job one.json").string() + "\n--progress\nalf\n");
  r = run(5, 0, 0);
  EXPECT_EQ(r.status, 0) << r.err;
  EXPECT_EQ(readText(dir_ / "args"), "run\n" + (dir_ / "frames.json").string() + "\n--progress\nalf\n--frame=5\n");
  // A task id not in the list is a broken submission: fail, never requeue.
  r = run(3, 0, 0);
  EXPECT_EQ(r.status, 2);
  EXPECT_FALSE(requeued());
  EXPECT_NE(r.err.find("task 3 is not in"), std::string::npos) << r.err;
}

TEST_F(ScriptBehaviour, Usr1IsForwardedOnceAndTheTaskRequeues) {
  const int status = runAndSignal(SIGUSR1);
  EXPECT_EQ(status, 1);
  EXPECT_EQ(readText(dir_ / "signals"), "TERM\n");  // exactly one: volstyle stops cleanly
  EXPECT_TRUE(requeued());
}

TEST_F(ScriptBehaviour, TermToTheShellIsNotForwarded) {
  // Slurm's own SIGTERM (scancel, time limit) reaches volstyle directly; a
  // forwarded copy would be a second signal and volstyle would exit at once.
  const int status = runAndSignal(SIGTERM);
  EXPECT_EQ(status, 0);
  EXPECT_FALSE(fs::exists(dir_ / "signals"));
  EXPECT_FALSE(requeued());
}

TEST_F(ScriptBehaviour, ATaskSlurmIsEndingIsNotRequeued) {
  // scancel: volstyle stops (exit 1, a retryable code) because Slurm
  // signalled it too; the shell got SIGTERM, so the task must not come back.
  const int status = runAndSignal(SIGTERM, 1);
  EXPECT_EQ(status, 1);
  EXPECT_FALSE(requeued());
}
