#pragma once
// Guards a claimed ticket must pass before it runs (serve): its paths are
// confined (jobs/guards/confinement.hpp), and its output directory is not the output
// directory of another ticket in flight.
//
// Duplicate job ids. Tickets are named "<job_id>+<stamp>-<random>", so two
// submissions of one job id are two tickets; by default both write
// out/<job_id>. Publication is a rename of a complete staging directory, so
// files never mix, but two tickets running at once would race to publish and
// one done/ ticket would point at the other's output. The rule therefore is:
// a claimed ticket whose (resolved) output directory is also that of a ticket
// claimed by any worker right now fails with exit code 2, naming the other
// ticket. One that runs after the earlier one finished replaces its output
// as a whole (a resubmission; result.json says which ticket published it).
//
// Nested outputs. Publishing replaces a directory whole, so an output inside
// another job's output (out/ and out/keepme) is deleted when the outer job is
// published again. A ticket whose output directory contains or lies inside
// that of a ticket in flight fails here with exit code 2 naming both; one
// inside or around a published output is refused by the spec check and again
// at publication (jobs/service/result.hpp nestedOutputConflict).

#include <string>

#include "jobs/guards/confinement.hpp"
#include "jobs/spec/spec.hpp"
#include "jobs/service/spool.hpp"

namespace volstyle::jobs {

/// A ticket in flight whose output directory is, contains or lies inside a
/// given one (publishing either whole would replace or delete the other).
struct OutputInFlight {
  enum class Relation { None, Same, Inside, Contains };  ///< the given directory vs theirs
  std::string ticket;
  std::filesystem::path directory;  ///< theirs, resolved
  Relation relation = Relation::None;
};

/// The first ticket in cur/ (other than `claim`) whose resolved output
/// directory is, contains or lies inside `outputDir`.
OutputInFlight ticketInFlightNear(const Spool& spool, const Claim& claim, const std::filesystem::path& outputDir);

/// Confine `spec`'s paths (replacing them by their resolved forms) and check
/// for an output directory that is, contains or lies inside one in flight. Returns "" when the ticket may run, else
/// the error line for its result.json (exit code 2).
std::string guardTicket(const Spool& spool, const Claim& claim, JobSpec& spec, const PathPolicy& paths);

}  // namespace volstyle::jobs
