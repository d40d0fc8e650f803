// volstyle_bench_refraction: what curved rays cost (issue 7 item 4; not a test).
// One scene, two device scenes: straight rays and the same medium with a
// lens-like refractive-index field (a smooth +0.3 bump and a vertical gradient).
// Times render, W and Wᵀ (joint, fast path) alternately in the same run, so
// machine load affects both alike; the ratios are what to read.
#include "operators/device_scene.hpp"
#include "operators/ray_operator.hpp"
#include "vk/buffer.hpp"
#include "vk/context.hpp"
#include "volume/generate.hpp"
#include "volume/vdb_io.hpp"

#include <CLI/CLI.hpp>
#include <fmt/format.h>

#include <chrono>
#include <cmath>
#include <iostream>

using namespace volstyle;

namespace {
template <class F>
double seconds(F&& f) {
  auto t0 = std::chrono::steady_clock::now();
  f();
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}
}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"cost of refraction (curved camera rays) vs straight rays, same run"};
  std::string volume;  // empty: the generated cloud
  int res = 64, pixels = 256, views = 2, reps = 3;
  double stepsPerVoxel = 2.0;
  app.add_option("--volume", volume, "a VDB (density grid 'density'); default: a generated cloud");
  app.add_option("--res", res, "generated cloud resolution, or max resolution of --volume")->capture_default_str();
  app.add_option("--pixels", pixels)->capture_default_str();
  app.add_option("--views", views)->capture_default_str();
  app.add_option("--reps", reps)->capture_default_str();
  app.add_option("--steps-per-voxel", stepsPerVoxel)->capture_default_str();
  CLI11_PARSE(app, argc, argv);

  Medium straight = volume.empty() ? proceduralCloud(res, 6.0) : readVdb(volume, {.maxResolution = res});
  straight.setConstantEmission({0.2f, 0.1f, 0.05f});
  Medium bent = straight;
  const glm::dvec3 c = glm::dvec3(bent.grid.dims()) * 0.5;
  const double radius = 0.3 * double(std::max({c.x, c.y, c.z}));
  bent.refractiveIndex = refractiveIndexFrom(bent.grid.dims(), [&](glm::dvec3 p) {
    return 1.1 + 0.1 * p.y / double(bent.grid.dims().y) + 0.3 * std::exp(-glm::dot(p - c, p - c) / (radius * radius));
  });

  const glm::ivec3 d = straight.grid.dims();
  glm::dvec3 lo(straight.grid.worldFromGrid() * glm::dvec4(0, 0, 0, 1));
  glm::dvec3 hi(straight.grid.worldFromGrid() * glm::dvec4(glm::dvec3(d), 1));
  auto cams = ringCameras((lo + hi) * 0.5, glm::length(hi - lo) * 0.5 / std::sin(glm::radians(20.0)), 15.0, views,
                          {0, 1, 0}, 40.0, pixels, pixels, 30.0);
  EnvironmentMap env = EnvironmentMap::constant({0.5f, 0.6f, 0.8f});
  volstyle::vk::Context ctx;
  std::cout << fmt::format("grid {}x{}x{}, {} bricks; {} views of {}^2 pixels, {} steps/voxel; device {}\n", d.x, d.y,
                           d.z, straight.grid.brickCount(), views, pixels, stepsPerVoxel, ctx.selected().name);

  MarchSettings march{.stepsPerVoxel = stepsPerVoxel};
  DeviceScene sceneS(ctx, straight, env), sceneB(ctx, bent, env);
  auto dirs = sampleLightDirections(env, {{{0.4, 1, 0.3}, {6, 5.6, 5}}}, 16, 1);
  sceneS.computeInscatter(dirs, march);
  sceneB.computeInscatter(dirs, march);
  RayOperator opS(sceneS, cams, march), opB(sceneB, cams, march);
  const Linearisation lin = Linearisation::Joint;
  volstyle::vk::DeviceBuffer x(ctx, opS.unknownSize(lin) * 4, "x"), y(ctx, opS.residualSize() * 4, "y");
  volstyle::vk::DeviceBuffer px(ctx, opS.residualSize() * 4, "pixels");
  x.fillZero();
  {
    auto v = x.view<float>();
    for (size_t i = 0; i < v.size(); ++i) v[i] = 0.5f;
  }
  opS.render(px);  // y: a non-zero residual for Wᵀ
  y.upload(px.view<const float>().data(), opS.residualSize() * 4);

  struct Timing {
    double render = 0, w = 0, wt = 0;
  } tS, tB;
  auto once = [&](RayOperator& op, Timing& t) {
    t.render += seconds([&] { op.render(px); });
    t.w += seconds([&] { op.applyW(lin, x, px); });
    volstyle::vk::DeviceBuffer xt(ctx, op.unknownSize(lin) * 4, "xt");
    t.wt += seconds([&] { op.applyWt(lin, y, xt); });
  };
  Timing warm;
  once(opS, warm);  // pipelines, first touch
  once(opB, warm);
  for (int r = 0; r < reps; ++r) {
    once(opS, tS);
    once(opB, tB);
  }
  auto row = [&](const char* what, double s, double b) {
    std::cout << fmt::format("{:<12} straight {:>9.4f} s   refracted {:>9.4f} s   ratio {:>5.2f}\n", what, s / reps,
                             b / reps, b / s);
  };
  row("render", tS.render, tB.render);
  row("W (joint)", tS.w, tB.w);
  row("Wt (joint)", tS.wt, tB.wt);
  return 0;
}
