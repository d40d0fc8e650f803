#include "solve/bounded_lsq.hpp"

#include <fmt/format.h>

namespace volstyle::solve {

std::string_view name(Direction direction) {
  switch (direction) {
    case Direction::None: return "none";
    case Direction::Conjugate: return "conjugate";
    case Direction::Release: return "release";
  }
  return "?";
}

std::string_view name(StepKind kind) {
  switch (kind) {
    case StepKind::Start: return "start";
    case StepKind::Interior: return "interior";
    case StepKind::Projected: return "projected";
    case StepKind::ToBreakpoint: return "to-breakpoint";
  }
  return "?";
}

std::string_view name(StopReason reason) {
  switch (reason) {
    case StopReason::ProjectedGradient: return "projected-gradient";
    case StopReason::Residual: return "residual";
    case StopReason::MaxIterations: return "max-iterations";
    case StopReason::Stagnation: return "stagnation";
    case StopReason::Divergence: return "divergence";
    case StopReason::NonFinite: return "non-finite";
    case StopReason::ZeroCurvature: return "zero-curvature";
  }
  return "?";
}

std::string describe(const IterationRecord& record) {
  const ObjectiveTerms& f = record.objective;
  return fmt::format(
      "it {:3d}  f {:.9e} (data {:.3e} lap {:.3e} mag {:.3e} prior {:.3e})  |D r| {:.3e}  |Pg| {:.3e}  "
      "|rho| {:.3e}  {} step {:.3e} {} beta {:.3g}  free {}  W {:.1f} ms Wt {:.1f} ms L {:.1f} ms vec {:.1f} ms",
      record.iteration, f.total(), f.data, f.laplacian, f.magnitude, f.prior, record.residualNorm,
      record.projectedGradientNorm, record.releaseGradientNorm, name(record.direction), record.step,
      name(record.kind), record.beta, record.freeVariables,
      1e3 * record.seconds.applyW, 1e3 * record.seconds.applyWt, 1e3 * record.seconds.applyLaplacian,
      1e3 * record.seconds.vector);
}

}  // namespace volstyle::solve
