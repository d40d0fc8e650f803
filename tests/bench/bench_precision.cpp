// volstyle_bench_precision: what fp16 storage (issue 7 item 2) buys and costs, in
// one run (not a test). The same scene is built twice, fields as fp32 and as fp16
// (sigma_t, emission, albedo, in-scatter and the unknowns W reads), and W, Wᵀ and
// the render are timed ALTERNATELY, so machine-load drift hits both alike; read the
// fp16/fp32 ratios. Also prints the fields' device bytes and the error fp16 adds
// (relative RMS of the fp16 render and W x against fp32).
#include "operators/device_scene.hpp"
#include "operators/ray_operator.hpp"
#include "operators/storage_decision.hpp"
#include "vk/buffer.hpp"
#include "vk/context.hpp"
#include "volume/vdb_io.hpp"

#include <CLI/CLI.hpp>
#include "bench_framing.hpp"
#include <fmt/format.h>

#include <chrono>
#include <cmath>
#include <iostream>

using namespace volstyle;

namespace {
double relRms(std::span<const float> ref, std::span<const float> x) {
  double num = 0, den = 0;
  for (size_t i = 0; i < ref.size(); ++i) {
    num += (double(x[i]) - ref[i]) * (double(x[i]) - ref[i]);
    den += double(ref[i]) * ref[i];
  }
  return den > 0 ? std::sqrt(num / den) : 0.0;
}
}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"volstyle fp32 vs fp16 storage: W, Wt, render timing and error in one run"};
  std::string volume = std::string(VOLSTYLE_TEST_DATA) + "/gaffer_smoke.vdb";
  std::string hdr = std::string(VOLSTYLE_TEST_DATA) + "/rooftop_small.hdr";
  int res = 128, pixels = 256, views = 2, lights = 32, reps = 3;
  double stepsDiagonal = 256;
  std::string linName = "emission+albedo";
  app.add_option("--volume", volume)->capture_default_str();
  app.add_option("--res", res)->capture_default_str();
  app.add_option("--pixels", pixels)->capture_default_str();
  app.add_option("--views", views)->capture_default_str();
  app.add_option("--lights", lights)->capture_default_str();
  app.add_option("--reps", reps)->capture_default_str();
  app.add_option("--steps-diagonal", stepsDiagonal)->capture_default_str();
  app.add_option("--unknowns", linName)->capture_default_str();
  CLI11_PARSE(app, argc, argv);
  const Linearisation lin = parseLinearisation(linName);

  Medium m = readVdb(volume, {.densityScale = 1.0, .maxResolution = res});
  m.setConstantEmission({0.05f, 0.03f, 0.01f});
  glm::ivec3 d = m.grid.dims();
  auto cams = bench::ringAroundVolume(m, views, pixels);
  EnvironmentMap env = EnvironmentMap::load(hdr, 1.0f, 0.0, UpAxis::Y);
  volstyle::vk::Context ctx;
  std::cout << fmt::format("{}: grid {}x{}x{}, {} slots; {} views of {}^2, {} unknowns\n", volume, d.x, d.y, d.z,
                           m.grid.slotCount(), views, pixels, name(lin));

  const StorageDecision decision = decideStoragePrecision(m, Precision::Fp16, {.inscatterUpperBound = 0.0, .unknowns = lin});
  std::cout << "half-storage check on this volume: " << (decision.fallbacks.empty() ? "every field passes" : "")
            << "\n";
  for (const auto& f : decision.fallbacks) std::cout << "  " << f << "\n";

  MarchSettings full{.stepsPerVoxel = bench::stepsPerVoxelForDiagonal(m, stepsDiagonal)};
  MarchSettings half = full;
  half.storage = StoragePrecision::uniform(Precision::Fp16);  // forced: timing is what is asked here
  DeviceScene sFull(ctx, m, env), sHalf(ctx, m, env, half.storage);
  auto dirs = sampleLightDirections(env, {}, lights, 1);
  sFull.computeInscatter(dirs, full);
  sHalf.computeInscatter(dirs, half);
  std::cout << fmt::format("field bytes on the device (sigma_t, emission, albedo, in-scatter): fp32 {:.1f} MiB, fp16 "
                           "{:.1f} MiB ({:.3f})\n",
                           sFull.fieldBytes() / 1048576.0, sHalf.fieldBytes() / 1048576.0,
                           double(sHalf.fieldBytes()) / double(sFull.fieldBytes()));

  RayOperator opFull(sFull, cams, full), opHalf(sHalf, cams, half);
  volstyle::vk::DeviceBuffer x(ctx, opFull.unknownSize(lin) * 4, "x"), xt(ctx, opFull.unknownSize(lin) * 4, "xt");
  volstyle::vk::DeviceBuffer y[2] = {{ctx, opFull.residualSize() * 4, "y32"}, {ctx, opFull.residualSize() * 4, "y16"}};
  volstyle::vk::DeviceBuffer px[2] = {{ctx, opFull.residualSize() * 4, "px32"}, {ctx, opFull.residualSize() * 4, "px16"}};
  std::vector<float> xv(opFull.unknownSize(lin));
  for (size_t i = 0; i < xv.size(); ++i) xv[i] = 0.25f + 0.5f * float((i * 2654435761u) % 1000) / 1000.0f;
  x.upload(xv.data(), xv.size() * 4);
  double t[2][3] = {{0, 0, 0}, {0, 0, 0}};
  auto time = [](auto f) {
    auto t0 = std::chrono::steady_clock::now();
    f();
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  };
  for (int rep = 0; rep <= reps; ++rep)
    for (int k = 0; k < 2; ++k) {
      RayOperator& op = k == 0 ? opFull : opHalf;
      double a = time([&] { op.applyW(lin, x, y[k]); });
      double b = time([&] { op.applyWt(lin, y[0], xt); });  // same y for both
      double c = time([&] { op.render(px[k]); });
      if (rep > 0) {  // rep 0 warms up (pipeline creation)
        t[k][0] += a / reps;
        t[k][1] += b / reps;
        t[k][2] += c / reps;
      }
    }
  for (int k = 0; k < 2; ++k)
    std::cout << fmt::format("{:<6} W {:8.4f} s   Wt {:8.4f} s   render {:8.4f} s\n", k ? "fp16" : "fp32", t[k][0],
                             t[k][1], t[k][2]);
  std::cout << fmt::format("fp16/fp32 time: W {:.3f}  Wt {:.3f}  render {:.3f}\n", t[1][0] / t[0][0], t[1][1] / t[0][1],
                           t[1][2] / t[0][2]);
  std::cout << fmt::format("fp16 error (relative RMS vs fp32): render {:.3g}  W x {:.3g}\n",
                           relRms(px[0].view<const float>(), px[1].view<const float>()),
                           relRms(y[0].view<const float>(), y[1].view<const float>()));
  return 0;
}
