// Stylization on the device: recovery of known fields, optimality against a
// double-precision reference with an explicit W, inconsistent targets and
// weights, bounds, and what emission / albedo alone cannot do (paper §6).
#include "../engine/device_fixture.hpp"
#include "stylize_fixtures.hpp"

#include "operators/cpu_twin.hpp"
#include "operators/device_scene.hpp"
#include "operators/ray_operator.hpp"
#include "solve/bounded_lsq.hpp"
#include "solve/device_space.hpp"
#include "solve/host_space.hpp"
#include "stylize/scattering_passes.hpp"
#include "stylize/stylize.hpp"
#include "volume/generate.hpp"

#include <cmath>
#include <random>

namespace volstyle::test {
namespace {

std::vector<Camera> views(int count, int res, double elevation = 15.0) { return ringViews(count, res, elevation); }

// A smooth ground-truth colour field over the grid.
void paintField(VoxelField& f, const SparseGrid& g, glm::vec3 base, glm::vec3 amp, double freq) {
  for (uint32_t s = 0; s < g.slotCount(); ++s) {
    glm::dvec3 v(g.voxelOfSlot(s));
    for (int c = 0; c < 3; ++c)
      f.at(s, c) = float(base[c] + amp[c] * std::sin(freq * v.x + c) * std::cos(freq * 0.7 * v.y - c));
  }
}

StylizeSettings quickSettings(Linearisation lin) {
  StylizeSettings s;
  s.unknowns = lin;
  s.regularisation = {0.0, 0.0, 0.0};
  s.maxIterations = 20;
  s.tolerance = 1e-7;
  s.lightDirections = 32;
  s.march.stepsPerVoxel = 1.5;
  return s;
}

struct RecoveryCase {
  Linearisation lin;
};
class Recovery : public DeviceTest, public ::testing::WithParamInterface<RecoveryCase> {};

TEST_P(Recovery, ConsistentTargetsAreMatched) {
  const Linearisation lin = GetParam().lin;
  Medium start = proceduralCloud(20, 5.0, 5);
  Medium truth = start;
  EnvironmentMap env = skyMap();
  if (lin == Linearisation::Extinction) {
    // Constant medium radiance Qo: no albedo, constant emission; a background
    // brighter than Qo everywhere (the log needs L_bg > Qo).
    env = EnvironmentMap::constant(glm::vec3(1.0f, 0.9f, 0.8f));
    start.setConstantAlbedo(glm::vec3(0.0f));
    start.setConstantEmission(glm::vec3(0.4f));
    truth = start;
    for (uint32_t s = 0; s < truth.grid.slotCount(); ++s) truth.sigmaT.at(s) *= 1.6f;
  } else {
    if (lin != Linearisation::Albedo) paintField(truth.emission, truth.grid, {0.3f, 0.15f, 0.05f}, {0.2f, 0.1f, 0.05f}, 0.4);
    if (lin != Linearisation::Emission) paintField(truth.albedo, truth.grid, {0.6f, 0.5f, 0.4f}, {0.3f, 0.3f, 0.3f}, 0.3);
  }
  auto cams = views(4, 32);
  StylizeSettings s = quickSettings(lin);
  if (lin == Linearisation::Extinction) s.qo = glm::vec3(0.4f);
  auto imgs = renderViews(context(), truth, env, {}, cams, s.march, s.lightDirections, s.lightSeed);
  auto r = stylize(context(), start, env, {}, targetsFrom(imgs, cams), s);
  std::cout << name(lin) << ": relative RMS target-view residual " << r.initialTargetResidual << " -> "
            << r.finalTargetResidual << "; relative residual of the solved part " << r.initialRelativeResidual << " -> " << r.finalRelativeResidual
            << " in " << r.report.solution.iteration << " iterations (" << r.report.stopMessage << "), free unknowns "
            << r.freeUnknowns << "/" << r.totalUnknowns << "\n";
  for (const auto& w : r.warnings) std::cout << "  warning: " << w << "\n";
  EXPECT_LE(r.finalTargetResidual, 1e-3);
  EXPECT_LE(r.report.solution.iteration, 20);

  // Field error over well-observed voxels: those whose trilinear support holds
  // extinction in the truth (the others do not change any render).
  const VoxelField& got = lin == Linearisation::Albedo ? r.medium.albedo : r.medium.emission;
  const VoxelField& want = lin == Linearisation::Albedo ? truth.albedo : truth.emission;
  double num = 0, den = 0;
  for (uint32_t i = 0; i < truth.grid.slotCount(); ++i) {
    if (truth.sigmaT.at(i) < 2.0f) continue;
    if (lin == Linearisation::Extinction) {
      double d = r.medium.sigmaT.at(i) - truth.sigmaT.at(i);
      num += d * d;
      den += double(truth.sigmaT.at(i)) * truth.sigmaT.at(i);
    } else {
      for (int c = 0; c < 3; ++c) {
        double d = got.at(i, c) - want.at(i, c);
        num += d * d;
        den += double(want.at(i, c)) * want.at(i, c);
      }
    }
  }
  double fieldErr = std::sqrt(num / den);
  std::cout << "  field relative RMS error over well-observed voxels (sigma_t >= 2): " << fieldErr << "\n";
  // Four views cannot pin down a 3-D field voxel by voxel (the problem is
  // underdetermined): the bound says the solve moved toward the truth rather
  // than anywhere that happens to match the pixels.
  EXPECT_LT(fieldErr, 0.6);
}

INSTANTIATE_TEST_SUITE_P(Linearisations, Recovery,
                         ::testing::Values(RecoveryCase{Linearisation::Emission}, RecoveryCase{Linearisation::Albedo},
                                           RecoveryCase{Linearisation::Joint}, RecoveryCase{Linearisation::Extinction}),
                         [](const auto& i) {
                           std::string n = name(i.param.lin);
                           for (auto& c : n)
                             if (c == '+') c = '_';
                           return n;
                         });

// ----- Optimality certificate: device solve vs an explicit double-precision reference.

using SpMat = Eigen::SparseMatrix<double>;

SpMat explicitW(const CpuTwin& twin, Linearisation lin) {
  std::vector<Eigen::Triplet<double>> trip;
  std::vector<double> e(twin.residualSize(), 0.0);
  for (size_t k = 0; k < twin.residualSize(); ++k) {
    if (k % kPixelComponents == 3) continue;
    e[k] = 1.0;
    auto row = twin.applyWt(lin, e);
    for (size_t j = 0; j < row.size(); ++j)
      if (row[j] != 0.0) trip.emplace_back(int(k), int(j), row[j]);
    e[k] = 0.0;
  }
  SpMat W(int(twin.residualSize()), int(twin.unknownSize(lin)));
  W.setFromTriplets(trip.begin(), trip.end());
  return W;
}

// The graph Laplacian laplacian.comp applies: y_i = sum over stored 6-neighbours (x_i - x_j).
SpMat explicitLaplacian(const SparseGrid& g, int blocks) {
  std::vector<Eigen::Triplet<double>> trip;
  const size_t slots = g.slotCount();
  const glm::ivec3 nb[6] = {{1, 0, 0}, {-1, 0, 0}, {0, 1, 0}, {0, -1, 0}, {0, 0, 1}, {0, 0, -1}};
  for (int b = 0; b < blocks; ++b)
    for (uint32_t s = 0; s < slots; ++s)
      for (const auto& d : nb) {
        uint32_t n = g.slot(g.voxelOfSlot(s) + d);
        if (n == kInvalidSlot) continue;
        for (int c = 0; c < 3; ++c) {
          int i = int(b * slots * 3 + s * 3 + c), j = int(b * slots * 3 + n * 3 + c);
          trip.emplace_back(i, i, 1.0);
          trip.emplace_back(i, j, -1.0);
        }
      }
  SpMat L(int(slots * 3 * blocks), int(slots * 3 * blocks));
  L.setFromTriplets(trip.begin(), trip.end());
  return L;
}

// Data-relative weights mean the same at any exposure and view size: the
// same albedo problem with 8x the light and views of twice the resolution
// (data term 8^2 x 4 = 256x larger) solves to the same field; absolute
// weights, relatively 256x weaker there, do not.
TEST_F(DeviceTest, DataRelativeWeightsGiveTheSameSolveAtAnyExposureAndViewSize) {
  Medium start = proceduralCloud(16, 5.0, 5);
  Medium truth = start;
  paintField(truth.albedo, truth.grid, {0.6f, 0.5f, 0.4f}, {0.3f, 0.3f, 0.3f}, 0.3);
  auto solveAt = [&](float exposure, int res, StylizeSettings::RegularisationScale scale) {
    StylizeSettings s = quickSettings(Linearisation::Albedo);
    s.regularisation = {std::ldexp(1.0, -6), 0.0, std::ldexp(1.0, -9)};
    s.regularisationScale = scale;
    s.maxIterations = 40;
    const std::vector<DirectionalLight> sun{{glm::dvec3(0.3, 1.0, 0.2), glm::dvec3(2.0 * exposure)}};
    const EnvironmentMap env = EnvironmentMap::constant(glm::vec3(0.5f * exposure));
    auto cams = views(2, res);
    auto imgs = renderViews(context(), truth, env, sun, cams, s.march, s.lightDirections, s.lightSeed);
    auto r = stylize(context(), start, env, sun, targetsFrom(imgs, cams), s);
    return std::make_pair(r.medium.albedo.values, r.dataCurvature);
  };
  const auto [dataLow, curvatureLow] = solveAt(1.0f, 24, StylizeSettings::RegularisationScale::Data);
  const auto [dataHigh, curvatureHigh] = solveAt(8.0f, 48, StylizeSettings::RegularisationScale::Data);
  const auto [absLow, unusedLow] = solveAt(1.0f, 24, StylizeSettings::RegularisationScale::Absolute);
  const auto [absHigh, unusedHigh] = solveAt(8.0f, 48, StylizeSettings::RegularisationScale::Absolute);
  auto relDiff = [](const std::vector<float>& a, const std::vector<float>& b) {
    double num = 0, den = 0;
    for (size_t i = 0; i < a.size(); ++i) {
      num += double(a[i] - b[i]) * (a[i] - b[i]);
      den += double(a[i]) * a[i];
    }
    return std::sqrt(num / den);
  };
  const double dataShift = relDiff(dataLow, dataHigh), absShift = relDiff(absLow, absHigh);
  std::printf("  albedo change from 8x light and 2x view resolution: data-relative weights %.4f, absolute %.4f "
              "(data curvature %.3g -> %.3g, x%.0f)\n",
              dataShift, absShift, curvatureLow, curvatureHigh, curvatureHigh / curvatureLow);
  EXPECT_GT(curvatureHigh / curvatureLow, 100.0) << "the data term grew ~256x";
  EXPECT_LT(dataShift, 0.5 * absShift) << "data-relative weights must move the answer far less than absolute ones";
}

TEST_F(DeviceTest, BoundedSolveMatchesDoublePrecisionOptimum) {
  const Linearisation lin = Linearisation::Joint;
  Medium m = proceduralCloud(12, 6.0, 8);
  EnvironmentMap env = skyMap();
  MarchSettings march{.stepsPerVoxel = 1.5};
  auto cams = views(2, 24);
  DeviceScene scene(context(), m, env);
  scene.computeInscatter(sampleLightDirections(env, {}, 32, 1), march);
  RayOperator op(scene, cams, march);
  CpuTwin twin(m, env, cams, march);
  auto ls = scene.downloadInscatter();
  twin.setInscatter({ls.begin(), ls.end()});

  const size_t nUnk = op.unknownSize(lin), nRes = op.residualSize(), slots = m.grid.slotCount();
  // Targets that need albedo above 1 in places: the bounds bind.
  std::mt19937_64 rng(testSeed());
  std::cout << "seed " << testSeed() << "\n";
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::vector<float> obs(nRes, 0.0f), wts(nRes, 0.0f);
  for (size_t k = 0; k < nRes; ++k)
    if (k % 4 != 3) {
      obs[k] = float(0.6 * u(rng) + (k % 8 < 4 ? 0.8 : 0.0));
      wts[k] = float(0.5 + u(rng));
    }
  std::vector<float> lower(nUnk, 0.0f), upper(nUnk, 3.0e38f), start(nUnk, 0.0f), prior(nUnk), mask(nUnk, 0.0f);
  for (size_t i = slots * 3; i < nUnk; ++i) upper[i] = 1.0f;
  for (size_t i = 0; i < nUnk; ++i) {
    prior[i] = i < slots * 3 ? 0.0f : 0.8f;
    start[i] = prior[i];
  }
  // Free: the voxels the stylizer would solve for.
  auto matters = voxelsThatMatter(m, march.basis);
  for (uint32_t s = 0; s < slots; ++s)
    for (int b = 0; b < 2; ++b)
      for (int c = 0; c < 3; ++c) mask[b * slots * 3 + s * 3 + c] = matters[s] ? 1.0f : 0.0f;
  solve::Regularisation reg{0.01, 1e-4, 0.01};

  // Reference: the same problem with W built explicitly from the twin, solved in double.
  auto toVec = [](const std::vector<float>& v) { return Eigen::VectorXd(Eigen::Map<const Eigen::VectorXf>(v.data(), v.size()).cast<double>()); };
  Eigen::VectorXd lo = toVec(lower), hi = Eigen::VectorXd::Constant(nUnk, std::numeric_limits<double>::infinity());
  for (size_t i = slots * 3; i < nUnk; ++i) hi[i] = 1.0;
  solve::HostSpace host(explicitW(twin, lin), explicitLaplacian(m.grid, 2), lo, hi);
  Eigen::VectorXd ho = toVec(obs), hw = toVec(wts), hp = toVec(prior), hm = toVec(mask), ha = toVec(start);
  solve::LeastSquaresProblem<Eigen::VectorXd> hproblem{ho, hw, reg, &hp, &hm};
  solve::SolveSettings tight;
  tight.maxIterations = 3000;
  tight.projectedGradientRelativeTolerance = 1e-12;
  auto href = solve::solveBounded(host, hproblem, ha, tight);
  const double fStar = href.solution.objective.total();

  // Device, float.
  solve::DeviceSpace dev(op, lin, lower, upper);
  auto o = dev.residualFrom(obs), w = dev.residualFrom(wts), p = dev.unknownFrom(prior), mk = dev.unknownFrom(mask);
  auto a = dev.unknownFrom(start);
  solve::LeastSquaresProblem<solve::DeviceSpace::Vec> problem{o, w, reg, &p, &mk};
  solve::SolveSettings ss;
  ss.maxIterations = 300;
  ss.projectedGradientRelativeTolerance = 1e-5;
  ss.residualRefreshInterval = 8;  // as the stylizer runs it
  auto rep = solve::solveBounded(dev, problem, a, ss);
  auto sol = dev.download(a);

  // Certificate, evaluated in double on the explicit problem.
  Eigen::VectorXd da = toVec(sol);
  double fDev = solve::evaluateObjective(host, hproblem, da).total();
  // ‖P g‖ of the explicit problem at a: g on free variables not held by a bound.
  auto projectedGradient = [&](const Eigen::VectorXd& a) {
    Eigen::VectorXd r = host.residualFromUnknown() * a - ho;
    Eigen::VectorXd g = host.residualFromUnknown().transpose() * (hw.cwiseProduct(r)) +
                        reg.laplacian * (host.laplacian() * (host.laplacian() * a)) + reg.magnitude * a +
                        reg.prior * (a - hp);
    Eigen::VectorXd isFree;
    host.freeVariables(a, g, isFree);
    return g.cwiseProduct(isFree).cwiseProduct(hm).norm();
  };
  double pg = projectedGradient(da), pg0 = projectedGradient(toVec(start));
  size_t atBound = 0;
  for (Eigen::Index i = 0; i < da.size(); ++i) atBound += hm[i] > 0 && (da[i] <= lo[i] || da[i] >= hi[i]);
  std::cout << "reference f* = " << fStar << " (" << href.solution.iteration << " its, " << href.stopMessage
            << "); device f = " << fDev << " (" << rep.solution.iteration << " its, " << rep.stopMessage
            << "); relative gap " << (fDev - fStar) / fStar << "; projected gradient " << pg << " / initial " << pg0
            << " = " << pg / pg0 << "; " << atBound << " free unknowns at a bound\n";
  EXPECT_GT(atBound, 0u) << "the bounds must bind in this test";
  EXPECT_LE(std::abs(fDev - fStar) / fStar, 1e-3);
  EXPECT_LE(pg / pg0, 1e-4);
  for (size_t i = 0; i < sol.size(); ++i) {
    ASSERT_GE(sol[i], lower[i]);
    ASSERT_LE(sol[i], upper[i]);
  }
}

// ----- Inconsistent targets, weights, bounds and §6.

struct Scene2 {
  Medium m = proceduralCloud(16, 5.0, 9);
  EnvironmentMap env = skyMap();
  std::vector<Camera> cams = views(2, 28, 10.0);
};

double viewResidual(const ImageRGBA& a, const ImageRGBA& b) {
  double s = 0;
  for (size_t i = 0; i < a.rgba.size(); ++i)
    if (i % 4 != 3) s += (a.rgba[i] - b.rgba[i]) * (a.rgba[i] - b.rgba[i]);
  return std::sqrt(s);
}

TEST_F(DeviceTest, InconsistentTargetsGiveTheWeightedCompromise) {
  // Two paintings of the SAME view that disagree (one warmer, one cooler): no
  // volume matches both, and the least-squares answer renders the weighted
  // mean (w0 t0 + w1 t1) / (w0 + w1), so the residuals split as e0 / e1 = w1 / w0.
  Scene2 sc;
  StylizeSettings s = quickSettings(Linearisation::Joint);
  s.regularisation = {0.0, 0.0, 1e-4};
  s.maxIterations = 40;
  std::vector<Camera> cams = {sc.cams[0], sc.cams[0]};
  auto base = renderViews(context(), sc.m, sc.env, {}, {sc.cams[0]}, s.march, s.lightDirections);
  auto tint = [](ImageRGBA img, glm::vec3 f) {
    for (size_t i = 0; i < img.rgba.size(); i += 4)
      for (int c = 0; c < 3; ++c) img.rgba[i + c] *= 1.0f + (f[c] - 1.0f) * img.rgba[i + 3];  // only where the cloud is
    return img;
  };
  std::vector<ImageRGBA> painted = {tint(base[0], {1.25f, 0.9f, 0.85f}), tint(base[0], {0.85f, 0.9f, 1.25f})};
  double ratio[2];
  for (int run = 0; run < 2; ++run) {
    auto targets = targetsFrom(painted, cams);
    const float w0 = run == 0 ? 1.0f : 4.0f;
    targets[0].weight.assign(cams[0].pixelCount(), w0);
    auto r = stylize(context(), sc.m, sc.env, {}, targets, s);
    auto out = renderViews(context(), r.medium, sc.env, {}, {cams[0]}, s.march, s.lightDirections);
    double e0 = viewResidual(out[0], painted[0]), e1 = viewResidual(out[0], painted[1]);
    ratio[run] = e0 / e1;
    std::cout << "weight " << w0 << ": residual to painting 0 " << e0 << ", to painting 1 " << e1 << ", ratio " << ratio[run]
              << " (least squares predicts " << 1.0 / w0 << "), objective " << r.report.solution.objective.total()
              << " (start " << r.report.log.front().objective.total() << ")\n";
    EXPECT_TRUE(std::isfinite(e0) && std::isfinite(e1));
    EXPECT_LT(r.report.solution.objective.total(), r.report.log.front().objective.total());
    for (uint32_t i = 0; i < r.medium.grid.slotCount(); ++i)
      for (int c = 0; c < 3; ++c) {
        ASSERT_GE(r.medium.albedo.at(i, c), 0.0f);
        ASSERT_LE(r.medium.albedo.at(i, c), 1.0f);
        ASSERT_GE(r.medium.emission.at(i, c), 0.0f);
      }
  }
  EXPECT_NEAR(ratio[0], 1.0, 0.15) << "equal weights: the compromise sits halfway";
  EXPECT_NEAR(ratio[1], 0.25, 0.1) << "weight 4 on painting 0: residuals split 1 : 4";
}

// A TD paints one view much brighter and leaves the other as it was: the
// emission that brightens the first shows in the second too, which gets worse
// than before; the result says which view and by how much.
TEST_F(DeviceTest, AnUnpaintedViewMadeWorseByTheOthersIsWarnedAbout) {
  Scene2 sc;
  StylizeSettings s = quickSettings(Linearisation::Emission);
  s.maxIterations = 30;
  auto base = renderViews(context(), sc.m, sc.env, {}, sc.cams, s.march, s.lightDirections);
  std::vector<ImageRGBA> painted = base;
  for (size_t i = 0; i < painted[0].rgba.size(); i += 4)
    for (int c = 0; c < 3; ++c) painted[0].rgba[i + c] += 0.6f * painted[0].rgba[i + 3];  // brighter where the cloud is
  auto r = stylize(context(), sc.m, sc.env, {}, targetsFrom(painted, sc.cams), s);
  ASSERT_EQ(r.finalViewResiduals.size(), 2u);
  std::printf("  painted view %.4f -> %.4f, unpainted view %.4f -> %.4f\n", r.initialViewResiduals[0],
              r.finalViewResiduals[0], r.initialViewResiduals[1], r.finalViewResiduals[1]);
  EXPECT_LT(r.finalViewResiduals[0], r.initialViewResiduals[0]);
  EXPECT_GT(r.finalViewResiduals[1], r.initialViewResiduals[1] + 0.005);
  bool warned = false;
  for (const auto& w : r.warnings) warned = warned || w.find("view 'view1' matches its target worse") != std::string::npos;
  EXPECT_TRUE(warned) << ::testing::PrintToString(r.warnings);
  for (const auto& w : r.warnings) EXPECT_EQ(w.find("view 'view0' matches its target worse"), std::string::npos) << w;
}

// Paint no solve can reach, by cause: (1) an albedo-only solve asked for more
// light than albedo 1 scatters; (2) a bright stripe painted over empty space
// beside the volume. The reach report accounts for most of the final
// residual and names the cause with what would reach it.
TEST_F(DeviceTest, UnreachablePaintIsExplainedByCause) {
  Scene2 sc;
  {
    StylizeSettings s = quickSettings(Linearisation::Albedo);
    auto base = renderViews(context(), sc.m, sc.env, {}, sc.cams, s.march, s.lightDirections);
    for (auto& img : base)
      for (size_t i = 0; i < img.rgba.size(); i += 4)
        for (int c = 0; c < 3; ++c) img.rgba[i + c] += 2.0f * img.rgba[i + 3];  // far brighter where the cloud is
    auto r = stylize(context(), sc.m, sc.env, {}, targetsFrom(base, sc.cams), s);
    ASSERT_TRUE(r.reach.measured);
    const double share = r.reach.share(r.reach.brighterThanAlbedoOne);
    std::printf("  albedo > 1 needed: %.1f%% of the final squared residual explained (%zu channels)\n", 100 * share,
                r.reach.albedoChannels);
    EXPECT_GE(share, 0.8);
    bool named = false;
    for (const auto& w : r.warnings) named = named || w.find("brighter than albedo 1") != std::string::npos;
    EXPECT_TRUE(named) << ::testing::PrintToString(r.warnings);
  }
  {
    StylizeSettings s = quickSettings(Linearisation::Emission);
    auto base = renderViews(context(), sc.m, sc.env, {}, sc.cams, s.march, s.lightDirections);
    // A bright stripe over the top rows of view 0, where no ray crosses the cloud.
    ImageRGBA& img = base[0];
    size_t painted = 0;
    for (int y = 0; y < img.height; ++y)
      for (int x = 0; x < img.width; ++x) {
        float* px = &img.rgba[(size_t(y) * img.width + x) * 4];
        if (px[3] > 0.0f) continue;  // only where the view sees no cloud at all
        if (y < 4) {
          px[0] += 1.0f, px[1] += 1.0f, px[2] += 1.0f;
          ++painted;
        }
      }
    ASSERT_GT(painted, 20u);
    auto r = stylize(context(), sc.m, sc.env, {}, targetsFrom(base, sc.cams), s);
    const double share = r.reach.share(r.reach.brighterWithoutDensity);
    std::printf("  paint over empty space: %.1f%% of the final squared residual explained (%zu channels)\n",
                100 * share, r.reach.emptyChannels);
    EXPECT_GE(share, 0.8);
    bool named = false;
    for (const auto& w : r.warnings) named = named || w.find("paint over empty space") != std::string::npos;
    EXPECT_TRUE(named) << ::testing::PrintToString(r.warnings);
  }
}

// The extra cameras (a job's novel views) rendered in the solve's own scene
// are the renders a fresh scene of the result gives: same in-scatter (it
// depends on extinction only; an extinction result recomputes it), same fields.
TEST_F(DeviceTest, ExtraCamerasRenderTheResultAsAFreshSceneWould) {
  Scene2 sc;
  const std::vector<Camera> extra = views(3, 20, 35.0);
  for (Linearisation lin : {Linearisation::Joint, Linearisation::Extinction}) {
    StylizeSettings s = quickSettings(lin);
    s.maxIterations = 3;
    s.alsoRender = extra;
    Medium start = sc.m;
    EnvironmentMap env = sc.env;
    if (lin == Linearisation::Extinction) {
      env = EnvironmentMap::constant(glm::vec3(1.0f, 0.9f, 0.8f));
      start.setConstantAlbedo(glm::vec3(0.0f));
      start.setConstantEmission(glm::vec3(0.4f));
      s.qo = glm::vec3(0.4f);
    }
    auto imgs = renderViews(context(), start, env, {}, sc.cams, s.march, s.lightDirections);
    for (auto& img : imgs)
      for (size_t i = 0; i < img.rgba.size(); i += 4) img.rgba[i] *= 1.2f;
    auto r = stylize(context(), start, env, {}, targetsFrom(imgs, sc.cams), s);
    ASSERT_EQ(r.alsoRendered.size(), extra.size());
    auto fresh = renderViews(context(), r.medium, env, {}, extra, s.march, s.lightDirections, s.lightSeed);
    for (size_t v = 0; v < extra.size(); ++v) {
      double d = 0.0, n = 0.0;
      for (size_t i = 0; i < fresh[v].rgba.size(); ++i) {
        d = std::max(d, double(std::abs(fresh[v].rgba[i] - r.alsoRendered[v].rgba[i])));
        n = std::max(n, double(std::abs(fresh[v].rgba[i])));
      }
      EXPECT_LE(d, 1e-6 * n) << "view " << v << (lin == Linearisation::Joint ? " joint" : " extinction");
    }
  }
}

// A forward-scattering cloud (g = 0.7, lit by a low sun the ring's views look
// toward and away from): targets rendered from a known albedo are matched by
// the albedo solve with the scene's own phase, and not by one that assumes the
// isotropic phase; the extra cameras of the anisotropic solve render as a fresh
// scene would (their in-scatter fields are computed with the views').
TEST_F(DeviceTest, ForwardScatteringPaintIsMatchedOnlyWithItsPhase) {
  Medium truth = proceduralCloud(20, 5.0, 5);
  truth.anisotropy = 0.7;
  paintField(truth.albedo, truth.grid, {0.6f, 0.5f, 0.4f}, {0.3f, 0.3f, 0.3f}, 0.3);
  const EnvironmentMap env = EnvironmentMap::constant(glm::vec3(0.05f, 0.06f, 0.08f));
  const std::vector<DirectionalLight> sun = {{glm::normalize(glm::dvec3(1.0, 0.3, 0.0)), {4.0, 3.8, 3.5}}};
  const auto cams = views(4, 32);
  StylizeSettings s = quickSettings(Linearisation::Albedo);
  s.maxIterations = 60;  // a sunlit cloud converges more slowly than the sky-lit Recovery cases
  s.alsoRender = views(2, 20, 35.0);
  const auto imgs = renderViews(context(), truth, env, sun, cams, s.march, s.lightDirections, s.lightSeed);
  Medium start = truth;
  start.setConstantAlbedo(glm::vec3(0.8f));
  const auto withPhase = stylize(context(), start, env, sun, targetsFrom(imgs, cams), s);
  Medium isotropic = start;
  isotropic.anisotropy = 0.0;
  s.alsoRender.clear();
  const auto withoutPhase = stylize(context(), isotropic, env, sun, targetsFrom(imgs, cams), s);
  std::printf("  g = 0.7 paint: albedo solve with g = 0.7 residual %.3g -> %.3g (%d iterations); assuming isotropic "
              "%.3g -> %.3g (%d iterations)\n",
              withPhase.initialTargetResidual, withPhase.finalTargetResidual, withPhase.report.solution.iteration,
              withoutPhase.initialTargetResidual, withoutPhase.finalTargetResidual,
              withoutPhase.report.solution.iteration);
  EXPECT_LE(withPhase.finalTargetResidual, 1e-3);
  EXPECT_GT(withoutPhase.finalTargetResidual, 10 * withPhase.finalTargetResidual);
  const std::vector<Camera> extra = views(2, 20, 35.0);
  ASSERT_EQ(withPhase.alsoRendered.size(), extra.size());
  const auto fresh = renderViews(context(), withPhase.medium, env, sun, extra, s.march, s.lightDirections, s.lightSeed);
  for (size_t v = 0; v < extra.size(); ++v)
    for (size_t i = 0; i < fresh[v].rgba.size(); ++i)
      ASSERT_NEAR(fresh[v].rgba[i], withPhase.alsoRendered[v].rgba[i], 1e-6 + 1e-6 * std::abs(fresh[v].rgba[i]));
}

// Multiple scattering: targets rendered with every order from a known albedo.
// The solve with the orders reaches them, pass by pass (each pass's answer
// rendered with its own orders at least 2x closer than the last: the damped
// step of scattering_passes.cpp), single scattering cannot.
TEST_F(DeviceTest, MultiplyScatteredPaintIsMatchedWithTheOrdersOfScattering) {
  Medium truth = proceduralCloud(20, 5.0, 5);
  paintField(truth.albedo, truth.grid, {0.75f, 0.7f, 0.65f}, {0.2f, 0.2f, 0.2f}, 0.3);
  const EnvironmentMap env = EnvironmentMap::constant(glm::vec3(0.3f, 0.4f, 0.6f));
  const std::vector<DirectionalLight> sun = {{glm::normalize(glm::dvec3(0.4, 1.0, 0.3)), {4.0, 3.8, 3.5}}};
  const auto cams = views(4, 32);
  StylizeSettings s = quickSettings(Linearisation::Albedo);
  s.maxIterations = 40;
  ScatteringOrderSettings orders;
  orders.directions = 16;
  orders.tolerance = 1e-3;
  const auto imgs = renderViews(context(), truth, env, sun, cams, s.march, s.lightDirections, s.lightSeed, orders);
  Medium start = truth;
  start.setConstantAlbedo(glm::vec3(0.85f));
  const auto single = stylize(context(), start, env, sun, targetsFrom(imgs, cams), s);
  s.multipleScattering = orders;
  s.scatteringPasses.maxPasses = 4;
  int reported = 0;
  s.onScatteringPass = [&](const ScatteringPass&) { ++reported; };
  const auto multiple = stylize(context(), start, env, sun, targetsFrom(imgs, cams), s);
  const std::vector<ScatteringPass>& passes = multiple.scatteringPasses;
  EXPECT_EQ(reported, int(passes.size()));
  std::printf("  multiply scattered paint: single-scattering solve %.3g -> %.3g; with the orders %.3g -> %.3g\n",
              single.initialTargetResidual, single.finalTargetResidual, multiple.initialTargetResidual,
              multiple.finalTargetResidual);
  for (size_t p = 0; p < passes.size(); ++p)
    std::printf("    pass %zu: held %.4g, own %.4g (%d iterations)\n", p + 1, passes[p].heldResidual,
                passes[p].ownResidual, passes[p].iterations);
  ASSERT_TRUE(multiple.scattering.has_value());
  EXPECT_GT(multiple.scattering->multipleShare, 0.2);
  EXPECT_DOUBLE_EQ(multiple.finalTargetResidual, passes.back().ownResidual);  // what is reported: the answer's own
  for (size_t p = 1; p < passes.size(); ++p) EXPECT_LT(passes[p].ownResidual, 0.5 * passes[p - 1].ownResidual);
  EXPECT_LE(multiple.finalTargetResidual, 2e-3);
  EXPECT_GT(single.finalTargetResidual, 10 * multiple.finalTargetResidual);
}

// Why the residual is not zero (residual_causes.hpp): each cause planted on
// its own in a scene where the others are absent, and the measurement must
// give it most of the residual. A share that went to the wrong cause (or a
// stage that explained nothing) fails the case.
double causeShare(const StylizeResult& r, ResidualCause cause) {
  const ResidualCauses& c = r.causes;
  switch (cause) {
    case ResidualCause::MoreIterations: return c.share(c.moreIterations);
    case ResidualCause::Regularisation: return c.share(c.regularisation);
    case ResidualCause::ConflictingViews: return c.share(c.conflictingViews);
    case ResidualCause::BeyondReach: return c.share(c.beyondReach);
    case ResidualCause::FinerThanGrid: return c.share(c.finerThanGrid);
    case ResidualCause::None: break;
  }
  return 0.0;
}

void expectCause(const StylizeResult& r, ResidualCause cause, double atLeast, const std::string& warning) {
  ASSERT_TRUE(r.causes.measured);
  const ResidualCauses& c = r.causes;
  std::printf("  planted %-18s: more iterations %.3f, regularisation %.3f, conflict %.3f, beyond reach %.3f, finer "
              "%.3f (%d steps)\n",
              std::string(name(cause)).c_str(), c.share(c.moreIterations), c.share(c.regularisation),
              c.share(c.conflictingViews), c.share(c.beyondReach), c.share(c.finerThanGrid), c.stepsTaken);
  EXPECT_GE(causeShare(r, cause), atLeast);
  bool warned = false;
  for (const auto& w : r.warnings) warned = warned || w.find(warning) != std::string::npos;
  EXPECT_TRUE(warned) << ::testing::PrintToString(r.warnings);
  // The per-pixel map names the same cause for most of the residual's pixels.
  size_t named = 0, withCause = 0;
  for (const auto& view : c.pixelCause)
    for (ResidualCause p : view) {
      withCause += p != ResidualCause::None;
      named += p == cause;
    }
  EXPECT_GT(withCause, 0u);
  EXPECT_GE(double(named), 0.5 * double(withCause)) << named << " of " << withCause << " pixels";
}

TEST_F(DeviceTest, ResidualCausesAreFoundWhereTheyArePlanted) {
  Scene2 sc;
  auto brighter = [&](const StylizeSettings& s, float by) {
    auto imgs = renderViews(context(), sc.m, sc.env, {}, sc.cams, s.march, s.lightDirections);
    for (auto& img : imgs)
      for (size_t i = 0; i < img.rgba.size(); i += 4)
        for (int c = 0; c < 3; ++c) img.rgba[i + c] *= 1.0f + by * img.rgba[i + 3];  // only where the cloud is
    return imgs;
  };
  {  // Stopped after 1 step of a reachable painting: more iterations.
    StylizeSettings s = quickSettings(Linearisation::Emission);
    s.explainResidual = StylizeSettings::ExplainResidual::Always;  // 0.6 % left: Auto counts it reached
    s.maxIterations = 1;
    auto r = stylize(context(), sc.m, sc.env, {}, targetsFrom(brighter(s, 0.8f), sc.cams), s);
    expectCause(r, ResidualCause::MoreIterations, 0.6, "goes with more iterations");
  }
  {  // A heavy prior toward the start: the regularisation holds the change back.
    StylizeSettings s = quickSettings(Linearisation::Emission);
    s.explainResidual = StylizeSettings::ExplainResidual::Always;
    s.regularisationScale = StylizeSettings::RegularisationScale::Data;
    s.regularisation = {0.0, 0.0, 4.0};
    s.maxIterations = 40;
    auto r = stylize(context(), sc.m, sc.env, {}, targetsFrom(brighter(s, 0.8f), sc.cams), s);
    expectCause(r, ResidualCause::Regularisation, 0.6, "what the regularisation holds back");
  }
  {  // One camera painted twice, warmer and cooler: each alone is reachable, together they conflict.
    StylizeSettings s = quickSettings(Linearisation::Joint);
    s.explainResidual = StylizeSettings::ExplainResidual::Auto;  // not reached: measured without being asked
    s.maxIterations = 40;
    std::vector<Camera> cams = {sc.cams[0], sc.cams[0]};
    auto base = renderViews(context(), sc.m, sc.env, {}, {sc.cams[0]}, s.march, s.lightDirections);
    auto tint = [](ImageRGBA img, glm::vec3 f) {
      for (size_t i = 0; i < img.rgba.size(); i += 4)
        for (int c = 0; c < 3; ++c) img.rgba[i + c] *= 1.0f + (f[c] - 1.0f) * img.rgba[i + 3];
      return img;
    };
    auto r = stylize(context(), sc.m, sc.env, {},
                     targetsFrom({tint(base[0], {1.3f, 1.1f, 0.9f}), tint(base[0], {0.9f, 1.1f, 1.3f})}, cams), s);
    expectCause(r, ResidualCause::ConflictingViews, 0.6, "asking the same voxels for different changes");
  }
  {  // One view, a pixel checkerboard over a grid whose voxels cover several pixels: finer than the grid.
    Medium coarse = proceduralCloud(8, 5.0, 9);
    std::vector<Camera> cams = {views(1, 48, 10.0)[0]};
    StylizeSettings s = quickSettings(Linearisation::Emission);
    s.explainResidual = StylizeSettings::ExplainResidual::Always;
    s.maxIterations = 40;
    auto imgs = renderViews(context(), coarse, sc.env, {}, cams, s.march, s.lightDirections);
    for (int y = 0; y < imgs[0].height; ++y)
      for (int x = 0; x < imgs[0].width; ++x) {
        float* px = &imgs[0].rgba[(size_t(y) * imgs[0].width + x) * 4];
        for (int c = 0; c < 3; ++c) px[c] += ((x + y) % 2 ? 0.3f : 0.0f) * px[3];  // brighter only: emission reaches it
      }
    auto r = stylize(context(), coarse, sc.env, {}, targetsFrom(imgs, cams), s);
    expectCause(r, ResidualCause::FinerThanGrid, 0.6, "changes faster from pixel to pixel");
  }
  {  // An albedo-only solve asked for more light than albedo 1 scatters: beyond reach.
    StylizeSettings s = quickSettings(Linearisation::Albedo);
    s.explainResidual = StylizeSettings::ExplainResidual::Always;
    auto r = stylize(context(), sc.m, sc.env, {}, targetsFrom(brighter(s, 3.0f), sc.cams), s);
    expectCause(r, ResidualCause::BeyondReach, 0.6, "brighter than albedo 1");
  }
  {  // A TD's fire job: a bright stripe over empty space in one view, the background darkened in the other.
    StylizeSettings s = quickSettings(Linearisation::Emission);
    s.explainResidual = StylizeSettings::ExplainResidual::Auto;
    s.regularisationScale = StylizeSettings::RegularisationScale::Data;
    s.regularisation = {0.015625, 0.0, 0.0};  // the jobs' default
    s.maxIterations = 40;
    auto imgs = renderViews(context(), sc.m, sc.env, {}, sc.cams, s.march, s.lightDirections);
    for (int y = 0; y < imgs[0].height; ++y)
      for (int x = 0; x < imgs[0].width; ++x) {
        float* a = &imgs[0].rgba[(size_t(y) * imgs[0].width + x) * 4];
        float* b = &imgs[1].rgba[(size_t(y) * imgs[1].width + x) * 4];
        if (y < 4 && a[3] == 0.0f) a[0] += 1.0f, a[1] += 0.6f, a[2] += 0.2f;  // stripe where no ray meets the cloud
        for (int c = 0; c < 3; ++c) b[c] *= 1.0f - 0.5f * (1.0f - b[3]);      // background darkened by half
      }
    auto r = stylize(context(), sc.m, sc.env, {}, targetsFrom(imgs, sc.cams), s);
    expectCause(r, ResidualCause::BeyondReach, 0.8, "paint over empty space");
    bool darker = false;
    for (const auto& w : r.warnings) darker = darker || w.find("painted darker than any emission") != std::string::npos;
    EXPECT_TRUE(darker) << ::testing::PrintToString(r.warnings);
  }
  {  // Reached: consistent targets, converged, nothing measured under Auto.
    StylizeSettings s = quickSettings(Linearisation::Emission);
    s.explainResidual = StylizeSettings::ExplainResidual::Auto;
    s.maxIterations = 60;
    auto imgs = renderViews(context(), sc.m, sc.env, {}, sc.cams, s.march, s.lightDirections);
    auto r = stylize(context(), sc.m, sc.env, {}, targetsFrom(imgs, sc.cams), s);
    EXPECT_FALSE(r.causes.measured) << "target residual " << r.finalTargetResidual;
  }
}

// The model's own error as a stop (StylizeSettings::modelError): targets
// rendered from the true albedo by another job's settings (finer steps, other
// light directions) differ from this job's model of them by its error. From
// the truth, a solve without the stop moves the albedo to fit that error; with
// it the volume stays exactly as it was and the result says the targets
// already matched. From another start, the solve stops once the residual is
// at the model's error, in fewer iterations.
TEST_F(DeviceTest, SolveStopsAtTheModelsOwnError) {
  Scene2 sc;
  Medium truth = sc.m;
  paintField(truth.albedo, truth.grid, {0.7f, 0.6f, 0.5f}, {0.2f, 0.2f, 0.2f}, 0.3);
  StylizeSettings s = quickSettings(Linearisation::Albedo);
  s.maxIterations = 40;
  MarchSettings other = s.march;
  other.stepsPerVoxel = 4.0;
  auto imgs = renderViews(context(), truth, sc.env, {}, sc.cams, other, 512, s.lightSeed + 17);
  const auto targets = targetsFrom(imgs, sc.cams);
  auto albedoError = [&](const Medium& m) {
    double num = 0, den = 0;
    for (size_t i = 0; i < m.albedo.values.size(); ++i) {
      num += std::pow(double(m.albedo.values[i]) - truth.albedo.values[i], 2);
      den += std::pow(double(truth.albedo.values[i]), 2);
    }
    return std::sqrt(num / den);
  };
  const double modelError = 0.02;  // of the whole render
  StylizeSettings unstopped = s;
  auto fitted = stylize(context(), truth, sc.env, {}, targets, unstopped);
  s.modelError = modelError;
  auto kept = stylize(context(), truth, sc.env, {}, targets, s);
  std::printf("  from the truth: relative residual %.4f (model error %.3g of the render, %.4f of the painted part); "
              "albedo error without the stop %.4f (%d iterations), with it %.4f (%d iterations)\n",
              kept.initialRelativeResidual, modelError, kept.modelErrorRelative, albedoError(fitted.medium),
              fitted.report.solution.iteration,
              albedoError(kept.medium), kept.report.solution.iteration);
  ASSERT_GT(kept.initialRelativeResidual, 1e-3) << "the two settings must differ measurably";
  ASSERT_LT(kept.initialRelativeResidual, kept.modelErrorRelative) << "and by less than the model error given";
  EXPECT_GT(albedoError(fitted.medium), 1e-3) << "without the stop the solve fits the model's error";
  EXPECT_TRUE(kept.matchedWithinModelError);
  EXPECT_EQ(kept.report.solution.iteration, 0);
  EXPECT_EQ(kept.medium.albedo.values, truth.albedo.values);
  EXPECT_NE(kept.report.stopMessage.find("model's own error"), std::string::npos) << kept.report.stopMessage;

  Medium start = sc.m;
  start.setConstantAlbedo(glm::vec3(0.3f));
  auto full = stylize(context(), start, sc.env, {}, targets, unstopped);
  auto stopped = stylize(context(), start, sc.env, {}, targets, s);
  std::printf("  from albedo 0.3: without the stop %d iterations to relative residual %.4f (albedo error %.4f); "
              "with it %d iterations to %.4f (albedo error %.4f; stop at %.4f)\n",
              full.report.solution.iteration, full.finalRelativeResidual, albedoError(full.medium),
              stopped.report.solution.iteration, stopped.finalRelativeResidual, albedoError(stopped.medium),
              stopped.modelErrorRelative);
  EXPECT_TRUE(stopped.stoppedAtModelError);
  EXPECT_FALSE(stopped.matchedWithinModelError);
  EXPECT_LE(stopped.report.solution.residualNorm, stopped.modelErrorLevel * (1 + 1e-6));
  EXPECT_GT(stopped.report.solution.iteration, 0);
  EXPECT_LT(stopped.report.solution.iteration, full.report.solution.iteration);
}

TEST_F(DeviceTest, BoundedSolverBeatsClampedCgWhenTargetsNeedOutOfBoundValues) {
  Scene2 sc;
  StylizeSettings s = quickSettings(Linearisation::Albedo);
  auto base = renderViews(context(), sc.m, sc.env, {}, sc.cams, s.march, s.lightDirections);
  // Much brighter than albedo 1 allows in the upper half, much darker (negative emission) nowhere reachable.
  for (auto& img : base)
    for (int y = 0; y < img.height / 2; ++y)
      for (int x = 0; x < img.width; ++x)
        for (int c = 0; c < 3; ++c) img.rgba[(size_t(y) * img.width + x) * 4 + c] *= 1.8f;
  auto targets = targetsFrom(base, sc.cams);
  double f[3];
  for (SolveMethod m : {SolveMethod::Bounded, SolveMethod::Cgls, SolveMethod::CglsClamp}) {
    s.method = m;
    auto r = stylize(context(), sc.m, sc.env, {}, targets, s);
    // Objective of the returned (feasible) field, re-evaluated by a 0-iteration solve.
    StylizeSettings eval = s;
    eval.maxIterations = 0;
    auto e = stylize(context(), r.medium, sc.env, {}, targets, eval);
    f[int(m)] = e.report.solution.objective.total();
    std::cout << name(m) << ": objective of the feasible result " << f[int(m)] << "\n";
    for (float v : r.medium.albedo.values) {
      ASSERT_GE(v, 0.0f);
      ASSERT_LE(v, 1.0f);
    }
  }
  EXPECT_LT(f[0], f[1]);
  EXPECT_LT(f[0], f[2]);
}

TEST_F(DeviceTest, EmissionOnlyLightensAlbedoOnlyDarkens) {
  // Albedo 0.5 everywhere, emission 0. The painting scales the cloud's own light
  // by 0.4 on the left (needs albedo 0.2: only albedo can darken) and by 2.5 on
  // the right (needs albedo 1.25 > 1: only emission can add that much).
  Scene2 sc;
  sc.cams.resize(1);  // one view, so the two halves never ask the same voxel for opposite things
  sc.m.setConstantAlbedo(glm::vec3(0.5f));
  StylizeSettings s = quickSettings(Linearisation::Joint);
  s.maxIterations = 30;
  auto base = renderViews(context(), sc.m, sc.env, {}, sc.cams, s.march, s.lightDirections);
  Medium empty = sc.m;
  empty.setConstantAlbedo(glm::vec3(0.0f));
  auto background = renderViews(context(), empty, sc.env, {}, sc.cams, s.march, s.lightDirections);  // T * L_bg
  for (size_t v = 0; v < base.size(); ++v) {
    auto& img = base[v];
    for (int y = 0; y < img.height; ++y)
      for (int x = 0; x < img.width; ++x) {
        size_t p = (size_t(y) * img.width + x) * 4;
        for (int c = 0; c < 3; ++c) {
          float bg = background[v].rgba[p + c], own = img.rgba[p + c] - bg;
          img.rgba[p + c] = bg + own * (x < img.width / 2 ? 0.4f : 2.5f);
        }
      }
  }
  auto targets = targetsFrom(base, sc.cams);
  double res[3];
  int i = 0;
  for (Linearisation lin : {Linearisation::Emission, Linearisation::Albedo, Linearisation::Joint}) {
    s.unknowns = lin;
    auto r = stylize(context(), sc.m, sc.env, {}, targets, s);
    res[i++] = r.finalTargetResidual;
    std::cout << name(lin) << ": relative target-view residual " << r.initialTargetResidual << " -> "
              << r.finalTargetResidual << "\n";
  }
  EXPECT_GT(res[0], 3 * res[2]) << "emission cannot darken";
  EXPECT_GT(res[1], 3 * res[2]) << "albedo cannot brighten past albedo 1";
}

TEST_F(DeviceTest, UserMaskHoldsVoxelsOutsideItFixed) {
  Scene2 sc;
  StylizeSettings s = quickSettings(Linearisation::Emission);
  auto base = renderViews(context(), sc.m, sc.env, {}, sc.cams, s.march, s.lightDirections);
  for (auto& img : base)
    for (size_t i = 0; i < img.rgba.size(); i += 4) img.rgba[i] += 0.3f * img.rgba[i + 3];  // redder everywhere
  // A mask from a third camera (not a target view) that keeps only the left half.
  Camera maskCam = Camera::lookAt({0, 3.2, 0.01}, {0, 0, 0}, {0, 0, -1}, 50.0, 32, 32);
  MaskView mask{maskCam, std::vector<float>(maskCam.pixelCount(), 0.0f)};
  for (int y = 0; y < 32; ++y)
    for (int x = 0; x < 16; ++x) mask.inside[y * 32 + x] = 1.0f;
  s.masks = {mask};
  auto r = stylize(context(), sc.m, sc.env, {}, targetsFrom(base, sc.cams), s);
  size_t changedInside = 0, changedOutside = 0;
  glm::dmat4 worldFromGrid = sc.m.grid.worldFromGrid();
  glm::dmat4 camFromWorld = glm::inverse(maskCam.worldFromCamera);
  for (uint32_t i = 0; i < sc.m.grid.slotCount(); ++i) {
    bool changed = r.medium.emission.at(i, 0) != sc.m.emission.at(i, 0);
    glm::dvec3 p(camFromWorld * worldFromGrid * glm::dvec4(glm::dvec3(sc.m.grid.voxelOfSlot(i)), 1.0));
    double nx = (p.x / -p.z) / std::tan(glm::radians(25.0));
    bool inLeft = nx < 0.0;
    (inLeft ? changedInside : changedOutside) += changed;
  }
  std::cout << "changed voxels inside the mask " << changedInside << ", outside " << changedOutside << "\n";
  EXPECT_GT(changedInside, 100u);
  EXPECT_EQ(changedOutside, 0u);
}

// Extinction: a mask (or the automatic visual hull) carves voxels that hold
// no extinction, so they are set to 0, not held at their start value.
TEST_F(DeviceTest, ExtinctionMaskCarvesVoxelsToZero) {
  Medium start = proceduralCloud(16, 5.0, 5);
  start.setConstantAlbedo(glm::vec3(0.0f));
  start.setConstantEmission(glm::vec3(0.4f));
  const EnvironmentMap env = EnvironmentMap::constant(glm::vec3(1.0f, 0.9f, 0.8f));
  StylizeSettings s = quickSettings(Linearisation::Extinction);
  s.qo = glm::vec3(0.4f);
  auto cams = views(3, 32);
  auto imgs = renderViews(context(), start, env, {}, cams, s.march, s.lightDirections, s.lightSeed);
  Camera maskCam = Camera::lookAt({0, 3.2, 0.01}, {0, 0, 0}, {0, 0, -1}, 50.0, 32, 32);
  MaskView mask{maskCam, std::vector<float>(maskCam.pixelCount(), 0.0f)};
  for (int y = 0; y < 32; ++y)
    for (int x = 0; x < 16; ++x) mask.inside[y * 32 + x] = 1.0f;
  s.masks = {mask};
  auto r = stylize(context(), start, env, {}, targetsFrom(imgs, cams), s);
  glm::dmat4 worldFromGrid = start.grid.worldFromGrid();
  glm::dmat4 camFromWorld = glm::inverse(maskCam.worldFromCamera);
  size_t carved = 0, carvedNonZero = 0, keptDense = 0;
  for (uint32_t i = 0; i < start.grid.slotCount(); ++i) {
    if (start.sigmaT.at(i) <= 0.0f) continue;
    glm::dvec3 p(camFromWorld * worldFromGrid * glm::dvec4(glm::dvec3(start.grid.voxelOfSlot(i)), 1.0));
    if (p.z >= 0) continue;
    const double nx = (p.x / -p.z) / std::tan(glm::radians(25.0)), ny = (p.y / -p.z) / std::tan(glm::radians(25.0));
    if (std::abs(nx) > 0.95 || std::abs(ny) > 0.95 || std::abs(nx) < 0.1) continue;  // clear of the mask's edges
    if (nx > 0) {
      ++carved;
      carvedNonZero += r.medium.sigmaT.at(i) != 0.0f;
    } else {
      keptDense += r.medium.sigmaT.at(i) > 0.0f;
    }
  }
  std::cout << "carved voxels " << carved << " (non-zero after the solve: " << carvedNonZero << "), inside with extinction "
            << keptDense << "\n";
  EXPECT_GT(carved, 50u);
  EXPECT_EQ(carvedNonZero, 0u);
  EXPECT_GT(keptDense, 50u);
}

}  // namespace
}  // namespace volstyle::test
