#pragma once
// Guards a claimed ticket must pass before it runs (serve): its paths are
// confined (jobs/confinement.hpp), and its output directory is not the output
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

#include <string>

#include "jobs/confinement.hpp"
#include "jobs/spec.hpp"
#include "jobs/spool.hpp"

namespace volstyle::jobs {

/// The ticket (in cur/, other than `claim`) whose spec names the same output
/// directory as `outputDir` after resolving, or "" if none.
std::string ticketInFlightWithOutput(const Spool& spool, const Claim& claim, const std::filesystem::path& outputDir);

/// Confine `spec`'s paths (replacing them by their resolved forms) and check
/// for a duplicate output directory. Returns "" when the ticket may run, else
/// the error line for its result.json (exit code 2).
std::string guardTicket(const Spool& spool, const Claim& claim, JobSpec& spec, const PathPolicy& paths);

}  // namespace volstyle::jobs
