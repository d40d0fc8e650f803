#include "jobs/farm/slurm.hpp"

#include <algorithm>
#include <charconv>
#include <set>

#include <fmt/format.h>

#include "engine/core/errors.hpp"
#include "jobs/service/exit_codes.hpp"

namespace volstyle::jobs::slurm {

namespace fs = std::filesystem;

namespace {

bool isDigits(std::string_view s) {
  return !s.empty() && std::all_of(s.begin(), s.end(), [](char c) { return c >= '0' && c <= '9'; });
}

long toLong(std::string_view s, std::string_view what) {
  long v = 0;
  auto [p, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
  if (ec != std::errc() || p != s.data() + s.size())
    throw SettingError(fmt::format("array: '{}' is not a whole number ({})", s, what));
  return v;
}

std::vector<std::string_view> split(std::string_view s, char sep) {
  std::vector<std::string_view> out;
  size_t start = 0;
  while (true) {
    size_t pos = s.find(sep, start);
    out.push_back(s.substr(start, pos == std::string_view::npos ? std::string_view::npos : pos - start));
    if (pos == std::string_view::npos) break;
    start = pos + 1;
  }
  return out;
}

void noNewline(std::string_view value, std::string_view option) {
  if (value.find_first_of("\n\r") != std::string_view::npos)
    throw SettingError(fmt::format("{}: must not contain a line break", option));
}

}  // namespace

std::vector<ArrayTask> tasksForJobs(const std::vector<fs::path>& jobs) {
  if (jobs.empty()) throw SettingError("jobs: no job spec given");
  std::vector<ArrayTask> tasks;
  long i = 1;
  for (const auto& j : jobs) tasks.push_back({i++, j, std::nullopt});
  return tasks;
}

std::vector<ArrayTask> tasksForFrames(const fs::path& job, const std::vector<long>& frames, long maxArrayIndex) {
  if (frames.empty()) throw SettingError(fmt::format("{}: frames: the job has no frames", job.string()));
  std::set<long> seen;
  bool indexable = true;
  for (long f : frames) {
    if (!seen.insert(f).second) throw SettingError(fmt::format("{}: frames: frame {} is listed twice", job.string(), f));
    if (f < 0 || f > maxArrayIndex) indexable = false;
  }
  std::vector<ArrayTask> tasks;
  long i = 1;
  for (long f : frames) tasks.push_back({indexable ? f : i++, job, f});
  return tasks;
}

std::string arraySpec(std::vector<long> indices) {
  if (indices.empty()) throw SettingError("array: no tasks");
  std::sort(indices.begin(), indices.end());
  indices.erase(std::unique(indices.begin(), indices.end()), indices.end());
  if (indices.front() < 0) throw SettingError(fmt::format("array: index {} is negative", indices.front()));
  // Greedy: from each start, take the longest run with one constant step;
  // runs of fewer than 3 are written out (a-b:s is no shorter than "a,b").
  std::vector<std::string> parts;
  size_t i = 0;
  while (i < indices.size()) {
    size_t j = i + 1;
    if (j < indices.size()) {
      const long step = indices[j] - indices[i];
      while (j + 1 < indices.size() && indices[j + 1] - indices[j] == step) ++j;
      if (j - i + 1 >= 3 || step == 1) {
        parts.push_back(step == 1 ? fmt::format("{}-{}", indices[i], indices[j])
                                  : fmt::format("{}-{}:{}", indices[i], indices[j], step));
        i = j + 1;
        continue;
      }
    }
    parts.push_back(std::to_string(indices[i]));
    ++i;
  }
  return fmt::format("{}", fmt::join(parts, ","));
}

std::vector<long> expandArraySpec(std::string_view spec) {
  std::set<long> out;
  if (spec.empty()) throw SettingError("array: empty");
  for (std::string_view part : split(spec, ',')) {
    std::string_view range = part, step = "1";
    if (auto c = part.find(':'); c != std::string_view::npos) {
      range = part.substr(0, c);
      step = part.substr(c + 1);
    }
    std::string_view lo = range, hi = range;
    if (auto d = range.find('-'); d != std::string_view::npos) {
      lo = range.substr(0, d);
      hi = range.substr(d + 1);
    }
    if (!isDigits(lo) || !isDigits(hi) || !isDigits(step))
      throw SettingError(fmt::format("array: malformed element '{}'", part));
    const long a = toLong(lo, "start"), b = toLong(hi, "end"), s = toLong(step, "step");
    if (s <= 0 || b < a) throw SettingError(fmt::format("array: malformed element '{}'", part));
    for (long v = a; v <= b; v += s) out.insert(v);
  }
  return {out.begin(), out.end()};
}

std::string taskListText(const std::vector<ArrayTask>& tasks) {
  std::string out =
      "# volstyle Slurm task list: SLURM_ARRAY_TASK_ID <TAB> job spec <TAB> frame (empty: the whole job)\n";
  for (const auto& t : tasks) {
    const std::string job = t.job.string();
    if (job.find_first_of("\t\n\r") != std::string::npos)
      throw SettingError(fmt::format("{}: a job path with a tab or line break cannot go in a task list", job));
    out += fmt::format("{}\t{}\t{}\n", t.index, job, t.frame ? std::to_string(*t.frame) : std::string());
  }
  return out;
}

std::vector<ArrayTask> parseTaskList(std::string_view text, const std::string& file) {
  std::vector<ArrayTask> tasks;
  int lineNo = 0;
  for (std::string_view line : split(text, '\n')) {
    ++lineNo;
    if (line.empty() || line.front() == '#') continue;
    auto fields = split(line, '\t');
    if (fields.size() != 3 || !isDigits(fields[0]) || fields[1].empty())
      throw SettingError(fmt::format("{}: line {}: expected INDEX<TAB>JOB<TAB>FRAME", file, lineNo));
    ArrayTask t{toLong(fields[0], "index"), fs::path(std::string(fields[1])), std::nullopt};
    if (!fields[2].empty()) {
      std::string_view f = fields[2];
      const bool neg = f.front() == '-';
      if (!isDigits(neg ? f.substr(1) : f))
        throw SettingError(fmt::format("{}: line {}: frame '{}' is not a whole number", file, lineNo, f));
      t.frame = toLong(f, "frame");
    }
    tasks.push_back(std::move(t));
  }
  return tasks;
}

std::string shellQuote(std::string_view s) {
  std::string out = "'";
  for (char c : s) {
    if (c == '\'') out += "'\\''";
    else out += c;
  }
  return out + "'";
}

bool isValidTimeLimit(std::string_view s) {
  if (s == "UNLIMITED" || s == "INFINITE" || s == "unlimited" || s == "infinite") return true;
  std::string_view days, rest = s;
  if (auto d = s.find('-'); d != std::string_view::npos) {
    days = s.substr(0, d);
    rest = s.substr(d + 1);
    if (!isDigits(days)) return false;
  }
  auto parts = split(rest, ':');
  for (auto p : parts)
    if (!isDigits(p)) return false;
  // Without days: MIN, MIN:SS, HH:MM:SS. With days: D-HH, D-HH:MM, D-HH:MM:SS.
  return parts.size() >= 1 && parts.size() <= 3;
}

Disposition dispositionFor(int exitCode, int restartCount, int maxRequeues) {
  if (exitCode == 0) return Disposition::Complete;
  if (!isRetryable(exitCode)) return Disposition::Fail;
  return restartCount < maxRequeues ? Disposition::Requeue : Disposition::Fail;
}

void validate(const ArrayOptions& o) {
  if (o.jobName.empty() || o.jobName.find_first_of(" \t\n\r'\"%/") != std::string::npos)
    throw SettingError(fmt::format("--job-name: '{}' must be non-empty, without blanks, quotes, % or /", o.jobName));
  for (auto [path, name] : {std::pair{&o.volstyle, "--volstyle"}, {&o.taskList, "task list"}, {&o.logDir, "--log-dir"}}) {
    if (path->empty() || !path->is_absolute())
      throw SettingError(fmt::format("{}: '{}' must be an absolute path (tasks run on other nodes, in other directories)",
                                     name, path->string()));
    noNewline(path->string(), name);
  }
  if (o.logDir.string().find('%') != std::string::npos)
    throw SettingError(fmt::format("--log-dir: '{}': '%' would be read as a Slurm filename pattern", o.logDir.string()));
  if (!o.timeLimit.empty() && !isValidTimeLimit(o.timeLimit))
    throw SettingError(fmt::format("--time: '{}' is not a Slurm time limit (MIN, HH:MM:SS, D-HH:MM, ...)", o.timeLimit));
  if (o.signalLeadSeconds < 0 || o.signalLeadSeconds > 65535)
    throw SettingError(fmt::format("--signal-lead: {} must be 0..65535 seconds", o.signalLeadSeconds));
  if (o.maxRequeues < 0) throw SettingError(fmt::format("--max-requeues: {} must be >= 0", o.maxRequeues));
  if (o.maxParallel < 0) throw SettingError(fmt::format("--max-parallel: {} must be >= 0", o.maxParallel));
  if (o.cpusPerTask < 0) throw SettingError(fmt::format("--cpus-per-task: {} must be >= 0", o.cpusPerTask));
  for (auto [v, name] : {std::pair{&o.partition, "--partition"}, {&o.account, "--account"}, {&o.qos, "--qos"},
                         {&o.mem, "--mem"}, {&o.gres, "--gres"}}) {
    noNewline(*v, name);
    if (v->find_first_of(" \t") != std::string::npos)
      throw SettingError(fmt::format("{}: '{}' must not contain blanks", name, *v));
  }
  if (o.progress != "alf" && o.progress != "log" && o.progress != "none")
    throw SettingError(fmt::format("progress: '{}' (a farm log wants alf, log or none)", o.progress));
  for (const auto& d : o.extraDirectives) {
    noNewline(d, "--sbatch");
    if (d.rfind("-", 0) != 0) throw SettingError(fmt::format("--sbatch: '{}' is not an sbatch option (starts with -)", d));
  }
}

std::string batchScript(const std::vector<ArrayTask>& tasks, const ArrayOptions& o) {
  validate(o);
  std::vector<long> indices;
  for (const auto& t : tasks) indices.push_back(t.index);
  std::string array = arraySpec(indices);
  if (o.maxParallel > 0) array += fmt::format("%{}", o.maxParallel);

  std::string s = "#!/bin/bash\n";
  auto directive = [&](std::string_view d) { s += fmt::format("#SBATCH {}\n", d); };
  directive(fmt::format("--job-name={}", o.jobName));
  directive(fmt::format("--array={}", array));
  // Per-task logs; append so that a requeued task's attempts stay in one file.
  directive(fmt::format("--output={}/%x_%A_%a.out", o.logDir.string()));
  directive(fmt::format("--error={}/%x_%A_%a.err", o.logDir.string()));
  directive("--open-mode=append");
  directive("--requeue");
  directive("--ntasks=1");
  if (o.signalLeadSeconds > 0) directive(fmt::format("--signal=B:USR1@{}", o.signalLeadSeconds));
  if (!o.partition.empty()) directive(fmt::format("--partition={}", o.partition));
  if (!o.timeLimit.empty()) directive(fmt::format("--time={}", o.timeLimit));
  if (!o.account.empty()) directive(fmt::format("--account={}", o.account));
  if (!o.qos.empty()) directive(fmt::format("--qos={}", o.qos));
  if (o.cpusPerTask > 0) directive(fmt::format("--cpus-per-task={}", o.cpusPerTask));
  if (!o.mem.empty()) directive(fmt::format("--mem={}", o.mem));
  if (!o.gres.empty()) directive(fmt::format("--gres={}", o.gres));
  for (const auto& d : o.extraDirectives) directive(d);

  s += fmt::format(
      R"SH(#
# Generated by `volstyle submit --slurm`: {ntasks} array task(s), each one
# `volstyle run` of the job (and frame) on its line of the task list.
# Exit codes (jobs/service/exit_codes.hpp) -> Slurm:
#   0        COMPLETED
#   2        invalid spec: FAILED, never requeued
#   1, 3, 4  (and deaths by signal): `scontrol requeue` of this array task
#            while SLURM_RESTART_COUNT < MAX_REQUEUES, else FAILED
# SIGUSR1 to this shell (--signal=B:USR1@lead, before the time limit) is
# forwarded to volstyle as SIGTERM: it stops at the next iteration boundary,
# publishes nothing and exits 1, so the task is requeued. SIGTERM itself is
# not forwarded (scancel and the time limit deliver it to volstyle directly)
# and a task that got it is never requeued: it ends CANCELLED or TIMEOUT.
set -u
VOLSTYLE={volstyle}
TASKS={tasks}
MAX_REQUEUES={maxRequeues}
PROGRESS={progress}

note() {{ printf 'volstyle-slurm: %s\n' "$*" >&2; }}

task="${{SLURM_ARRAY_TASK_ID:-}}"
restarts="${{SLURM_RESTART_COUNT:-0}}"
array_task="${{SLURM_ARRAY_JOB_ID:-${{SLURM_JOB_ID:-0}}}}_${{task}}"

exit_name() {{
  case "$1" in
    0) echo done ;; 2) echo invalid_spec ;; 3) echo missing_input ;; 4) echo no_device ;;
    *) if [ "$1" -gt 128 ]; then echo "killed by signal $(( $1 - 128 ))"; else echo failure; fi ;;
  esac
}}

# Maps a volstyle exit code onto the task's Slurm fate (see the header).
finish() {{
  local rc="$1"
  if [ "$rc" -eq 0 ]; then note "task $task: exit 0 (done)"; exit 0; fi
  if [ "$rc" -eq 2 ]; then note "task $task: exit 2 (invalid_spec): FAILED, not requeued"; exit 2; fi
  if [ "${{terminated:-0}}" -eq 1 ]; then
    note "task $task: exit $rc ($(exit_name "$rc")) after Slurm's SIGTERM: not requeued (cancelled or out of time)"
    exit "$rc"
  fi
  if [ "$restarts" -lt "$MAX_REQUEUES" ]; then
    note "task $task: exit $rc ($(exit_name "$rc")): requeueing $array_task (restart $(( restarts + 1 )) of at most $MAX_REQUEUES)"
    # On success Slurm ends this shell and puts the task back to PENDING.
    if scontrol requeue "$array_task"; then exit "$rc"; fi
    note "task $task: scontrol requeue $array_task failed (cancelled?): ending with exit $rc"
  else
    note "task $task: exit $rc ($(exit_name "$rc")): requeued $restarts time(s) already, FAILED"
  fi
  exit "$rc"
}}

[ -n "$task" ] || {{ note "SLURM_ARRAY_TASK_ID is not set: submit this script with sbatch"; exit 2; }}
if [ ! -r "$TASKS" ]; then note "task list $TASKS is not readable on $(hostname)"; finish 3; fi
job="" frame="" found=0
while IFS=$'\t' read -r idx j f; do
  case "$idx" in ''|'#'*) continue ;; esac
  if [ "$idx" = "$task" ]; then job="$j"; frame="$f"; found=1; break; fi
done < "$TASKS"
[ "$found" -eq 1 ] || {{ note "task $task is not in $TASKS"; exit 2; }}

args=(run "$job" --progress "$PROGRESS")
[ -n "$frame" ] && args+=("--frame=$frame")

child="" stop_requested=0
stop_child() {{
  note "task $task: $1: asking volstyle to stop at the next iteration boundary"
  stop_requested=1
  [ -n "$child" ] && kill -TERM "$child" 2>/dev/null
}}
trap 'stop_child SIGUSR1' USR1
# SIGTERM to the shell means Slurm is ending the task (scancel, time limit,
# preemption): volstyle got it too; the task must not requeue itself then.
terminated=0
trap 'terminated=1; note "task $task: SIGTERM: Slurm is ending this task (volstyle gets the signal from Slurm too)"' TERM

note "task $task: attempt $(( restarts + 1 )) on ${{SLURMD_NODENAME:-$(hostname)}} (batch shell pid $$): $VOLSTYLE ${{args[*]}}"
"$VOLSTYLE" "${{args[@]}}" </dev/null &
child=$!
# A stop asked for before volstyle started (the time limit is that close): pass it on now.
[ "$stop_requested" -eq 1 ] && kill -TERM "$child" 2>/dev/null
# A trapped signal interrupts `wait` (status 128+N) while volstyle still runs:
# wait until it is gone, then ask bash for its own exit status (kept for it).
while kill -0 "$child" 2>/dev/null; do wait "$child"; done
wait "$child"; rc=$?
finish "$rc"
)SH",
      fmt::arg("ntasks", tasks.size()), fmt::arg("volstyle", shellQuote(o.volstyle.string())),
      fmt::arg("tasks", shellQuote(o.taskList.string())), fmt::arg("maxRequeues", o.maxRequeues),
      fmt::arg("progress", shellQuote(o.progress)));
  return s;
}

}  // namespace volstyle::jobs::slurm
