// volstyle_bench: the solver benchmark (not a test). Runs fixed, documented cases
// and, for each, the fast path (MarchSettings defaults) and the naive reference
// path (MarchSettings::naive: every sample marched, one atomic per basis weight
// and channel) in the same run, so speed-ups are ratios measured side by side.
//
// Cases (issue 6):
//   flagship   tests/data/gaffer_smoke.vdb resampled so its longest side has
//              128 voxels, 256 ray-march steps along the grid diagonal, two 512^2
//              views, joint emission + albedo, environment rooftop_small.hdr;
//   views      the flagship with 1, 2, 4, 8 views;
//   grids      the flagship with 64^3, 128^3, 256^3 grids (longest side);
//   dense      the flagship volume with every brick of its box stored.
// views, grids and dense run in operator mode unless --full-solves: the in-scatter once
// per path, W and Wᵀ interleaved (naive, fast, fast, naive), peak memory, the
// forward errors, no solve (a solve there costs what the flagship's W and Wᵀ
// counts times these figures; the solver's counts do not depend on the grid).
// Per case and path: time per solver iteration split into W, Wᵀ and vector work
// (plus the Laplacian), the in-scatter precompute, ray samples per second for W
// and Wᵀ (samples the naive path marches, i.e. the work W represents), the Wᵀ/W
// time ratio, W and Wᵀ applications per iteration, iterations and time to
// solution, peak host RSS and device allocations, the final residuals, and the
// forward operator's error: fast against naive on the case itself, and the
// device against the CPU twin on a 48^2 sub-case of the first view.
//
//   build/tests/bench/volstyle_bench                     # flagship
//   build/tests/bench/volstyle_bench --cases all         # the full sweep (hours on 2-core lavapipe)
//   build/tests/bench/volstyle_bench --quick             # sanity run: 64^3, 128^2, 3 iterations
#include "operators/cpu_twin.hpp"
#include "operators/device_scene.hpp"
#include "operators/march_settings.hpp"
#include "operators/ray_operator.hpp"
#include "stylize/stylize.hpp"
#include "vk/buffer.hpp"
#include "vk/context.hpp"
#include "volume/vdb_io.hpp"

#include <CLI/CLI.hpp>
#include "bench_framing.hpp"
#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <chrono>
#include <cmath>
#include <ctime>
#include <fstream>
#include <iostream>
#include <sstream>

using namespace volstyle;

namespace {

struct Case {
  std::string name;
  int res = 128, pixels = 512, views = 2;
  bool dense = false;
  bool solve = true;  // false: operator mode (no solve; see the header)
};

struct PathResult {
  double inscatterSeconds = 0, perIteration = 0, perW = 0, perWt = 0, vectorPerIteration = 0,
         laplacianPerIteration = 0, wPerIteration = 0, wtPerIteration = 0, solveSeconds = 0;
  double wtSetupSeconds = 0;  // the Wᵀ gather's set-up (sample weights), once per solve; 0 where Wᵀ scatters
  double perSparseW = 0, sparseWPerIteration = 0;  // W of projection corrections (part of the W counts)
  int iterations = 0;
  std::string stop;
  double finalRelativeResidual = 0, finalTargetResidual = 0, initialTargetResidual = 0;
  double peakRssMiB = 0, peakDeviceMiB = 0;
};

struct CaseResult {
  Case c;
  glm::ivec3 dims{0};
  size_t bricks = 0, slots = 0;
  double samples = 0;       // ray samples the naive path marches for one W
  double skippable = 0;     // fraction of 4^3 blocks the fast path skips
  double fastVsNaiveW = 0;  // relative RMS of W a0, fast vs naive
  double fastVsNaiveRender = 0;
  // Operator seconds measured interleaved, naive-fast-fast-naive (drift in the
  // machine's load cancels to first order): [0] fast, [1] naive.
  double abbaW[2] = {0, 0}, abbaWt[2] = {0, 0}, abbaInscatter[2] = {0, 0};
  // The same in process CPU seconds (lavapipe's threads included): on a shared,
  // loaded machine the wall clock counts other people's work, this does not.
  double cpuW[2] = {0, 0}, cpuWt[2] = {0, 0}, cpuInscatter[2] = {0, 0};
  double twinW = 0, twinRender = 0;  // device fast path vs CPU twin, 48^2 sub-case
  PathResult fast, naive;
};

double processCpuSeconds() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return double(ts.tv_sec) + 1e-9 * double(ts.tv_nsec);
}

double peakRssMiB() {
  std::ifstream f("/proc/self/status");
  std::string line;
  while (std::getline(f, line))
    if (line.rfind("VmHWM:", 0) == 0) return std::stod(line.substr(6)) / 1024.0;
  return 0.0;
}
void resetPeakRss() { std::ofstream("/proc/self/clear_refs") << "5"; }  // Linux: VmHWM := VmRSS

double relativeRms(std::span<const float> ref, std::span<const float> x) {
  double num = 0, den = 0;
  for (size_t i = 0; i < ref.size(); ++i) {
    num += (double(x[i]) - ref[i]) * (double(x[i]) - ref[i]);
    den += double(ref[i]) * ref[i];
  }
  return std::sqrt(num / std::max(den, 1e-300));
}
double relativeRms(const std::vector<double>& ref, std::span<const float> x) {
  double num = 0, den = 0;
  for (size_t i = 0; i < ref.size(); ++i) {
    num += (x[i] - ref[i]) * (x[i] - ref[i]);
    den += ref[i] * ref[i];
  }
  return std::sqrt(num / std::max(den, 1e-300));
}

// Samples per ray exactly as ray_march.comp splits a ray (without skipping), in double.
double countSamples(const Medium& m, const std::vector<Camera>& cams, const MarchSettings& march) {
  double total = 0;
  const glm::dvec3 lo(-1.0), hi = glm::dvec3(m.grid.dims());
  for (const auto& cam : cams) {
    glm::dmat4 g = m.grid.gridFromWorld() * cam.worldFromCamera;
    glm::dvec3 o(g[3]);
    for (int py = 0; py < cam.height; ++py)
      for (int px = 0; px < cam.width; ++px) {
        glm::dvec3 d = glm::dmat3(g) * cam.directionCamera(px, py);
        double t0 = -1e300, t1 = 1e300;
        for (int a = 0; a < 3; ++a) {
          double ta = (lo[a] - o[a]) / d[a], tb = (hi[a] - o[a]) / d[a];
          t0 = std::max(t0, std::min(ta, tb));
          t1 = std::min(t1, std::max(ta, tb));
        }
        t0 = std::max(t0, 0.0);
        if (t1 > t0) total += std::max(1.0, std::ceil((t1 - t0) * glm::length(d) / march.stepIndex()));
      }
  }
  return total;
}

std::vector<float> jointStart(const Medium& m) {
  std::vector<float> a(m.emission.values);
  a.insert(a.end(), m.albedo.values.begin(), m.albedo.values.end());
  return a;
}

CaseResult runCase(const volstyle::vk::Context& ctx, const Case& c, const std::string& volume, const std::string& hdr,
                   double stepsDiagonal, int lights, int iterations, double tolerance, bool skipNaive,
                   double minTransmittance) {
  CaseResult out;
  out.c = c;
  Medium m = readVdb(volume, {.densityScale = 1.0, .dense = c.dense, .maxResolution = c.res});
  out.dims = m.grid.dims();
  out.bricks = m.grid.brickCount();
  out.slots = m.grid.slotCount();
  MarchSettings march{.stepsPerVoxel = bench::stepsPerVoxelForDiagonal(m, stepsDiagonal)};
  MarchSettings naive = march;
  naive.naive = true;
  march.minTransmittance = minTransmittance;  // early ray termination: fast path only, its error is printed
  auto cams = bench::ringAroundVolume(m, c.views, c.pixels);
  EnvironmentMap env = EnvironmentMap::load(hdr, 1.0f, 0.0, UpAxis::Y);
  out.samples = countSamples(m, cams, march);

  // Forward error, fast vs naive, on the case itself; device vs twin on a sub-case.
  {
    DeviceScene scene(ctx, m, env);
    out.skippable = scene.skippableBlockFraction();
    auto dirs = sampleLightDirections(env, {}, lights, 1);
    double lastCpu = 0;  // process CPU seconds of the last `seconds` call
    auto seconds = [&lastCpu](auto&& f) {
      double c0 = processCpuSeconds();
      auto t0 = std::chrono::steady_clock::now();
      f();
      lastCpu = processCpuSeconds() - c0;
      return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    };
      if (!c.solve) {
      resetPeakRss();
      volstyle::vk::DeviceBuffer::resetPeak();
    }
    if (c.solve)
      for (int k : {1, 0, 0, 1}) {
        out.abbaInscatter[k] += 0.5 * seconds([&] { scene.computeInscatter(dirs, k ? naive : march); });
        out.cpuInscatter[k] += 0.5 * lastCpu;
      }
    else
      for (int k : {1, 0}) {
        out.abbaInscatter[k] = seconds([&] { scene.computeInscatter(dirs, k ? naive : march); });
        out.cpuInscatter[k] = lastCpu;
      }
    RayOperator fastOp(scene, cams, march), naiveOp(scene, cams, naive);
    const Linearisation lin = Linearisation::Joint;
    std::vector<float> a0 = jointStart(m);
    volstyle::vk::DeviceBuffer x(ctx, a0.size() * 4, "a0"), yf(ctx, fastOp.residualSize() * 4, "W a0 fast"),
        yn(ctx, fastOp.residualSize() * 4, "W a0 naive"), xt(ctx, a0.size() * 4, "Wt y");
    x.upload(a0.data(), a0.size() * 4);
    fastOp.applyW(lin, x, yf);  // warm-up: pipeline creation
    naiveOp.applyW(lin, x, yn);
    fastOp.applyWt(lin, yf, xt);
    naiveOp.applyWt(lin, yn, xt);
    for (int k : {1, 0, 0, 1}) {
      RayOperator& op = k ? naiveOp : fastOp;
      out.abbaW[k] += 0.5 * seconds([&] { op.applyW(lin, x, yf); });
      out.cpuW[k] += 0.5 * lastCpu;
      out.abbaWt[k] += 0.5 * seconds([&] { op.applyWt(lin, yf, xt); });
      out.cpuWt[k] += 0.5 * lastCpu;
    }
    fastOp.applyW(lin, x, yf);
    naiveOp.applyW(lin, x, yn);
    out.fastVsNaiveW = relativeRms(yn.view<const float>(), yf.view<const float>());
    fastOp.render(yf);
    naiveOp.render(yn);
    out.fastVsNaiveRender = relativeRms(yn.view<const float>(), yf.view<const float>());

    Camera sub = cams[0];
    sub.width = sub.height = 48;
    RayOperator subOp(scene, {sub}, march);
    CpuTwin twin(m, env, {sub}, march);
    auto ls = scene.downloadInscatter();
    twin.setInscatter(std::vector<double>(ls.begin(), ls.end()));
    volstyle::vk::DeviceBuffer ys(ctx, subOp.residualSize() * 4, "W a0 sub");
    subOp.applyW(lin, x, ys);
    out.twinW = relativeRms(twin.applyW(lin, std::vector<double>(a0.begin(), a0.end())), ys.view<const float>());
    subOp.render(ys);
    out.twinRender = relativeRms(twin.render(), ys.view<const float>());
    if (!c.solve) {
      for (int k = 0; k < 2; ++k) {
        PathResult& r = k == 0 ? out.fast : out.naive;
        r.perW = out.abbaW[k];
        r.perWt = out.abbaWt[k];
        r.inscatterSeconds = out.abbaInscatter[k];
        r.peakRssMiB = peakRssMiB();  // both paths' operators live together here
        r.peakDeviceMiB = volstyle::vk::DeviceBuffer::peakBytes() / 1048576.0;
      }
      return out;
    }
  }

  // Targets: the original renders with a warm cast where the smoke is.
  auto base = renderViews(ctx, m, env, {}, cams, naive, lights);  // the same targets for both paths
  std::vector<TargetView> targets;
  for (size_t i = 0; i < cams.size(); ++i) {
    ImageRGBA t = base[i];
    for (size_t p = 0; p < t.rgba.size(); p += 4) {
      float cover = t.rgba[p + 3];
      t.rgba[p] *= 1.0f + 0.3f * cover;
      t.rgba[p + 2] *= 1.0f - 0.2f * cover;
    }
    targets.push_back({fmt::format("view{}", i), cams[i], t, {}});
  }
  for (int k = 0; k < (skipNaive ? 1 : 2); ++k) {
    PathResult& r = k == 0 ? out.fast : out.naive;
    StylizeSettings s;
    s.unknowns = Linearisation::Joint;
    s.maxIterations = iterations;
    s.tolerance = tolerance;
    s.march = k == 0 ? march : naive;
    s.lightDirections = lights;
    resetPeakRss();
    volstyle::vk::DeviceBuffer::resetPeak();
    auto t0 = std::chrono::steady_clock::now();
    StylizeResult sr = stylize(ctx, m, env, {}, targets, s);
    r.solveSeconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const auto& rep = sr.report;
    const int its = std::max(1, rep.solution.iteration);
    r.iterations = rep.solution.iteration;
    r.stop = rep.stopMessage;
    r.inscatterSeconds = sr.inscatterSeconds;
    r.wtSetupSeconds = sr.adjointSetupSeconds;
    // W per application counts the full ones; the projection corrections' W apart.
    r.perW = (rep.seconds.applyW - rep.seconds.applyWSparse) /
             std::max<double>(1, double(rep.counts.applyW - rep.counts.applyWSparse));
    r.perSparseW = rep.seconds.applyWSparse / std::max<double>(1, double(rep.counts.applyWSparse));
    r.sparseWPerIteration = double(rep.counts.applyWSparse) / its;
    r.perWt = rep.seconds.applyWt / std::max<double>(1, rep.counts.applyWt);
    r.wPerIteration = double(rep.counts.applyW) / its;
    r.wtPerIteration = double(rep.counts.applyWt) / its;
    r.vectorPerIteration = rep.seconds.vector / its;
    r.laplacianPerIteration = rep.seconds.applyLaplacian / its;
    r.perIteration = (rep.seconds.applyW + rep.seconds.applyWt + rep.seconds.applyLaplacian + rep.seconds.vector) / its;
    r.finalRelativeResidual = sr.finalRelativeResidual;
    r.initialTargetResidual = sr.initialTargetResidual;
    r.finalTargetResidual = sr.finalTargetResidual;
    r.peakRssMiB = peakRssMiB();
    r.peakDeviceMiB = volstyle::vk::DeviceBuffer::peakBytes() / 1048576.0;
  }
  return out;
}

void printOperatorCase(const CaseResult& r) {
  const auto& c = r.c;
  const PathResult &f = r.fast, &n = r.naive;
  std::cout << fmt::format("\n== {} (operator mode): {}x{}x{} grid{}, {} bricks ({} slots), {} view(s) of {}^2, {:.3g} M samples per W, "
                           "{:.1f}% of 4^3 blocks skippable\n",
                           c.name, r.dims.x, r.dims.y, r.dims.z, c.dense ? " (dense)" : "", r.bricks, r.slots, c.views,
                           c.pixels, r.samples / 1e6, 100 * r.skippable);
  std::cout << fmt::format("{:<44}{:>14}{:>14}{:>10}\n", "metric", "fast", "naive", "ratio");
  auto row = [&](const std::string& k, double a, double b, const char* spec) {
    std::cout << fmt::format("{:<44}{:>14}{:>14}{:>9.2f}x\n", k, fmt::format(fmt::runtime(spec), a),
                             fmt::format(fmt::runtime(spec), b), b / a);
  };
  row("W per application [s] (interleaved)", f.perW, n.perW, "{:.3f}");
  row("Wt per application [s] (interleaved)", f.perWt, n.perWt, "{:.3f}");
  row("in-scatter precompute [s]", f.inscatterSeconds, n.inscatterSeconds, "{:.2f}");
  row("W ns per marched sample", 1e9 * f.perW / r.samples, 1e9 * n.perW / r.samples, "{:.1f}");
  row("Wt ns per marched sample", 1e9 * f.perWt / r.samples, 1e9 * n.perWt / r.samples, "{:.1f}");
  row("in-scatter ns per slot", 1e9 * f.inscatterSeconds / double(r.slots), 1e9 * n.inscatterSeconds / double(r.slots), "{:.0f}");
  row("W process CPU [s] (interleaved)", r.cpuW[0], r.cpuW[1], "{:.3f}");
  row("Wt process CPU [s] (interleaved)", r.cpuWt[0], r.cpuWt[1], "{:.3f}");
  row("in-scatter process CPU [s]", r.cpuInscatter[0], r.cpuInscatter[1], "{:.2f}");
  std::cout << fmt::format("Wt / W fast {:.2f} naive {:.2f}; peak host RSS {:.0f} MiB, peak device allocations {:.0f} MiB (both paths)\n",
                           f.perWt / f.perW, n.perWt / n.perW, f.peakRssMiB, f.peakDeviceMiB);
  std::cout << fmt::format("forward error: fast vs naive W a0 {:.3g}, render {:.3g} (relative RMS); "
                           "device vs CPU twin (48^2 sub-case) W a0 {:.3g}, render {:.3g}\n",
                           r.fastVsNaiveW, r.fastVsNaiveRender, r.twinW, r.twinRender);
}

void printCase(const CaseResult& r, bool naiveRun) {
  const auto& c = r.c;
  if (!c.solve) return printOperatorCase(r);
  std::cout << fmt::format("\n== {}: {}x{}x{} grid{}, {} bricks ({} slots), {} view(s) of {}^2, {:.3g} M samples per W, "
                           "{:.1f}% of 4^3 blocks skippable\n",
                           c.name, r.dims.x, r.dims.y, r.dims.z, c.dense ? " (dense)" : "", r.bricks, r.slots, c.views,
                           c.pixels, r.samples / 1e6, 100 * r.skippable);
  auto row = [&](const std::string& k, auto fast, auto naive, const std::string& fmtSpec) {
    std::string f = fmt::format(fmt::runtime("{:" + fmtSpec + "}"), fast);
    std::string n = naiveRun ? fmt::format(fmt::runtime("{:" + fmtSpec + "}"), naive) : "-";
    std::cout << fmt::format("{:<44}{:>14}{:>14}\n", k, f, n);
  };
  std::cout << fmt::format("{:<44}{:>14}{:>14}\n", "metric", "fast", "naive");
  const PathResult &f = r.fast, &n = r.naive;
  row("time per iteration [s]", f.perIteration, n.perIteration, ".3f");
  row("  W per application [s]", f.perW, n.perW, ".3f");
  row("  Wt per application [s]", f.perWt, n.perWt, ".3f");
  row("  W, Wt applications per iteration", fmt::format("{:.2f}, {:.2f}", f.wPerIteration, f.wtPerIteration),
      fmt::format("{:.2f}, {:.2f}", n.wPerIteration, n.wtPerIteration), "");
  row("  of which corrections' W [n, s each]", fmt::format("{:.2f}, {:.3f}", f.sparseWPerIteration, f.perSparseW),
      fmt::format("{:.2f}, {:.3f}", n.sparseWPerIteration, n.perSparseW), "");
  row("  vector work per iteration [s]", f.vectorPerIteration, n.vectorPerIteration, ".3f");
  row("  Laplacian per iteration [s]", f.laplacianPerIteration, n.laplacianPerIteration, ".3f");
  row("in-scatter precompute [s]", f.inscatterSeconds, n.inscatterSeconds, ".2f");
  row("Wt gather set-up (sample weights) [s]", f.wtSetupSeconds, n.wtSetupSeconds, ".2f");
  row("Wt / W time ratio", f.perWt / f.perW, n.perWt / n.perW, ".2f");
  row("W ray samples/s [M]", r.samples / f.perW / 1e6, r.samples / n.perW / 1e6, ".1f");
  row("Wt ray samples/s [M]", r.samples / f.perWt / 1e6, r.samples / n.perWt / 1e6, ".1f");
  row("iterations", f.iterations, n.iterations, "");
  row("time to solution incl. set-up [s]", f.solveSeconds, n.solveSeconds, ".1f");
  row("rel. residual of solved part, end", f.finalRelativeResidual, n.finalRelativeResidual, ".4g");
  row("rel. target-view residual, end", f.finalTargetResidual, n.finalTargetResidual, ".4g");
  row("peak host RSS [MiB]", f.peakRssMiB, n.peakRssMiB, ".0f");
  row("peak device allocations [MiB]", f.peakDeviceMiB, n.peakDeviceMiB, ".0f");
  std::cout << fmt::format("interleaved (naive, fast, fast, naive), same scene: W fast {:.3f} s naive {:.3f} s ({:.2f}x); "
                           "Wt fast {:.3f} s naive {:.3f} s ({:.2f}x); Wt/W fast {:.2f} naive {:.2f}; in-scatter fast {:.2f} s "
                           "naive {:.2f} s ({:.2f}x)\n",
                           r.abbaW[0], r.abbaW[1], r.abbaW[1] / r.abbaW[0], r.abbaWt[0], r.abbaWt[1],
                           r.abbaWt[1] / r.abbaWt[0], r.abbaWt[0] / r.abbaW[0], r.abbaWt[1] / r.abbaW[1],
                           r.abbaInscatter[0], r.abbaInscatter[1], r.abbaInscatter[1] / r.abbaInscatter[0]);
  std::cout << fmt::format("interleaved, process CPU seconds: W fast {:.3f} naive {:.3f} ({:.2f}x); Wt fast {:.3f} naive {:.3f} "
                           "({:.2f}x); Wt/W fast {:.2f} naive {:.2f}; in-scatter fast {:.2f} naive {:.2f} ({:.2f}x)\n",
                           r.cpuW[0], r.cpuW[1], r.cpuW[1] / r.cpuW[0], r.cpuWt[0], r.cpuWt[1], r.cpuWt[1] / r.cpuWt[0],
                           r.cpuWt[0] / r.cpuW[0], r.cpuWt[1] / r.cpuW[1], r.cpuInscatter[0], r.cpuInscatter[1],
                           r.cpuInscatter[1] / r.cpuInscatter[0]);
  if (naiveRun)
    std::cout << fmt::format("speed-up naive/fast (solver runs, one after the other): iteration {:.2f}x, W {:.2f}x, Wt {:.2f}x, vector {:.1f}x\n",
                             n.perIteration / f.perIteration, n.perW / f.perW, n.perWt / f.perWt,
                             n.vectorPerIteration / f.vectorPerIteration);
  std::cout << fmt::format("forward error: fast vs naive W a0 {:.3g}, render {:.3g} (relative RMS); "
                           "device vs CPU twin (48^2 sub-case) W a0 {:.3g}, render {:.3g}\n",
                           r.fastVsNaiveW, r.fastVsNaiveRender, r.twinW, r.twinRender);
  std::cout << "stop (fast): " << f.stop << "\n";
}

nlohmann::json toJson(const PathResult& p) {
  return {{"per_iteration_s", p.perIteration}, {"W_s", p.perW}, {"Wt_s", p.perWt}, {"W_per_iteration", p.wPerIteration},
          {"Wt_per_iteration", p.wtPerIteration}, {"vector_s_per_iteration", p.vectorPerIteration},
          {"laplacian_s_per_iteration", p.laplacianPerIteration}, {"inscatter_s", p.inscatterSeconds},
          {"wt_setup_s", p.wtSetupSeconds}, {"sparse_W_s", p.perSparseW},
          {"sparse_W_per_iteration", p.sparseWPerIteration},
          {"iterations", p.iterations}, {"solve_s", p.solveSeconds}, {"rel_residual_end", p.finalRelativeResidual},
          {"target_residual_start", p.initialTargetResidual}, {"target_residual_end", p.finalTargetResidual},
          {"peak_rss_mib", p.peakRssMiB}, {"peak_device_mib", p.peakDeviceMiB}, {"stop", p.stop}};
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"volstyle solver benchmark: fast path and naive reference path side by side"};
  std::string volume = std::string(VOLSTYLE_TEST_DATA) + "/gaffer_smoke.vdb";
  std::string hdr = std::string(VOLSTYLE_TEST_DATA) + "/rooftop_small.hdr";
  std::string cases = "flagship", csv = "bench_solver.csv", json = "bench_solver.json", device;
  int lights = 32, iterations = 20;
  double stepsDiagonal = 256, tolerance = 1e-3;
  bool quick = false, skipNaive = false, fullSolves = false;
  double minTransmittance = 0.0;
  app.add_option("--cases", cases, "comma list of flagship, views, grids, dense, grid256views8, or all")->capture_default_str();
  app.add_flag("--quick", quick, "sanity run: 64^3 grid, 128^2 views, 3 iterations");
  app.add_flag("--skip-naive", skipNaive, "fast path only (no side-by-side ratios)");
  app.add_flag("--full-solves", fullSolves, "views, grids and dense cases: full solves instead of operator mode (hours)");
  app.add_option("--min-transmittance", minTransmittance,
                 "fast path only: stop a ray once T < this (early termination; 0 = never, the default)")
      ->capture_default_str();
  app.add_option("--volume", volume, "VDB (density grid 'density')")->capture_default_str();
  app.add_option("--environment", hdr, "environment map")->capture_default_str();
  app.add_option("--steps-diagonal", stepsDiagonal, "ray-march steps along the grid diagonal")->capture_default_str();
  app.add_option("--lights", lights, "light directions for the in-scatter field")->capture_default_str();
  app.add_option("--iterations", iterations, "max solver iterations")->capture_default_str();
  app.add_option("--tolerance", tolerance, "relative projected-gradient tolerance")->capture_default_str();
  app.add_option("--csv", csv, "CSV output")->capture_default_str();
  app.add_option("--json", json, "JSON output")->capture_default_str();
  app.add_option("--device", device, "Vulkan device");
  CLI11_PARSE(app, argc, argv);

  std::vector<Case> list;
  auto want = [&](const std::string& n) { return cases == "all" || ("," + cases + ",").find("," + n + ",") != std::string::npos; };
  if (quick) {
    list.push_back({"quick", 64, 128, 2, false});
    iterations = std::min(iterations, 3);
  } else {
    if (want("flagship")) list.push_back({"flagship", 128, 512, 2, false});
    if (want("views"))
      for (int v : {1, 2, 4, 8}) list.push_back({fmt::format("views{}", v), 128, 512, v, false, fullSolves});
    if (want("grids"))
      for (int g : {64, 128, 256}) list.push_back({fmt::format("grid{}", g), g, 512, 2, false, fullSolves});
    if (want("grid256views8")) list.push_back({"grid256views8", 256, 512, 8, false, fullSolves});
    if (want("dense")) list.push_back({"dense", 128, 512, 2, true, fullSolves});
  }

  volstyle::vk::Context ctx(volstyle::vk::ContextOptions{.deviceSelector = device});
  std::cout << fmt::format("device: {} ({}); {} steps along the diagonal, {} light directions, <= {} iterations, "
                           "fast path min. transmittance {}\n",
                           ctx.selected().name, ctx.selected().type, stepsDiagonal, lights, iterations, minTransmittance);
  std::ofstream out(csv);
  out << "case,grid,dense,bricks,views,pixels,path,per_iteration_s,W_s,Wt_s,W_per_it,Wt_per_it,vector_s_per_it,"
         "laplacian_s_per_it,inscatter_s,Wt_over_W,W_Msamples_s,Wt_Msamples_s,iterations,solve_s,rel_residual_end,"
         "target_residual_end,peak_rss_mib,peak_device_mib,fast_vs_naive_W,twin_W\n";
  nlohmann::json all = nlohmann::json::array();
  for (const Case& c : list) {
    CaseResult r = runCase(ctx, c, volume, hdr, stepsDiagonal, lights, iterations, tolerance, skipNaive, minTransmittance);
    printCase(r, !skipNaive);
    for (int k = 0; k < (skipNaive && c.solve ? 1 : 2); ++k) {
      const PathResult& p = k == 0 ? r.fast : r.naive;
      out << fmt::format("{},{}x{}x{},{},{},{},{},{},{:.4f},{:.4f},{:.4f},{:.2f},{:.2f},{:.4f},{:.4f},{:.3f},{:.3f},{:.1f},{:.1f},"
                         "{},{:.2f},{:.5g},{:.5g},{:.0f},{:.0f},{:.3g},{:.3g}\n",
                         c.name, r.dims.x, r.dims.y, r.dims.z, c.dense, r.bricks, c.views, c.pixels, k ? "naive" : "fast",
                         p.perIteration, p.perW, p.perWt, p.wPerIteration, p.wtPerIteration, p.vectorPerIteration,
                         p.laplacianPerIteration, p.inscatterSeconds, p.perWt / p.perW, r.samples / p.perW / 1e6,
                         r.samples / p.perWt / 1e6, p.iterations, p.solveSeconds, p.finalRelativeResidual,
                         p.finalTargetResidual, p.peakRssMiB, p.peakDeviceMiB, r.fastVsNaiveW, r.twinW);
    }
    out.flush();
    nlohmann::json j = {{"case", c.name}, {"grid", {r.dims.x, r.dims.y, r.dims.z}}, {"dense", c.dense},
                        {"bricks", r.bricks}, {"views", c.views}, {"pixels", c.pixels}, {"samples_per_W", r.samples},
                        {"skippable_block_fraction", r.skippable}, {"fast_vs_naive_W_rel_rms", r.fastVsNaiveW},
                        {"fast_vs_naive_render_rel_rms", r.fastVsNaiveRender}, {"twin_W_rel_rms", r.twinW},
                        {"twin_render_rel_rms", r.twinRender}, {"fast", toJson(r.fast)},
                        {"interleaved", {{"W_fast_s", r.abbaW[0]}, {"W_naive_s", r.abbaW[1]}, {"Wt_fast_s", r.abbaWt[0]},
                                         {"Wt_naive_s", r.abbaWt[1]}, {"inscatter_fast_s", r.abbaInscatter[0]},
                                         {"inscatter_naive_s", r.abbaInscatter[1]}, {"W_fast_cpu_s", r.cpuW[0]},
                                         {"W_naive_cpu_s", r.cpuW[1]}, {"Wt_fast_cpu_s", r.cpuWt[0]},
                                         {"Wt_naive_cpu_s", r.cpuWt[1]}, {"inscatter_fast_cpu_s", r.cpuInscatter[0]},
                                         {"inscatter_naive_cpu_s", r.cpuInscatter[1]}}}};
    j["mode"] = c.solve ? "solve" : "operators";
    if (!skipNaive || !c.solve) j["naive"] = toJson(r.naive);
    all.push_back(j);
    std::ofstream(json) << all.dump(2) << "\n";
  }
  std::cout << "wrote " << csv << " and " << json << "\n";
  return 0;
}
