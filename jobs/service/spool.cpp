#include "jobs/service/spool.hpp"

#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdlib>
#include <fstream>
#include <system_error>
#include <thread>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "jobs/service/durable_fs.hpp"
#include "jobs/service/exit_codes.hpp"
#include "jobs/service/crash_note.hpp"
#include "jobs/spec/json_limits.hpp"
#include "jobs/spec/utf8_text.hpp"
#include "jobs/service/result.hpp"

namespace volstyle::jobs {

namespace fs = std::filesystem;
using nlohmann::json;
using std::chrono::milliseconds;

namespace {

constexpr const char* kSpecFile = "spec.json";
constexpr const char* kTicketFile = "ticket.json";
constexpr const char* kHistoryFile = "history.json";
constexpr const char* kClaimedFile = "claimed.json";
constexpr const char* kDroppedFile = "dropped.json";
constexpr std::string_view kAdoptMarker = ".adopt~";
constexpr std::string_view kSubmitMarker = ".submit~";

bool validJobIdChar(char c) {
  return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '.' || c == '_' || c == '-';
}

std::string sanitizeJobId(std::string s) {
  for (char& c : s)
    if (!validJobIdChar(c)) c = '_';
  // A leading dot would make the ticket a hidden name that no listing sees:
  // queued for ever (found by the hostile corpus, job_id "../../evil").
  if (!s.empty() && s.front() == '.') s.front() = '_';
  if (s.empty()) s = "job";
  if (s.size() > 128) s.resize(128);
  return s;
}

std::string makeTicket(const std::string& jobId) {
  return fmt::format("{}+{}-{}", sanitizeJobId(jobId), durable::compactTimeUtc(std::chrono::system_clock::now()),
                     durable::randomHex(8));
}

std::string ticketOrderKey(const std::string& ticket) {
  const auto plus = ticket.find('+');
  return plus == std::string::npos ? ticket : ticket.substr(plus + 1);
}

std::optional<std::chrono::system_clock::time_point> ticketTime(const std::string& ticket) {
  // <job>+YYYYMMDDTHHMMSSmmmZ-<rand>
  const auto plus = ticket.find('+');
  if (plus == std::string::npos || ticket.size() < plus + 20) return std::nullopt;
  const std::string s = ticket.substr(plus + 1, 19);
  const std::string iso = fmt::format("{}-{}-{}T{}:{}:{}.{}Z", s.substr(0, 4), s.substr(4, 2), s.substr(6, 2),
                                      s.substr(9, 2), s.substr(11, 2), s.substr(13, 2), s.substr(15, 3));
  return durable::parseIsoTimeUtc(iso);
}

std::vector<std::string> listNames(const fs::path& dir) {
  std::vector<std::string> out;
  std::error_code ec;
  for (auto it = fs::directory_iterator(dir, ec); !ec && it != fs::directory_iterator(); it.increment(ec)) {
    std::string n = it->path().filename().string();
    if (n.empty() || n[0] == '.') continue;
    out.push_back(std::move(n));
  }
  return out;
}

std::optional<json> readJson(const fs::path& p) {
  auto text = durable::readFile(p);
  // Too deep to handle safely. Strings are not capped here: this reads the
  // spool's own files too (result.json messages may be long); spec text is
  // checked in full where it enters (claims, adoption, parseJobText).
  if (!text || jsonBeyondLimits(*text, kMaxJsonDepth, std::string::npos)) return std::nullopt;
  json j = json::parse(*text, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded()) return std::nullopt;
  return j;
}

fs::path outputDirOf(const json& spec) {
  if (!spec.is_object()) return {};
  auto o = spec.find("outputs");
  if (o == spec.end() || !o->is_object()) return {};
  auto d = o->find("directory");
  if (d == o->end() || !d->is_string()) return {};
  fs::path p = d->get<std::string>();
  if (!p.is_absolute()) return {};
  return p.lexically_normal();
}

bool pidAlive(long pid) {
  if (pid <= 0) return true;
  if (::kill(static_cast<pid_t>(pid), 0) == 0) return true;
  return errno == EPERM;
}

void appendHistory(const fs::path& ticketDir, const json& entry) {
  json h = readJson(ticketDir / kHistoryFile).value_or(json::array());
  if (!h.is_array()) h = json::array();
  h.push_back(entry);
  durable::writeFileAtomic(ticketDir / kHistoryFile, h.dump(2) + "\n");
}

std::string userName() {
  if (const char* u = std::getenv("USER"); u && *u) return u;
  if (const char* l = ::getlogin(); l && *l) return l;
  return "unknown";
}

double secondsBetween(fs::file_time_type later, fs::file_time_type earlier) {
  return std::chrono::duration<double>(later - earlier).count();
}

std::string ageText(double s) {
  if (s < 0) s = 0;
  const long v = static_cast<long>(s);
  if (v < 60) return fmt::format("{}s", v);
  if (v < 3600) return fmt::format("{}m{:02}s", v / 60, v % 60);
  if (v < 86400) return fmt::format("{}h{:02}m", v / 3600, (v % 3600) / 60);
  return fmt::format("{}d{:02}h", v / 86400, (v % 86400) / 3600);
}

}  // namespace

// ----- names --------------------------------------------------------------------

std::string WorkerId::str() const { return fmt::format("{}@{}.{}", host, pid, nonce); }

std::optional<WorkerId> WorkerId::parse(std::string_view text) {
  const auto at = text.rfind('@');
  if (at == std::string_view::npos || at == 0) return std::nullopt;
  const std::string_view rest = text.substr(at + 1);
  const auto dot = rest.find('.');
  if (dot == std::string_view::npos || dot == 0 || dot + 1 >= rest.size()) return std::nullopt;
  WorkerId w;
  w.host = std::string(text.substr(0, at));
  try {
    std::size_t used = 0;
    w.pid = std::stol(std::string(rest.substr(0, dot)), &used);
    if (used != dot) return std::nullopt;
  } catch (...) {
    return std::nullopt;
  }
  w.nonce = std::string(rest.substr(dot + 1));
  if (w.host.find('~') != std::string::npos || w.nonce.find('~') != std::string::npos) return std::nullopt;
  return w;
}

WorkerId WorkerId::forThisProcess() { return WorkerId{durable::hostName(), static_cast<long>(::getpid()), durable::randomHex(6)}; }

std::string EntryName::str() const {
  std::string s = fmt::format("{}~a{}", ticket, attempts);
  if (owner) s += "~" + owner->str();
  if (recoverer) s += "~" + recoverer->str();
  return s;
}

std::string EntryName::claimName() const {
  std::string s = fmt::format("{}~a{}", ticket, attempts);
  if (owner) s += "~" + owner->str();
  return s;
}

std::string EntryName::jobId() const { return ticket.substr(0, ticket.find('+')); }

std::optional<EntryName> EntryName::parse(std::string_view name) {
  std::vector<std::string_view> parts;
  std::size_t start = 0;
  while (true) {
    const auto p = name.find('~', start);
    parts.push_back(name.substr(start, p == std::string_view::npos ? std::string_view::npos : p - start));
    if (p == std::string_view::npos) break;
    start = p + 1;
  }
  if (parts.size() < 2 || parts.size() > 4) return std::nullopt;
  EntryName e;
  e.ticket = std::string(parts[0]);
  const auto plus = e.ticket.find('+');
  if (plus == std::string::npos || plus == 0 || plus + 1 >= e.ticket.size()) return std::nullopt;
  if (!std::all_of(e.ticket.begin(), e.ticket.begin() + static_cast<long>(plus), validJobIdChar)) return std::nullopt;
  if (parts[1].size() < 2 || parts[1][0] != 'a') return std::nullopt;
  try {
    std::size_t used = 0;
    e.attempts = std::stoi(std::string(parts[1].substr(1)), &used);
    if (used != parts[1].size() - 1 || e.attempts < 0) return std::nullopt;
  } catch (...) {
    return std::nullopt;
  }
  if (parts.size() >= 3) {
    e.owner = WorkerId::parse(parts[2]);
    if (!e.owner) return std::nullopt;
  }
  if (parts.size() == 4) {
    e.recoverer = WorkerId::parse(parts[3]);
    if (!e.recoverer) return std::nullopt;
  }
  return e;
}

std::string_view toString(SpoolEvent::Kind kind) {
  switch (kind) {
    case SpoolEvent::Kind::Requeued: return "requeued";
    case SpoolEvent::Kind::Failed: return "failed";
    case SpoolEvent::Kind::Completed: return "completed";
    case SpoolEvent::Kind::Adopted: return "adopted";
  }
  return "?";
}

// ----- Claim ----------------------------------------------------------------------

fs::path Claim::path() const { return root_ / "cur" / entry_.str(); }

json Claim::history() const {
  auto h = readJson(path() / kHistoryFile);
  return h && h->is_array() ? *h : json::array();
}

bool Claim::stillOwned() const {
  std::error_code ec;
  return fs::is_directory(path(), ec);
}

namespace {

// Write result.json into the ticket we own and move it to done/ or failed/.
Claim::Result finishInto(const fs::path& root, const fs::path& ticketDir, const std::string& ticket,
                         std::string_view sub, const json& manifest) {
  try {
    durable::writeFileAtomic(ticketDir / std::string(kResultManifestName), manifest.dump(2) + "\n");
  } catch (const std::system_error&) {
    std::error_code ec;
    if (!fs::exists(ticketDir, ec)) return Claim::Result::LostClaim;
    throw;
  }
  const fs::path dest = root / std::string(sub) / ticket;
  const int err = durable::renameConfirmed(ticketDir, dest);
  if (err == ENOENT) return Claim::Result::LostClaim;
  if (err == EEXIST || err == ENOTEMPTY) {
    // A recoverer finished this ticket already (it saw our publication).
    durable::removeAllQuiet(ticketDir);
    return Claim::Result::Ok;
  }
  if (err != 0) throw std::system_error(err, std::generic_category(), "cannot move ticket to " + dest.string());
  durable::syncPath(dest.parent_path());
  durable::syncPath(ticketDir.parent_path());
  return Claim::Result::Ok;
}

json withClaim(json manifest, const EntryName& e) {
  manifest["ticket"] = e.ticket;
  manifest["claim"] = e.claimName();
  manifest["attempt"] = std::max(1, e.attempts);
  return manifest;
}

}  // namespace

Claim::Result Claim::publishDone(const json& manifestIn) {
  if (stagingDir_.empty()) throw std::logic_error("publishDone: claim has no staging directory");
  const json manifest = withClaim(manifestIn, entry_);
  if (publishStagedDirectory(stagingDir_, outputDir_, manifest, entry_.claimName()) == PublishResult::StagingGone)
    return Result::LostClaim;
  // Published: from here on the ticket IS done. If a recoverer takes the claim
  // now it sees result.json naming this claim and finishes the bookkeeping.
  for (int tries = 0;; ++tries) {
    try {
      finishInto(root_, path(), entry_.ticket, "done", manifest);
      break;
    } catch (const std::exception& e) {
      if (tries >= 3) {
        // Leave the claim for recovery (it completes published claims).
        bookkeepingPending_ = true;
        spdlog::error("published {} but cannot move ticket {} to done/: {}", outputDir_.string(), entry_.ticket,
                      e.what());
        break;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(100 << tries));
    }
  }
  return Result::Ok;
}

void Claim::removeStagingAndCreatedParents() {
  if (!stagingDir_.empty()) durable::removeAllQuiet(stagingDir_);
  std::error_code ec;
  for (auto it = createdParents_.rbegin(); it != createdParents_.rend(); ++it) fs::remove(*it, ec);  // only if empty
}

Claim::Result Claim::finishFailed(const json& manifest) {
  removeStagingAndCreatedParents();
  return finishInto(root_, path(), entry_.ticket, "failed", withClaim(manifest, entry_));
}

Claim::RequeueResult Claim::requeue(bool countAttempt, int maxAttempts, const json& failureManifest,
                                    const json& historyEntry) {
  try {
    appendHistory(path(), historyEntry);
  } catch (const std::system_error&) {
    if (!stillOwned()) return RequeueResult::LostClaim;
    throw;
  }
  const int made = countAttempt ? entry_.attempts : std::max(0, entry_.attempts - 1);
  if (countAttempt && made >= maxAttempts)
    return finishFailed(failureManifest) == Result::Ok ? RequeueResult::Failed : RequeueResult::LostClaim;
  removeStagingAndCreatedParents();
  const fs::path dest = root_ / "new" / EntryName{entry_.ticket, made, std::nullopt, std::nullopt}.str();
  const int err = durable::renameConfirmed(path(), dest);
  if (err == ENOENT) return RequeueResult::LostClaim;
  if (err != 0) throw std::system_error(err, std::generic_category(), "cannot requeue to " + dest.string());
  durable::syncPath(dest.parent_path());
  durable::syncPath(path().parent_path());
  return RequeueResult::Requeued;
}

// ----- Spool ----------------------------------------------------------------------

Spool::Spool(fs::path root) : root_(fs::absolute(std::move(root)).lexically_normal()) {
  for (const char* sub : {"tmp", "new", "cur", "done", "failed", "hb"}) fs::create_directories(root_ / sub);
}

std::string Spool::submit(const json& resolvedSpec, const std::string& jobId) {
  const std::string ticket = makeTicket(jobId);
  const WorkerId me = WorkerId::forThisProcess();
  const fs::path tmp = dir("tmp") / (ticket + std::string(kSubmitMarker) + me.str());
  fs::create_directory(tmp);
  try {
    durable::writeFileAtomic(tmp / kSpecFile, resolvedSpec.dump(2) + "\n");
    const json info{{"ticket", ticket},
                    {"job_id", jobId},
                    {"submitted_at", durable::isoTimeUtc(std::chrono::system_clock::now())},
                    {"submitted_by", {{"host", me.host}, {"pid", me.pid}, {"user", userName()}}}};
    durable::writeFileAtomic(tmp / kTicketFile, info.dump(2) + "\n");
    durable::syncPath(tmp);
    const fs::path dest = dir("new") / EntryName{ticket, 0, std::nullopt, std::nullopt}.str();
    const int err = durable::renameConfirmed(tmp, dest);
    if (err != 0) throw std::system_error(err, std::generic_category(), "cannot enqueue into " + dest.string());
    durable::syncPath(dir("new"));
    durable::syncPath(dir("tmp"));
  } catch (...) {
    durable::removeAllQuiet(tmp);
    throw;
  }
  return ticket;
}

void Spool::registerWorker(const WorkerId& me, milliseconds lease) {
  const json info{{"host", me.host},
                  {"pid", me.pid},
                  {"started_at", durable::isoTimeUtc(std::chrono::system_clock::now())},
                  {"lease_ms", lease.count()},
                  {"version", softwareVersion()}};
  durable::writeFileAtomic(dir("hb") / me.str(), info.dump() + "\n");
}

bool Spool::heartbeat(const WorkerId& me, milliseconds lease) {
  const fs::path hb = dir("hb") / me.str();
  const int err = durable::touchNow(hb);
  if (err == 0) return true;
  if (err == ENOENT) {
    try {
      registerWorker(me, lease);
      return true;
    } catch (...) {
      return false;
    }
  }
  return false;
}

void Spool::unregisterWorker(const WorkerId& me) {
  std::error_code ec;
  fs::remove(dir("hb") / me.str(), ec);
  fs::remove(dir("tmp") / (".clock~" + me.str()), ec);
}

fs::file_time_type Spool::fileSystemNow(const WorkerId& me) const {
  const fs::path probe = root_ / "tmp" / (".clock~" + me.str());
  int err = durable::touchNow(probe);
  if (err == ENOENT) {
    std::ofstream(probe).put('\n');
    err = durable::touchNow(probe);
  }
  if (err == 0)
    if (auto t = durable::mtime(probe)) return *t;
  return fs::file_time_type::clock::now();
}

std::optional<Claim> Spool::claimNext(const WorkerId& me, milliseconds retryBackoff) {
  std::vector<EntryName> queued;
  const auto now = retryBackoff.count() > 0 ? fileSystemNow(me) : fs::file_time_type{};
  for (const auto& n : listNames(dir("new"))) {
    auto e = EntryName::parse(n);
    if (!e || e->owner) continue;
    std::error_code ec;
    if (!fs::is_directory(dir("new") / n, ec)) continue;
    if (retryBackoff.count() > 0 && e->attempts > 0) {
      const milliseconds wait =
          std::min<milliseconds>(retryBackoff * (1LL << std::min(e->attempts - 1, 20)), std::chrono::minutes(10));
      if (const auto mt = durable::mtime(dir("new") / n); mt && now - *mt < wait) continue;
    }
    queued.push_back(*e);
  }
  std::sort(queued.begin(), queued.end(),
            [](const EntryName& a, const EntryName& b) { return ticketOrderKey(a.ticket) < ticketOrderKey(b.ticket); });

  for (const auto& q : queued) {
    const fs::path src = dir("new") / q.str();
    Claim c;
    c.root_ = root_;
    c.entry_ = EntryName{q.ticket, q.attempts + 1, me, std::nullopt};

    auto text = durable::readFile(src / kSpecFile);
    if (!text) {
      std::error_code ec;
      if (!fs::exists(src, ec)) continue;  // taken by another worker meanwhile
      c.specError_ = "cannot read spec.json of the ticket";
      c.spec_ = nullptr;
    } else if (auto deep = jsonBeyondLimits(*text)) {
      c.spec_ = nullptr;
      c.specError_ = "invalid JSON: " + *deep;
    } else {
      std::vector<std::string> duplicates;
      try {
        c.spec_ = parseJsonNotingDuplicates(*text, duplicates);
        if (!duplicates.empty()) {
          c.specError_ = duplicateKeysText(duplicates);
          c.spec_ = nullptr;
        }
      } catch (const json::exception& e) {  // parse_error, and out_of_range for 1e400
        c.spec_ = nullptr;
        std::string what = e.what();
        if (auto pos = what.find("] "); pos != std::string::npos) what = what.substr(pos + 2);
        // The message quotes raw bytes; the result manifest must stay valid UTF-8.
        c.specError_ = "invalid JSON: " + validUtf8(what);
      }
    }

    // The staging directory exists BEFORE the claim does: a recoverer that
    // finds no staging directory for a claim knows it was published or revoked.
    c.outputDir_ = outputDirOf(c.spec_);
    if (!c.outputDir_.empty() && outputGuard_ && !outputGuard_(c.outputDir_)) {
      // Outside the worker's output roots: create nothing there; the worker fails the ticket.
      c.stagingError_ = "the output directory is outside the allowed output roots: " + c.outputDir_.string();
    } else if (!c.outputDir_.empty()) {
      const fs::path staging = stagingDirFor(c.outputDir_, c.entry_.claimName());
      std::error_code ec;
      for (fs::path p = c.outputDir_.parent_path(); !p.empty() && !fs::exists(p, ec); p = p.parent_path()) {
        c.createdParents_.insert(c.createdParents_.begin(), p);
        if (p == p.root_path()) break;
      }
      fs::create_directories(c.outputDir_.parent_path(), ec);
      if (!ec) fs::create_directory(staging, ec);
      if (ec)
        c.stagingError_ = fmt::format("cannot create the staging directory {}: {}", staging.string(), ec.message());
      else
        c.stagingDir_ = staging;
    } else if (c.specError_.empty()) {
      c.stagingError_ = "the spec has no absolute outputs.directory";
    }

    const fs::path dest = c.path();
    const int err = durable::renameConfirmed(src, dest);
    if (err != 0) {
      if (!c.stagingDir_.empty()) durable::removeAllQuiet(c.stagingDir_);
      if (err == ENOENT) continue;  // another worker won the race
      throw std::system_error(err, std::generic_category(), "cannot claim " + src.string());
    }
    durable::syncPath(dir("cur"));
    durable::syncPath(dir("new"));
    try {
      durable::writeFileAtomic(dest / kClaimedFile,
                               json{{"owner", me.str()},
                                    {"claimed_at", durable::isoTimeUtc(std::chrono::system_clock::now())}}
                                       .dump() +
                                   "\n");
    } catch (...) {
      // Informational only (status shows the claim's age).
    }
    if (auto info = readJson(dest / kTicketFile))
      if (info->contains("submitted_at") && (*info)["submitted_at"].is_string())
        c.submittedAt_ = durable::parseIsoTimeUtc((*info)["submitted_at"].get<std::string>());
    if (!c.submittedAt_) c.submittedAt_ = ticketTime(c.entry_.ticket);
    return c;
  }
  return std::nullopt;
}

namespace {

// Move a half-finished adoption (tmp/<ticket>.adopt~<owner>/dropped.json) into new/.
bool completeAdoption(const fs::path& root, const fs::path& adoptDir, const std::string& ticket,
                      const Spool::Resolver& resolve) {
  auto text = durable::readFile(adoptDir / kDroppedFile);
  if (!text) return false;
  // Too deep to handle safely (jobs/spec/json_limits.hpp): kept as text like invalid JSON.
  std::string specText = *text;  // invalid JSON stays as is: the worker reports it
  std::string jobId = ticket.substr(0, ticket.find('+'));
  json raw(json::value_t::discarded);
  std::vector<std::string> duplicates;
  if (!jsonBeyondLimits(*text)) {
    try {
      raw = parseJsonNotingDuplicates(*text, duplicates);
    } catch (const json::exception&) {
    }
  }
  // Duplicate keys: the text stays as dropped (resolving would keep one of
  // them silently); the claim refuses it, as validate and submit do.
  if (!raw.is_discarded() && duplicates.empty()) {
    json resolved = raw;
    try {
      if (resolve) resolved = resolve(raw);
    } catch (...) {
      resolved = raw;
    }
    specText = resolved.dump(2) + "\n";
  }
  durable::writeFileAtomic(adoptDir / kSpecFile, specText);
  const json info{{"ticket", ticket},
                  {"job_id", jobId},
                  {"submitted_at", durable::isoTimeUtc(std::chrono::system_clock::now())},
                  {"submitted_by", {{"host", durable::hostName()}, {"pid", static_cast<long>(::getpid())}, {"user", "(dropped file)"}}}};
  durable::writeFileAtomic(adoptDir / kTicketFile, info.dump(2) + "\n");
  durable::syncPath(adoptDir);
  const fs::path dest = root / "new" / EntryName{ticket, 0, std::nullopt, std::nullopt}.str();
  const int err = durable::renameConfirmed(adoptDir, dest);
  if (err != 0) return false;
  durable::syncPath(dest.parent_path());
  return true;
}

}  // namespace

std::vector<SpoolEvent> Spool::adoptDropped(const WorkerId& me, const Resolver& resolve, milliseconds minAge) {
  std::vector<SpoolEvent> events;
  const auto now = fileSystemNow(me);
  for (const auto& n : listNames(dir("new"))) {
    const fs::path f = dir("new") / n;
    std::error_code ec;
    if (!fs::is_regular_file(f, ec) || fs::path(n).extension() != ".json") continue;
    const auto mt = durable::mtime(f);
    if (!mt || now - *mt < minAge) continue;

    std::string jobId = fs::path(n).stem().string();
    if (auto raw = readJson(f))
      if (raw->is_object() && raw->contains("job_id") && (*raw)["job_id"].is_string())
        jobId = (*raw)["job_id"].get<std::string>();
    const std::string ticket = makeTicket(jobId);
    const fs::path adoptDir = dir("tmp") / (ticket + std::string(kAdoptMarker) + me.str());
    fs::create_directory(adoptDir, ec);
    if (ec) continue;
    // The grab: only one worker's rename of the dropped file succeeds.
    if (durable::renameConfirmed(f, adoptDir / kDroppedFile) != 0) {
      durable::removeAllQuiet(adoptDir);
      continue;
    }
    durable::syncPath(dir("new"));
    if (completeAdoption(root_, adoptDir, ticket, resolve))
      events.push_back({SpoolEvent::Kind::Adopted, ticket, "from dropped file " + n});
  }
  return events;
}

bool Spool::ownerStale(const WorkerId& owner, const RecoveryOptions& options, fs::file_time_type now) const {
  const fs::path hb = dir("hb") / owner.str();
  const auto mt = durable::mtime(hb);
  if (!mt) return true;  // registered before any claim; gone means dead
  milliseconds lease = options.lease;
  if (auto info = readJson(hb); info && info->contains("lease_ms") && (*info)["lease_ms"].is_number_integer())
    lease = std::max(lease, milliseconds((*info)["lease_ms"].get<long long>()));
  if (now - *mt > lease) return true;
  if (options.sameHostLiveness && owner.host == durable::hostName() && !pidAlive(owner.pid)) return true;
  return false;
}

std::vector<SpoolEvent> Spool::recoverStale(const WorkerId& me, const RecoveryOptions& options) {
  std::vector<SpoolEvent> events;
  const auto now = fileSystemNow(me);
  for (const auto& n : listNames(dir("cur"))) {
    auto e = EntryName::parse(n);
    if (!e || !e->owner) continue;
    const WorkerId& effective = e->recoverer ? *e->recoverer : *e->owner;
    if (effective == me) continue;
    if (!ownerStale(effective, options, now)) continue;
    EntryName grabbed = *e;
    grabbed.recoverer = me;
    // The grab: among concurrent recoverers (and the owner finishing), one rename wins.
    if (durable::renameConfirmed(dir("cur") / n, dir("cur") / grabbed.str()) != 0) continue;
    durable::syncPath(dir("cur"));
    try {
      if (auto ev = recoverEntry(me, grabbed, options)) events.push_back(*ev);
    } catch (const std::exception& ex) {
      spdlog::warn("recovering {} failed: {} (another worker will retry after the lease)", grabbed.str(), ex.what());
    }
  }
  sweep(me, options, now);
  return events;
}

std::optional<SpoolEvent> Spool::recoverEntry(const WorkerId& me, const EntryName& grabbed,
                                              const RecoveryOptions& options) {
  const fs::path ticketDir = dir("cur") / grabbed.str();
  const std::string claimName = grabbed.claimName();
  const json spec = readJson(ticketDir / kSpecFile).value_or(json(nullptr));
  const fs::path out = outputDirOf(spec);

  // 1. Revoke the owner's staging directory: after this rename the owner can
  //    never publish (its publication is a rename of that same directory).
  if (!out.empty()) {
    const fs::path staging = stagingDirFor(out, claimName);
    const fs::path revoked = fs::path(staging.string() + ".revoked~" + me.str());
    if (durable::renameConfirmed(staging, revoked) == 0) durable::removeAllQuiet(revoked);
    // Leftovers of earlier recoverers that died half-way.
    const std::string prefix = staging.filename().string() + ".revoked~";
    std::error_code ec;
    for (auto it = fs::directory_iterator(staging.parent_path(), ec); !ec && it != fs::directory_iterator();
         it.increment(ec))
      if (it->path().filename().string().rfind(prefix, 0) == 0) durable::removeAllQuiet(it->path());
  }

  // 2. Did the owner publish before it died? Its result.json names its claim.
  if (!out.empty()) {
    if (auto published = readJson(out / std::string(kResultManifestName));
        published && published->is_object() && published->value("claim", std::string{}) == claimName) {
      durable::writeFileAtomic(ticketDir / std::string(kResultManifestName), published->dump(2) + "\n");
      const fs::path dest = dir("done") / grabbed.ticket;
      const int err = durable::renameConfirmed(ticketDir, dest);
      if (err == EEXIST || err == ENOTEMPTY) durable::removeAllQuiet(ticketDir);
      else if (err != 0) throw std::system_error(err, std::generic_category(), "cannot move to " + dest.string());
      durable::syncPath(dir("done"));
      return SpoolEvent{SpoolEvent::Kind::Completed, grabbed.ticket,
                        "owner " + grabbed.owner->str() + " had published before it stopped"};
    }
  }

  // 3. Not published: the attempt is lost. Requeue or give up; at once when
  //    the ticket killed its worker (its crash note, jobs/service/crash_note.hpp): the
  //    next attempt would kill the next worker.
  std::error_code ec;
  fs::remove(ticketDir / std::string(kResultManifestName), ec);
  const auto crash = readCrashNote(ticketDir / kCrashNoteFile);
  const std::string reason =
      crash ? fmt::format("the ticket killed its worker {} on attempt {} ({}); not retried, since it would kill the "
                          "next worker too: check the spec and inputs, or run it with `volstyle run` to reproduce",
                          grabbed.owner->str(), grabbed.attempts, *crash)
            : fmt::format("lease expired on attempt {}: worker {} stopped heartbeating", grabbed.attempts,
                          grabbed.owner->str());
  appendHistory(ticketDir, json{{"attempt", grabbed.attempts},
                                {"owner", grabbed.owner->str()},
                                {"outcome", crash ? "worker_crashed" : "lease_expired"},
                                {"exit_code", 1},
                                {"message", reason},
                                {"recovered_by", me.str()},
                                {"at", durable::isoTimeUtc(std::chrono::system_clock::now())}});
  if (crash || grabbed.attempts >= options.maxAttempts) {
    ManifestInfo info;
    info.jobId = grabbed.jobId();
    info.ticket = grabbed.ticket;
    info.claim = claimName;
    info.attempt = grabbed.attempts;
    info.done = false;
    info.exitCode = 1;
    info.message = crash ? reason : fmt::format("gave up after {} attempts; last: {}", grabbed.attempts, reason);
    info.startedAt = info.finishedAt = std::chrono::system_clock::now();
    info.submittedAt = ticketTime(grabbed.ticket);
    info.spec = spec.is_object() ? spec : json::object();
    info.history = readJson(ticketDir / kHistoryFile).value_or(json::array());
    durable::writeFileAtomic(ticketDir / std::string(kResultManifestName), makeResultManifest(info).dump(2) + "\n");
    const fs::path dest = dir("failed") / grabbed.ticket;
    const int err = durable::renameConfirmed(ticketDir, dest);
    if (err == EEXIST || err == ENOTEMPTY) durable::removeAllQuiet(ticketDir);
    else if (err != 0) throw std::system_error(err, std::generic_category(), "cannot move to " + dest.string());
    durable::syncPath(dir("failed"));
    return SpoolEvent{SpoolEvent::Kind::Failed, grabbed.ticket, info.message};
  }
  const fs::path dest = dir("new") / EntryName{grabbed.ticket, grabbed.attempts, std::nullopt, std::nullopt}.str();
  const int err = durable::renameConfirmed(ticketDir, dest);
  if (err != 0) throw std::system_error(err, std::generic_category(), "cannot requeue to " + dest.string());
  durable::syncPath(dir("new"));
  durable::syncPath(dir("cur"));
  return SpoolEvent{SpoolEvent::Kind::Requeued, grabbed.ticket, reason};
}

void Spool::sweep(const WorkerId& me, const RecoveryOptions& options, fs::file_time_type now) {
  const auto longAgo = std::max<milliseconds>(options.lease * 10, milliseconds(60000));
  std::vector<std::string> claimants;
  for (const auto& n : listNames(dir("cur")))
    if (auto e = EntryName::parse(n)) {
      if (e->owner) claimants.push_back(e->owner->str());
      if (e->recoverer) claimants.push_back(e->recoverer->str());
    }
  // Heartbeats of workers dead for long, that own nothing.
  for (const auto& n : listNames(dir("hb"))) {
    if (n == me.str() || std::find(claimants.begin(), claimants.end(), n) != claimants.end()) continue;
    const auto mt = durable::mtime(dir("hb") / n);
    if (mt && now - *mt > longAgo) {
      std::error_code ec;
      fs::remove(dir("hb") / n, ec);
      fs::remove(dir("tmp") / (".clock~" + n), ec);
    }
  }
  // tmp/: adoptions whose worker died half-way are completed; aborted
  // submissions are removed once old.
  std::error_code ec;
  for (auto it = fs::directory_iterator(dir("tmp"), ec); !ec && it != fs::directory_iterator(); it.increment(ec)) {
    const std::string n = it->path().filename().string();
    if (n.rfind(".clock~", 0) == 0) {
      const auto mt = durable::mtime(it->path());
      if (n != ".clock~" + me.str() && mt && now - *mt > longAgo) durable::removeAllQuiet(it->path());
      continue;
    }
    if (const auto a = n.rfind(kAdoptMarker); a != std::string::npos) {
      auto owner = WorkerId::parse(n.substr(a + kAdoptMarker.size()));
      if (owner && !(*owner == me) && ownerStale(*owner, options, now))
        completeAdoption(root_, it->path(), n.substr(0, a), nullptr);
      continue;
    }
    const auto mt = durable::mtime(it->path());
    if (mt && now - *mt > std::max<milliseconds>(longAgo, milliseconds(3600 * 1000))) durable::removeAllQuiet(it->path());
  }
}

bool Spool::idle() const {
  for (const auto& n : listNames(dir("new"))) {
    if (EntryName::parse(n)) return false;
    if (fs::path(n).extension() == ".json") return false;
  }
  for (const auto& n : listNames(dir("cur")))
    if (EntryName::parse(n)) return false;
  return true;
}

SpoolStatus Spool::status(milliseconds lease, std::size_t maxFinished) const {
  SpoolStatus s;
  s.root = root_;
  const WorkerId probe{durable::hostName(), static_cast<long>(::getpid()), "status"};
  const auto fsNow = fileSystemNow(probe);
  {
    std::error_code ec;
    fs::remove(dir("tmp") / (".clock~" + probe.str()), ec);
  }
  const auto sysNow = std::chrono::system_clock::now();
  auto sinceTime = [&](std::optional<std::chrono::system_clock::time_point> t) {
    return t ? std::chrono::duration<double>(sysNow - *t).count() : 0.0;
  };

  for (const auto& n : listNames(dir("new"))) {
    StatusEntry e;
    e.state = StatusEntry::State::Queued;
    if (auto name = EntryName::parse(n); name && !name->owner) {
      e.ticket = name->ticket;
      e.jobId = name->jobId();
      e.attempts = name->attempts;
      e.ageSeconds = sinceTime(ticketTime(name->ticket));
    } else if (fs::path(n).extension() == ".json") {
      e.ticket = n;
      e.jobId = fs::path(n).stem().string();
      e.dropped = true;
      if (auto mt = durable::mtime(dir("new") / n)) e.ageSeconds = secondsBetween(fsNow, *mt);
    } else {
      continue;
    }
    s.queued.push_back(e);
  }
  std::sort(s.queued.begin(), s.queued.end(),
            [](const StatusEntry& a, const StatusEntry& b) { return ticketOrderKey(a.ticket) < ticketOrderKey(b.ticket); });

  RecoveryOptions ro;
  ro.lease = lease;
  for (const auto& n : listNames(dir("cur"))) {
    auto name = EntryName::parse(n);
    if (!name || !name->owner) continue;
    StatusEntry e;
    e.state = StatusEntry::State::Running;
    e.ticket = name->ticket;
    e.jobId = name->jobId();
    e.attempts = name->attempts;
    e.owner = name->owner;
    e.recoverer = name->recoverer;
    if (auto c = readJson(dir("cur") / n / kClaimedFile); c && c->contains("claimed_at") && (*c)["claimed_at"].is_string())
      e.ageSeconds = sinceTime(durable::parseIsoTimeUtc((*c)["claimed_at"].get<std::string>()));
    const WorkerId& effective = name->recoverer ? *name->recoverer : *name->owner;
    if (auto mt = durable::mtime(dir("hb") / effective.str())) e.heartbeatAgeSeconds = secondsBetween(fsNow, *mt);
    e.stale = ownerStale(effective, ro, fsNow);
    s.running.push_back(e);
  }

  auto finished = [&](const char* sub, StatusEntry::State state, std::vector<StatusEntry>& out, std::size_t& total) {
    std::vector<std::pair<fs::file_time_type, std::string>> names;
    for (const auto& n : listNames(dir(sub)))
      if (auto mt = durable::mtime(dir(sub) / n)) names.emplace_back(*mt, n);
    total = names.size();
    std::sort(names.begin(), names.end(), [](const auto& a, const auto& b) { return a.first > b.first; });
    if (names.size() > maxFinished) names.resize(maxFinished);
    for (const auto& [mt, n] : names) {
      StatusEntry e;
      e.state = state;
      e.ticket = n;
      e.jobId = n.substr(0, n.find('+'));
      e.ageSeconds = secondsBetween(fsNow, mt);
      if (auto r = readJson(dir(sub) / n / std::string(kResultManifestName)); r && r->is_object()) {
        e.exitCode = r->value("exit_code", 0);
        e.message = r->value("message", std::string{});
        e.outputDirectory = r->value("output_directory", std::string{});
        e.attempts = r->value("attempt", 0);
        if (r->contains("timings") && (*r)["timings"].is_object())
          e.finishedAt = (*r)["timings"].value("finished_at", std::string{});
      }
      out.push_back(e);
    }
  };
  finished("done", StatusEntry::State::Done, s.done, s.doneTotal);
  finished("failed", StatusEntry::State::Failed, s.failed, s.failedTotal);
  return s;
}

json SpoolStatus::toJson() const {
  auto entry = [](const StatusEntry& e) {
    json j{{"ticket", e.ticket}, {"job_id", e.jobId}, {"attempts", e.attempts}, {"age_s", e.ageSeconds}};
    if (e.owner) j["owner"] = {{"host", e.owner->host}, {"pid", e.owner->pid}, {"id", e.owner->str()}};
    if (e.recoverer) j["recovering_by"] = e.recoverer->str();
    if (e.state == StatusEntry::State::Running) {
      j["heartbeat_age_s"] = e.heartbeatAgeSeconds ? json(*e.heartbeatAgeSeconds) : json(nullptr);
      j["stale"] = e.stale;
    }
    if (e.state == StatusEntry::State::Done || e.state == StatusEntry::State::Failed) {
      j["exit_code"] = e.exitCode;
      j["message"] = e.message;
      j["finished_at"] = e.finishedAt;
      if (!e.outputDirectory.empty()) j["output_directory"] = e.outputDirectory;
    }
    if (e.dropped) j["dropped_file"] = true;
    return j;
  };
  json j{{"spool", root.string()},
         {"counts",
          {{"queued", queued.size()}, {"running", running.size()}, {"done", doneTotal}, {"failed", failedTotal}}}};
  for (const auto& [key, list] : {std::pair<const char*, const std::vector<StatusEntry>*>{"queued", &queued},
                                  {"running", &running},
                                  {"done", &done},
                                  {"failed", &failed}}) {
    json arr = json::array();
    for (const auto& e : *list) arr.push_back(entry(e));
    j[key] = arr;
  }
  return j;
}

std::string SpoolStatus::format() const {
  std::string out = fmt::format("spool {}: {} queued, {} running, {} done, {} failed\n", root.string(), queued.size(),
                                running.size(), doneTotal, failedTotal);
  if (!queued.empty()) {
    out += "\nqueued:\n";
    for (const auto& e : queued)
      out += e.dropped ? fmt::format("  {}  (dropped file, waiting to be adopted)\n", e.ticket)
                       : fmt::format("  {}  attempts {}  waiting {}\n", e.ticket, e.attempts, ageText(e.ageSeconds));
  }
  if (!running.empty()) {
    out += "\nrunning:\n";
    for (const auto& e : running) {
      std::string hb = e.heartbeatAgeSeconds ? "heartbeat " + ageText(*e.heartbeatAgeSeconds) + " ago" : "no heartbeat";
      out += fmt::format("  {}  attempt {}  on {} pid {}  for {}  {}{}{}\n", e.ticket, e.attempts, e.owner->host,
                         e.owner->pid, ageText(e.ageSeconds), hb, e.stale ? "  STALE (will be requeued)" : "",
                         e.recoverer ? "  being recovered by " + e.recoverer->str() : "");
    }
  }
  if (!done.empty()) {
    out += done.size() < doneTotal ? fmt::format("\ndone (newest {} of {}):\n", done.size(), doneTotal) : "\ndone:\n";
    for (const auto& e : done)
      out += fmt::format("  {}  {} ago  {}{}\n", e.ticket, ageText(e.ageSeconds),
                         e.outputDirectory.empty() ? "" : "-> " + e.outputDirectory, e.message.empty() ? "" : "  " + e.message);
  }
  if (!failed.empty()) {
    out += failed.size() < failedTotal ? fmt::format("\nfailed (newest {} of {}):\n", failed.size(), failedTotal)
                                       : "\nfailed:\n";
    for (const auto& e : failed)
      out += fmt::format("  {}  {} ago  exit {} ({}): {}\n", e.ticket, ageText(e.ageSeconds), e.exitCode,
                         exitCodeName(e.exitCode), e.message);
  }
  return out;
}

}  // namespace volstyle::jobs
