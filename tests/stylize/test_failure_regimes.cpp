// Where the stylizer's methods fail (docs/ACCURACY.md "Where methods fail"): each test
// drives one method into its failure regime and checks that stylize() detects
// it (a plain-words warning and a structured field), does the safest thing, and
// prints the figures docs/ACCURACY.md quotes. Device tests on small generated volumes.
#include "../engine/device_fixture.hpp"
#include "stylize_fixtures.hpp"

#include "operators/device_scene.hpp"
#include "operators/ray_operator.hpp"
#include "solve/device_space.hpp"
#include "stylize/failure_checks.hpp"
#include "stylize/stylize.hpp"
#include "volume/generate.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <random>

namespace volstyle::test {
namespace {

std::vector<Camera> ring(int count, int res, double elevation = 15.0, double fov = 42.0, double start = 25.0) {
  return ringViews(count, res, elevation, fov, start);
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

bool anyWarningContains(const StylizeResult& r, const std::string& text) {
  return std::any_of(r.warnings.begin(), r.warnings.end(),
                     [&](const std::string& w) { return w.find(text) != std::string::npos; });
}

void printWarnings(const StylizeResult& r) {
  for (const auto& w : r.warnings) std::cout << "    warning: " << w << "\n";
}

bool allFinite(const Medium& m) {
  auto finite = [](const VoxelField& f) {
    return std::all_of(f.values.begin(), f.values.end(), [](float v) { return std::isfinite(v); });
  };
  return finite(m.sigmaT) && finite(m.albedo) && finite(m.emission);
}

// Relative RMS error of σt over voxels with truth σt >= 2 (the well-observed core).
double extinctionError(const Medium& got, const Medium& truth) {
  double num = 0, den = 0;
  for (uint32_t i = 0; i < truth.grid.slotCount(); ++i) {
    if (truth.sigmaT.at(i) < 2.0f) continue;
    const double d = got.sigmaT.at(i) - truth.sigmaT.at(i);
    num += d * d;
    den += double(truth.sigmaT.at(i)) * truth.sigmaT.at(i);
  }
  return std::sqrt(num / den);
}

// Relative RMS error of the emission over voxels with σt >= 1.
double emissionError(const Medium& got, const Medium& truth) {
  double num = 0, den = 0;
  for (uint32_t i = 0; i < truth.grid.slotCount(); ++i) {
    if (truth.sigmaT.at(i) < 1.0f) continue;
    for (int c = 0; c < 3; ++c) {
      const double d = got.emission.at(i, c) - truth.emission.at(i, c);
      num += d * d;
      den += double(truth.emission.at(i, c)) * truth.emission.at(i, c);
    }
  }
  return std::sqrt(num / den);
}

// RMS over RGB of a − b.
double rmsDifference(const ImageRGBA& a, const ImageRGBA& b) {
  double s = 0;
  size_t n = 0;
  for (size_t i = 0; i < a.rgba.size(); ++i)
    if (i % 4 != 3) {
      s += double(a.rgba[i] - b.rgba[i]) * (a.rgba[i] - b.rgba[i]);
      ++n;
    }
  return std::sqrt(s / double(n));
}

// ----- Extinction when Qo is not constant: the log linearisation's premise.

TEST_F(DeviceTest, ExtinctionErrorGrowsWithQoVariationAndIsWarnedPastTheThreshold) {
  // Albedo 0, emission Le = Qo (1 + v p(x)) with p a smooth pattern in [-1, 1]:
  // the medium radiance varies by ~2v of its mean. The solve assumes Qo = 0.4.
  const Medium base = proceduralCloud(16, 5.0, 5);
  const EnvironmentMap env = EnvironmentMap::constant(glm::vec3(1.0f, 0.9f, 0.8f));
  const auto cams = ring(4, 24);
  StylizeSettings s = quickSettings(Linearisation::Extinction);
  s.qo = glm::vec3(0.4f);
  std::printf("  violation v | Qo variation | warned | sigma_t error (core) | target residual\n");
  std::vector<double> errors, variations;
  std::vector<bool> warned;
  for (double v : {0.0, 0.005, 0.02, 0.05, 0.15, 0.3, 0.6}) {
    Medium start = base;
    start.setConstantAlbedo(glm::vec3(0.0f));
    for (uint32_t i = 0; i < start.grid.slotCount(); ++i) {
      const glm::dvec3 x(start.grid.voxelOfSlot(i));
      const double pattern = std::sin(0.45 * x.x) * std::cos(0.35 * x.y + 0.5);
      for (int c = 0; c < 3; ++c) start.emission.at(i, c) = float(0.4 * (1.0 + v * pattern));
    }
    Medium truth = start;
    for (uint32_t i = 0; i < truth.grid.slotCount(); ++i) truth.sigmaT.at(i) *= 1.6f;
    auto imgs = renderViews(context(), truth, env, {}, cams, s.march, s.lightDirections, s.lightSeed);
    StylizeResult r = stylize(context(), start, env, {}, targetsFrom(imgs, cams), s);
    const double err = extinctionError(r.medium, truth);
    const bool w = anyWarningContains(r, "varies by");
    std::printf("  %11.2f | %12.3f | %6s | %20.4f | %.4f\n", v, r.qoVariation, w ? "yes" : "no", err,
                r.finalTargetResidual);
    errors.push_back(err);
    variations.push_back(r.qoVariation);
    warned.push_back(w);
    EXPECT_TRUE(allFinite(r.medium));
    EXPECT_EQ(w, r.qoVariation > kQoVariationWarn) << "the warning fires exactly past the threshold";
  }
  EXPECT_LT(errors[0], 0.1) << "constant Qo: the log linearisation is exact";
  for (size_t i = 1; i < errors.size(); ++i) {
    EXPECT_GT(variations[i], variations[i - 1]);
    EXPECT_GT(errors[i], errors[i - 1]) << "error must grow with the violation";
  }
  EXPECT_FALSE(warned[0]);
  EXPECT_TRUE(warned.back());
  EXPECT_GT(errors.back(), 2.0 * errors[0]);

  // Constant radiance, but solve.qo set 25% too high: the other half of the premise.
  Medium start = base;
  start.setConstantAlbedo(glm::vec3(0.0f));
  start.setConstantEmission(glm::vec3(0.4f));
  Medium truth = start;
  for (uint32_t i = 0; i < truth.grid.slotCount(); ++i) truth.sigmaT.at(i) *= 1.6f;
  auto imgs = renderViews(context(), truth, env, {}, cams, s.march, s.lightDirections, s.lightSeed);
  s.qo = glm::vec3(0.5f);
  StylizeResult wrongQo = stylize(context(), start, env, {}, targetsFrom(imgs, cams), s);
  printWarnings(wrongQo);
  std::printf("  solve.qo 0.5 for a medium radiance of 0.4: sigma_t error %.4f (vs %.4f with the right Qo)\n",
              extinctionError(wrongQo.medium, truth), errors[0]);
  EXPECT_NEAR(wrongQo.qoMeanLuminance, 0.4, 1e-4);
  EXPECT_TRUE(anyWarningContains(wrongQo, "differs from the medium's own radiance"));
  EXPECT_GT(extinctionError(wrongQo.medium, truth), 2.0 * errors[0]);
}

// ----- Log-domain targets with no logarithm.

TEST_F(DeviceTest, LogDomainTargetsWithoutALogarithmAreMaskedCountedAndNamed) {
  Medium start = proceduralCloud(16, 5.0, 5);
  start.setConstantAlbedo(glm::vec3(0.0f));
  start.setConstantEmission(glm::vec3(0.4f));
  const EnvironmentMap env = EnvironmentMap::constant(glm::vec3(1.0f, 0.9f, 0.8f));
  const auto cams = ring(2, 24);
  StylizeSettings s = quickSettings(Linearisation::Extinction);
  s.qo = glm::vec3(0.4f);
  auto imgs = renderViews(context(), start, env, {}, cams, s.march, s.lightDirections, s.lightSeed);
  // View 1: the top 3 rows painted below Qo (0.3), the bottom 2 rows brighter
  // than the background (1.2 x L_bg): neither has a logarithm.
  ImageRGBA& img = imgs[1];
  for (int y = 0; y < img.height; ++y)
    for (int x = 0; x < img.width; ++x)
      for (int c = 0; c < 3; ++c) {
        float& px = img.rgba[(size_t(y) * img.width + x) * 4 + c];
        if (y < 3) px = 0.3f;
        if (y >= img.height - 2) px = 1.2f * glm::vec3(1.0f, 0.9f, 0.8f)[c];
      }
  auto targets = targetsFrom(imgs, cams);
  StylizeResult r = stylize(context(), start, env, {}, targets, s);
  printWarnings(r);
  ASSERT_EQ(r.logDomainRejected.size(), 2u);
  const size_t row = size_t(img.width) * 3;
  std::printf("  view1: %zu at/below Qo (painted %zu), %zu beyond the background (painted %zu); view0: %zu\n",
              r.logDomainRejected[1].atOrBeyondQo, 3 * row, r.logDomainRejected[1].beyondBackground, 2 * row,
              r.logDomainRejected[0].total());
  EXPECT_EQ(r.logDomainRejected[0].total(), 0u);
  EXPECT_EQ(r.logDomainRejected[1].atOrBeyondQo, 3 * row);
  EXPECT_EQ(r.logDomainRejected[1].beyondBackground, 2 * row);
  EXPECT_EQ(r.maskedPixels, 5 * row);
  EXPECT_TRUE(anyWarningContains(r, "view 'view1'"));
  EXPECT_TRUE(anyWarningContains(r, "at or below Qo"));
  EXPECT_TRUE(anyWarningContains(r, "brighter than the background allows"));
  EXPECT_FALSE(anyWarningContains(r, "view 'view0'"));
  // The start is already optimal to float rounding: no false divergence alarm.
  EXPECT_FALSE(anyWarningContains(r, "objective rose")) << r.report.stopMessage;
  EXPECT_TRUE(allFinite(r.medium));
  for (float v : r.medium.sigmaT.values) ASSERT_GE(v, 0.0f);

  // A glowing medium in front of a darker background (Qo > L_bg) is valid on the
  // other side of Qo: nothing rejected, and the extinction is recovered.
  Medium glow = start;
  glow.setConstantEmission(glm::vec3(2.0f));
  Medium truth = glow;
  for (uint32_t i = 0; i < truth.grid.slotCount(); ++i) truth.sigmaT.at(i) *= 1.6f;
  const EnvironmentMap dark = EnvironmentMap::constant(glm::vec3(0.2f, 0.25f, 0.3f));
  s.qo = glm::vec3(2.0f);
  s.maxIterations = 40;
  auto glowImgs = renderViews(context(), truth, dark, {}, cams, s.march, s.lightDirections, s.lightSeed);
  StylizeResult g = stylize(context(), glow, dark, {}, targetsFrom(glowImgs, cams), s);
  printWarnings(g);
  std::printf("  glowing medium (Qo 2 > background 0.2..0.3): rejected %zu, target residual %.3g -> %.3g in %d "
              "iterations (%s), sigma_t error %.4f\n",
              g.maskedPixels, g.initialTargetResidual, g.finalTargetResidual, g.report.solution.iteration,
              g.report.stopMessage.c_str(), extinctionError(g.medium, truth));
  EXPECT_EQ(g.maskedPixels, 0u) << "before this check every such pixel was rejected (den <= 0)";
  EXPECT_LT(g.finalTargetResidual, 0.25 * g.initialTargetResidual);
}

TEST(LogDomainObservation, ClassifiesEachSideOfQo) {
  EXPECT_EQ(logDomainObservation(0.7, 1.0, 0.4).kind, LogDomainPixel::Valid);
  EXPECT_NEAR(logDomainObservation(0.7, 1.0, 0.4).opticalDepth, -std::log(0.5), 1e-12);
  EXPECT_EQ(logDomainObservation(0.4, 1.0, 0.4).kind, LogDomainPixel::AtOrBeyondQo);
  EXPECT_EQ(logDomainObservation(0.3, 1.0, 0.4).kind, LogDomainPixel::AtOrBeyondQo);
  EXPECT_EQ(logDomainObservation(1.2, 1.0, 0.4).kind, LogDomainPixel::BeyondBackground);
  EXPECT_EQ(logDomainObservation(1.0 + 1e-5, 1.0, 0.4).kind, LogDomainPixel::Valid);  // rounding of T = 1
  EXPECT_EQ(logDomainObservation(1.0 + 1e-5, 1.0, 0.4).opticalDepth, 0.0);
  EXPECT_EQ(logDomainObservation(0.5, 0.4, 0.4).kind, LogDomainPixel::BackgroundAtQo);
  // Qo above the background: valid between them.
  EXPECT_EQ(logDomainObservation(1.0, 0.2, 2.0).kind, LogDomainPixel::Valid);
  EXPECT_EQ(logDomainObservation(2.5, 0.2, 2.0).kind, LogDomainPixel::AtOrBeyondQo);
  EXPECT_EQ(logDomainObservation(0.1, 0.2, 2.0).kind, LogDomainPixel::BeyondBackground);
  EXPECT_EQ(logDomainObservation(std::nan(""), 1.0, 0.4).kind, LogDomainPixel::AtOrBeyondQo);
}

// ----- Coverage: voxels seen by no view or by one view only.

TEST_F(DeviceTest, CoverageCountsVoxelsSeenByNoneOneAndSeveralViews) {
  const Medium m = proceduralCloud(16, 5.0, 9);
  const EnvironmentMap env = skyMap();
  // View 0 sees the whole cloud; view 1, from 90 degrees away with a narrow
  // field of view, sees only its middle.
  std::vector<Camera> cams = {ring(1, 24, 10.0, 42.0, 0.0)[0], ring(1, 24, 10.0, 14.0, 90.0)[0]};
  StylizeSettings s = quickSettings(Linearisation::Emission);
  s.maxIterations = 2;
  auto imgs = renderViews(context(), m, env, {}, cams, s.march, s.lightDirections);
  StylizeResult r = stylize(context(), m, env, {}, targetsFrom(imgs, cams), s);
  printWarnings(r);
  const CoverageSummary& c = r.coverage;
  // Independent geometric bounds on "seen by both": the voxel's centre inside
  // view 1's image (lower), any corner of its trilinear support (centre ± 1
  // voxel) inside it (upper).
  auto insideImage = [](const Camera& cam, glm::dvec3 world) {
    glm::dvec3 p = glm::dvec3(glm::inverse(cam.worldFromCamera) * glm::dvec4(world, 1.0));
    if (p.z >= 0) return false;
    const double t = std::tan(glm::radians(cam.fovYDegrees) * 0.5);
    return std::abs(p.x / -p.z) < t && std::abs(p.y / -p.z) < t;
  };
  size_t centreInside = 0, supportInside = 0, counted = 0;
  const glm::dmat4 worldFromGrid = m.grid.worldFromGrid();
  const double h = glm::length(glm::dvec3(worldFromGrid[0]));  // world size of one voxel
  const auto matters = voxelsThatMatter(m, s.march.basis);
  for (uint32_t i = 0; i < m.grid.slotCount(); ++i) {
    if (!matters[i]) continue;
    ++counted;
    glm::dvec3 x(worldFromGrid * glm::dvec4(glm::dvec3(m.grid.voxelOfSlot(i)), 1.0));
    centreInside += insideImage(cams[1], x) ? 1 : 0;
    bool any = false;
    for (int corner = 0; corner < 8; ++corner)
      any = any || insideImage(cams[1], x + h * glm::dvec3(corner & 1 ? 1 : -1, corner & 2 ? 1 : -1, corner & 4 ? 1 : -1));
    supportInside += any ? 1 : 0;
  }
  std::printf("  coverage of %zu voxels: none %zu, one %zu (view0 alone %zu, view1 alone %zu), two+ %zu; "
              "geometric bounds on two+: centre in view 1 %zu, support in view 1 %zu\n",
              c.voxels, c.seenByNone, c.seenByOne, c.seenOnlyBy[0], c.seenOnlyBy[1], c.seenByTwoOrMore, centreInside,
              supportInside);
  EXPECT_EQ(c.voxels, counted);
  EXPECT_EQ(c.seenByNone + c.seenByOne + c.seenByTwoOrMore, c.voxels);
  EXPECT_GT(c.seenByOne, c.voxels / 5);
  // View 1 alone: only voxels view 0 sees through too much extinction.
  EXPECT_LE(c.seenOnlyBy[1], c.voxels / 100);
  EXPECT_LE(c.seenByNone, c.voxels / 100);
  EXPECT_GE(c.seenByTwoOrMore + c.seenOnlyBy[1], centreInside * 99 / 100);
  EXPECT_LE(c.seenByTwoOrMore, supportInside);
  EXPECT_TRUE(anyWarningContains(r, "seen by one target view only"));
  EXPECT_TRUE(anyWarningContains(r, "by 'view0' alone"));
}

TEST_F(DeviceTest, OneViewStripesAndWhatTheLaplacianWeightDoes) {
  // One painted view adds a red square; a side view (90 degrees) shows where the
  // solve put it: along the painted view's rays (stripes). The Laplacian weight
  // trades the painted view's fit for smoother (less striped) side views.
  const Medium m = proceduralCloud(16, 5.0, 9);
  const EnvironmentMap env = skyMap();
  const Camera painted = ring(1, 24, 10.0, 42.0, 0.0)[0], side = ring(1, 24, 10.0, 42.0, 90.0)[0];
  StylizeSettings s = quickSettings(Linearisation::Emission);
  s.maxIterations = 40;
  auto base = renderViews(context(), m, env, {}, {painted, side}, s.march, s.lightDirections);
  ImageRGBA target = base[0];
  for (int y = 8; y < 16; ++y)
    for (int x = 8; x < 16; ++x) target.rgba[(size_t(y) * 24 + x) * 4] += 0.5f * target.rgba[(size_t(y) * 24 + x) * 4 + 3];
  // Side-view stripe measure: RMS of the finite differences of the change image
  // (how sharp the streak of the square is from the side).
  auto sharpness = [](const ImageRGBA& a, const ImageRGBA& b) {
    double s2 = 0;
    size_t n = 0;
    for (int y = 0; y + 1 < a.height; ++y)
      for (int x = 0; x + 1 < a.width; ++x)
        for (int c = 0; c < 3; ++c) {
          auto d = [&](int xx, int yy) {
            size_t i = (size_t(yy) * a.width + xx) * 4 + c;
            return double(a.rgba[i]) - b.rgba[i];
          };
          const double gx = d(x + 1, y) - d(x, y), gy = d(x, y + 1) - d(x, y);
          s2 += gx * gx + gy * gy;
          ++n;
        }
    return std::sqrt(s2 / double(n));
  };
  std::printf("  laplacian weight | painted-view residual | side-view change RMS | side-view streak sharpness | "
              "seen by one view\n");
  std::vector<double> fit, sharp;
  for (double lambda : {0.0, 1.0 / 512, 1.0 / 32, 0.5}) {
    s.regularisation = {lambda, 0.0, 0.0};
    StylizeResult r = stylize(context(), m, env, {}, {{"painted", painted, target, {}}}, s);
    auto sideRender = renderViews(context(), r.medium, env, {}, {side}, s.march, s.lightDirections);
    const double change = rmsDifference(sideRender[0], base[1]), edge = sharpness(sideRender[0], base[1]);
    std::printf("  %16.5f | %21.4f | %20.5f | %26.5f | %zu of %zu\n", lambda, r.finalTargetResidual, change, edge,
                r.coverage.seenByOne, r.coverage.voxels);
    fit.push_back(r.finalTargetResidual);
    sharp.push_back(edge);
    EXPECT_EQ(r.coverage.seenByOne, r.coverage.voxels - r.coverage.seenByNone) << "one view: all seen voxels by one";
    EXPECT_TRUE(anyWarningContains(r, "seen by one target view only"));
    EXPECT_TRUE(allFinite(r.medium));
  }
  for (size_t i = 1; i < fit.size(); ++i) {
    EXPECT_GE(fit[i], fit[i - 1] * 0.999) << "more Laplacian weight cannot fit the painting better";
    EXPECT_LT(sharp[i], sharp[i - 1]) << "more Laplacian weight must soften the streaks";
  }
}

// ----- Very high optical depth: transmittance underflows, W columns vanish.

TEST_F(DeviceTest, VeryHighOpticalDepthHidesVoxelsAndTheyAreHeldAndReported) {
  const EnvironmentMap env = skyMap();
  const auto cams = ring(2, 24);
  StylizeSettings s = quickSettings(Linearisation::Emission);
  std::printf("  peak sigma_t (per voxel optical depth) | seen by none | hidden by depth | held | changed voxels\n");
  for (double sigmaMax : {5.0, 400.0}) {
    const Medium m = proceduralCloud(16, sigmaMax, 5);
    auto imgs = renderViews(context(), m, env, {}, cams, s.march, s.lightDirections);
    for (auto& img : imgs)
      for (size_t i = 0; i < img.rgba.size(); i += 4) img.rgba[i] += 0.3f * img.rgba[i + 3];  // redder
    StylizeResult r = stylize(context(), m, env, {}, targetsFrom(imgs, cams), s);
    size_t changed = 0;
    for (uint32_t i = 0; i < m.grid.slotCount(); ++i)
      for (int c = 0; c < 3; ++c) changed += r.medium.emission.at(i, c) != m.emission.at(i, c) ? 1 : 0;
    const CoverageSummary& c = r.coverage;
    std::printf("  %7.0f (%5.1f) | %12zu | %15zu | %4zu | %zu channels of %zu voxels\n", sigmaMax,
                sigmaMax * 2.0 / 16, c.seenByNone, c.hiddenByOpticalDepth, r.unseenVoxelsHeld, changed, c.voxels);
    printWarnings(r);
    std::printf("  cost: coverage %.3f s (2 Wt); the solve %d iterations (%s), %lld Wt in %.3f s, %lld W in %.3f s\n",
                r.coverageSeconds, r.report.solution.iteration, r.report.stopMessage.c_str(), (long long)r.report.counts.applyWt,
                r.report.seconds.applyWt, (long long)r.report.counts.applyW, r.report.seconds.applyW);
    EXPECT_TRUE(allFinite(r.medium));
    for (float v : r.medium.emission.values) ASSERT_GE(v, 0.0f);
    EXPECT_LT(r.finalTargetResidual, r.initialTargetResidual);
    EXPECT_EQ(r.unseenVoxelsHeld, c.seenByNone) << "λ_L = 0: every unseen voxel is held";
    EXPECT_LE(changed, 3 * (c.voxels - c.seenByNone)) << "held voxels never change";
    if (sigmaMax > 100.0) {
      EXPECT_GT(c.hiddenByOpticalDepth, c.voxels / 20) << "the dense core is hidden";
      EXPECT_TRUE(anyWarningContains(r, "optical depth above"));
    } else {
      EXPECT_EQ(c.hiddenByOpticalDepth, 0u);
      EXPECT_FALSE(anyWarningContains(r, "optical depth above"));
    }
  }
}

// A thin volume (at most ~6 optical depth through it) with a faint halo: the
// halo's voxels are in view but too faint to show. They are not "hidden by
// optical depth" (nothing here is deep enough to hide anything), and no new
// view would help, so the warning does not suggest one (a fire of at most 7.4
// was told both).
TEST_F(DeviceTest, FaintVoxelsInAThinVolumeAreNotBlamedOnOpticalDepth) {
  const EnvironmentMap env = skyMap();
  const auto cams = ring(2, 24);
  StylizeSettings s = quickSettings(Linearisation::Emission);
  Medium m = proceduralCloud(16, 3.0, 5);
  float peak = 0.0f;
  for (float v : m.sigmaT.values) peak = std::max(peak, v);
  for (float& v : m.sigmaT.values)
    if (v > 0.0f && v < 0.3f * peak) v = 1e-7f * peak;  // the halo: present, but faint
  auto imgs = renderViews(context(), m, env, {}, cams, s.march, s.lightDirections);
  for (auto& img : imgs)
    for (size_t i = 0; i < img.rgba.size(); i += 4) img.rgba[i] += 0.3f * img.rgba[i + 3];
  StylizeResult r = stylize(context(), m, env, {}, targetsFrom(imgs, cams), s);
  const CoverageSummary& c = r.coverage;
  std::printf("  thin volume with a faint halo: seen by none %zu, too faint %zu, hidden by depth %zu of %zu voxels\n",
              c.seenByNone, c.tooFaint, c.hiddenByOpticalDepth, c.voxels);
  printWarnings(r);
  EXPECT_GT(c.tooFaint, c.voxels / 20) << "the halo is in view but too faint";
  EXPECT_EQ(c.hiddenByOpticalDepth, 0u);
  EXPECT_FALSE(anyWarningContains(r, "optical depth above"));
  EXPECT_TRUE(anyWarningContains(r, "too little extinction"));
  if (c.seenByNone == c.tooFaint) EXPECT_FALSE(anyWarningContains(r, "Add a view that sees them"));
}

// ----- No regularisation on noisy targets: semi-convergence.

// The noisy-target cases' truth: `start` with a smooth coloured emission field.
Medium withSmoothEmission(Medium m) {
  for (uint32_t i = 0; i < m.grid.slotCount(); ++i) {
    const glm::dvec3 v(m.grid.voxelOfSlot(i));
    for (int c = 0; c < 3; ++c)
      m.emission.at(i, c) = float(0.3 + 0.2 * std::sin(0.4 * v.x + c) * std::cos(0.28 * v.y - c));
  }
  return m;
}

TEST_F(DeviceTest, NoisyUnregularisedSolveSemiConvergesAndTheNoiseLevelStopsItInTime) {
  const Medium start = proceduralCloud(16, 5.0, 5);
  const Medium truth = withSmoothEmission(start);
  const EnvironmentMap env = skyMap();
  const auto cams = ring(3, 24);
  StylizeSettings s = quickSettings(Linearisation::Emission);
  auto clean = renderViews(context(), truth, env, {}, cams, s.march, s.lightDirections);
  const double sigma = 0.01;
  std::mt19937_64 rng(20260);
  std::normal_distribution<float> noise(0.0f, float(sigma));
  auto noisy = clean;
  for (auto& img : noisy)
    for (size_t i = 0; i < img.rgba.size(); ++i)
      if (i % 4 != 3) img.rgba[i] += noise(rng);
  const auto targets = targetsFrom(noisy, cams);

  std::vector<double> errors;
  std::printf("  iterations | emission error (sigma_t >= 1) | relative residual\n");
  const int kMax = 16;
  StylizeResult last;
  std::vector<int> ks = {0, 1, 2, 3, 4, 6, 8, 12, 16};
  for (int k : ks) {
    s.maxIterations = k;
    last = stylize(context(), start, env, {}, targets, s);
    errors.push_back(emissionError(last.medium, truth));
    std::printf("  %10d | %29.4f | %.4f\n", k, errors.back(), last.finalRelativeResidual);
  }
  const auto best = std::min_element(errors.begin(), errors.end());
  const int kBest = ks[best - errors.begin()];
  std::printf("  error minimum %.4f at %d iterations; %.4f after %d (x%.2f)\n", *best, kBest, errors.back(), kMax,
              errors.back() / *best);
  EXPECT_GT(kBest, 0);
  EXPECT_LT(kBest, kMax);
  EXPECT_GT(errors.back(), 1.1 * *best) << "semi-convergence: the error rises again";
  EXPECT_TRUE(anyWarningContains(last, "looks noisy")) << "the detector fires on noisy, unregularised targets";
  for (double e : last.targetNoiseEstimate) std::printf("  estimated noise per view %.4f (true %.4f)\n", e, sigma);

  // The same solve told the noise level stops at the discrepancy.
  s.maxIterations = kMax;
  s.targetNoise = sigma;
  StylizeResult stopped = stylize(context(), start, env, {}, targets, s);
  const double stopError = emissionError(stopped.medium, truth);
  std::printf("  with target_noise %.3f: stopped after %d (%s), error %.4f = x%.3f the minimum\n", sigma,
              stopped.report.solution.iteration, stopped.report.stopMessage.c_str(), stopError, stopError / *best);
  EXPECT_EQ(stopped.report.stopReason, solve::StopReason::Residual);
  EXPECT_GT(stopped.discrepancyLevel, 0.0);
  EXPECT_LE(stopped.report.solution.iteration, kBest + 1) << "stops before the error rises";
  EXPECT_LE(stopError, 1.25 * *best);
  EXPECT_FALSE(anyWarningContains(stopped, "looks noisy")) << "no warning once the noise level is given";

  // Clean targets: the detector stays quiet.
  s.targetNoise = 0.0;
  s.maxIterations = 1;
  StylizeResult quiet = stylize(context(), start, env, {}, targetsFrom(clean, cams), s);
  for (double e : quiet.targetNoiseEstimate) std::printf("  estimated noise of a clean render %.5f\n", e);
  EXPECT_FALSE(anyWarningContains(quiet, "looks noisy"));
}

// target_noise on a regularised solve (the jobs' default Laplacian): the
// discrepancy stop ends it before the regularised optimum. Issue 24 saw that
// stop (after 1 iteration) leave a held-out error of 0.110 where the defaults
// reached 0.062. Measured here against every fixed weight from 2^-8 to 4
// (each converged, the level computed but never reached) and against Morozov's
// choice of the weight (the one whose residual is nearest the level): on
// noisy emission targets the early stop is within 1.2x of the best fixed
// weight on the held-out views and on the field.
TEST_F(DeviceTest, TheNoiseLevelStopOnARegularisedSolveIsAsGoodAsTheBestFixedWeight) {
  const Medium start = proceduralCloud(16, 5.0, 5);
  const Medium truth = withSmoothEmission(start);
  const EnvironmentMap env = skyMap();
  const auto cams = ring(3, 24);
  const auto heldOut = ring(2, 24, 40.0);
  StylizeSettings s = quickSettings(Linearisation::Emission);
  s.regularisationScale = StylizeSettings::RegularisationScale::Data;
  s.regularisation = {0.015625, 0.0, 0.0};  // the jobs' default
  s.maxIterations = 60;
  s.tolerance = 1e-3;
  auto noisy = renderViews(context(), truth, env, {}, cams, s.march, s.lightDirections);
  const auto heldOutTruth = renderViews(context(), truth, env, {}, heldOut, s.march, s.lightDirections);
  const double sigma = 0.01;
  std::mt19937_64 rng(20261);
  std::normal_distribution<float> noise(0.0f, float(sigma));
  for (auto& img : noisy)
    for (size_t i = 0; i < img.rgba.size(); ++i)
      if (i % 4 != 3) img.rgba[i] += noise(rng);
  const auto targets = targetsFrom(noisy, cams);
  auto heldOutError = [&](const Medium& m) {
    const auto r = renderViews(context(), m, env, {}, heldOut, s.march, s.lightDirections);
    double num = 0.0, den = 0.0;
    for (size_t v = 0; v < r.size(); ++v)
      for (size_t i = 0; i < r[v].rgba.size(); ++i)
        if (i % 4 != 3) {
          const double d = r[v].rgba[i] - heldOutTruth[v].rgba[i];
          num += d * d, den += double(heldOutTruth[v].rgba[i]) * heldOutTruth[v].rgba[i];
        }
    return std::sqrt(num / den);
  };
  double bestField = 1e30, bestHeldOut = 1e30, morozovGap = 1e30, morozovField = 0.0, morozovHeldOut = 0.0;
  for (double lambda : {4.0, 1.0, 0.25, 0.0625, 0.015625, 0.00390625}) {
    StylizeSettings fixed = s;
    fixed.regularisation = {lambda, 0.0, 0.0};
    fixed.targetNoise = sigma;
    fixed.discrepancyFactor = 1e-9;  // the level measured, never reached
    const StylizeResult r = stylize(context(), start, env, {}, targets, fixed);
    const double level = r.discrepancyLevel / fixed.discrepancyFactor * s.discrepancyFactor;
    const double field = emissionError(r.medium, truth), held = heldOutError(r.medium);
    std::printf("  laplacian %-10.4g %2d iterations, residual %.4f (noise level %.4f), field %.4f, held-out %.4f\n",
                lambda, r.report.solution.iteration, r.report.solution.residualNorm, level, field, held);
    bestField = std::min(bestField, field);
    bestHeldOut = std::min(bestHeldOut, held);
    if (std::abs(r.report.solution.residualNorm - level) < morozovGap)
      morozovGap = std::abs(r.report.solution.residualNorm - level), morozovField = field, morozovHeldOut = held;
  }
  s.targetNoise = sigma;
  const StylizeResult told = stylize(context(), start, env, {}, targets, s);
  const double field = emissionError(told.medium, truth), held = heldOutError(told.medium);
  std::printf("  default laplacian + target_noise %.3f: stopped after %d (%s), field %.4f, held-out %.4f\n", sigma,
              told.report.solution.iteration, told.report.stopMessage.c_str(), field, held);
  std::printf("  vs the best fixed weight: field x%.2f, held-out x%.2f; Morozov's weight: field %.4f, held-out %.4f\n",
              field / bestField, held / bestHeldOut, morozovField, morozovHeldOut);
  EXPECT_EQ(told.report.stopReason, solve::StopReason::Residual);
  EXPECT_LE(field, 1.2 * bestField);
  EXPECT_LE(held, 1.2 * bestHeldOut);
}

// ----- Run-to-run variation from the order of atomic additions.

TEST_F(DeviceTest, RunToRunVariationOfWAndWtIsBounded) {
  const Medium m = proceduralCloud(20, 5.0, 5);
  const EnvironmentMap env = skyMap();
  const auto cams = ring(4, 32);
  const MarchSettings march{.stepsPerVoxel = 1.5};
  DeviceScene scene(context(), m, env);
  scene.computeInscatter(sampleLightDirections(env, {}, 32, 1), march);
  RayOperator op(scene, cams, march);
  const Linearisation lin = Linearisation::Joint;
  const size_t nRes = op.residualSize(), nUnk = op.unknownSize(lin);
  std::vector<float> lower(nUnk, 0.0f), upper(nUnk, 3e38f);
  solve::DeviceSpace space(op, lin, lower, upper);
  std::mt19937_64 rng(77);
  std::uniform_real_distribution<float> u(-1.0f, 1.0f);
  std::vector<float> x(nUnk), y(nRes, 0.0f), yAbs(nRes, 0.0f);
  for (float& v : x) v = 0.5f + 0.5f * u(rng);
  for (size_t k = 0; k < nRes; ++k)
    if (k % 4 != 3) {
      y[k] = u(rng);
      yAbs[k] = std::abs(y[k]);
    }
  auto xv = space.unknownFrom(x), yv = space.residualFrom(y), yAbsV = space.residualFrom(yAbs);
  auto out = space.residual();
  auto back = space.unknown();
  std::vector<float> wRef, wtRef;
  space.applyWt(yAbsV, back);
  const std::vector<float> scale = space.download(back);  // Wᵀ|y| (W >= 0): the sum of |contributions|
  const int runs = 8;
  double wSpread = 0.0, wtSpreadScaled = 0.0, wtSpreadRelMax = 0.0;
  double maxAbs = 0.0;
  for (float v : scale) maxAbs = std::max(maxAbs, double(std::abs(v)));
  size_t wtDiffering = 0;
  for (int run = 0; run < runs; ++run) {
    space.applyW(xv, out);
    space.applyWt(yv, back);
    auto w = space.download(out), wt = space.download(back);
    if (run == 0) {
      wRef = w;
      wtRef = wt;
      continue;
    }
    for (size_t k = 0; k < w.size(); ++k) wSpread = std::max(wSpread, double(std::abs(w[k] - wRef[k])));
    for (size_t i = 0; i < wt.size(); ++i) {
      const double d = std::abs(double(wt[i]) - wtRef[i]);
      if (d > 0) ++wtDiffering;
      if (scale[i] > 0) wtSpreadScaled = std::max(wtSpreadScaled, d / scale[i]);
      wtSpreadRelMax = std::max(wtSpreadRelMax, d / maxAbs);
    }
  }
  constexpr double kFloatEpsilon = 5.96e-8;  // unit roundoff of float
  std::printf("  %d runs: W max |difference| %.3g (gather, no atomics); Wt: %zu element-runs differ, max "
              "|difference| / (Wt|y|)_i = %.3g (= %.1f u), / max|Wt y| = %.3g\n",
              runs, wSpread, wtDiffering, wtSpreadScaled, wtSpreadScaled / kFloatEpsilon, wtSpreadRelMax);
  EXPECT_EQ(wSpread, 0.0) << "W gathers: it must be bit-identical from run to run";
  // Float sums of the same terms in two orders differ by at most 2 (n − 1) u Σ|terms|;
  // the stated bound for the atomics: 1e-5 Σ|terms| (≈170 u, n ≲ 85 effective terms).
  EXPECT_LE(wtSpreadScaled, 1e-5);

  // Whole solves: the variation reaching the result.
  StylizeSettings s = quickSettings(Linearisation::Joint);
  auto imgs = renderViews(context(), m, env, {}, cams, s.march, s.lightDirections);
  for (auto& img : imgs)
    for (size_t i = 0; i < img.rgba.size(); i += 4) img.rgba[i] *= 1.2f;
  const auto targets = targetsFrom(imgs, cams);
  StylizeResult a = stylize(context(), m, env, {}, targets, s), b = stylize(context(), m, env, {}, targets, s);
  double fieldSpread = 0.0;
  for (size_t i = 0; i < a.medium.emission.values.size(); ++i)
    fieldSpread = std::max(fieldSpread, double(std::abs(a.medium.emission.values[i] - b.medium.emission.values[i])));
  for (size_t i = 0; i < a.medium.albedo.values.size(); ++i)
    fieldSpread = std::max(fieldSpread, double(std::abs(a.medium.albedo.values[i] - b.medium.albedo.values[i])));
  const double fa = a.report.solution.objective.total(), fb = b.report.solution.objective.total();
  std::printf("  two solves: objective %.9g vs %.9g (relative %.3g), iterations %d vs %d, max field difference %.3g, "
              "target residual %.6f vs %.6f\n",
              fa, fb, std::abs(fa - fb) / fa, a.report.solution.iteration, b.report.solution.iteration, fieldSpread,
              a.finalTargetResidual, b.finalTargetResidual);
  EXPECT_LE(std::abs(fa - fb) / fa, 1e-4);
  EXPECT_LE(std::abs(a.finalTargetResidual - b.finalTargetResidual), 1e-4);
}

// ----- A solve that produces non-finite values.

TEST_F(DeviceTest, NonFiniteSolverStateStopsReportsAndWritesNothingNonFinite) {
  const Medium m = proceduralCloud(16, 5.0, 5);
  const EnvironmentMap env = skyMap();
  const auto cams = ring(2, 24);
  StylizeSettings s = quickSettings(Linearisation::Emission);
  auto imgs = renderViews(context(), m, env, {}, cams, s.march, s.lightDirections);
  // Finite but enormous painted values (3e38, near the float maximum): the squared
  // residuals and Wᵀ of them overflow to Inf on the device.
  for (size_t i = 0; i < imgs[0].rgba.size(); i += 4)
    if (imgs[0].rgba[i + 3] > 0.5f) imgs[0].rgba[i] = 3.0e38f;
  StylizeResult r = stylize(context(), m, env, {}, targetsFrom(imgs, cams), s);
  printWarnings(r);
  std::printf("  stop: %s (%s) after %d steps\n", std::string(solve::name(r.report.stopReason)).c_str(),
              r.report.stopMessage.c_str(), r.report.solution.iteration);
  EXPECT_EQ(r.report.stopReason, solve::StopReason::NonFinite);
  EXPECT_TRUE(anyWarningContains(r, "NaN or Inf"));
  EXPECT_TRUE(allFinite(r.medium));
  EXPECT_EQ(r.medium.emission.values, m.emission.values) << "stopped at the start: the volume is unchanged";
  for (const auto& img : r.resultRenders)
    for (float v : img.rgba) ASSERT_TRUE(std::isfinite(v));
}

}  // namespace
}  // namespace volstyle::test
