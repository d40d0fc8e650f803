// render.auto end to end: the automatic settings meet the requested accuracy
// against a converged reference and cost less counted work than the fixed
// default (samples, light directions; never wall time).
//
// Cases, in the order they were used:
//  * DevelopmentCloud: a generated cloud (volume/generate.hpp, seed 7), what
//    the chooser was written and checked against.
//  * FirstHeldOutSmoke: usd_smoke_000003.vdb. Run once as the held-out case
//    with the first light-direction estimate (the N-vs-2N difference): it
//    FAILED (1.06e-2 > 1e-2; light error 1.01e-2 against an estimate of
//    5.7e-3). The estimate became a Richardson one over N, 2N, 4N; this case
//    is kept as a regression check, but it is no longer held out.
//  * SecondHeldOutHydrogen: scivis_hydrogen_posdensity.vdb under
//    StinsonBeach.hdr (a sun of radiance 3e4), run as the held-out case with
//    the second light estimate (spread of 4 seeds at 16 directions,
//    extrapolated as N^-1/2): it asked 1128 directions, more work than the
//    default. The estimate became a measured ladder (spread at each N, on a
//    2x coarser medium); kept as a regression check, no longer held out.
//  * HeldOutDensityAndHeat: usd_densityAndHeat.vdb with its `heat` grid as
//    emission, StinsonBeach.hdr turned 120°, other views and sun: run once
//    as the held-out case: accuracy met, but with the chooser's own work
//    1.40x the default's. The shadow rays got their own step and the chooser
//    cheaper fields (0.42x); kept as a regression check, no longer held out.
//  * FourthHeldOutGafferSmoke: gaffer_smoke.vdb, never used to tune the
//    chooser, fixed before the final chooser's runs (the held-out case).
// Every case asserts the accuracy and the work with the chooser included.
// Reference: exact traversal, 8 Gauss parts per cell, 1024 light directions
// from another seed, on the device. Each case ~1 min on lavapipe here.
#include "device_fixture.hpp"
#include "operators/device_scene.hpp"
#include "operators/storage_decision.hpp"
#include "stylize/auto_settings.hpp"
#include "stylize/stylize.hpp"
#include "volume/generate.hpp"
#include "volume/vdb_io.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

namespace volstyle {
namespace {

using test::DeviceTest;

double relativeRmsRgb(const std::vector<ImageRGBA>& ref, const std::vector<ImageRGBA>& x) {
  double num = 0, den = 0;
  for (size_t v = 0; v < ref.size(); ++v)
    for (size_t i = 0; i < ref[v].rgba.size(); ++i) {
      if (i % 4 == 3) continue;
      num += (double(x[v].rgba[i]) - ref[v].rgba[i]) * (double(x[v].rgba[i]) - ref[v].rgba[i]);
      den += double(ref[v].rgba[i]) * ref[v].rgba[i];
    }
  return std::sqrt(num / den);
}

// Counted work of a stylize solve with these settings: one in-scatter, plus
// the passes a 20-iteration solve marches (2 per iteration, preconditioner,
// residual refreshes, the two final renders): 2·20 + 2 + 3 + 2 = 47.
double solveWork(const autoset::WorkCount& w) { return w.inscatterSamples + 47.0 * w.cameraSamplesPerPass; }

// Extinction scaled to a peak optical depth of `tauPerVoxel` per voxel.
void scalePeakOpticalDepth(Medium& m, double tauPerVoxel) {
  const double voxel = std::cbrt(std::abs(glm::determinant(glm::dmat3(m.grid.worldFromIndex()))));
  float peak = 0;
  for (float s : m.sigmaT.values) peak = std::max(peak, s);
  ASSERT_GT(peak, 0.0f);
  for (float& s : m.sigmaT.values) s *= float(tauPerVoxel / (peak * voxel));
}

// Cameras on the volume's bounding sphere, fov 40°, square.
std::vector<Camera> viewsAround(const Medium& m, const std::vector<glm::dvec3>& from, int pixels) {
  const glm::dvec3 lo(m.grid.worldFromGrid() * glm::dvec4(0, 0, 0, 1));
  const glm::dvec3 hi(m.grid.worldFromGrid() * glm::dvec4(glm::dvec3(m.grid.dims()), 1));
  const glm::dvec3 centre = 0.5 * (lo + hi);
  const double dist = 0.5 * glm::length(hi - lo) / std::sin(glm::radians(20.0));
  std::vector<Camera> views;
  for (const auto& d : from) views.push_back(Camera::lookAt(centre + dist * glm::normalize(d), centre, {0, 1, 0}, 40, pixels, pixels));
  return views;
}

void expectAutoMeetsAccuracyCheaply(const char* name, const Medium& medium, const EnvironmentMap& env,
                                    const std::vector<DirectionalLight>& sun, const std::vector<Camera>& views) {
  const double accuracy = 0.01;
  autoset::AutoRequest req;
  req.accuracy = accuracy;
  // As a job without render.precision does (jobs/run/auto_plan.cpp): 16-bit
  // volume fields offered for the groups the half-storage rule allows.
  req.fp16Candidate =
      decideStoragePrecision(medium, Precision::Fp16, {.inscatterUpperBound = inscatterUpperBound(env, sun), .solves = false})
          .storage;
  const autoset::AutoSettings chosen = autoset::chooseSettings(test::context(), medium, env, sun, views, req);
  for (const auto& c : chosen.choices) std::printf("[%s] auto: %s\n", name, autoset::describe(c).c_str());
  std::fflush(stdout);

  MarchSettings reference;
  reference.traversal = Traversal::Exact;
  reference.stepsPerVoxel = 8;
  DeviceScene refScene(test::context(), medium, env);
  refScene.computeInscatter(sampleLightDirections(env, sun, 1024, /*seed*/ 99), reference);
  const auto ref = renderViews(refScene, views, reference);
  const MarchSettings fixedDefault;  // march, trilinear, 2 steps per voxel, no termination
  const auto def = renderViews(test::context(), medium, env, sun, views, fixedDefault, 256);
  const auto aut = renderViews(test::context(), medium, env, sun, views, chosen.march, chosen.lightDirections);
  const double errDefault = relativeRmsRgb(ref, def), errAuto = relativeRmsRgb(ref, aut);
  // Each knob's actual error alone, beside its estimate: steps with the
  // reference's lights, lights with the reference's march.
  MarchSettings stepsOnly = chosen.march;
  stepsOnly.minTransmittance = 0;
  stepsOnly.storage = {};  // refScene stores fp32
  const auto s = renderViews(refScene, views, stepsOnly);  // camera steps alone (reference in-scatter)
  const auto l = renderViews(test::context(), medium, env, sun, views, reference, chosen.lightDirections);

  const autoset::WorkCount wDefault = autoset::countWork(medium, views, fixedDefault, 256);
  const autoset::WorkCount wAuto = autoset::countWork(medium, views, chosen.march, chosen.lightDirections);
  const double costDefault = solveWork(wDefault);
  const double chooser = chosen.chooserInscatterSamples + chosen.chooserTwinSamples;
  const double costAuto = solveWork(wAuto) + chooser;
  std::printf(
      "[%s] requested %.3g; error vs reference: auto %.3g (steps %g, shadow steps %g, %d lights, T_cut %.3g, %s; "
      "alone: camera steps %.3g, lights %.3g), default %.3g (2 steps, 256 lights)\n"
      "[%s] counted work (samples): auto %.4g (solve %.4g + chooser %.4g) vs default %.4g: ratio %.2f; camera "
      "samples/pass %.4g vs %.4g, in-scatter %.4g vs %.4g\n",
      name, accuracy, errAuto, chosen.march.stepsPerVoxel, chosen.march.shadowStepsPerVoxel, chosen.lightDirections,
      chosen.march.minTransmittance, chosen.march.storage.anyHalf() ? "fp16 fields" : "fp32",
      relativeRmsRgb(ref, s), relativeRmsRgb(ref, l), errDefault, name, costAuto, solveWork(wAuto), chooser,
      costDefault, costAuto / costDefault, wAuto.cameraSamplesPerPass, wDefault.cameraSamplesPerPass,
      wAuto.inscatterSamples, wDefault.inscatterSamples);
  std::printf("[%s] chooser: in-scatter %.4g, twin %.4g samples\n", name, chosen.chooserInscatterSamples,
              chosen.chooserTwinSamples);
  ::testing::Test::RecordProperty("cost_ratio_with_chooser", std::to_string(costAuto / costDefault));
  ::testing::Test::RecordProperty("cost_ratio_solve_only", std::to_string(solveWork(wAuto) / costDefault));
  EXPECT_LE(errAuto, accuracy) << name;
  EXPECT_LT(costAuto, costDefault) << name;
}

class AutoEndToEnd : public DeviceTest {};

TEST_F(AutoEndToEnd, DevelopmentCloud) {
  VOLSTYLE_REQUIRE_TEST_DATA(hdr, "rooftop_small.hdr");
  Medium medium = proceduralCloud(32, 1.0, 7);
  scalePeakOpticalDepth(medium, 0.4);
  medium.setConstantAlbedo(glm::vec3(0.9f, 0.8f, 0.7f));
  const EnvironmentMap env = EnvironmentMap::load(hdr, 1.0f, 30.0, UpAxis::Y);
  const std::vector<DirectionalLight> sun{{glm::normalize(glm::dvec3(0.3, 1, 0.2)), glm::dvec3(3, 2.8, 2.5)}};
  expectAutoMeetsAccuracyCheaply("generated cloud (development)", medium, env, sun,
                                 viewsAround(medium, {{0, 0.2, 1}, {0.9, 0.3, -0.4}}, 64));
}

TEST_F(AutoEndToEnd, FirstHeldOutSmoke) {
  VOLSTYLE_REQUIRE_TEST_DATA(vdb, "usd_smoke_000003.vdb");
  VOLSTYLE_REQUIRE_TEST_DATA(hdr, "rooftop_small.hdr");
  VdbReadOptions opt;
  opt.maxResolution = 32;
  Medium medium = readVdb(vdb, opt);
  scalePeakOpticalDepth(medium, 0.4);
  medium.setConstantAlbedo(glm::vec3(0.9f, 0.8f, 0.7f));
  const EnvironmentMap env = EnvironmentMap::load(hdr, 1.0f, 30.0, UpAxis::Y);
  const std::vector<DirectionalLight> sun{{glm::normalize(glm::dvec3(0.3, 1, 0.2)), glm::dvec3(3, 2.8, 2.5)}};
  expectAutoMeetsAccuracyCheaply("usd_smoke_000003 (first held-out, now tuned on)", medium, env, sun,
                                 viewsAround(medium, {{0, 0.2, 1}, {0.9, 0.3, -0.4}}, 64));
}

TEST_F(AutoEndToEnd, HeldOutDensityAndHeat) {
  VOLSTYLE_REQUIRE_TEST_DATA(vdb, "usd_densityAndHeat.vdb");
  VOLSTYLE_REQUIRE_TEST_DATA(hdr, "StinsonBeach.hdr");
  VdbReadOptions opt;
  opt.emissionGrid = "heat";
  opt.defaultEmission = glm::vec3(1.5f, 0.6f, 0.2f);  // the colour `heat` scales
  opt.maxResolution = 32;
  Medium medium = readVdb(vdb, opt);
  scalePeakOpticalDepth(medium, 0.5);
  medium.setConstantAlbedo(glm::vec3(0.6f, 0.6f, 0.65f));
  const EnvironmentMap env = EnvironmentMap::load(hdr, 0.5f, 120.0, UpAxis::Y);
  const std::vector<DirectionalLight> sun{{glm::normalize(glm::dvec3(0.5, 0.4, -0.7)), glm::dvec3(1.5, 1.4, 1.2)}};
  // Run once as the held-out case with the full claim: accuracy met (3.0e-3),
  // but auto's counted work WITH the chooser was 1.40x the default's (solve
  // alone 0.50x): the chooser's own in-scatter ladders cost as much as this
  // small job's solve. Then the shadow rays got their own step (the in-scatter
  // field is most of the work) and the chooser's fields were made cheaper
  // (one field for the camera ladder, coarse shadow rays for it, the shadow
  // ladder reusing its lower pair): 0.42x with the chooser. Tuned on since;
  // the full claim is asserted, FourthHeldOutGafferSmoke is the held-out case.
  expectAutoMeetsAccuracyCheaply("usd_densityAndHeat (third held-out, now tuned on)", medium, env, sun,
                                 viewsAround(medium, {{-1, 0.3, 0.2}, {0.3, 0.6, 1}}, 64));
}

TEST_F(AutoEndToEnd, SecondHeldOutHydrogen) {
  VOLSTYLE_REQUIRE_TEST_DATA(vdb, "scivis_hydrogen_posdensity.vdb");
  VOLSTYLE_REQUIRE_TEST_DATA(hdr, "StinsonBeach.hdr");
  VdbReadOptions opt;
  opt.densityGrid = "posdensity";
  opt.maxResolution = 32;
  Medium medium = readVdb(vdb, opt);
  scalePeakOpticalDepth(medium, 0.3);
  medium.setConstantAlbedo(glm::vec3(0.7f, 0.85f, 0.95f));
  const EnvironmentMap env = EnvironmentMap::load(hdr, 1.0f, -70.0, UpAxis::Y);
  const std::vector<DirectionalLight> sun{{glm::normalize(glm::dvec3(-0.6, 0.7, 0.4)), glm::dvec3(2, 2.2, 2.6)}};
  // With the chooser of densityAndHeat's run: accuracy met (4.95e-3), work
  // with the chooser 1.16x the default's (solve alone 0.50x); with the shadow
  // step of its own: 0.32x, the full claim asserted.
  expectAutoMeetsAccuracyCheaply("scivis_hydrogen (second held-out, now tuned on)", medium, env, sun,
                                 viewsAround(medium, {{1, 0.5, 0.3}, {-0.4, 0.1, -1}, {0.2, -0.8, 0.6}}, 56));
}

// The fourth held-out case, for the chooser with its own shadow-ray step
// (MarchSettings::shadowStepsPerVoxel): gaffer_smoke.vdb (dense billowing
// smoke, never used to tune render.auto) under rooftop_small.hdr turned 200°,
// a low sun from behind, three views. Fixed before the chooser's final run on
// the tuned-on cases above, and run once.
TEST_F(AutoEndToEnd, FourthHeldOutGafferSmoke) {
  VOLSTYLE_REQUIRE_TEST_DATA(vdb, "gaffer_smoke.vdb");
  VOLSTYLE_REQUIRE_TEST_DATA(hdr, "rooftop_small.hdr");
  VdbReadOptions opt;
  opt.maxResolution = 32;
  Medium medium = readVdb(vdb, opt);
  scalePeakOpticalDepth(medium, 0.6);
  medium.setConstantAlbedo(glm::vec3(0.85f, 0.85f, 0.9f));
  const EnvironmentMap env = EnvironmentMap::load(hdr, 0.8f, 200.0, UpAxis::Y);
  const std::vector<DirectionalLight> sun{{glm::normalize(glm::dvec3(-0.2, 0.3, -1)), glm::dvec3(2.5, 2.2, 1.8)}};
  expectAutoMeetsAccuracyCheaply("gaffer_smoke (fourth held-out)", medium, env, sun,
                                 viewsAround(medium, {{0, 0.1, 1}, {1, 0.4, 0.1}, {-0.6, -0.3, -0.7}}, 64));
}

}  // namespace
}  // namespace volstyle
