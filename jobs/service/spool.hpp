#pragma once
// The spool: a maildir-like file queue on a local or shared file system.
// No daemon, no RPC, no locks: every state change is one rename(2).
//
//   SPOOL/tmp/     submissions and adoptions being assembled
//   SPOOL/new/     queued tickets            <ticket>~a<N>
//   SPOOL/cur/     claimed tickets           <ticket>~a<N>~<owner>
//                  being recovered           <ticket>~a<N>~<owner>~<recoverer>
//   SPOOL/done/    finished tickets          <ticket>/ (spec.json, result.json)
//   SPOOL/failed/  given-up tickets          <ticket>/ (spec.json, result.json, history.json)
//   SPOOL/hb/      one heartbeat file per live worker   <owner>
//
// A ticket is a directory holding spec.json (the resolved spec), ticket.json
// (who submitted it, when) and history.json (earlier attempts). Its name is
// "<job_id>+<UTC stamp>-<random>"; N counts the attempts made so far; an owner
// is "<host>@<pid>.<nonce>". See jobs/README.md for the protocol and its
// guarantees (at-least-once execution, exactly-once publication).

#include <chrono>
#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

namespace volstyle::jobs {

/// A worker process: "<host>@<pid>.<nonce>". The random nonce tells apart
/// processes that reuse a pid.
struct WorkerId {
  std::string host;
  long pid = 0;
  std::string nonce;

  std::string str() const;
  static std::optional<WorkerId> parse(std::string_view text);
  /// This process, with a fresh nonce.
  static WorkerId forThisProcess();
  bool operator==(const WorkerId&) const = default;
};

/// The name of a ticket directory in new/ or cur/.
struct EntryName {
  std::string ticket;
  int attempts = 0;                  ///< new/: attempts made; cur/: the running attempt (1-based)
  std::optional<WorkerId> owner;     ///< cur/ only
  std::optional<WorkerId> recoverer; ///< cur/ only, while a stale claim is being recovered

  std::string str() const;
  /// "<ticket>~a<N>~<owner>": identifies one attempt (names its staging directory).
  std::string claimName() const;
  std::string jobId() const;  ///< the part of the ticket before '+'
  static std::optional<EntryName> parse(std::string_view name);
};

/// What a recovery / adoption pass did, for logs and tests.
struct SpoolEvent {
  enum class Kind {
    Requeued,   ///< a stale claim went back to new/
    Failed,     ///< a stale claim ran out of attempts and went to failed/
    Completed,  ///< a stale claim had already published; moved to done/
    Adopted,    ///< a bare JSON file dropped into new/ became a ticket
  };
  Kind kind;
  std::string ticket;
  std::string detail;
};
std::string_view toString(SpoolEvent::Kind kind);

/// A ticket this worker claimed (cur/<name>). Exactly one of publishDone,
/// finishFailed or requeue should end it.
class Claim {
 public:
  const std::string& ticket() const { return entry_.ticket; }
  std::string jobId() const { return entry_.jobId(); }
  int attempt() const { return entry_.attempts; }
  const EntryName& entry() const { return entry_; }
  std::string name() const { return entry_.str(); }
  std::filesystem::path path() const;

  /// spec.json as stored (resolved at submit); null if unreadable (see specError()).
  const nlohmann::json& spec() const { return spec_; }
  const std::string& specError() const { return specError_; }
  /// Final output directory (spec's outputs.directory) and the staging
  /// directory created for this attempt before the claim; empty if the spec
  /// has no usable output directory or it could not be created (stagingError()).
  const std::filesystem::path& outputDir() const { return outputDir_; }
  const std::filesystem::path& stagingDir() const { return stagingDir_; }
  const std::string& stagingError() const { return stagingError_; }
  std::optional<std::chrono::system_clock::time_point> submittedAt() const { return submittedAt_; }
  /// Earlier attempts (history.json), an array.
  nlohmann::json history() const;

  /// The claim is still ours (a recoverer has not taken it).
  bool stillOwned() const;
  /// publishDone published but could not move the ticket to done/; the claim
  /// is left for recovery, which completes it once this worker's heartbeat
  /// stops (the worker should exit).
  bool bookkeepingPending() const { return bookkeepingPending_; }

  enum class Result { Ok, LostClaim };
  /// Publish the staging directory as the output directory with `manifest`
  /// as result.json (written last), then move the ticket to done/.
  /// LostClaim: the claim was recovered by another worker first; nothing was
  /// published and the staging directory is gone.
  Result publishDone(const nlohmann::json& manifest);
  /// Move the ticket to failed/ with `manifest` (status failed) as result.json.
  Result finishFailed(const nlohmann::json& manifest);

  enum class RequeueResult { Requeued, Failed, LostClaim };
  /// Put the ticket back into new/. countAttempt=false (the worker was told to
  /// stop) leaves the attempt count unchanged. When counted attempts reach
  /// maxAttempts the ticket goes to failed/ with `failureManifest` instead.
  RequeueResult requeue(bool countAttempt, int maxAttempts, const nlohmann::json& failureManifest,
                        const nlohmann::json& historyEntry);

 private:
  friend class Spool;
  std::filesystem::path root_;
  EntryName entry_;
  nlohmann::json spec_;
  std::string specError_;
  std::filesystem::path outputDir_, stagingDir_;
  // Parents of the output directory this claim created for its staging
  // directory (outermost first): a ticket that fails removes them again when
  // empty, so a refused ticket leaves nothing in the output tree.
  std::vector<std::filesystem::path> createdParents_;
  void removeStagingAndCreatedParents();
  std::string stagingError_;
  std::optional<std::chrono::system_clock::time_point> submittedAt_;
  bool bookkeepingPending_ = false;
};

struct StatusEntry {
  enum class State { Queued, Running, Done, Failed };
  State state = State::Queued;
  std::string ticket;
  std::string jobId;
  int attempts = 0;
  std::optional<WorkerId> owner;       ///< running only
  std::optional<WorkerId> recoverer;   ///< running only, while being recovered
  double ageSeconds = 0;               ///< queued: since submission; running: since the claim; done/failed: since finishing
  std::optional<double> heartbeatAgeSeconds;  ///< running: since the owner's last heartbeat (nullopt: none)
  bool stale = false;                  ///< running: heartbeat older than the lease
  int exitCode = 0;                    ///< done/failed
  std::string message;                 ///< done/failed (from result.json)
  std::string outputDirectory;         ///< done
  std::string finishedAt;              ///< done/failed
  bool dropped = false;                ///< queued: a bare JSON file not adopted yet
};

struct SpoolStatus {
  std::filesystem::path root;
  std::vector<StatusEntry> queued, running, done, failed;
  std::size_t doneTotal = 0, failedTotal = 0;  ///< done/failed may list only the newest

  nlohmann::json toJson() const;
  std::string format() const;
};

class Spool {
 public:
  /// Opens the spool at `root`, creating the directories if missing.
  explicit Spool(std::filesystem::path root);
  const std::filesystem::path& root() const { return root_; }
  std::filesystem::path dir(std::string_view sub) const { return root_ / std::string(sub); }

  /// Atomically enqueue `resolvedSpec` (write tmp/, fsync, rename into new/).
  /// Returns the ticket name.
  std::string submit(const nlohmann::json& resolvedSpec, const std::string& jobId);

  /// Worker liveness: hb/<owner>, touched by heartbeat(). `lease` is recorded
  /// so recoverers with a shorter lease still wait for this worker's.
  void registerWorker(const WorkerId& me, std::chrono::milliseconds lease);
  /// Touch hb/<me> (recreating it, with `lease`, if it vanished). Returns false on I/O error.
  bool heartbeat(const WorkerId& me, std::chrono::milliseconds lease = std::chrono::milliseconds(0));
  void unregisterWorker(const WorkerId& me);

  /// Claim the oldest queued ticket: create its staging directory, then
  /// rename new/<entry> to cur/<entry~owner>. std::nullopt if the queue is empty.
  /// A ticket requeued after k counted attempts is passed over until
  /// `retryBackoff` x 2^(k-1) (at most 10 minutes) has gone by since its
  /// requeue (the ticket directory's mtime, set when its history was
  /// appended), on the spool's file-system clock. Zero: at once.
  std::optional<Claim> claimNext(const WorkerId& me, std::chrono::milliseconds retryBackoff = {});
  /// Output directories claimNext may create a staging directory for; others
  /// get a stagingError and nothing is created (path confinement,
  /// jobs/guards/confinement.hpp). Unset: every absolute directory.
  void setOutputGuard(std::function<bool(const std::filesystem::path&)> allowed) { outputGuard_ = std::move(allowed); }

  /// Turn bare *.json files dropped into new/ (older than minAge, so a file
  /// still being copied is left alone) into tickets. `resolve` maps the raw
  /// spec to the resolved one (or returns it unchanged if it does not parse).
  using Resolver = std::function<nlohmann::json(const nlohmann::json& raw)>;
  std::vector<SpoolEvent> adoptDropped(const WorkerId& me, const Resolver& resolve, std::chrono::milliseconds minAge);

  struct RecoveryOptions {
    std::chrono::milliseconds lease{60000};
    int maxAttempts = 3;
    /// Also treat claims of dead processes on this host (kill(pid, 0) fails
    /// with ESRCH) as stale without waiting for the lease.
    bool sameHostLiveness = true;
  };
  /// Recover claims whose owner's heartbeat is older than the lease: revoke
  /// the owner's staging directory, then requeue (or fail, after maxAttempts)
  /// the ticket -- or, if the owner had already published, finish it in done/.
  /// Also removes leftovers of dead workers. Race-safe with any number of
  /// concurrent workers and recoverers.
  std::vector<SpoolEvent> recoverStale(const WorkerId& me, const RecoveryOptions& options);

  /// Listing of every state; done/failed limited to the newest `maxFinished`.
  SpoolStatus status(std::chrono::milliseconds lease, std::size_t maxFinished = static_cast<std::size_t>(-1)) const;
  /// Nothing queued (new/ has no tickets or dropped files) and nothing claimed.
  bool idle() const;

  /// "Now" according to the file system holding the spool (the clock that
  /// stamps heartbeat mtimes; on NFS the server's).
  std::filesystem::file_time_type fileSystemNow(const WorkerId& me) const;

 private:
  std::filesystem::path root_;
  std::function<bool(const std::filesystem::path&)> outputGuard_;
  std::optional<SpoolEvent> recoverEntry(const WorkerId& me, const EntryName& grabbed, const RecoveryOptions& options);
  bool ownerStale(const WorkerId& owner, const RecoveryOptions& options, std::filesystem::file_time_type now) const;
  void sweep(const WorkerId& me, const RecoveryOptions& options, std::filesystem::file_time_type now);
};

}  // namespace volstyle::jobs
