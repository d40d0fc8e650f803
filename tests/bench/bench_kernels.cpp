// volstyle_bench_kernels: where a solver iteration's time goes, operator by
// operator (not a test). Builds the flagship scene once and times, in the same
// run: W and Wᵀ (fast and naive path), one elementwise vector op, one batched
// dot, an empty submission (the host/device round trip), the Laplacian and the
// in-scatter precompute; then the same with a Henyey-Greenstein phase (one
// in-scatter field per viewer). Prints per-call means; ratios are what to read.
#include "linalg/device_vectors.hpp"
#include "operators/device_scene.hpp"
#include "operators/multiple_scattering.hpp"
#include "operators/ray_operator.hpp"
#include "solve/device_space.hpp"
#include "vk/buffer.hpp"
#include "vk/context.hpp"
#include "volume/vdb_io.hpp"

#include <CLI/CLI.hpp>
#include "bench_framing.hpp"
#include <fmt/format.h>

#include <chrono>
#include <cmath>
#include <ctime>
#include <iostream>
#include <memory>

using namespace volstyle;

namespace {
// CPU seconds of the whole process (lavapipe's worker threads included): on a
// shared machine the wall clock counts other people's load, this does not.
double processCpuSeconds() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return double(ts.tv_sec) + 1e-9 * double(ts.tv_nsec);
}

template <class F>
double meanSeconds(int reps, F&& f) {
  f();  // warm-up (pipeline creation, first touch)
  auto t0 = std::chrono::steady_clock::now();
  for (int i = 0; i < reps; ++i) f();
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() / reps;
}
}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"volstyle per-operator timing (flagship scene by default)"};
  std::string volume = std::string(VOLSTYLE_TEST_DATA) + "/gaffer_smoke.vdb";
  std::string hdr = std::string(VOLSTYLE_TEST_DATA) + "/rooftop_small.hdr";
  int res = 128, pixels = 512, views = 2, lights = 32, reps = 3;
  double stepsDiagonal = 256, minT = 0.0;
  bool dense = false;
  app.add_option("--volume", volume)->capture_default_str();
  app.add_option("--res", res)->capture_default_str();
  app.add_option("--pixels", pixels)->capture_default_str();
  app.add_option("--views", views)->capture_default_str();
  app.add_option("--lights", lights)->capture_default_str();
  app.add_option("--reps", reps)->capture_default_str();
  app.add_option("--steps-diagonal", stepsDiagonal)->capture_default_str();
  app.add_option("--min-transmittance", minT)->capture_default_str();
  app.add_flag("--dense", dense);
  double anisotropy = 0.7;
  int novel = 6;
  app.add_option("--anisotropy", anisotropy, "g of the phase section (0: skip it)")->capture_default_str();
  app.add_option("--novel", novel, "novel cameras that share the phase section's in-scatter pass with the views")
      ->capture_default_str();
  bool scatteringOrders = true;
  app.add_option("--orders", scatteringOrders, "time the orders of scattering (multiple scattering)")->capture_default_str();
  double ordersAnisotropy = 0.8;
  app.add_option("--orders-anisotropy", ordersAnisotropy,
                 "g of the orders' phase-lobe row, against the job's isotropic row (0: skip it)")
      ->capture_default_str();
  bool operatorsOnly = false;
  app.add_flag("--operators-only", operatorsOnly, "W, Wt and render only (skip the vector-op, dot and Laplacian timings)");
  CLI11_PARSE(app, argc, argv);

  Medium m = readVdb(volume, {.densityScale = 1.0, .dense = dense, .maxResolution = res});
  glm::ivec3 d = m.grid.dims();
  auto cams = bench::ringAroundVolume(m, views, pixels);
  EnvironmentMap env = EnvironmentMap::load(hdr, 1.0f, 0.0, UpAxis::Y);
  volstyle::vk::Context ctx;
  size_t nonzero = 0;
  for (float s : m.sigmaT.values) nonzero += s > 0 ? 1 : 0;
  std::cout << fmt::format("grid {}x{}x{}, {} bricks ({} slots, {} with sigma > 0)\n", d.x, d.y, d.z, m.grid.brickCount(),
                           m.grid.slotCount(), nonzero);

  DeviceScene scene(ctx, m, env);
  std::cout << fmt::format("4^3 blocks the fast march skips (extinction bit clear): {:.1f}%\n",
                           100.0 * scene.skippableBlockFraction());
  MarchSettings march{.stepsPerVoxel = bench::stepsPerVoxelForDiagonal(m, stepsDiagonal), .minTransmittance = minT};
  auto dirs = sampleLightDirections(env, {}, lights, 1);
  // The in-scatter with buffer loads first, then with texel fetches (the field
  // the operators below read is the last one computed; both are the same floats).
  MarchSettings inscatterBufferLoads = march;
  inscatterBufferLoads.texelLoads = false;
  double tInBuffer = meanSeconds(1, [&] { scene.computeInscatter(dirs, inscatterBufferLoads); });
  double tIn = meanSeconds(1, [&] { scene.computeInscatter(dirs, march); });
  std::cout << fmt::format("{:<40}{:>10.4f} s\n", "in-scatter precompute", tIn);
  std::cout << fmt::format("{:<40}{:>10.4f} s   (fast/fastbuf {:.3f})\n", "in-scatter precompute, buffer loads",
                           tInBuffer, tIn / tInBuffer);

  // Both paths built up front and timed alternately, so machine load drifts
  // affect both alike.
  MarchSettings naiveMarch = march;
  naiveMarch.naive = true;
  MarchSettings bufferMarch = march;
  bufferMarch.texelLoads = false;  // the fast path with 64-bit buffer loads instead of texel fetches: what that lever buys
  MarchSettings scatterMarch = march;
  scatterMarch.gatherAdjoint = false;  // the fast path with the march's atomic-scatter Wᵀ instead of the cell gather
  RayOperator fastOp(scene, cams, march), naiveOp(scene, cams, naiveMarch), bufferOp(scene, cams, bufferMarch);
  RayOperator scatterOp(scene, cams, scatterMarch);
  std::cout << fmt::format("fast path field loads: {}\n", fastOp.texelLoads() ? "texel fetches" : "64-bit buffer loads (no texel support)");
  const Linearisation lin = Linearisation::Joint;
  std::cout << fmt::format("fast path Wt: {}\n", fastOp.gathersAdjoint(lin) ? "cell gather" : "atomic scatter");
  {
    const double c0 = processCpuSeconds();
    const auto t0 = std::chrono::steady_clock::now();
    fastOp.prepareAdjoint();
    const double tPrep = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::cout << fmt::format("{:<40}{:>10.4f} s   process CPU {:.4f} s   (once per extinction field)\n",
                             "Wt gather set-up (sample weights, cells)", tPrep, processCpuSeconds() - c0);
  }
  volstyle::vk::DeviceBuffer x(ctx, fastOp.unknownSize(lin) * 4, "x"), y(ctx, fastOp.residualSize() * 4, "y");
  volstyle::vk::DeviceBuffer xt(ctx, fastOp.unknownSize(lin) * 4, "xt"), px(ctx, fastOp.residualSize() * 4, "px");
  std::vector<float> xv(fastOp.unknownSize(lin), 0.5f);
  x.upload(xv.data(), xv.size() * 4);
  constexpr int kPaths = 4;
  double t[kPaths][3] = {}, cpu[kPaths][3] = {};
  for (int rep = 0; rep <= reps; ++rep)
    for (int k = 0; k < kPaths; ++k) {
      RayOperator& op = k == 0 ? fastOp : k == 1 ? naiveOp : k == 2 ? bufferOp : scatterOp;
      double c0 = 0;
      auto time = [&](auto f) {
        c0 = processCpuSeconds();
        auto t0 = std::chrono::steady_clock::now();
        f();
        return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      };
      double a = time([&] { op.applyW(lin, x, y); });
      double ac = processCpuSeconds() - c0;
      double b = time([&] { op.applyWt(lin, y, xt); });
      double bc = processCpuSeconds() - c0;
      double c = time([&] { op.render(px); });
      double cc = processCpuSeconds() - c0;
      if (rep > 0) {  // rep 0 warms up (pipeline creation)
        t[k][0] += a / reps;
        t[k][1] += b / reps;
        t[k][2] += c / reps;
        cpu[k][0] += ac / reps;
        cpu[k][1] += bc / reps;
        cpu[k][2] += cc / reps;
      }
    }
  // fastbuf: fast path, 64-bit buffer loads; fastsct: fast path, scatter Wᵀ
  const char* pathName[kPaths] = {"fast", "naive", "fastbuf", "fastsct"};
  for (int k = 0; k < kPaths; ++k)
    std::cout << fmt::format("{:<8} W {:8.4f} s   Wt {:8.4f} s   render {:8.4f} s   Wt/W {:.2f}\n", pathName[k],
                             t[k][0], t[k][1], t[k][2], t[k][1] / t[k][0]);
  std::cout << fmt::format("fast/naive: W {:.3f}  Wt {:.3f}  render {:.3f}\n", t[0][0] / t[1][0], t[0][1] / t[1][1],
                           t[0][2] / t[1][2]);
  for (int k = 0; k < kPaths; ++k)
    std::cout << fmt::format("{:<8} process CPU s: W {:8.4f}   Wt {:8.4f}   render {:8.4f}   Wt/W {:.2f}\n",
                             pathName[k], cpu[k][0], cpu[k][1], cpu[k][2], cpu[k][1] / cpu[k][0]);
  std::cout << fmt::format("fast/naive, process CPU: W {:.3f}  Wt {:.3f}  render {:.3f}\n", cpu[0][0] / cpu[1][0],
                           cpu[0][1] / cpu[1][1], cpu[0][2] / cpu[1][2]);
  std::cout << fmt::format("fast/fastbuf (texel fetches vs 64-bit buffer loads), process CPU: W {:.3f}  Wt {:.3f}  render {:.3f}\n",
                           cpu[0][0] / cpu[2][0], cpu[0][1] / cpu[2][1], cpu[0][2] / cpu[2][2]);
  std::cout << fmt::format("fast/fastsct (Wt cell gather vs atomic scatter), process CPU: Wt {:.3f}  (wall {:.3f})\n",
                           cpu[0][1] / cpu[3][1], t[0][1] / t[3][1]);

  // The anisotropic phase on the same scene: one in-scatter field per viewer
  // (the views and a novel ring, as a stylize job holds them; 8 viewers share a
  // shadow-ray pass), then W and Wᵀ reading each view's field, timed alternately
  // with the isotropic fast path above.
  if (anisotropy != 0.0) {
    Medium ma = m;
    ma.anisotropy = anisotropy;
    DeviceScene sceneA(ctx, ma, env);
    std::vector<Camera> viewers = cams;
    for (const Camera& c : bench::ringAroundVolume(m, novel, 64)) viewers.push_back(c);
    const double tIso = meanSeconds(1, [&] { scene.computeInscatter(dirs, march); });
    const double tAniso = meanSeconds(1, [&] { sceneA.computeInscatter(dirs, march, viewers); });
    std::cout << fmt::format("{:<40}{:>10.4f} s   isotropic {:.4f} s   (ratio {:.2f}; {} viewers, {} field bytes)\n",
                             fmt::format("in-scatter, g = {}", anisotropy), tAniso, tIso, tAniso / tIso, viewers.size(),
                             sceneA.fieldBytes());
    RayOperator anisoOp(sceneA, cams, march);
    anisoOp.prepareAdjoint();
    double tw[2] = {}, twt[2] = {};
    for (int rep = 0; rep <= reps; ++rep)
      for (int k = 0; k < 2; ++k) {
        RayOperator& op = k == 0 ? fastOp : anisoOp;
        auto t0 = std::chrono::steady_clock::now();
        op.applyW(lin, x, y);
        auto t1 = std::chrono::steady_clock::now();
        op.applyWt(lin, y, xt);
        auto t2 = std::chrono::steady_clock::now();
        if (rep == 0) continue;
        tw[k] += std::chrono::duration<double>(t1 - t0).count() / reps;
        twt[k] += std::chrono::duration<double>(t2 - t1).count() / reps;
      }
    std::cout << fmt::format("g = {}: W {:.4f} s   Wt {:.4f} s   (vs isotropic W {:.2f}x  Wt {:.2f}x; texel loads {}, "
                             "gathered Wt {})\n",
                             anisotropy, tw[1], twt[1], tw[1] / tw[0], twt[1] / twt[0], anisoOp.texelLoads(),
                             anisoOp.gathersAdjoint(lin));
  }

  // Multiple scattering: the orders as a job computes them (the input grid, 32
  // directions, the tail extrapolated, tolerance render.accuracy / 4) against
  // the plain sum to the same tolerance and a grid 2x coarser, each against a
  // plain sum 10x tighter (relative RMS over the medium's slots, RGB): the
  // speed/accuracy trade of the orders. The transport's set-up (its scene and
  // the isotropic L_1) is timed apart; a solve's passes share it.
  if (scatteringOrders) {
    Medium mc = m;
    mc.setConstantAlbedo(glm::vec3(0.85f));
    const double tSingle = meanSeconds(1, [&] { scene.computeInscatter(dirs, march); });
    struct Row {
      const char* name;
      int coarsening;
      bool extrapolate;
      double tolerance;
    };
    const Row reference{"plain sum, tolerance 2.5e-4", 1, false, 2.5e-4};
    const Row rows[] = {{"the job's: extrapolated", 1, true, 0.0025},
                        {"plain sum", 1, false, 0.0025},
                        {"2x coarser, extrapolated", 2, true, 0.0025}};
    std::unique_ptr<ScatteringTransport> transports[3];
    auto run = [&](const Row& r) {
      auto& t = transports[r.coarsening];
      if (!t) {
        t = std::make_unique<ScatteringTransport>(ctx, mc, env, dirs, march, r.coarsening);
        std::cout << fmt::format("orders of scattering, albedo 0.85: transport set-up on the {} grid {:.3f} s "
                                 "(single in-scatter of the same lights {:.3f} s)\n",
                                 r.coarsening > 1 ? "2x coarser" : "input", t->setupSeconds(), tSingle);
      }
      ScatteringOrderSettings os;
      os.coarsening = r.coarsening;
      os.extrapolate = r.extrapolate;
      os.tolerance = r.tolerance;
      return t->orders(mc, os);
    };
    const ScatteringOrders ref = run(reference);
    auto line = [&](const Row& r, const ScatteringOrders& o) {
      double d2 = 0, n2 = 0;
      for (size_t i = 0; i < ref.beyondSingle.size(); ++i) {
        d2 += (o.beyondSingle[i] - ref.beyondSingle[i]) * (o.beyondSingle[i] - ref.beyondSingle[i]);
        n2 += ref.beyondSingle[i] * ref.beyondSingle[i];
      }
      std::cout << fmt::format("orders of scattering, albedo 0.85, {:28}: {:7.3f} s for {:2} orders ({:.3f} s per order "
                               "beyond the first, {:.2f}x the single in-scatter), extrapolated tail {:.1f}%; vs the "
                               "tight plain sum: {:.3g}; share {:.1f}%\n",
                               r.name, o.seconds, o.orders, o.seconds / std::max(1, o.orders - 1),
                               o.seconds / std::max(1, o.orders - 1) / tSingle, 100.0 * o.extrapolatedShare,
                               std::sqrt(d2 / std::max(n2, 1e-300)), 100.0 * o.multipleShare);
    };
    line(reference, ref);
    double isotropicPerOrder = 0.0;  // the job's row
    for (const Row& r : rows) {
      const ScatteringOrders o = run(r);
      if (&r == &rows[0]) isotropicPerOrder = o.seconds / std::max(1, o.orders - 1);
      line(r, o);
    }
    // The same job's orders with a Henyey-Greenstein phase: the first moments
    // and lobes (multiple_scattering.hpp) on top of each gather, and L_1 with
    // its moment computed in the set-up.
    if (ordersAnisotropy != 0.0) {
      Medium mp = mc;
      mp.anisotropy = ordersAnisotropy;
      ScatteringTransport phased(ctx, mp, env, dirs, march, 1);
      ScatteringOrderSettings os;
      os.tolerance = 0.0025;
      const ScatteringOrders o = phased.orders(mp, os);
      const double perOrder = o.seconds / std::max(1, o.orders - 1);
      std::cout << fmt::format("orders of scattering, albedo 0.85, the job's with g = {} (lobes): set-up {:.3f} s (L_1 and "
                               "its first moment), {:.3f} s for {} orders ({:.3f} s per order beyond the first, {:.2f}x "
                               "the isotropic job's per order), extrapolated tail {:.1f}%; share {:.1f}%\n",
                               ordersAnisotropy, phased.setupSeconds(), o.seconds, o.orders, perOrder,
                               perOrder / isotropicPerOrder, 100.0 * o.extrapolatedShare, 100.0 * o.multipleShare);
    }
  }

  if (operatorsOnly) return 0;
  const size_t n = m.grid.slotCount() * 6, nr = size_t(views) * pixels * pixels * 4;
  volstyle::vk::DeviceBuffer a(ctx, n * 4, "a"), b(ctx, n * 4, "b"), ra(ctx, nr * 4, "ra"), rb(ctx, nr * 4, "rb");
  a.fillZero();
  b.fillZero();
  ra.fillZero();
  rb.fillZero();
  DeviceVectors onDevice(ctx, VectorExecution::Device), onHost(ctx, VectorExecution::Host);
  for (const DeviceVectors* v : {&onDevice, &onHost}) {
    const char* where = v->onHost() ? "host" : "device";
    double tAx = meanSeconds(reps * 4, [&] { v->axpby(0.5, a, 0.25, b, n); });
    double tAxR = meanSeconds(reps * 4, [&] { v->axpby(0.5, ra, 0.25, rb, nr); });
    std::vector<DeviceVectors::DotPair> four = {{&a, &b, n}, {&a, &a, n}, {&ra, &rb, nr}, {&rb, &rb, nr}};
    std::vector<double> res4(4);
    double tDots = meanSeconds(reps * 4, [&] { v->dots(four, res4); });
    std::cout << fmt::format("{:<40}{:>10.4f} s\n", fmt::format("axpby unknown ({} floats, {})", n, where), tAx);
    std::cout << fmt::format("{:<40}{:>10.4f} s\n", fmt::format("axpby residual ({} floats, {})", nr, where), tAxR);
    std::cout << fmt::format("{:<40}{:>10.4f} s\n", fmt::format("dots x4 (2 unknown, 2 residual, {})", where), tDots);
  }
  double tEmpty = meanSeconds(reps * 20, [&] {
    ctx.submitAndWait([](const ::vk::raii::CommandBuffer&) {});
  });
  std::vector<float> lower(n, 0.0f), upper(n, 3e38f);
  solve::DeviceSpace space(*new RayOperator(scene, cams, march), Linearisation::Joint, lower, upper);
  auto ua = space.unknown(), ub = space.unknown();
  double tLap = meanSeconds(reps, [&] { space.applyLaplacian(ua, ub); });
  std::cout << fmt::format("{:<40}{:>10.6f} s\n", "empty submission (round trip)", tEmpty);
  std::cout << fmt::format("{:<40}{:>10.4f} s\n", "Laplacian", tLap);
  return 0;
}
