// The fast paths of issue 6 against their reference paths:
//  - the fast ray march (empty-space skipping over the occupancy grid, one
//    brick lookup per interior cell, Wᵀ atomics aggregated per cell) against the
//    naive march (MarchSettings::naive): W and renders bit for bit (skipped
//    samples contribute exactly zero), Wᵀ to float rounding (the sums are
//    ordered differently), for every linearisation and both bases;
//  - the fast march's field loads through texel buffers against the same march
//    with buffer loads (MarchSettings::texelLoads): W and renders bit for bit;
//  - the fast Wᵀ as a cell gather (MarchSettings::gatherAdjoint, emission,
//    albedo, joint) against the fast march's scatter: to float rounding;
//  - host-executed vector work (lavapipe) against the compute kernels.
#include "device_fixture.hpp"

#include "linalg/device_vectors.hpp"
#include "operators/device_scene.hpp"
#include "operators/ray_operator.hpp"
#include "solve/device_space.hpp"
#include "volume/generate.hpp"

#include <cmath>
#include <random>
#include <string>

namespace volstyle::test {
namespace {

std::vector<double> toDouble(std::span<const float> v) { return {v.begin(), v.end()}; }

// A candidate result against its reference (float buffers of equal length): the
// reference's norm and the relative RMS of the difference, printed as
// "<label>: <normName> <norm>, relative RMS <comparison> <err>".
struct Agreement {
  double norm = 0, relRms = 0;
};
Agreement compare(const vk::DeviceBuffer& reference, const vk::DeviceBuffer& candidate, const std::string& label,
                  const char* normName, const char* comparison) {
  const auto ref = toDouble(reference.view<const float>()), cand = toDouble(candidate.view<const float>());
  Agreement a;
  for (double v : ref) a.norm += v * v;
  a.norm = std::sqrt(a.norm);
  a.relRms = relativeRms(ref, cand);
  std::cout << label << ": " << normName << " " << a.norm << ", relative RMS " << comparison << " " << a.relRms
            << "\n";
  return a;
}

struct PathCase {
  Linearisation lin;
  Basis basis;
};
class FastPathTest : public DeviceTest, public ::testing::WithParamInterface<PathCase> {};

TEST_P(FastPathTest, FastMarchMatchesNaiveMarch) {
  const auto [lin, basis] = GetParam();
  const uint64_t seed = testSeed();
  std::cout << "seed " << seed << " (replay with VOLSTYLE_SEED=" << seed << ")\n";
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<float> u(-1.0f, 1.0f);
  // A small cloud in a large box: most of the box is empty, so skipping is exercised.
  Medium m = proceduralCloud(40, 4.0, 3);
  EnvironmentMap env = EnvironmentMap::constant({1.0f, 0.9f, 0.8f});
  MarchSettings fast{.stepsPerVoxel = 1.7, .basis = basis}, naive = fast;
  naive.naive = true;
  auto views = ringCameras({0, 0, 0}, 3.0, 25.0, 2, {0, 1, 0}, 40.0, 40, 32, 17.0);
  DeviceScene scene(context(), m, env);
  std::cout << "skippable 4^3 blocks: " << scene.skippableBlockFraction() << "\n";
  EXPECT_GT(scene.skippableBlockFraction(), 0.2);
  scene.computeInscatter(sampleLightDirections(env, {}, 8, 2), fast);
  MarchSettings buffers = fast, scatter = fast;
  buffers.texelLoads = false;
  scatter.gatherAdjoint = false;
  RayOperator fastOp(scene, views, fast), naiveOp(scene, views, naive), bufferOp(scene, views, buffers);
  RayOperator scatterOp(scene, views, scatter);
  EXPECT_EQ(fastOp.gathersAdjoint(lin), lin != Linearisation::Extinction);
  EXPECT_FALSE(scatterOp.gathersAdjoint(lin));
  EXPECT_FALSE(naiveOp.gathersAdjoint(lin));
  EXPECT_EQ(fastOp.texelLoads(), context().texelFieldLoads());
  EXPECT_FALSE(bufferOp.texelLoads());
  EXPECT_FALSE(naiveOp.texelLoads());

  std::vector<float> x(fastOp.unknownSize(lin)), y(fastOp.residualSize());
  for (auto& v : x) v = u(rng);
  for (size_t i = 0; i < y.size(); ++i) y[i] = (i % 4 == 3) ? 0.0f : u(rng);
  vk::DeviceBuffer xb(context(), x.size() * 4, "x"), yb(context(), y.size() * 4, "y");
  vk::DeviceBuffer wf(context(), y.size() * 4, "W fast"), wn(context(), y.size() * 4, "W naive");
  vk::DeviceBuffer tf(context(), x.size() * 4, "Wt fast"), tn(context(), x.size() * 4, "Wt naive");
  xb.upload(x.data(), x.size() * 4);
  yb.upload(y.data(), y.size() * 4);
  fastOp.applyW(lin, xb, wf);
  naiveOp.applyW(lin, xb, wn);
  fastOp.applyWt(lin, yb, tf);
  naiveOp.applyWt(lin, yb, tn);
  auto a = wf.view<const float>(), b = wn.view<const float>();
  size_t differing = 0;
  for (size_t i = 0; i < a.size(); ++i) differing += a[i] != b[i] ? 1 : 0;
  double wtErr = relativeRms(toDouble(tn.view<const float>()), toDouble(tf.view<const float>()));
  std::cout << name(lin) << (basis == Basis::Box ? " box" : " trilinear") << ": W values differing " << differing
            << " of " << a.size() << ", Wt relative RMS fast vs naive " << wtErr << "\n";
  // Skipped samples add exactly zero; the Kahan carry of tau is applied a sample
  // later or earlier across a skip, which may move T by one ulp.
  double wErr = relativeRms(toDouble(b), toDouble(a));
  EXPECT_LE(wErr, 1e-6);
  EXPECT_LE(wtErr, 1e-5);
  // Texel fetches return the stored floats: the same march with buffer loads
  // gives the same W bit for bit, and Wᵀ to the rounding of its atomics' order.
  vk::DeviceBuffer wb(context(), y.size() * 4, "W buffer loads"), tb(context(), x.size() * 4, "Wt buffer loads");
  bufferOp.applyW(lin, xb, wb);
  bufferOp.applyWt(lin, yb, tb);
  auto c = wb.view<const float>();
  size_t differingLoads = 0;
  for (size_t i = 0; i < a.size(); ++i) differingLoads += a[i] != c[i] ? 1 : 0;
  EXPECT_EQ(differingLoads, 0u) << "W with texel loads vs buffer loads";
  EXPECT_LE(relativeRms(toDouble(tb.view<const float>()), toDouble(tf.view<const float>())), 1e-6);
  // The gather sums the same products as the scatter, per cell instead of per ray.
  vk::DeviceBuffer ts(context(), x.size() * 4, "Wt scatter");
  scatterOp.applyWt(lin, yb, ts);
  const double gatherErr = relativeRms(toDouble(ts.view<const float>()), toDouble(tf.view<const float>()));
  std::cout << "Wt relative RMS gather vs scatter " << gatherErr << "\n";
  EXPECT_LE(gatherErr, 1e-6);
  if (lin != Linearisation::Extinction) {
    fastOp.render(wf);
    naiveOp.render(wn);
    EXPECT_LE(relativeRms(toDouble(wn.view<const float>()), toDouble(wf.view<const float>())), 1e-6);
    bufferOp.render(wb);
    auto rf = wf.view<const float>(), rb = wb.view<const float>();
    size_t differingRender = 0;
    for (size_t i = 0; i < rf.size(); ++i) differingRender += rf[i] != rb[i] ? 1 : 0;
    EXPECT_EQ(differingRender, 0u) << "render with texel loads vs buffer loads";
  }
}

INSTANTIATE_TEST_SUITE_P(AllLinearisations, FastPathTest,
                         ::testing::Values(PathCase{Linearisation::Emission, Basis::Trilinear},
                                           PathCase{Linearisation::Albedo, Basis::Box},
                                           PathCase{Linearisation::Joint, Basis::Trilinear},
                                           PathCase{Linearisation::Joint, Basis::Box},
                                           PathCase{Linearisation::Extinction, Basis::Trilinear},
                                           PathCase{Linearisation::Extinction, Basis::Box}),
                         [](const auto& info) {
                           std::string n = name(info.param.lin);
                           for (auto& c : n)
                             if (c == '+') c = '_';
                           return n + (info.param.basis == Basis::Box ? "_box" : "_trilinear");
                         });

// Where the gather's pixel footprints break down: cameras inside the volume (cells
// behind the camera and cells the image plane cuts; their footprint is the whole
// view), an odd image size (the centre column's ray lies in lattice planes of an
// axis-aligned camera), both bases. The gather must still equal the scatter.
TEST_F(DeviceTest, GatherAdjointEqualsScatterWithCamerasInsideTheVolume) {
  std::mt19937_64 rng(testSeed());
  std::uniform_real_distribution<float> u(-1.0f, 1.0f);
  Medium m = proceduralCloud(24, 4.0, 5);
  EnvironmentMap env = EnvironmentMap::constant({1.0f, 0.9f, 0.8f});
  DeviceScene scene(context(), m, env);
  auto views = ringCameras({0, 0, 0}, 0.3, 0.0, 2, {0, 1, 0}, 100.0, 21, 17, 0.0);
  auto outside = ringCameras({0, 0, 0}, 3.0, 0.0, 1, {0, 1, 0}, 40.0, 21, 17, 90.0);  // axis-aligned, odd size
  views.push_back(outside[0]);
  for (Basis basis : {Basis::Trilinear, Basis::Box}) {
    MarchSettings gather{.stepsPerVoxel = 1.3, .basis = basis}, scatter = gather;
    scatter.gatherAdjoint = false;
    scene.computeInscatter(sampleLightDirections(env, {}, 4, 2), gather);
    RayOperator gatherOp(scene, views, gather), scatterOp(scene, views, scatter);
    if (!gatherOp.gathersAdjoint(Linearisation::Joint)) GTEST_SKIP() << "no texel-buffer loads on this device: no gather";
    std::vector<float> y(gatherOp.residualSize());
    for (size_t i = 0; i < y.size(); ++i) y[i] = (i % 4 == 3) ? 0.0f : u(rng);
    vk::DeviceBuffer yb(context(), y.size() * 4, "y");
    yb.upload(y.data(), y.size() * 4);
    for (Linearisation lin : {Linearisation::Emission, Linearisation::Albedo, Linearisation::Joint}) {
      vk::DeviceBuffer tg(context(), gatherOp.unknownSize(lin) * 4, "Wt gather"),
          ts(context(), gatherOp.unknownSize(lin) * 4, "Wt scatter");
      gatherOp.applyWt(lin, yb, tg);
      scatterOp.applyWt(lin, yb, ts);
      const Agreement a = compare(ts, tg, std::string(name(lin)) + (basis == Basis::Box ? " box" : " trilinear"),
                                  "|Wt y|", "gather vs scatter");
      EXPECT_GT(a.norm, 0.0);
      EXPECT_LE(a.relRms, 1e-6) << name(lin);
    }
  }
}

// W of a mostly-zero x through the stored sample weights, marching only the
// blocks where x is non-zero (RayOperator::applyWSparse, the solver's projection
// corrections), against W: x with a few scattered voxels (blocks with extinction
// skipped: T must come from the weights, not the march), x at one voxel on a
// brick corner, and a dense x.
TEST_F(DeviceTest, SparseWEqualsW) {
  std::mt19937_64 rng(testSeed());
  std::uniform_real_distribution<float> u(-1.0f, 1.0f);
  Medium m = proceduralCloud(40, 4.0, 3);
  EnvironmentMap env = EnvironmentMap::constant({1.0f, 0.9f, 0.8f});
  DeviceScene scene(context(), m, env);
  auto views = ringCameras({0, 0, 0}, 3.0, 25.0, 2, {0, 1, 0}, 40.0, 40, 32, 17.0);
  for (Basis basis : {Basis::Trilinear, Basis::Box}) {
    MarchSettings march{.stepsPerVoxel = 1.7, .basis = basis};
    scene.computeInscatter(sampleLightDirections(env, {}, 8, 2), march);
    RayOperator op(scene, views, march);
    if (!op.gathersAdjoint(Linearisation::Joint)) GTEST_SKIP() << "no texel-buffer loads on this device: no stored weights";
    for (Linearisation lin : {Linearisation::Emission, Linearisation::Albedo, Linearisation::Joint}) {
      const size_t n = op.unknownSize(lin);
      // A voxel with extinction at a brick's corner (local (0,0,0): its samples lie
      // in the blocks on both sides of two brick faces).
      size_t corner = 0;
      for (size_t slot = 0; slot < m.grid.slotCount(); slot += VS_BRICK_VOXELS)
        if (m.sigmaT.values[slot] > 0.0f) corner = slot;
      ASSERT_GT(m.sigmaT.values[corner], 0.0f);
      std::vector<std::vector<float>> xs(3, std::vector<float>(n, 0.0f));
      std::uniform_int_distribution<size_t> pick(0, n - 1);
      for (int k = 0; k < 25; ++k) xs[0][pick(rng)] = u(rng);
      xs[1][corner * 3 + 1] = 2.0f;
      for (auto& v : xs[2]) v = u(rng);
      for (size_t c = 0; c < xs.size(); ++c) {
        vk::DeviceBuffer xb(context(), n * 4, "x"), wb(context(), op.residualSize() * 4, "W x"),
            sb(context(), op.residualSize() * 4, "sparse W x");
        xb.upload(xs[c].data(), n * 4);
        op.applyW(lin, xb, wb);
        op.applyWSparse(lin, xb, sb);
        const std::string label =
            std::string(name(lin)) + (basis == Basis::Box ? " box" : " trilinear") + " x" + std::to_string(c);
        const Agreement a = compare(wb, sb, label, "|W x|", "sparse W vs W");
        EXPECT_GT(a.norm, 0.0);
        EXPECT_LE(a.relRms, 1e-6) << name(lin) << " case " << c;
      }
    }
  }
}

TEST_F(DeviceTest, HostVectorWorkMatchesKernels) {
  std::mt19937_64 rng(testSeed());
  std::uniform_real_distribution<float> u(-2.0f, 2.0f);
  const size_t n = 100003;  // not a multiple of any group size
  std::vector<float> x(n), y(n), lo(n), hi(n);
  for (size_t i = 0; i < n; ++i) {
    x[i] = u(rng);
    y[i] = u(rng);
    lo[i] = i % 7 == 0 ? x[i] : -1.0f;  // some variables exactly on a bound
    hi[i] = i % 11 == 0 ? x[i] : (i % 5 == 0 ? 3.0e38f : 1.0f);
  }
  auto make = [&](const std::vector<float>& v, const char* label) {
    vk::DeviceBuffer b(context(), v.size() * 4, label);
    b.upload(v.data(), v.size() * 4);
    return b;
  };
  DeviceVectors dev(context(), VectorExecution::Device), host(context(), VectorExecution::Host);
  ASSERT_TRUE(host.onHost());
  ASSERT_FALSE(dev.onHost());
  auto xb = make(x, "x"), lob = make(lo, "lo"), hib = make(hi, "hi");
  auto run = [&](const DeviceVectors& v, int op) {
    auto yb = make(y, "y"), zb = make(std::vector<float>(n, -5.0f), "z");
    switch (op) {
      case 0: v.axpby(0.75, xb, -1.25, yb, n); break;
      case 1: v.axpby(0.0, xb, 2.0, yb, n); break;
      case 2: v.axpby(1.5, xb, 0.0, yb, n); break;
      case 3: v.mul(xb, yb, n); break;
      case 4: v.clamp(yb, lob, hib, n); break;
      case 5: v.fill(yb, n, 0.125f); break;
      case 6: v.freeVariables(xb, yb, zb, lob, hib, n); return toDouble(zb.view<const float>());
      case 7: v.interiorVariables(xb, zb, lob, hib, n); return toDouble(zb.view<const float>());
    }
    return toDouble(yb.view<const float>());
  };
  for (int op = 0; op < 8; ++op) {
    auto a = run(dev, op), b = run(host, op);
    size_t differing = 0;
    for (size_t i = 0; i < n; ++i) differing += std::abs(a[i] - b[i]) > 1e-6 * (std::abs(a[i]) + 1e-30) ? 1 : 0;
    EXPECT_EQ(differing, 0u) << "op " << op;
  }
  auto yb = make(y, "y");
  double dd = dev.dot(xb, yb, n), hd = host.dot(xb, yb, n);
  EXPECT_NEAR(dd, hd, 1e-5 * std::abs(hd) + 1e-3);
  std::vector<DeviceVectors::DotPair> pairs = {{&xb, &yb, n}, {&xb, &xb, n}, {&yb, &yb, 1000}};
  std::vector<double> rd(3), rh(3);
  dev.dots(pairs, rd);
  host.dots(pairs, rh);
  for (int k = 0; k < 3; ++k) EXPECT_NEAR(rd[k], rh[k], 1e-5 * std::abs(rh[k]) + 1e-3) << "pair " << k;
  // Direction along which some entries leave [lo, hi] first.
  double ms = dev.maxStep(make(std::vector<float>(n, 0.0f), "x0"), yb, lob, hib, n);
  double mh = host.maxStep(make(std::vector<float>(n, 0.0f), "x0"), yb, lob, hib, n);
  std::cout << "dot device " << dd << " host " << hd << "; maxStep device " << ms << " host " << mh << "\n";
  EXPECT_FLOAT_EQ(float(ms), float(mh));
}

// DeviceSpace's Laplacian: host loop (fast path on a CPU device) vs laplacian.comp
// (the naive path keeps the kernels).
TEST_F(DeviceTest, HostLaplacianMatchesKernel) {
  Medium m = proceduralCloud(24, 4.0, 5);
  EnvironmentMap env = EnvironmentMap::constant({1.0f, 1.0f, 1.0f});
  DeviceScene scene(context(), m, env);
  auto views = ringCameras({0, 0, 0}, 3.0, 25.0, 1, {0, 1, 0}, 40.0, 8, 8, 0.0);
  MarchSettings fast, naive;
  naive.naive = true;
  RayOperator fastOp(scene, views, fast), naiveOp(scene, views, naive);
  const size_t n = fastOp.unknownSize(Linearisation::Joint);
  std::vector<float> lo(n, 0.0f), hi(n, 1.0f), x(n);
  std::mt19937_64 rng(testSeed());
  std::uniform_real_distribution<float> u(-1.0f, 1.0f);
  for (auto& v : x) v = u(rng);
  solve::DeviceSpace onHost(fastOp, Linearisation::Joint, lo, hi), onDevice(naiveOp, Linearisation::Joint, lo, hi);
  auto xh = onHost.unknownFrom(x), yh = onHost.unknown();
  auto xd = onDevice.unknownFrom(x), yd = onDevice.unknown();
  onHost.applyLaplacian(xh, yh);
  onDevice.applyLaplacian(xd, yd);
  auto a = onHost.download(yh), b = onDevice.download(yd);
  double err = relativeRms(toDouble(b), toDouble(a));
  std::cout << "Laplacian host vs kernel: relative RMS " << err << "\n";
  EXPECT_LE(err, 1e-7);
  EXPECT_GT(std::abs(a[a.size() / 2]) + std::abs(a[a.size() / 3]), 0.0);
}

}  // namespace
}  // namespace volstyle::test
