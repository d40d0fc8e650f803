// The job subcommands through CLI11: exit codes, output, help texts.

#include <gtest/gtest.h>

#include <fstream>

#include "cli/commands_jobs.hpp"
#include "jobs/service/spool.hpp"
#include "test_helpers.hpp"

namespace fs = std::filesystem;
using nlohmann::json;
using namespace volstyle::jobs;
using volstyle::jobs::test::TempDir;

namespace {

JobOutcome tinyExecutor(const JobSpec& spec, const fs::path& out, ProgressSink& progress, const std::atomic<bool>&) {
  progress.update(0.5, "half");
  std::ofstream(out / "out.txt") << spec.jobId << "\n";
  progress.update(1.0);
  return JobOutcome::done("tiny");
}

struct CliResult {
  int code;
  std::string out;
};

CliResult runCli(const std::string& args) {
  CLI::App app{"volstyle"};
  app.require_subcommand(1);
  volstyle::cli::addJobCommands(app, tinyExecutor);
  testing::internal::CaptureStdout();
  int code = 0;
  try {
    app.parse(args, false);
  } catch (const CLI::ParseError& e) {
    code = app.exit(e);
  }
  return {code, testing::internal::GetCapturedStdout()};
}

class CliTest : public ::testing::Test {
 protected:
  void SetUp() override {
    volstyle::jobs::test::makeInputFixture(tmp.path());
    job = tmp / "job.json";
    volstyle::jobs::test::writeText(
        job, volstyle::jobs::test::renderJob("cli_job", tmp.path(), tmp / "out/cli_job").dump(2));
  }
  TempDir tmp{"volstyle_cli"};
  fs::path job;
};

}  // namespace

TEST_F(CliTest, Validate) {
  CliResult ok = runCli("validate " + job.string());
  EXPECT_EQ(ok.code, 0);
  CliResult resolved = runCli("validate --print-resolved " + job.string());
  EXPECT_EQ(json::parse(resolved.out)["outputs"]["directory"], (tmp / "out/cli_job").string());

  const fs::path corpus = VOLSTYLE_JOBS_CORPUS_DIR;
  CliResult missing = runCli("validate --base " + tmp.path().string() + " " + (corpus / "cloud.json").string());
  EXPECT_EQ(missing.code, 3);
  EXPECT_NE(missing.out.find("/views/1/target/file: file not found: shots/v1.exr"), std::string::npos) << missing.out;
  CliResult invalid = runCli("validate --json --base " + tmp.path().string() + " " + (corpus / "bad_enum.json").string());
  EXPECT_EQ(invalid.code, 2);
  const json report = json::parse(invalid.out);
  EXPECT_EQ(report["exit_code"], 2);
  EXPECT_EQ(report["diagnostics"].size(), 6u);
}

TEST_F(CliTest, RunSubmitServeStatus) {
  CliResult run = runCli("run --progress alf --log-level error " + job.string());
  EXPECT_EQ(run.code, 0);
  EXPECT_NE(run.out.find("ALF_PROGRESS 50%\n"), std::string::npos) << run.out;
  EXPECT_NE(run.out.find("ALF_PROGRESS 100%\n"), std::string::npos) << run.out;
  EXPECT_TRUE(fs::exists(tmp / "out/cli_job/result.json"));

  const fs::path spool = tmp / "spool";
  CliResult sub = runCli("submit --log-level error --spool " + spool.string() + " " + job.string());
  EXPECT_EQ(sub.code, 0);
  const std::string ticket = sub.out.substr(0, sub.out.find('\n'));
  EXPECT_TRUE(fs::is_directory(spool / "new" / (ticket + "~a0"))) << sub.out;
  // The enqueued spec is the resolved one.
  const json queued = volstyle::jobs::test::readJsonFile(spool / "new" / (ticket + "~a0") / "spec.json");
  EXPECT_EQ(queued["volume"]["file"], (tmp / "cloud.vdb").string());
  EXPECT_TRUE(queued.contains("render"));

  CliResult st = runCli("status --spool " + spool.string());
  EXPECT_NE(st.out.find("1 queued, 0 running, 0 done, 0 failed"), std::string::npos) << st.out;

  CliResult serve = runCli("serve --once --poll 0.01 --log-level error --spool " + spool.string());
  EXPECT_EQ(serve.code, 0);
  CliResult st2 = runCli("status --json --spool " + spool.string());
  const json s = json::parse(st2.out);
  EXPECT_EQ(s["counts"]["done"], 1);
  EXPECT_EQ(s["done"][0]["ticket"], ticket);

  // Invalid specs are not enqueued.
  const fs::path bad = tmp / "bad.json";
  volstyle::jobs::test::writeText(bad, R"({"schema_version": "1.0", "job_id": "x", "task": "nope", "volume": {"file": "cloud.vdb"}})");
  CliResult rejected = runCli("submit --log-level off --spool " + spool.string() + " " + bad.string());
  EXPECT_EQ(rejected.code, 2);
  EXPECT_EQ(Spool(spool).status(std::chrono::seconds(60)).queued.size(), 0u);
}

TEST_F(CliTest, EveryCommandHasHelpWithExitCodes) {
  for (const char* cmd : {"run", "validate", "submit", "serve", "status"}) {
    CliResult h = runCli(std::string(cmd) + " --help");
    EXPECT_EQ(h.code, 0) << cmd;
    EXPECT_NE(h.out.find("Examples:"), std::string::npos) << cmd << "\n" << h.out;
    EXPECT_NE(h.out.find("Exit codes:"), std::string::npos) << cmd;
  }
}
