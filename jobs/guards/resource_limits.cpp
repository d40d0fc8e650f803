#include "jobs/guards/resource_limits.hpp"

#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <cmath>
#include <stdexcept>
#include <thread>
#include <utility>
#include <vector>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

namespace volstyle::jobs {

namespace {

using u64 = std::uint64_t;

constexpr u64 kBrickVoxels = 512;
constexpr u64 kFloat = 4;
constexpr u64 kPixelFloats = 4;  // RGBA per pixel in every residual / render buffer

// Vectors alive at once in the solve, counted in engine/solve/bounded_lsq.hpp
// (BoundedLsq's members with every option on: gradient, direction, face
// gradient, free set, face, release gradient, 3 Laplacian vectors, a - prior,
// 2 preconditioned gradients, step, Laplacian of step, projection correction = 15) and
// engine/stylize/stylize.cpp + solve/device_space.cpp (a, mask, prior,
// preconditioner, row sums, a0, lower and upper bounds = 8).
constexpr u64 kUnknownVectors = 23;
// Residual-sized: the solver's residual, weighted residual, direction image,
// weighted direction image, step image, weighted step image (6) and stylize's
// observations, weights and the current render (3).
constexpr u64 kResidualVectors = 9;
// Host copies of unknown-sized vectors in stylize.cpp (a0, prior, free mask,
// upper bounds, preconditioner download, solution download, the device
// space's initial values).
constexpr u64 kHostUnknownVectors = 7;
// Resident memory of a volstyle process besides job data: the binary, Vulkan
// loader + lavapipe (LLVM JIT), OCIO config, fonts, allocator slack. Measured
// (tests/hostile EstimateIsCloseToMeasuredPeaks, Debian 12, lavapipe): peak
// RSS 252 MiB for a 24^3 stylize job holding ~10 MiB of job data.
constexpr u64 kProcessBaselineBytes = 240ull << 20;

u64 pixelsOf(const CameraSpec& c) {
  // A FromExr camera not read at validation time: its size is unknown here
  // (the job reads the header itself); count nothing rather than guess.
  return c.resolved() ? u64(c.width) * u64(c.height) : 0;
}

int unknownsPerSlot(const JobSpec& spec) {
  if (!spec.solve) return 0;
  switch (spec.solve->unknowns) {
    case Unknowns::Emission: return 3;
    case Unknowns::Albedo: return 3;
    case Unknowns::EmissionAlbedo: return 6;
    case Unknowns::Extinction: return 1;
  }
  return 6;
}

struct Terms {
  std::vector<std::pair<std::string, u64>> items;
  u64 total = 0;
  void add(std::string name, u64 bytes) {
    if (bytes == 0) return;
    items.emplace_back(std::move(name), bytes);
    total = bytes > UINT64_MAX - total ? UINT64_MAX : total + bytes;  // saturate: absurd jobs stay absurd
  }
  nlohmann::json json() const {
    nlohmann::json j = nlohmann::json::object();
    for (const auto& [k, v] : items) j[k] = v;
    return j;
  }
};

u64 sat(u64 a, u64 b) { return a > UINT64_MAX - b ? UINT64_MAX : a + b; }

// Saturating multiply: absurd inputs must give a huge estimate, not a wrapped small one.
u64 mul(u64 a, u64 b) {
  if (a != 0 && b > UINT64_MAX / a) return UINT64_MAX;
  return a * b;
}

// Pixels of the job's views and of its novel-view ring (square, at the first
// view's width as the runner renders them; 256 when there is no view).
std::pair<u64, u64> pixelCounts(const JobSpec& spec) {
  u64 viewPixels = 0;
  for (const auto& view : spec.views) viewPixels += pixelsOf(view.camera);
  u64 novelPixels = 0;
  if (spec.outputs.wants(RenderKind::Novel) && spec.outputs.novelViews.count > 0) {
    const u64 res = spec.views.empty() || !spec.views.front().camera.resolved() ? 256 : u64(spec.views.front().camera.width);
    novelPixels = mul(u64(spec.outputs.novelViews.count), res * res);
  }
  return {viewPixels, novelPixels};
}

// In-scatter fields the device holds at once: one, or with an anisotropic phase
// one per camera rendered from the same scene (engine/operators/device_scene.hpp):
// a stylize job's views and novel ring together, a render job's views or a
// group of 8 ring cameras.
u64 inscatterFields(const JobSpec& spec) {
  if (spec.medium.anisotropy == 0.0 && !spec.volume.anisotropyGrid) return 1;
  const u64 views = spec.views.size();
  const u64 novel = spec.outputs.wants(RenderKind::Novel) ? u64(std::max(spec.outputs.novelViews.count, 0)) : 0;
  if (spec.task == Task::Stylize) return std::max<u64>(1, views + novel);
  return std::max<u64>({1, views, std::min<u64>(novel, 8)});
}

// Whether the solve's Wᵀ runs as the cell gather (engine/operators/adjoint_gather.hpp:
// emission, albedo or both, march traversal, straight rays; the device must
// offer texel loads, which is not known here: counted whenever the job allows it).
bool gathersAdjoint(const JobSpec& spec) {
  return spec.task == Task::Stylize && spec.solve && spec.solve->unknowns != Unknowns::Extinction &&
         spec.render.traversal == Traversal::March && !spec.volume.refractiveIndexGrid;
}

// Camera samples of the views: every pixel's ray taken as long as the box's mean
// chord, at the spec's steps per voxel (render.auto may pick finer steps; the
// estimate does not foresee them).
u64 cameraSamples(const JobSpec& spec, const VolumeFootprint& v, u64 viewPixels) {
  const double perRay = std::ceil(double(v.meanChordVoxels) * std::max(spec.render.stepsPerVoxel, 0.0)) + 1.0;
  return mul(viewPixels, perRay >= 1.8e19 ? UINT64_MAX : u64(perRay));
}

Terms hostTerms(const JobSpec& spec, const VolumeFootprint& v) {
  const u64 slots = mul(v.bricks, kBrickVoxels);
  const auto [viewPixels, novelPixels] = pixelCounts(spec);
  const bool stylize = spec.task == Task::Stylize;
  const u64 unk = mul(slots, u64(unknownsPerSlot(spec)));

  Terms t;
  t.add("process baseline", kProcessBaselineBytes);
  t.add("VDB trees read", v.vdbTreeBytes);
  t.add("active voxel list", mul(v.activeVoxels, 12));
  // sigma_t + albedo + emission (7 floats per slot); stylize also holds the
  // result medium and the downloaded in-scatter field (3 floats).
  t.add("volume fields", mul(slots, (stylize ? 7 + 7 + 3 : 7) * kFloat));
  t.add("brick table + occupancy", mul(v.boxBricks, 4 + 8 * 4));
  t.add("environment map", mul(v.environmentTexels, 2 * 4 * kFloat));
  // An anisotropic phase: every field downloaded and packed with sigma_t (3 + 4 floats).
  if (const u64 fields = inscatterFields(spec); fields > 1)
    t.add("per-view in-scatter fields", mul(mul(slots, fields), 7 * kFloat));
  // Orders of scattering (operators/multiple_scattering.cpp): the sum, the
  // source and the order in double, the upsampled sum, the float copies added
  // to the fields, and a stylize's held and own orders between passes (double).
  if (spec.render.scattering != Scattering::Single) t.add("orders of scattering", mul(slots, 3 * (6 * 8 + 2 * kFloat)));
  // refractive index: dense over the whole box (engine/volume/refractive_index.hpp).
  if (spec.volume.refractiveIndexGrid) t.add("refractive index", mul(v.boxBricks, kBrickVoxels * kFloat));
  if (stylize) {
    t.add("solver host vectors", mul(unk, kHostUnknownVectors * kFloat));
    // target colour + weight as loaded (RGBA + 1) and the decode buffer (RGBA),
    // observations / weights / targets flattened (3 x RGBA).
    t.add("target images", mul(viewPixels, (4 + 1 + 4 + 3 * 4) * kFloat));
    // original + result renders, their display previews (8-bit RGBA) and the contact sheet's 4 panels.
    t.add("view renders", mul(viewPixels, 2 * 4 * kFloat + 2 * 4 + 4 * 4));
    // the result VDB: density + albedo + emission + emission_sigma leaves.
    if (spec.outputs.wants(RenderKind::Volume)) t.add("result VDB", mul(slots, (1 + 3 + 3 + 3) * kFloat));
    // AdjointGather::prepare: the ray table downloaded, the cell list (at most 9^3
    // cells per brick) and its marks over the box, the occupancy recomputed.
    if (gathersAdjoint(spec))
      t.add("adjoint gather set-up", sat(sat(mul(viewPixels, 16), mul(v.bricks, 729 * 16)),
                                         mul(v.boxBricks, kBrickVoxels + 8 * 4)));
  } else {
    t.add("view renders", mul(viewPixels, 2 * 4 * kFloat + 4));
  }
  t.add("novel views", mul(novelPixels, 2 * 4 * kFloat + 4));
  return t;
}

Terms deviceTerms(const JobSpec& spec, const VolumeFootprint& v) {
  const u64 slots = mul(v.bricks, kBrickVoxels);
  const auto [viewPixels, novelPixels] = pixelCounts(spec);
  Terms t;
  // sigma_t, emission, albedo, in-scatter: 1 + 3 + 3 + 3 floats per slot.
  t.add("volume fields", mul(slots, 10 * kFloat));
  t.add("brick table + coordinates", sat(mul(v.boxBricks, 4), mul(v.bricks, 16)));
  t.add("occupancy grid", mul(v.boxBricks, 8 * 4));
  // Orders of scattering: their own scene on a grid at most as fine (fields, source, order).
  if (spec.render.scattering != Scattering::Single) t.add("orders of scattering", mul(slots, (10 + 6) * kFloat));
  // An anisotropic phase: the other views' fields and their packed copies (3 + 4 floats).
  if (const u64 fields = inscatterFields(spec); fields > 1)
    t.add("per-view in-scatter fields", mul(mul(slots, fields - 1), 7 * kFloat));
  t.add("environment map", mul(v.environmentTexels, 4 * kFloat));
  if (spec.volume.refractiveIndexGrid) t.add("refractive index", mul(v.boxBricks, kBrickVoxels * kFloat));
  t.add("light samples", mul(u64(spec.lighting.lightDirections + spec.lighting.directional.size()), 32));
  if (spec.task == Task::Stylize) {
    const u64 unk = mul(slots, u64(unknownsPerSlot(spec)));
    t.add("solver unknown vectors", mul(unk, kUnknownVectors * kFloat));
    t.add("solver residual vectors", mul(viewPixels, kResidualVectors * kPixelFloats * kFloat));
    // The fast Wᵀ's sample weights (4 bytes a camera sample), ray table (16 a
    // pixel), cells (16 each, at most 9^3 per brick) and a correction's occupancy.
    if (gathersAdjoint(spec))
      t.add("adjoint gather", sat(sat(mul(cameraSamples(spec, v, viewPixels), kFloat), mul(viewPixels, 16)),
                                  sat(mul(v.bricks, 729 * 16), mul(v.boxBricks, 8 * 4))));
  } else {
    t.add("render buffers", mul(viewPixels, kPixelFloats * kFloat));
  }
  // The novel ring is rendered in one residual-sized buffer after the solve.
  t.add("novel view buffer", mul(novelPixels, kPixelFloats * kFloat));
  return t;
}

}  // namespace

std::string formatBytes(std::uint64_t bytes) {
  static const char* units[] = {"B", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB"};
  double v = double(bytes);
  int u = 0;
  while (v >= 1024.0 && u < 6) {
    v /= 1024.0;
    ++u;
  }
  if (u == 0) return fmt::format("{} B", bytes);
  return fmt::format("{:.{}f} {}", v, v < 10 ? 1 : 0, units[u]);
}

std::uint64_t parseByteSize(const std::string& text, const std::string& what) {
  size_t pos = 0;
  double value = 0;
  try {
    value = std::stod(text, &pos);
  } catch (const std::exception&) {
    throw std::invalid_argument(fmt::format("{}: not a size: \"{}\" (expected e.g. 8G, 512M, 1048576)", what, text));
  }
  std::string unit = text.substr(pos);
  while (!unit.empty() && std::isspace(static_cast<unsigned char>(unit.front()))) unit.erase(unit.begin());
  for (auto& c : unit) c = char(std::toupper(static_cast<unsigned char>(c)));
  if (unit.size() > 1 && unit.back() == 'B') unit.pop_back();
  if (unit.size() > 1 && unit.back() == 'I') unit.pop_back();
  static const std::string prefixes = "KMGTP";
  double mult = 1;
  if (unit.size() == 1 && prefixes.find(unit[0]) != std::string::npos)
    mult = std::pow(1024.0, double(prefixes.find(unit[0]) + 1));
  else if (!unit.empty() && unit != "B")
    throw std::invalid_argument(fmt::format("{}: unknown unit in \"{}\" (use K, M, G, T; binary multiples)", what, text));
  const double bytes = value * mult;
  if (!std::isfinite(bytes) || bytes < 0 || bytes > 1.8e19)
    throw std::invalid_argument(fmt::format("{}: out of range: \"{}\"", what, text));
  return u64(bytes);
}

std::uint64_t defaultHostLimit() {
  const long pages = ::sysconf(_SC_PHYS_PAGES), page = ::sysconf(_SC_PAGESIZE);
  if (pages <= 0 || page <= 0) return 0;
  return u64(pages) * u64(page) / 10 * 8;
}

std::uint64_t peakResidentBytes() {
  struct rusage ru {};
  ::getrusage(RUSAGE_SELF, &ru);
  return u64(ru.ru_maxrss) * 1024;  // Linux: kilobytes
}

std::string MemoryEstimate::describe() const {
  std::string hostParts, deviceParts;
  auto parts = [](const nlohmann::json& terms) {
    std::vector<std::pair<std::string, u64>> items;
    for (auto it = terms.begin(); it != terms.end(); ++it) items.emplace_back(it.key(), it.value().get<u64>());
    std::sort(items.begin(), items.end(), [](const auto& a, const auto& b) { return a.second > b.second; });
    std::string out;
    for (size_t i = 0; i < items.size() && i < 3; ++i) {
      if (!out.empty()) out += ", ";
      out += fmt::format("{} {}", items[i].first, formatBytes(items[i].second));
    }
    return out;
  };
  return fmt::format("host {} ({}), device {} ({})", formatBytes(hostBytes), parts(breakdown.value("host", nlohmann::json::object())),
                     formatBytes(deviceBytes), parts(breakdown.value("device", nlohmann::json::object())));
}

// The grid a job computes on: render.solve_refinement f splits every stored
// voxel into f³ (an upper bound: children without extinction are not stored)
// and lengthens rays by f voxels per input voxel. The input medium is held
// beside it (its fields are counted as one more set of volume fields).
VolumeFootprint computeFootprint(const JobSpec& spec, VolumeFootprint v) {
  const int f = spec.task == Task::Stylize ? spec.render.solveRefinement : 1;
  if (f <= 1) return v;
  const u64 f3 = u64(f) * u64(f) * u64(f);
  v.bricks = mul(v.bricks, f3);
  v.boxBricks = mul(v.boxBricks, f3);
  v.activeVoxels = mul(v.activeVoxels, f3);
  v.meanChordVoxels *= double(f);
  return v;
}

MemoryEstimate estimateMemory(const JobSpec& spec, const VolumeFootprint& input) {
  const VolumeFootprint volume = computeFootprint(spec, input);
  Terms h = hostTerms(spec, volume);
  const Terms d = deviceTerms(spec, volume);
  if (volume.bricks != input.bricks) h.add("input volume fields", mul(mul(input.bricks, kBrickVoxels), 7 * kFloat));
  MemoryEstimate e;
  e.hostBytes = h.total;
  e.deviceBytes = d.total;
  // (the breakdown's "volume" is the grid computed on)
  e.breakdown = {{"host", h.json()},
                 {"device", d.json()},
                 {"volume", {{"bricks", volume.bricks},
                             {"box_bricks", volume.boxBricks},
                             {"active_voxels", volume.activeVoxels},
                             {"vdb_tree_bytes", volume.vdbTreeBytes},
                             {"environment_texels", volume.environmentTexels},
                             {"mean_chord_voxels", volume.meanChordVoxels}}}};
  return e;
}

std::string ResourceLimits::describe() const {
  return fmt::format("host memory {}, device memory {}, wall clock {}",
                     maxHostBytes ? formatBytes(maxHostBytes) : "unlimited",
                     maxDeviceBytes ? formatBytes(maxDeviceBytes) : "unlimited",
                     maxSeconds > 0 ? fmt::format("{:g} s", maxSeconds) : "unlimited");
}

std::optional<std::string> exceededLimit(const MemoryEstimate& e, const ResourceLimits& limits) {
  const u64 hostTotal = e.hostBytes > UINT64_MAX - e.deviceBytes ? UINT64_MAX : e.hostBytes + e.deviceBytes;
  if (limits.maxDeviceBytes && e.deviceBytes > limits.maxDeviceBytes)
    return fmt::format("estimated device memory {} exceeds the limit of {} (--max-device-memory); estimate: {}",
                       formatBytes(e.deviceBytes), formatBytes(limits.maxDeviceBytes), e.describe());
  if (limits.maxHostBytes && hostTotal > limits.maxHostBytes)
    return fmt::format("estimated host memory {} (host {} + device buffers {}, which are host memory on a CPU "
                       "device) exceeds the limit of {} (--max-host-memory); estimate: {}",
                       formatBytes(hostTotal), formatBytes(e.hostBytes), formatBytes(e.deviceBytes),
                       formatBytes(limits.maxHostBytes), e.describe());
  return std::nullopt;
}

SemanticHooks probeVolumesFirst(SemanticHooks hooks, FootprintReader reader, std::uint64_t memoryBudget) {
  if (!hooks.volumeBounds || !reader) return hooks;
  hooks.volumeBounds = [inner = hooks.volumeBounds, reader = std::move(reader), memoryBudget](const VolumeSpec& v) -> std::optional<Bounds3> {
    JobSpec probe;
    probe.volume = v;
    const FootprintResult r = reader(probe, memoryBudget);
    if (!r.unreadable.empty() || !r.footprint) return std::nullopt;
    return inner(v);
  };
  return hooks;
}

JobExecutor withResourceLimits(JobExecutor inner, ResourceLimits limits, FootprintReader footprint) {
  return [inner = std::move(inner), limits, footprint = std::move(footprint)](
             const JobSpec& spec, const std::filesystem::path& outDir, ProgressSink& progress,
             const std::atomic<bool>& stop) -> JobOutcome {
    std::optional<MemoryEstimate> estimate;
    if (footprint) {
      const FootprintResult read = footprint(spec, limits.maxHostBytes);
      if (!read.unreadable.empty()) return JobOutcome::retry(ExitCode::MissingInput, read.unreadable);
      if (const auto& fp = read.footprint) {
        estimate = estimateMemory(spec, *fp);
        spdlog::info("job {}: memory estimate {}", spec.jobId, estimate->describe());
        if (auto why = exceededLimit(*estimate, limits)) {
          std::string inputs = spec.volume.file.string();
          if (spec.lighting.environment) inputs += ", environment " + spec.lighting.environment->file.string();
          JobOutcome o = JobOutcome::failed(ExitCode::InvalidSpec,
                                            fmt::format("refused before loading (volume {}): {}", inputs, *why));
          o.metrics["memory_estimate"] = estimate->breakdown;
          return o;
        }
      }
    }

    // Wall clock: a watchdog forwards the caller's stop flag and sets it at the
    // deadline; past the grace it ends the process (the lease recovers the job).
    std::atomic<bool> jobStop{stop.load()};
    std::atomic<bool> finished{false}, timedOut{false};
    std::thread watchdog;
    const auto started = std::chrono::steady_clock::now();
    watchdog = std::thread([&] {
      const auto deadline = started + std::chrono::duration<double>(limits.maxSeconds);
      const auto hardDeadline = deadline + std::chrono::duration<double>(limits.stopGraceSeconds);
      while (!finished.load()) {
        const auto now = std::chrono::steady_clock::now();
        if (stop.load()) jobStop = true;
        if (limits.maxSeconds > 0 && now >= deadline && !timedOut.exchange(true)) {
          spdlog::error("job {}: wall-clock limit of {:g} s reached; stopping it", spec.jobId, limits.maxSeconds);
          jobStop = true;
        }
        if (limits.maxSeconds > 0 && now >= hardDeadline) {
          spdlog::critical("job {}: did not stop within {:g} s of its wall-clock limit; exiting so that the spool "
                           "recovers the ticket (exit 1)",
                           spec.jobId, limits.stopGraceSeconds);
          std::fflush(nullptr);
          ::_exit(1);
        }
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
      }
    });
    JobOutcome o;
    try {
      o = inner(spec, outDir, progress, jobStop);
    } catch (...) {
      finished = true;
      watchdog.join();
      throw;
    }
    finished = true;
    watchdog.join();
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
    if (timedOut.load() && !stop.load() && o.status != JobOutcome::Status::Done) {
      // What makes this kind of job long: iterations for a solve, pixels for renders.
      const char* advice = spec.task == Task::Stylize
                               ? "reduce solve.max_iterations or the job's size, or raise the limit"
                               : "reduce the views' resolution or outputs.novel_views.count, or raise the limit";
      JobOutcome t = JobOutcome::failed(
          ExitCode::Failure, fmt::format("exceeded the wall-clock limit of {:g} s (--max-seconds): stopped after {:.1f} s; {}",
                                         limits.maxSeconds, seconds, advice));
      t.metrics = o.metrics;
      t.device = o.device;
      o = std::move(t);
    }
    if (!o.metrics.is_object()) o.metrics = nlohmann::json::object();
    if (estimate) {
      o.metrics["memory_estimate"] = estimate->breakdown;
      o.metrics["memory_estimate"]["host_bytes"] = estimate->hostBytes;
      o.metrics["memory_estimate"]["device_bytes"] = estimate->deviceBytes;
    }
    o.metrics["memory_measured"]["peak_rss_bytes"] = peakResidentBytes();
    return o;
  };
}

}  // namespace volstyle::jobs
