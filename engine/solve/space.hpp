// The operations the least-squares solvers (bounded_lsq.hpp) may perform, as a
// concept. A Space owns the operator pair W / Wᵀ, the Laplacian, the per-element
// bounds of the unknowns and the storage of vectors; the solver only sequences
// calls. HostSpace (host_space.hpp) is the double-precision reference; the
// Vulkan Space implements every op as one or two compute dispatches.
//
// Two vector sizes exist: "unknown" vectors (one entry per coefficient a_i,
// several stacked blocks for the joint emission+albedo problem) and "residual"
// vectors (one entry per constraint pixel component). Every op's operands have
// the sizes its comment names.
//
// Cost model the solver is written against: applyW / applyWt are ray marches
// (expensive), applyLaplacian is a stencil pass, the elementwise ops are
// bandwidth-bound, and each *reduction* op (dots, maxStep, allFinite) makes the
// host wait for the device once. The solver therefore batches every inner
// product that is needed at the same point into one `dots` call and never reads
// a vector element on the host.
//
// Aliasing: the solver never passes the same vector as two operands of one op.
// Timing: the solver measures wall time around each call; a Space that queues
// work asynchronously should wait inside applyW / applyWt if their time is to
// be told apart from the vector work (otherwise it shows up in the next
// reduction).
#pragma once

#include <concepts>
#include <span>

namespace volstyle::solve {

// One inner product for Space::dots: <*first, *second>. Both of the same size.
template <class Vec>
struct DotPair {
  const Vec* first;
  const Vec* second;
};

template <class S>
concept SolverSpace = requires(S& space, typename S::Vec& y, const typename S::Vec& x, const typename S::Vec& x2,
                               double alpha, double beta, std::span<const DotPair<typename S::Vec>> pairs,
                               std::span<double> results) {
  // A handle to device or host storage; moved, never copied by the solver.
  requires std::movable<typename S::Vec>;

  // New vectors, all zeros: one entry per unknown / per residual.
  { space.unknown() } -> std::same_as<typename S::Vec>;
  { space.residual() } -> std::same_as<typename S::Vec>;

  // y = W x: unknown -> residual (a render of the volume whose property is x).
  { space.applyW(x, y) } -> std::same_as<void>;
  // y = Wᵀ x: residual -> unknown. Must be the exact transpose of applyW.
  { space.applyWt(x, y) } -> std::same_as<void>;
  // y = L x: unknown -> unknown, L a symmetric discrete Laplacian (so LᵀL = L²).
  // Only called when the Laplacian weight is non-zero.
  { space.applyLaplacian(x, y) } -> std::same_as<void>;

  // results[i] = <pairs[i].first, pairs[i].second>, with one host/device
  // synchronisation for the whole batch (a Space may loop over single dots).
  // A NaN or Inf anywhere in an operand must show in its result (a plain sum
  // does this): the solver relies on it to detect non-finite values for free.
  { space.dots(pairs, results) } -> std::same_as<void>;

  // y = alpha x + beta y. BLAS convention: x is not read when alpha == 0 and y
  // is not read when beta == 0, so a NaN there cannot leak into the result.
  { space.axpby(alpha, x, beta, y) } -> std::same_as<void>;
  // y = x ⊙ y elementwise (masks, residual weights).
  { space.mul(x, y) } -> std::same_as<void>;
  // y = x.
  { space.copy(x, y) } -> std::same_as<void>;

  // Bounds of the unknowns, per element (the Space holds `lower` and `upper`
  // unknown vectors; entries may be ±inf). Used by the bounded methods only.
  //
  // y = clamp(y, lower, upper).
  { space.project(y) } -> std::same_as<void>;
  // y_i = 0 where unknown i is held by its bound: x_i <= lower_i with
  // gradient_i > 0, or x_i >= upper_i with gradient_i < 0 (a descent step
  // would leave the box); y_i = 1 elsewhere. Called as freeVariables(x, g, y).
  { space.freeVariables(x, x2, y) } -> std::same_as<void>;
  // y_i = 1 where lower_i < x_i < upper_i, 0 where x_i is on (or beyond) a bound.
  { space.interiorVariables(x, y) } -> std::same_as<void>;
  // The largest t >= 0 with lower <= x + t d <= upper, taken over the entries
  // with d_i != 0; +inf or any huge value (>= 1e30) when no entry limits it.
  // Called as maxStep(x, d). One reduction.
  { space.maxStep(x, x2) } -> std::same_as<double>;

  // false if any entry is NaN or ±Inf. One reduction; used on the inputs only.
  { space.allFinite(x) } -> std::same_as<bool>;
};

}  // namespace volstyle::solve
