// fp16 storage (issue 7 item 2): the float -> half rounding (host and device agree
// bit for bit), the device against a CPU twin that models the same storage, the
// dot-product test of the fp16 pair, and the rule that refuses half for a field.
// Runtime: ~10 s on 2-core lavapipe (small scenes).
#include "device_fixture.hpp"

#include "operators/cpu_twin.hpp"
#include "operators/device_scene.hpp"
#include "operators/half_packer.hpp"
#include "operators/ray_operator.hpp"
#include "operators/storage_decision.hpp"
#include "operators/storage_precision.hpp"
#include "volume/generate.hpp"

#include <glm/gtc/matrix_transform.hpp>

#include <algorithm>
#include <bit>
#include <cmath>
#include <limits>
#include <random>
#include <tuple>

namespace volstyle::test {
namespace {

double dotD(const std::vector<double>& a, const std::vector<double>& b) {
  double s = 0;
  for (size_t i = 0; i < a.size(); ++i) s += a[i] * b[i];
  return s;
}
std::vector<double> toDouble(std::span<const float> v) { return {v.begin(), v.end()}; }

TEST(HalfRounding, KnownValuesRoundToNearestEvenAndSaturate) {
  EXPECT_EQ(halfBits(1.0f), 0x3C00);
  EXPECT_EQ(halfBits(-2.0f), 0xC000);
  EXPECT_EQ(halfBits(65504.0f), 0x7BFF);
  EXPECT_EQ(halfBits(1e6f), 0x7BFF) << "saturates, never inf";
  EXPECT_EQ(halfBits(-std::numeric_limits<float>::infinity()), 0xFBFF);
  EXPECT_EQ(halfBits(std::ldexp(1.0f, -14)), 0x0400);  // smallest normal
  EXPECT_EQ(halfBits(std::ldexp(1.0f, -24)), 0x0001);  // smallest subnormal
  EXPECT_EQ(halfBits(std::ldexp(1.0f, -25)), 0x0000) << "tie between 0 and 2^-24 rounds to even";
  EXPECT_EQ(halfBits(std::ldexp(3.0f, -25)), 0x0002) << "tie between 1 and 2 units rounds to even";
  EXPECT_EQ(halfBits(1.0f + std::ldexp(1.0f, -11)), 0x3C00) << "tie rounds to even";
  EXPECT_EQ(halfBits(1.0f + std::ldexp(3.0f, -11)), 0x3C02);
  EXPECT_EQ(halfBits(2047.5f), 0x6800) << "carry into the exponent (2048)";
  EXPECT_TRUE(std::isnan(roundToHalf(std::numeric_limits<float>::quiet_NaN())));
  // Every finite half survives the round trip.
  for (uint32_t h = 0; h < 0x10000; ++h) {
    if ((h & 0x7C00) == 0x7C00) continue;
    ASSERT_EQ(halfBits(floatFromHalfBits(uint16_t(h))), h) << std::hex << h;
  }
}

TEST_F(DeviceTest, DevicePackingMatchesHostBitForBit) {
  std::vector<float> v = {0.0f, -0.0f, 1.0f, 65504.0f, 65519.0f, 1e9f, -1e9f, std::ldexp(1.0f, -25),
                          std::ldexp(3.0f, -25), 1.0f + std::ldexp(1.0f, -11), 2047.5f, 6e-8f, -3e-5f};
  std::mt19937 rng(testSeed());
  for (int i = 0; i < 100000; ++i) v.push_back(std::bit_cast<float>(uint32_t(rng()) & 0xBFFFFFFFu) );  // any finite magnitude
  v.push_back(0.25f);  // odd count: the last word holds one half
  vk::DeviceBuffer in(context(), v.size() * 4, "floats"), out(context(), HalfPacker::packedBytes(v.size()), "halves");
  in.upload(v.data(), v.size() * 4);
  HalfPacker packer(context());
  context().submitAndWait([&](const ::vk::raii::CommandBuffer& cmd) {
    vk::Recorder r(cmd);
    packer.record(r, in, out, v.size());
    r.finish();
  });
  const std::vector<uint32_t> host = packHalves(v);
  auto dev = out.view<const uint32_t>();
  size_t mismatches = 0;
  for (size_t i = 0; i < host.size(); ++i) mismatches += dev[i] != host[i];
  EXPECT_EQ(mismatches, 0u) << "of " << host.size() << " words";
}

// A scene whose fields all pass the half rule, and a twin that models fp16 storage.
struct HalfScene {
  Medium m = proceduralCloud(20, 4.0, 3);
  EnvironmentMap env = EnvironmentMap::constant({1.0f, 0.9f, 0.8f});
  std::vector<Camera> views = ringCameras({0, 0, 0}, 3.5, 25.0, 2, {0, 1, 0}, 40.0, 24, 20, 17.0);
  HalfScene() { m.setConstantEmission({0.3f, 0.2f, 0.1f}); }
};

// The device with fp16 fields and unknowns against (a) the twin that models fp16
// storage: tight, float round-off only; (b) the plain twin: the size of fp16's own
// error, which must be well above (a), or (a) would prove nothing.
TEST_F(DeviceTest, Fp16DeviceMatchesTwinThatModelsHalfStorage) {
  HalfScene s;
  MarchSettings half{.stepsPerVoxel = 1.5};
  half.storage = StoragePrecision::uniform(Precision::Fp16);
  MarchSettings full{.stepsPerVoxel = 1.5};
  DeviceScene scene(context(), s.m, s.env, half.storage);
  auto dirs = sampleLightDirections(s.env, {}, 16, 2);
  scene.computeInscatter(dirs, half);
  RayOperator op(scene, s.views, half);

  CpuTwin twinHalf(s.m, s.env, s.views, half), twinFull(s.m, s.env, s.views, full);
  // In-scatter: the twin's double sum rounded to half vs the device's fp32 sum rounded to
  // half can differ by one half step where the sum lies near a rounding boundary.
  const auto lsDev = toDouble(scene.downloadInscatter());
  const auto lsHalf = twinHalf.computeInscatter(dirs);
  const auto lsFull = twinFull.computeInscatter(dirs);
  const double lsErrHalf = relativeRms(lsHalf, lsDev), lsErrFull = relativeRms(lsFull, lsDev);
  std::cout << "in-scatter: device fp16 vs twin(fp16) " << lsErrHalf << ", vs twin(fp32) " << lsErrFull << "\n";
  EXPECT_LE(lsErrHalf, 2e-4);
  twinHalf.setInscatter(lsDev);
  twinFull.setInscatter(lsFull);

  vk::DeviceBuffer px(context(), op.residualSize() * 4, "pixels");
  op.render(px);
  const auto dev = toDouble(px.view<const float>());
  const double rHalf = relativeRms(twinHalf.render(), dev), rFull = relativeRms(twinFull.render(), dev);
  std::cout << "render: device fp16 vs twin(fp16) " << rHalf << ", vs twin(fp32) " << rFull << "\n";
  EXPECT_LE(rHalf, 2e-5);
  EXPECT_GT(rFull, 5 * rHalf) << "fp16's own error must stand out from float round-off";

  std::mt19937_64 rng(testSeed());
  std::uniform_real_distribution<double> u(0.0, 1.0);
  for (Linearisation lin : {Linearisation::Emission, Linearisation::Albedo, Linearisation::Joint,
                            Linearisation::Extinction}) {
    std::vector<double> x(op.unknownSize(lin));
    for (auto& v : x) v = u(rng);
    std::vector<float> xf(x.begin(), x.end());
    vk::DeviceBuffer xb(context(), xf.size() * 4, "x"), yb(context(), op.residualSize() * 4, "Wx");
    xb.upload(xf.data(), xf.size() * 4);
    op.applyW(lin, xb, yb);
    const auto wx = toDouble(yb.view<const float>());
    const auto xd = toDouble(xf);
    const double eHalf = relativeRms(twinHalf.applyW(lin, xd), wx), eFull = relativeRms(twinFull.applyW(lin, xd), wx);
    std::cout << name(lin) << " W: device fp16 vs twin(fp16) " << eHalf << ", vs twin(fp32) " << eFull << "\n";
    EXPECT_LE(eHalf, 2e-5) << name(lin);
    EXPECT_GT(eFull, 5 * eHalf) << name(lin);
  }
}

// <W_h x, y> = <Q(x), Wᵀ_h y>: W_h reads x rounded to half (Q), Wᵀ_h writes fp32, and
// both read the same fp16 sigma_t and in-scatter. The check fails if either side
// read other fields (shown with an fp32-field Wᵀ) or if W did not read Q(x).
TEST_F(DeviceTest, Fp16DotProductHoldsForHalfRoundedUnknowns) {
  HalfScene s;
  MarchSettings half{.stepsPerVoxel = 1.5};
  half.storage = StoragePrecision::uniform(Precision::Fp16);
  MarchSettings full{.stepsPerVoxel = 1.5};
  DeviceScene sceneHalf(context(), s.m, s.env, half.storage), sceneFull(context(), s.m, s.env);
  auto dirs = sampleLightDirections(s.env, {}, 16, 2);
  sceneHalf.computeInscatter(dirs, half);
  sceneFull.computeInscatter(dirs, full);
  RayOperator opHalf(sceneHalf, s.views, half), opFull(sceneFull, s.views, full);

  std::mt19937_64 rng(testSeed());
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (Linearisation lin : {Linearisation::Emission, Linearisation::Albedo, Linearisation::Joint,
                            Linearisation::Extinction}) {
    std::vector<float> x(opHalf.unknownSize(lin)), y(opHalf.residualSize());
    for (auto& v : x) v = float(u(rng));
    for (size_t i = 0; i < y.size(); ++i) y[i] = (i % 4 == 3) ? 0.0f : float(u(rng));
    vk::DeviceBuffer xb(context(), x.size() * 4, "x"), yb(context(), y.size() * 4, "y");
    vk::DeviceBuffer wx(context(), y.size() * 4, "Wx"), wty(context(), x.size() * 4, "Wty"),
        wtyFull(context(), x.size() * 4, "Wty fp32");
    xb.upload(x.data(), x.size() * 4);
    yb.upload(y.data(), y.size() * 4);
    opHalf.applyW(lin, xb, wx);
    opHalf.applyWt(lin, yb, wty);
    opFull.applyWt(lin, yb, wtyFull);
    const auto Wx = toDouble(wx.view<const float>()), Wty = toDouble(wty.view<const float>()),
               WtyFull = toDouble(wtyFull.view<const float>()), yd = toDouble(y), xd = toDouble(x);
    std::vector<double> qx(x.size());
    for (size_t i = 0; i < x.size(); ++i) qx[i] = roundToHalf(x[i]);
    const double lhs = dotD(Wx, yd), scale = std::sqrt(dotD(Wx, Wx) * dotD(yd, yd));
    const double errQ = std::abs(lhs - dotD(qx, Wty)) / scale;        // the relation that must hold
    const double errX = std::abs(lhs - dotD(xd, Wty)) / scale;        // x instead of Q(x)
    const double errF = std::abs(lhs - dotD(qx, WtyFull)) / scale;    // Wᵀ reading fp32 fields
    std::cout << name(lin) << ": <W_h x,y> vs <Q(x),Wt_h y> " << errQ << "; vs <x,Wt_h y> " << errX
              << "; vs <Q(x),Wt_fp32 y> " << errF << "\n";
    // Measured: errQ ~1e-9 (fp32 sums in another order), errX and errF 4e-7 .. 4e-6.
    EXPECT_LE(errQ, 1e-7) << name(lin);
    EXPECT_GT(errX, 10 * errQ) << name(lin) << ": the test cannot tell Q(x) from x";
    if (lin != Linearisation::Extinction) {  // extinction's W reads no field: only Q(x) differs
      EXPECT_GT(errF, 10 * errQ) << name(lin) << ": the test cannot tell fp16 fields from fp32 ones";
    }
  }
}

TEST(HalfVerdict, AcceptsOrdinaryFieldsAndRefusesOverflowAndSubnormalDetail) {
  std::vector<float> ok(1000);
  for (size_t i = 0; i < ok.size(); ++i) ok[i] = 0.01f + 10.0f * float(i) / 1000.0f;
  ok[3] = 1e-7f;  // a few tail values below half's normal range are fine (0.1%)
  EXPECT_TRUE(halfStorageVerdict(measureHalfStorage(ok)).ok);
  const HalfFieldStats st = measureHalfStorage(ok);
  EXPECT_LE(st.l1RelativeError(), 2.5e-4) << "normal-range rounding: at most 2^-12 on average";

  std::vector<float> big = ok;
  big[10] = 70000.0f;
  const HalfVerdict vb = halfStorageVerdict(measureHalfStorage(big));
  EXPECT_FALSE(vb.ok);
  EXPECT_NE(vb.reason.find("exceed 65504"), std::string::npos) << vb.reason;

  // 5% of the values in the subnormal range: they err by <= 3e-8 absolute, which a
  // render sees only through the optical depth; without a transmittance measurement
  // the field passes.
  std::vector<float> haze = ok;
  for (size_t i = 0; i < 50; ++i) haze[i] = 2e-6f + 1e-7f * float(i);
  const HalfFieldStats sh = measureHalfStorage(haze);
  EXPECT_EQ(sh.belowNormal, 50u);
  EXPECT_TRUE(halfStorageVerdict(sh).ok) << halfStorageVerdict(sh).reason;
  // ... but the transmittance test refuses when the optical depth of such values moves.
  HalfFieldStats thin = sh;
  thin.maxTransmittanceError = 2e-3;
  const HalfVerdict vt = halfStorageVerdict(thin);
  EXPECT_FALSE(vt.ok);
  EXPECT_NE(vt.reason.find("transmittance"), std::string::npos) << vt.reason;

  // A field that is small throughout (largest 2e-5): fewer than 3 digits even at its peak.
  std::vector<float> dim(ok.size());
  for (size_t i = 0; i < dim.size(); ++i) dim[i] = 2e-5f * float(i + 1) / float(dim.size());
  const HalfVerdict vd = halfStorageVerdict(measureHalfStorage(dim));
  EXPECT_FALSE(vd.ok);
  EXPECT_NE(vd.reason.find("fewer than 3 significant digits"), std::string::npos) << vd.reason;
}

}  // namespace
}  // namespace volstyle::test

namespace volstyle::test {
namespace {

// Where fp16 breaks: extinction of large dynamic range in a large world. A dense
// core (sigma_t 1e-2 per metre) inside a haze of 8.6e-8 per metre, in a box 240 km
// across with 10 km voxels: the haze's optical depth (~0.02 across) lives in half's
// subnormal range, where its value rounds by 31%, always the same way. The decision
// must see it before any device work, keep sigma_t at fp32 (saying so) and keep fp16
// for the rest; the error it prevented is measured by forcing fp16 anyway.
TEST_F(DeviceTest, LargeDynamicRangeExtinctionFallsBackToFp32) {
  const double h = 1e4;  // metres per voxel
  SparseGrid grid = SparseGrid::dense({-12, -12, -12}, {24, 24, 24}, glm::scale(glm::dmat4(1.0), glm::dvec3(h)));
  VoxelField sigma(grid, 1);
  const float haze = 1.45f * std::ldexp(1.0f, -24);  // between two subnormal halves: rounds to 2^-24
  for (uint32_t s = 0; s < grid.slotCount(); ++s) {
    const glm::dvec3 c = glm::dvec3(grid.voxelOfSlot(s)) - 11.5;
    sigma.at(s) = glm::length(c) < 5.0 ? 1e-2f : haze;
  }
  Medium m = Medium::withConstants(grid, sigma, {0.8f, 0.8f, 0.8f}, {1.0f, 1.0f, 1.0f});
  const EnvironmentMap env = EnvironmentMap::constant({0.0f, 0.0f, 0.0f});  // emission alone: pixel = sum T alpha Le
  const auto views = ringCameras({0, 0, 0}, 4.2e5, 25.0, 2, {0, 1, 0}, 40.0, 24, 20, 17.0);

  const StorageDecision d = decideStoragePrecision(m, Precision::Fp16, {.inscatterUpperBound = 0.0, .solves = false});
  ASSERT_EQ(d.storage.sigmaT, Precision::Fp32);
  EXPECT_EQ(d.storage.emission, Precision::Fp16);
  EXPECT_EQ(d.storage.albedo, Precision::Fp16);
  ASSERT_EQ(d.fallbacks.size(), 1u);
  EXPECT_NE(d.fallbacks[0].find("sigma_t"), std::string::npos) << d.fallbacks[0];
  EXPECT_NE(d.fallbacks[0].find("transmittance"), std::string::npos) << d.fallbacks[0];
  std::cout << "decision: " << d.fallbacks[0] << "\n";

  auto render = [&](const StoragePrecision& st) {
    MarchSettings ms{.stepsPerVoxel = 1.5};
    ms.storage = st;
    DeviceScene scene(context(), m, env, st);
    scene.computeInscatter({}, ms);
    RayOperator op(scene, views, ms);
    vk::DeviceBuffer px(context(), op.residualSize() * 4, "pixels");
    op.render(px);
    return toDouble(px.view<const float>());
  };
  const auto ref = render({});
  const auto forced = render(StoragePrecision::uniform(Precision::Fp16));
  const auto decided = render(d.storage);
  // Per-pixel relative error of the radiance (RGB of pixels the medium covers), and
  // the relative RMS over the image.
  auto errors = [&](const std::vector<double>& v) {
    std::vector<double> rel;
    for (size_t i = 0; i < ref.size(); ++i)
      if (i % 4 != 3 && ref[i] > 0.0) rel.push_back(std::abs(v[i] - ref[i]) / ref[i]);
    std::sort(rel.begin(), rel.end());
    return std::tuple{rel[rel.size() / 2], rel.back(), relativeRms(ref, v)};
  };
  const auto [forcedMedian, forcedMax, forcedRms] = errors(forced);
  const auto [decidedMedian, decidedMax, decidedRms] = errors(decided);
  std::cout << "per-pixel relative error vs fp32: forced fp16 median " << forcedMedian << " max " << forcedMax
            << " (image relative RMS " << forcedRms << "); after the fallback median " << decidedMedian << " max "
            << decidedMax << " (RMS " << decidedRms << ")\n";
  EXPECT_GT(forcedMax, 0.1) << "the scene must actually break fp16, or the test shows nothing";
  EXPECT_LE(decidedMax, 1e-4);
}

// A field in the wrong units (sigma_t of 1e6 per world unit: a scene in millimetres
// with a density scale meant for metres): half would clip it at 65504.
TEST(StorageDecision, ExtinctionBeyondHalfRangeKeepsFp32AndSaysWhy) {
  Medium m = proceduralCloud(16, 4.0, 3);
  for (float& v : m.sigmaT.values) v *= 3e5f;
  const StorageDecision d =
      decideStoragePrecision(m, Precision::Fp16, {.inscatterUpperBound = 2.0, .targetMax = 1.5, .unknowns = Linearisation::Extinction});
  EXPECT_EQ(d.storage.sigmaT, Precision::Fp32);
  EXPECT_EQ(d.storage.unknown, Precision::Fp32) << "extinction unknowns start from the same sigma_t";
  EXPECT_EQ(d.storage.lscat, Precision::Fp16);
  ASSERT_EQ(d.fallbacks.size(), 2u);
  EXPECT_NE(d.fallbacks[0].find("exceed 65504"), std::string::npos) << d.fallbacks[0];
  EXPECT_NE(d.fallbacks[1].find("they start as sigma_t"), std::string::npos) << d.fallbacks[1];
  // fp32 requested: nothing measured, nothing said.
  EXPECT_TRUE(decideStoragePrecision(m, Precision::Fp32, {}).fallbacks.empty());
  // Bright targets: the unknowns keep fp32.
  Medium ok = proceduralCloud(16, 4.0, 3);
  const StorageDecision bright = decideStoragePrecision(ok, Precision::Fp16, {.inscatterUpperBound = 2.0, .targetMax = 1e4});
  EXPECT_EQ(bright.storage.unknown, Precision::Fp32);
  EXPECT_EQ(bright.storage.sigmaT, Precision::Fp16);
}

}  // namespace
}  // namespace volstyle::test

#include "volume/vdb_io.hpp"

namespace volstyle::test {
namespace {

// The rule on the project's real volumes at density scale 1: what half storage
// would do to each sigma_t (printed), and the verdict.
TEST(StorageDecision, RealVolumes) {
  const std::pair<const char*, const char*> files[] = {{"gaffer_smoke.vdb", "density"},
                                                       {"usd_smoke_000003.vdb", "density"},
                                                       {"scivis_hydrogen_posdensity.vdb", "posdensity"},
                                                       {"usd_densityAndHeat.vdb", "density"}};
  for (const auto& [f, grid] : files) {
    const std::filesystem::path p = testData(f);
    if (p.empty()) GTEST_FAIL() << "tests/data/" << f << " is missing: the checkout is incomplete";
    const Medium m = readVdb(p, {.densityGrid = grid, .densityScale = 1.0});
    const HalfFieldStats s = measureExtinctionHalfStorage(m);
    const HalfVerdict v = halfStorageVerdict(s);
    std::cout << f << ": " << s.nonzero << " nonzero, max " << s.maxAbs << ", min " << s.minNonzeroAbs << ", "
              << 100.0 * double(s.belowNormal) / double(std::max<size_t>(1, s.nonzero)) << "% below 6.1e-5, L1 rel error "
              << s.l1RelativeError() << ", transmittance error " << s.maxTransmittanceError << ": "
              << (v.ok ? "fp16 ok" : v.reason) << "\n";
    EXPECT_TRUE(v.ok) << f << ": real volumes at their own scale keep fp16";
  }
}

}  // namespace
}  // namespace volstyle::test
