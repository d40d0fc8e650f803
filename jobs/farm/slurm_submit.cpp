#include "jobs/farm/slurm_submit.hpp"

#include "jobs/farm/child_output.hpp"

#include <spawn.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <stdexcept>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "engine/core/errors.hpp"
#include "jobs/service/durable_fs.hpp"
#include "jobs/service/exit_codes.hpp"
#include "jobs/farm/frame_jobs.hpp"

extern char** environ;

namespace volstyle::jobs::slurm {

namespace fs = std::filesystem;

namespace {

// Runs argv[0] from PATH with stdout and stderr captured (both read through
// poll so a chatty child cannot block on a full pipe; see child_output.hpp).
ChildOutput runCaptured(const std::vector<std::string>& argv) {
  int outPipe[2], errPipe[2];
  if (::pipe(outPipe) != 0) throw std::runtime_error(fmt::format("pipe: {}", std::strerror(errno)));
  if (::pipe(errPipe) != 0) {
    ::close(outPipe[0]);
    ::close(outPipe[1]);
    throw std::runtime_error(fmt::format("pipe: {}", std::strerror(errno)));
  }
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_adddup2(&fa, outPipe[1], 1);
  posix_spawn_file_actions_adddup2(&fa, errPipe[1], 2);
  posix_spawn_file_actions_addclose(&fa, outPipe[0]);
  posix_spawn_file_actions_addclose(&fa, errPipe[0]);
  std::vector<char*> cargv;
  for (const auto& a : argv) cargv.push_back(const_cast<char*>(a.c_str()));
  cargv.push_back(nullptr);
  pid_t pid = 0;
  const int rc = ::posix_spawnp(&pid, cargv[0], &fa, nullptr, cargv.data(), environ);
  posix_spawn_file_actions_destroy(&fa);
  ::close(outPipe[1]);
  ::close(errPipe[1]);
  if (rc != 0) {
    ::close(outPipe[0]);
    ::close(errPipe[0]);
    throw std::runtime_error(fmt::format("cannot run {}: {}", argv[0], std::strerror(rc)));
  }
  return collectChild(pid, outPipe[0], errPipe[0]);
}

std::string trimmed(std::string s) {
  while (!s.empty() && (s.back() == '\n' || s.back() == '\r' || s.back() == ' ')) s.pop_back();
  return s;
}

void writeFile(const fs::path& file, std::string_view content) {
  try {
    durable::writeFileAtomic(file, content);
  } catch (const std::exception& e) {
    throw InputError(file, fmt::format("cannot write: {}", e.what()));
  }
}

}  // namespace

std::string specFileName(std::size_t position, const std::string& jobId) {
  std::string safe;
  for (char c : jobId) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '-' ||
                    c == '_' || c == '.';
    safe += ok ? c : '_';
  }
  if (safe.empty()) safe = "job";
  return fmt::format("{:04}_{}.json", position, safe);
}

std::vector<ArrayTask> planTasks(const std::vector<PlannedJob>& jobs, const fs::path& directory, long maxArrayIndex) {
  if (jobs.empty()) throw SettingError("jobs: no job spec given");
  auto specPath = [&](std::size_t i) { return directory / "jobs" / specFileName(i + 1, jobs[i].jobId); };
  if (jobs.size() == 1 && !jobs[0].frames.empty()) return tasksForFrames(specPath(0), jobs[0].frames, maxArrayIndex);
  std::vector<ArrayTask> tasks;
  long index = 1;
  for (std::size_t i = 0; i < jobs.size(); ++i) {
    if (jobs[i].frames.empty()) {
      tasks.push_back({index++, specPath(i), std::nullopt});
    } else {
      for (long f : jobs[i].frames) tasks.push_back({index++, specPath(i), f});
    }
  }
  return tasks;
}

Submission planSubmission(const std::vector<PlannedJob>& jobs, const fs::path& directory, ArrayOptions options) {
  if (!directory.is_absolute())
    throw SettingError(fmt::format("--slurm-dir: '{}' must be absolute", directory.string()));
  Submission s;
  s.directory = directory.lexically_normal();
  s.script = s.directory / "volstyle.sbatch";
  s.taskList = s.directory / "tasks.tsv";
  if (options.logDir.empty()) options.logDir = s.directory / "logs";
  s.logDir = options.logDir;
  options.taskList = s.taskList;
  s.tasks = planTasks(jobs, s.directory);
  s.taskListText = taskListText(s.tasks);
  s.scriptText = batchScript(s.tasks, options);
  return s;
}

void writeSubmission(const Submission& s, const std::vector<PlannedJob>& jobs) {
  for (const fs::path& d : {s.directory, s.directory / "jobs", s.logDir}) {
    std::error_code ec;
    fs::create_directories(d, ec);
    if (ec) throw InputError(d, fmt::format("cannot create directory: {}", ec.message()));
  }
  for (std::size_t i = 0; i < jobs.size(); ++i)
    writeFile(s.directory / "jobs" / specFileName(i + 1, jobs[i].jobId), jobs[i].resolvedSpec.dump(2) + "\n");
  writeFile(s.taskList, s.taskListText);
  writeFile(s.script, s.scriptText);
  ::chmod(s.script.c_str(), 0755);
}

std::string submitToSlurm(Submission& s, const std::string& sbatch) {
  const std::vector<std::string> argv{sbatch, "--parsable", s.script.string()};
  ChildOutput c = runCaptured(argv);
  if (c.status != 0)
    throw std::runtime_error(fmt::format("{} --parsable {} failed (exit {}): {}", sbatch, s.script.string(), c.status,
                                         trimmed(c.err).empty() ? "(no message)" : trimmed(c.err)));
  // --parsable prints "jobid" or "jobid;cluster".
  std::string id = trimmed(c.out);
  if (auto semi = id.find(';'); semi != std::string::npos) id = id.substr(0, semi);
  if (id.empty() || id.find_first_not_of("0123456789") != std::string::npos)
    throw std::runtime_error(fmt::format("{} printed no job id: '{}' (stderr: {})", sbatch, trimmed(c.out), trimmed(c.err)));
  s.arrayJobId = id;
  nlohmann::json rec{{"array_job_id", id},
                     {"script", s.script.string()},
                     {"task_list", s.taskList.string()},
                     {"log_dir", s.logDir.string()},
                     {"tasks", s.tasks.size()},
                     {"submitted_at", durable::isoTimeUtc(std::chrono::system_clock::now())},
                     {"submitted_by", fmt::format("{}@{}", durable::hostName(), ::getpid())}};
  writeFile(s.directory / "submitted.json", rec.dump(2) + "\n");
  return id;
}

int submitJobs(const SlurmSubmitRequest& req, std::ostream& out) {
  // Every spec is checked before anything is submitted: all or nothing.
  std::vector<PlannedJob> planned;
  int worst = 0;
  for (const auto& job : req.jobs) {
    ParseResult r = parseJobFile(job, req.parse);
    for (const auto& d : r.report.diagnostics) {
      if (d.severity == Diagnostic::Severity::Error) spdlog::error("{}", d.format());
      else spdlog::warn("{}", d.format());
    }
    if (!r.spec) {
      spdlog::error("{}: not submitted ({} error(s))", job, r.report.errorCount());
      // An invalid spec (2) outranks a missing input (3): fix the spec first.
      const int code = r.report.exitCode();
      if (worst == 0 || code == toInt(ExitCode::InvalidSpec)) worst = code;
      continue;
    }
    std::vector<long> frames;
    for (int f : framesOf(*r.spec)) frames.push_back(f);
    planned.push_back({r.spec->jobId, toJson(*r.spec), std::move(frames)});
  }
  if (worst != 0) {
    spdlog::error("nothing submitted: {} of {} job spec(s) not valid", req.jobs.size() - planned.size(), req.jobs.size());
    return worst;
  }
  try {
    ArrayOptions o = req.array;
    o.jobName = req.jobName.empty() ? planned.front().jobId : req.jobName;
    o.volstyle = req.volstyle.empty() ? currentExecutable() : fs::absolute(req.volstyle).lexically_normal();
    if (!req.logDir.empty()) o.logDir = fs::absolute(req.logDir).lexically_normal();
    const fs::path dir = req.slurmDir.empty() ? fs::absolute("volstyle-slurm") / submissionDirName(o.jobName)
                                              : fs::absolute(req.slurmDir).lexically_normal();
    Submission sub = planSubmission(planned, dir, o);
    if (req.dryRun) {
      out << sub.scriptText << "\n# ---- task list: " << sub.taskList.string() << " ----\n" << sub.taskListText;
      out.flush();
      return 0;
    }
    writeSubmission(sub, planned);
    const std::string id = submitToSlurm(sub, req.sbatch);
    out << id << "\n";
    out.flush();
    spdlog::info("submitted Slurm array job {}: {} task(s), --array={}; script {}; logs {}/{}_{}_<task>.out/.err", id,
                 sub.tasks.size(), [&] {
                   std::vector<long> idx;
                   for (const auto& t : sub.tasks) idx.push_back(t.index);
                   return arraySpec(idx);
                 }(),
                 sub.script.string(), sub.logDir.string(), o.jobName, id);
    return 0;
  } catch (const SettingError& e) {
    spdlog::error("{}", e.what());
    return toInt(ExitCode::InvalidSpec);
  } catch (const std::exception& e) {
    spdlog::error("Slurm submission failed: {}", e.what());
    return toInt(ExitCode::Failure);
  }
}

fs::path currentExecutable() {
  std::error_code ec;
  fs::path p = fs::read_symlink("/proc/self/exe", ec);
  if (ec) throw std::runtime_error(fmt::format("/proc/self/exe: {}", ec.message()));
  return p;
}

std::string submissionDirName(const std::string& jobName) {
  std::string stamp = durable::compactTimeUtc(std::chrono::system_clock::now());
  if (stamp.size() > 15) stamp = stamp.substr(0, 15);  // yyyymmddThhmmss
  return fmt::format("{}-{}-{}", jobName, stamp, durable::randomHex(4));
}

}  // namespace volstyle::jobs::slurm
