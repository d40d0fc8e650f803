#pragma once
// Resource limits of one job: host and device memory, estimated BEFORE
// anything big is allocated, and wall-clock time.
//
// The memory estimate is a model of what the engine allocates, term by term
// (the breakdown goes into the refusal message and into result.json metrics):
//   * the volume: the engine stores 8^3 bricks near active voxels
//     (volume/sparse_grid.hpp); the brick count comes from the VDB's tree
//     topology (VolumeFootprint, read without voxel values by
//     jobs/guards/volume_footprint.hpp), so a 65536^3 bounding box with a few voxels
//     is cheap and a dense 1024^3 one is not;
//   * per-slot fields: sigma_t, albedo, emission, in-scatter on the device,
//     the same plus the result copy on the host;
//   * the dense brick table and 4^3 occupancy grid over the whole box;
//   * images: views x pixels x RGBA (targets, weights, renders), novel views;
//   * solver vectors: unknowns per slot (1, 3 or 6) x the number of unknown-
//     and residual-sized vectors the bounded solver and the stylize set-up hold
//     at once (counted in engine/solve/bounded_lsq.hpp and stylize.cpp);
//   * the OpenVDB trees while reading and writing the volume;
//   * a fixed process baseline (Vulkan/lavapipe, OCIO, fonts), measured.
// On a CPU Vulkan device (lavapipe) device buffers are host memory, so the
// host check compares host + device estimates with the host limit.
// tests/hostile/test_resource_limits.cpp compares the estimate with measured
// peak RSS and DeviceBuffer::peakBytes() for several job sizes.

#include <chrono>
#include <cstdint>
#include <functional>
#include <optional>
#include <string>

#include <nlohmann/json.hpp>

#include "jobs/service/executor.hpp"
#include "jobs/spec/spec.hpp"

namespace volstyle::jobs {

/// What the memory estimate needs to know about the input volume, read from
/// the file's header and tree topology (no voxel values).
struct VolumeFootprint {
  std::uint64_t bricks = 0;            ///< engine bricks (8^3) the volume will occupy
  std::uint64_t boxBricks = 0;         ///< bricks of the whole (padded) bounding box: brick table cells
  std::uint64_t activeVoxels = 0;      ///< active voxels of the density grid
  std::uint64_t vdbTreeBytes = 0;      ///< leaf buffers of the grids the job reads (density, albedo, emission) once loaded
  std::uint64_t environmentTexels = 0; ///< environment map pixels (0 if none / unknown)
  /// Mean length of a line through the padded bounding box, 4 V / S (Cauchy's
  /// formula), voxels, rounded up: a camera ray's samples are about this times
  /// the steps per voxel (the fast Wᵀ stores a weight per sample).
  std::uint64_t meanChordVoxels = 0;
};

/// What reading a job's footprint gave: the footprint; or nothing (the file
/// cannot tell, e.g. no such grid: the job then fails with the loader's own
/// error); or `unreadable`: reading it blew the memory budget, crashed or hung
/// (a corrupt or hostile file) -- the job fails with exit code 3 and this
/// message without the engine ever opening the file.
struct FootprintResult {
  std::optional<VolumeFootprint> footprint;
  std::string unreadable;
};
/// Reads a job's footprint within `memoryBudget` bytes (0 = no budget).
using FootprintReader = std::function<FootprintResult(const JobSpec&, std::uint64_t memoryBudget)>;

struct MemoryEstimate {
  std::uint64_t hostBytes = 0;    ///< host allocations, baseline included, device buffers not
  std::uint64_t deviceBytes = 0;  ///< Vulkan buffers (DeviceBuffer) at their peak
  nlohmann::json breakdown = nlohmann::json::object();  ///< term -> bytes

  /// "host 1.2 GiB (volume fields 800 MiB, images 300 MiB, ...), device 900 MiB (...)"
  std::string describe() const;
};

MemoryEstimate estimateMemory(const JobSpec& spec, const VolumeFootprint& volume);

struct ResourceLimits {
  std::uint64_t maxHostBytes = 0;    ///< 0 = unlimited; compared with host + device (lavapipe)
  std::uint64_t maxDeviceBytes = 0;  ///< 0 = unlimited
  double maxSeconds = 0;             ///< 0 = unlimited; wall-clock per job
  double stopGraceSeconds = 30;      ///< after maxSeconds, how long a job may take to stop before the process exits

  bool any() const { return maxHostBytes || maxDeviceBytes || maxSeconds > 0; }
  std::string describe() const;
};

/// Why `estimate` exceeds `limits` (one line, with the estimate and its
/// biggest terms), or std::nullopt if it fits.
std::optional<std::string> exceededLimit(const MemoryEstimate& estimate, const ResourceLimits& limits);

/// "12 GiB", "512 MiB", "3.5 KiB", "17 B".
std::string formatBytes(std::uint64_t bytes);
/// "8G", "8GiB", "512M", "1.5T", "1000000" (bytes); binary multiples (K = 1024).
/// Throws std::invalid_argument naming `what` on anything else.
std::uint64_t parseByteSize(const std::string& text, const std::string& what);
/// 80% of physical memory: the default host limit of `serve`.
std::uint64_t defaultHostLimit();

/// An executor that enforces `limits` around `inner`:
///  * before `inner` runs (before the volume is loaded), the footprint is read
///    and the estimate checked; a job over a limit fails with exit code 2
///    (invalid_spec: not retried; reduce the job or raise the limit), the
///    message names the limit's option and the estimate;
///  * the estimate is recorded in the outcome's metrics ("memory_estimate"),
///    and the measured peaks ("memory_measured": peak RSS of the process,
///    device peak when the inner executor reports it);
///  * with maxSeconds, the job is asked to stop (its stop flag) once the
///    wall-clock limit passes; it then fails with exit code 1 and a message
///    saying so. A job that does not stop within stopGraceSeconds (stuck in a
///    device call) makes the process exit with code 1 so that the spool's
///    lease recovers the ticket: a worker never stays stuck for good.
JobExecutor withResourceLimits(JobExecutor inner, ResourceLimits limits, FootprintReader footprint);

/// The same hooks, but the volume-bounds hook (validation reads the VDB's grid
/// metadata in this process) runs only after `reader` read the file safely
/// (for readVolumeFootprint: in a memory-capped child); a file it cannot read
/// is left to the run, which then fails with the reader's message.
SemanticHooks probeVolumesFirst(SemanticHooks hooks, FootprintReader reader, std::uint64_t memoryBudget);

/// Peak resident set size of this process so far (getrusage), bytes.
std::uint64_t peakResidentBytes();

}  // namespace volstyle::jobs
