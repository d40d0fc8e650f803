#include "slurm_cluster.hpp"

#include "jobs/farm/child_output.hpp"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <signal.h>
#include <spawn.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <cerrno>
#include <chrono>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <random>
#include <sstream>
#include <stdexcept>
#include <thread>

#include <fmt/format.h>

extern char** environ;

namespace volstyle::testing {

namespace fs = std::filesystem;
using namespace std::chrono_literals;

CommandResult runCommand(const std::vector<std::string>& argv, const std::map<std::string, std::string>& env) {
  return runCommandTo(argv, env, {});
}

CommandResult runCommandTo(const std::vector<std::string>& argv, const std::map<std::string, std::string>& env,
                           const fs::path& outputFile) {
  std::map<std::string, std::string> merged;
  for (char** e = environ; *e; ++e) {
    std::string kv(*e);
    auto eq = kv.find('=');
    if (eq != std::string::npos) merged[kv.substr(0, eq)] = kv.substr(eq + 1);
  }
  for (const auto& [k, v] : env) merged[k] = v;
  std::vector<std::string> envStrings;
  for (const auto& [k, v] : merged) envStrings.push_back(k + "=" + v);
  std::vector<char*> cenv, cargv;
  for (auto& s : envStrings) cenv.push_back(s.data());
  cenv.push_back(nullptr);
  for (const auto& a : argv) cargv.push_back(const_cast<char*>(a.c_str()));
  cargv.push_back(nullptr);

  int outPipe[2], errPipe[2];
  if (::pipe2(outPipe, O_CLOEXEC) != 0 || ::pipe2(errPipe, O_CLOEXEC) != 0) throw std::runtime_error("pipe failed");
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, 0, "/dev/null", O_RDONLY, 0);
  if (outputFile.empty()) {
    posix_spawn_file_actions_adddup2(&fa, outPipe[1], 1);
    posix_spawn_file_actions_adddup2(&fa, errPipe[1], 2);
  } else {
    // A daemon forks and keeps its stdout/stderr: a pipe would never see EOF.
    posix_spawn_file_actions_addopen(&fa, 1, outputFile.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
    posix_spawn_file_actions_adddup2(&fa, 1, 2);
  }
  // Search PATH of the merged environment (a test may put fakes first).
  std::string program = argv.at(0);
  if (program.find('/') == std::string::npos) {
    std::stringstream path(merged.count("PATH") ? merged["PATH"] : "/usr/bin:/bin");
    std::string d;
    while (std::getline(path, d, ':'))
      if (::access((fs::path(d) / program).c_str(), X_OK) == 0) {
        program = (fs::path(d) / program).string();
        break;
      }
  }
  pid_t pid = 0;
  const int rc = ::posix_spawn(&pid, program.c_str(), &fa, nullptr, cargv.data(), cenv.data());
  posix_spawn_file_actions_destroy(&fa);
  ::close(outPipe[1]);
  ::close(errPipe[1]);
  CommandResult r;
  if (rc != 0) {
    ::close(outPipe[0]);
    ::close(errPipe[0]);
    r.status = 127;
    r.err = fmt::format("cannot run {}: {}", argv[0], std::strerror(rc));
    return r;
  }
  const jobs::ChildOutput c = jobs::collectChild(pid, outPipe[0], errPipe[0]);
  r.status = c.status;
  r.out = c.out;
  r.err = c.err;
  return r;
}

fs::path findProgram(const std::string& name) {
  std::string path = std::getenv("PATH") ? std::getenv("PATH") : "";
  path += ":/usr/sbin:/usr/bin:/sbin:/bin";
  std::stringstream ss(path);
  std::string d;
  while (std::getline(ss, d, ':'))
    if (!d.empty() && ::access((fs::path(d) / name).c_str(), X_OK) == 0) return fs::path(d) / name;
  return {};
}

namespace {

int freePort() {
  int s = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  a.sin_port = 0;
  socklen_t len = sizeof a;
  if (s < 0 || ::bind(s, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0 ||
      ::getsockname(s, reinterpret_cast<sockaddr*>(&a), &len) != 0)
    throw std::runtime_error(fmt::format("cannot find a free port: {}", std::strerror(errno)));
  ::close(s);
  return ntohs(a.sin_port);
}

std::string readText(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::string tail(const std::string& text, int lines) {
  size_t pos = text.size();
  for (int i = 0; i <= lines && pos != std::string::npos && pos > 0; ++i) pos = text.rfind('\n', pos - 1);
  return pos == std::string::npos ? text : text.substr(pos + 1);
}

// The value of " Key=value" in a one-line `scontrol -o` / `slurmd -C` record.
std::string field(const std::string& line, const std::string& key) {
  const std::string k = key + "=";
  size_t p = line.rfind(k, 0) == 0 ? 0 : line.find(" " + k);
  if (p == std::string::npos) return {};
  p += (p == 0 && line.rfind(k, 0) == 0) ? k.size() : k.size() + 1;
  return line.substr(p, line.find(' ', p) - p);
}

bool alive(pid_t pid) { return pid > 0 && ::kill(pid, 0) == 0; }

pid_t readPid(const fs::path& f) {
  std::ifstream in(f);
  long pid = 0;
  in >> pid;
  return pid_t(pid);
}

}  // namespace

std::optional<std::string> SlurmCluster::missingPackages() {
  std::vector<std::string> missing;
  for (const char* p : {"munged", "munge", "slurmctld", "slurmd", "sbatch", "scontrol", "scancel", "sinfo", "squeue"})
    if (findProgram(p).empty()) missing.push_back(p);
  if (missing.empty()) return std::nullopt;
  std::string s;
  for (const auto& m : missing) s += (s.empty() ? "" : ", ") + m;
  return "not installed: " + s + " (Debian packages slurm-wlm and munge; docker/install-deps.sh installs them)";
}

SlurmCluster::SlurmCluster(const fs::path& parent) {
  if (::geteuid() != 0) throw std::runtime_error("the Slurm test cluster runs its daemons as root; run the test as root");
  std::random_device rd;
  dir_ = parent / fmt::format("slurm-{:08x}", rd());
  fs::create_directories(dir_ / "state");
  fs::create_directories(dir_ / "spool");
  fs::create_directories(dir_ / "log");
  // munged refuses a socket directory that is not searchable by everyone.
  fs::permissions(dir_, fs::perms::owner_all | fs::perms::group_read | fs::perms::group_exec |
                            fs::perms::others_read | fs::perms::others_exec);
  for (fs::path p = parent; !p.empty() && p != p.root_path(); p = p.parent_path())
    fs::permissions(p, fs::perms::group_exec | fs::perms::others_exec, fs::perm_options::add);
  try {
    // Munge: a fresh key, our own socket, pid and log files.
    {
      std::ofstream key(dir_ / "munge.key", std::ios::binary);
      std::mt19937_64 g(rd());
      for (int i = 0; i < 128; ++i) {
        const uint64_t v = g();
        key.write(reinterpret_cast<const char*>(&v), sizeof v);
      }
    }
    ::chmod((dir_ / "munge.key").c_str(), 0400);
    const fs::path sock = dir_ / "munge.sock";
    pidFiles_.push_back(dir_ / "munged.pid");
    CommandResult m = runCommandTo({findProgram("munged").string(), "--socket=" + sock.string(),
                                  "--key-file=" + (dir_ / "munge.key").string(),
                                  "--pid-file=" + (dir_ / "munged.pid").string(),
                                  "--log-file=" + (dir_ / "log/munged.log").string(),
                                  "--seed-file=" + (dir_ / "munged.seed").string()},
                                 {}, dir_ / "log/munged.stdout");
    if (m.status != 0) throw std::runtime_error(fmt::format("munged exited {}: {}{}", m.status, m.out, m.err));

    // The node as slurmd sees this machine (name, CPUs, sockets, cores, threads).
    CommandResult c = runCommand({findProgram("slurmd").string(), "-C"});
    std::string nodeLine = c.out.substr(0, c.out.find('\n'));
    node_ = field(nodeLine, "NodeName");
    if (c.status != 0 || node_.empty()) throw std::runtime_error("slurmd -C failed: " + c.out + c.err);
    // Leave the memory out: the node then offers 1 MB, and jobs ask for none.
    std::string nodeDef = fmt::format("NodeName={} NodeAddr=127.0.0.1 CPUs={} Boards={} SocketsPerBoard={} "
                                      "CoresPerSocket={} ThreadsPerCore={} State=UNKNOWN",
                                      node_, field(nodeLine, "CPUs"), field(nodeLine, "Boards"),
                                      field(nodeLine, "SocketsPerBoard"), field(nodeLine, "CoresPerSocket"),
                                      field(nodeLine, "ThreadsPerCore"));
    const int ctldPort = freePort();
    int slurmdPort = freePort();
    while (slurmdPort == ctldPort) slurmdPort = freePort();
    const std::string d = dir_.string();
    conf_ = dir_ / "slurm.conf";
    std::ofstream(conf_) << fmt::format(
        "# Generated by tests/farm (SlurmCluster): a one-node cluster on localhost.\n"
        "ClusterName=volstyletest\n"
        "SlurmctldHost={node}(127.0.0.1)\n"
        "SlurmctldPort={ctld}\n"
        "SlurmdPort={slurmd}\n"
        "SlurmUser=root\n"
        "SlurmdUser=root\n"
        "AuthType=auth/munge\n"
        "CredType=cred/munge\n"
        // cred_expire is also how long a requeued job waits before it may start again (default 120 s).
        "AuthInfo=socket={d}/munge.sock,cred_expire=10\n"
        "StateSaveLocation={d}/state\n"
        "SlurmdSpoolDir={d}/spool\n"
        "SlurmctldPidFile={d}/slurmctld.pid\n"
        "SlurmdPidFile={d}/slurmd.pid\n"
        "SlurmctldLogFile={d}/log/slurmctld.log\n"
        "SlurmdLogFile={d}/log/slurmd.log\n"
        "SlurmctldDebug=info\n"
        "SlurmdDebug=info\n"
        "ProctrackType=proctrack/linuxproc\n"
        "TaskPlugin=task/none\n"
        "JobAcctGatherType=jobacct_gather/none\n"
        "AccountingStorageType=accounting_storage/none\n"
        "SchedulerType=sched/backfill\n"
        "SchedulerParameters=sched_interval=1\n"
        "SelectType=select/cons_tres\n"
        "SelectTypeParameters=CR_Core\n"
        "MpiDefault=none\n"
        "ReturnToService=2\n"
        "SlurmctldTimeout=30\n"
        "SlurmdTimeout=60\n"
        "InactiveLimit=0\n"
        "MinJobAge=600\n"
        "KillWait=10\n"
        "{nodeDef}\n"
        "PartitionName=test Nodes={node} Default=YES MaxTime=INFINITE State=UP\n",
        fmt::arg("node", node_), fmt::arg("ctld", ctldPort), fmt::arg("slurmd", slurmdPort), fmt::arg("d", d),
        fmt::arg("nodeDef", nodeDef));

    pidFiles_.push_back(dir_ / "slurmctld.pid");
    CommandResult ctld =
        runCommandTo({findProgram("slurmctld").string(), "-f", conf_.string(), "-i"}, env(), dir_ / "log/slurmctld.stdout");
    if (ctld.status != 0) throw std::runtime_error(fmt::format("slurmctld exited {}: {}{}", ctld.status, ctld.out, ctld.err));
    pidFiles_.push_back(dir_ / "slurmd.pid");
    CommandResult sd = runCommandTo({findProgram("slurmd").string(), "-f", conf_.string()}, env(), dir_ / "log/slurmd.stdout");
    if (sd.status != 0) throw std::runtime_error(fmt::format("slurmd exited {}: {}{}", sd.status, sd.out, sd.err));

    // Ready when the node is idle.
    const auto until = std::chrono::steady_clock::now() + 60s;
    std::string last;
    while (true) {
      CommandResult s = client({"sinfo", "-h", "-N", "-o", "%T"});
      last = s.out + s.err;
      if (s.status == 0 && s.out.find("idle") != std::string::npos) break;
      if (std::chrono::steady_clock::now() > until)
        throw std::runtime_error("the node did not become idle within 60 s; sinfo said: " + last);
      std::this_thread::sleep_for(500ms);
    }
  } catch (const std::exception& e) {
    const std::string logs = logTails();
    stop();
    throw std::runtime_error(fmt::format("{}\n{}", e.what(), logs));
  }
}

SlurmCluster::~SlurmCluster() { stop(); }

void SlurmCluster::stop() noexcept {
  try {
    if (!conf_.empty() && fs::exists(dir_ / "slurmctld.pid")) {
      // Cancel whatever is left, and wait for its processes to end: slurmstepd
      // outlives slurmd, so jobs must be gone before the daemons.
      client({"scancel", "--full", "--partition=test"});
      const auto until = std::chrono::steady_clock::now() + 30s;
      while (std::chrono::steady_clock::now() < until) {
        CommandResult q = client({"squeue", "-h", "-o", "%i"});
        if (q.status != 0 || q.out.empty()) break;
        std::this_thread::sleep_for(500ms);
      }
    }
    for (auto it = pidFiles_.rbegin(); it != pidFiles_.rend(); ++it) {
      const pid_t pid = readPid(*it);
      if (!alive(pid)) continue;
      ::kill(pid, SIGTERM);
      const auto until = std::chrono::steady_clock::now() + 15s;
      while (alive(pid) && std::chrono::steady_clock::now() < until) std::this_thread::sleep_for(100ms);
      if (alive(pid)) ::kill(pid, SIGKILL);
    }
  } catch (...) {
  }
  pidFiles_.clear();
}

std::vector<TaskState> SlurmCluster::tasks(const std::string& arrayJobId) const {
  CommandResult r = client({"scontrol", "show", "job", "-o", arrayJobId});
  std::vector<TaskState> out;
  std::stringstream ss(r.out);
  std::string line;
  while (std::getline(ss, line)) {
    if (line.find("JobId=") == std::string::npos) continue;
    TaskState t;
    t.arrayTaskId = field(line, "ArrayTaskId");
    t.state = field(line, "JobState");
    t.exitCode = field(line, "ExitCode");
    t.reason = field(line, "Reason");
    const std::string restarts = field(line, "Restarts");
    t.restarts = restarts.empty() ? 0 : std::atoi(restarts.c_str());
    out.push_back(t);
  }
  return out;
}

std::string SlurmCluster::logTails(int lines) const {
  std::string s;
  for (const char* f : {"munged.log", "munged.stdout", "slurmctld.log", "slurmctld.stdout", "slurmd.log", "slurmd.stdout"}) {
    const fs::path p = dir_ / "log" / f;
    s += fmt::format("---- {} (last {} lines) ----\n{}\n", p.string(), lines,
                     fs::exists(p) ? tail(readText(p), lines) : std::string("(missing)"));
  }
  return s;
}

}  // namespace volstyle::testing
