// volstyle_bench: the solver benchmark (not a test). Runs the paper's flagship
// configuration — a real volume resampled to 128^3, 256 ray-march steps along
// the grid diagonal, two 512^2 views, joint emission + albedo — and prints the
// per-iteration cost split into W, Wᵀ and vector work, ray samples per second,
// the Wᵀ/W ratio, iterations to the tolerance and memory. Also writes CSV.
//
//   build/tests/bench/volstyle_bench                 # flagship (minutes on 2-core lavapipe)
//   build/tests/bench/volstyle_bench --res 64 --pixels 128   # quick look
#include "operators/march_settings.hpp"
#include "stylize/stylize.hpp"
#include "vk/buffer.hpp"
#include "vk/context.hpp"
#include "volume/vdb_io.hpp"

#include <CLI/CLI.hpp>
#include <fmt/format.h>

#include <chrono>
#include <cmath>
#include <fstream>
#include <iostream>
#include <sys/resource.h>

using namespace volstyle;

int main(int argc, char** argv) {
  CLI::App app{"volstyle solver benchmark (paper flagship configuration by default)"};
  std::string volume = std::string(VOLSTYLE_SHARED_DATA) + "/gaffer_smoke.vdb", csv = "bench_solver.csv", device;
  int res = 128, pixels = 512, views = 2, lights = 32, iterations = 20;
  double stepsDiagonal = 256, tolerance = 1e-3;
  app.add_option("--volume", volume, "VDB (density grid 'density')")->capture_default_str();
  app.add_option("--res", res, "resample so the longest side has this many voxels")->capture_default_str();
  app.add_option("--pixels", pixels, "view resolution (square)")->capture_default_str();
  app.add_option("--views", views, "number of target views")->capture_default_str();
  app.add_option("--steps-diagonal", stepsDiagonal, "ray-march steps along the grid diagonal")->capture_default_str();
  app.add_option("--lights", lights, "light directions for the in-scatter field")->capture_default_str();
  app.add_option("--iterations", iterations, "max solver iterations")->capture_default_str();
  app.add_option("--tolerance", tolerance, "relative projected-gradient tolerance")->capture_default_str();
  app.add_option("--csv", csv, "CSV output")->capture_default_str();
  app.add_option("--device", device, "Vulkan device");
  CLI11_PARSE(app, argc, argv);

  auto t0 = std::chrono::steady_clock::now();
  Medium m = readVdb(volume, {.densityScale = 1.0, .maxResolution = res});
  glm::ivec3 d = m.grid.dims();
  double diagonal = std::sqrt(double(d.x) * d.x + double(d.y) * d.y + double(d.z) * d.z);
  MarchSettings march{.stepsPerVoxel = stepsDiagonal / diagonal};
  glm::dvec3 lo(m.grid.worldFromGrid() * glm::dvec4(0, 0, 0, 1)), hi(m.grid.worldFromGrid() * glm::dvec4(glm::dvec3(d), 1));
  glm::dvec3 centre = (lo + hi) * 0.5;
  double radius = glm::length(hi - lo) * 0.5;
  auto cams = ringCameras(centre, radius / std::sin(glm::radians(20.0)), 15.0, views, {0, 1, 0}, 40.0, pixels, pixels, 30.0);
  EnvironmentMap env = EnvironmentMap::constant({0.4f, 0.5f, 0.7f});
  std::vector<DirectionalLight> sun = {{{0.3, 1.0, 0.2}, {5.0, 4.6, 4.2}}};

  volstyle::vk::Context ctx(volstyle::vk::ContextOptions{.deviceSelector = device});
  std::cout << fmt::format("device: {} ({})\n", ctx.selected().name, ctx.selected().type);
  std::cout << fmt::format("volume: {} resampled to {}x{}x{} grid, {} bricks stored ({} of {} voxel slots), {:.3f} steps/voxel "
                           "({} along the diagonal)\n", volume, d.x, d.y, d.z, m.grid.brickCount(), m.grid.slotCount(),
                           size_t(d.x) * d.y * d.z, march.stepsPerVoxel, stepsDiagonal);

  // Targets: the original renders with a warm colour cast where the smoke is
  // (weighted by coverage, so the background stays reachable): a stylization.
  auto base = renderViews(ctx, m, env, sun, cams, march, lights);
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
  StylizeSettings s;
  s.unknowns = Linearisation::Joint;
  s.maxIterations = iterations;
  s.tolerance = tolerance;
  s.march = march;
  s.lightDirections = lights;
  auto tSolve = std::chrono::steady_clock::now();
  StylizeResult r = stylize(ctx, m, env, sun, targets, s);
  double solveTotal = std::chrono::duration<double>(std::chrono::steady_clock::now() - tSolve).count();

  const auto& rep = r.report;
  const double rays = double(cams.size()) * pixels * pixels;
  const double samplesPerRay = stepsDiagonal;  // upper bound: rays that cross the whole grid diagonal
  const double nW = rep.counts.applyW, nWt = rep.counts.applyWt;
  const double perW = rep.seconds.applyW / std::max(1.0, nW), perWt = rep.seconds.applyWt / std::max(1.0, nWt);
  const int its = std::max(1, rep.solution.iteration);
  const double perIt = (rep.seconds.applyW + rep.seconds.applyWt + rep.seconds.applyLaplacian + rep.seconds.vector) / its;
  struct rusage ru;
  getrusage(RUSAGE_SELF, &ru);

  std::cout << "\n";
  std::cout << fmt::format("{:<44}{:>14}\n", "metric", "value");
  auto row = [](const std::string& k, const std::string& v) { std::cout << fmt::format("{:<44}{:>14}\n", k, v); };
  row("pixels (constraints x3 channels)", fmt::format("{:.0f}", rays));
  row("in-scatter precompute [s]", fmt::format("{:.2f}", r.inscatterSeconds));
  row("iterations (to tolerance or max)", fmt::format("{}", rep.solution.iteration));
  row("stop", rep.stopMessage.substr(0, 40));
  row("time per iteration [s]", fmt::format("{:.3f}", perIt));
  row("  W per application [s]", fmt::format("{:.3f}", perW));
  row("  Wt per application [s]", fmt::format("{:.3f}", perWt));
  row("  vector work per iteration [s]", fmt::format("{:.3f}", rep.seconds.vector / its));
  row("  Laplacian per iteration [s]", fmt::format("{:.3f}", rep.seconds.applyLaplacian / its));
  row("Wt / W time ratio", fmt::format("{:.2f}", perWt / perW));
  row("W ray samples/s (<=, diagonal bound) [M]", fmt::format("{:.1f}", rays * samplesPerRay / perW / 1e6));
  row("Wt ray samples/s (<=, diagonal bound) [M]", fmt::format("{:.1f}", rays * samplesPerRay / perWt / 1e6));
  row("rel. residual of solved part start->end", fmt::format("{:.3g} -> {:.3g}", r.initialRelativeResidual, r.finalRelativeResidual));
  row("rel. target-view residual start->end", fmt::format("{:.3g} -> {:.3g}", r.initialTargetResidual, r.finalTargetResidual));
  row("solve total incl. set-up [s]", fmt::format("{:.2f}", solveTotal));
  row("peak host RSS [MiB]", fmt::format("{:.0f}", ru.ru_maxrss / 1024.0));
  row("peak device allocations [MiB]", fmt::format("{:.0f}", volstyle::vk::DeviceBuffer::peakBytes() / 1048576.0));
  row("wall time total [s]", fmt::format("{:.1f}", std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count()));

  std::ofstream out(csv);
  out << "res,pixels,views,steps_diagonal,iterations,per_iteration_s,W_s,Wt_s,vector_s_per_it,Wt_over_W,inscatter_s,"
         "rel_residual_end,peak_rss_mib,peak_device_mib\n";
  out << fmt::format("{},{},{},{},{},{:.4f},{:.4f},{:.4f},{:.4f},{:.3f},{:.3f},{:.4g},{:.0f},{:.0f}\n", res, pixels, views,
                     stepsDiagonal, rep.solution.iteration, perIt, perW, perWt, rep.seconds.vector / its, perWt / perW,
                     r.inscatterSeconds, r.finalRelativeResidual, ru.ru_maxrss / 1024.0,
                     volstyle::vk::DeviceBuffer::peakBytes() / 1048576.0);
  std::cout << "wrote " << csv << "\n";
  return 0;
}
