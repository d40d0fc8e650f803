// render.auto's pure parts: budget split, footprint -> steps, the resolution
// rule, Richardson, the termination bound, resampling geometry, and the spec's
// pinned fields. No device.
#include "jobs/spec/spec.hpp"
#include "stylize/auto_settings.hpp"
#include "volume/generate.hpp"
#include "volume/resample.hpp"

#include <gtest/gtest.h>

#include <cmath>

namespace volstyle {
namespace {

TEST(AutoRules, BudgetSharesAddUpInQuadrature) {
  const autoset::ErrorBudget b = autoset::splitErrorBudget(0.01);
  const double sumSq = b.steps * b.steps + b.lights * b.lights + b.termination * b.termination +
                       b.precision * b.precision + b.shadowSteps * b.shadowSteps;
  EXPECT_NEAR(std::sqrt(sumSq), 0.01, 1e-15);
  EXPECT_NEAR(b.steps, 0.01 * std::sqrt(0.2), 1e-15);
  EXPECT_NEAR(b.shadowSteps, 0.01 * std::sqrt(0.2), 1e-15);
  EXPECT_NEAR(b.lights, 0.01 * std::sqrt(0.4), 1e-15);
  EXPECT_NEAR(b.termination, 0.01 * std::sqrt(0.1), 1e-15);
  // Unnormalised shares are normalised.
  const autoset::ErrorBudget c = autoset::splitErrorBudget(0.02, {1, 1, 1, 1, 0});
  EXPECT_NEAR(c.lights, 0.01, 1e-15);
  EXPECT_EQ(c.shadowSteps, 0.0);
}

Camera viewAt(double distance, int pixels, double fov = 40) {
  return Camera::lookAt({0, 0, distance}, {0, 0, 0}, {0, 1, 0}, fov, pixels, pixels);
}

TEST(AutoRules, FootprintFollowsDistanceFovAndResolution) {
  const Medium box = homogeneousBox(16, 1.0, 0.1);  // voxel 0.1 world units
  // Far away the box's size is negligible: pixel = 2 tan(20°) d / H.
  const double expected = 1000.0 * 2 * std::tan(glm::radians(20.0)) / 100 / 0.1;
  EXPECT_NEAR(autoset::pixelFootprintVoxels(viewAt(1000.0, 100), box.grid), expected, 2e-3 * expected);
  EXPECT_NEAR(autoset::pixelFootprintVoxels(viewAt(1000.0, 200), box.grid), expected / 2, 2e-3 * expected);
  // Nearer: smaller; measured to the nearest point of the box, not its centre.
  const double near = autoset::pixelFootprintVoxels(viewAt(10.0, 100), box.grid);
  EXPECT_LT(near, expected / 100);
  // Inside the box: 0 (finest possible).
  EXPECT_NEAR(autoset::pixelFootprintVoxels(viewAt(0.1, 100), box.grid), 0.0, 1e-9);
  // The smallest over views.
  EXPECT_NEAR(autoset::smallestPixelFootprintVoxels({viewAt(1000.0, 100), viewAt(1000.0, 400)}, box.grid),
              expected / 4, 2e-3 * expected);
}

TEST(AutoRules, StepLadderStopsAtWhatTheViewsResolve) {
  // Pixel footprint >= 1 voxel: half a voxel is the finest step worth marching.
  EXPECT_DOUBLE_EQ(autoset::finestUsefulStepsPerVoxel(3.0), 2.0);
  EXPECT_DOUBLE_EQ(autoset::finestUsefulStepsPerVoxel(1.0), 2.0);
  // Zoomed in, a pixel covers a quarter voxel: steps of an eighth voxel.
  EXPECT_DOUBLE_EQ(autoset::finestUsefulStepsPerVoxel(0.25), 8.0);
  EXPECT_DOUBLE_EQ(autoset::finestUsefulStepsPerVoxel(0.0), 64.0);
  EXPECT_DOUBLE_EQ(autoset::finestUsefulStepsPerVoxel(1e-6), 64.0);
  EXPECT_EQ(autoset::stepCandidates(3.0), (std::vector<double>{0.5, 1, 2}));
  EXPECT_EQ(autoset::stepCandidates(0.3), (std::vector<double>{0.5, 1, 2, 4, 2.0 / 0.3}));
}

TEST(AutoRules, ResolutionRuleKeepsCoarseVoxelsBelowHalfAPixel) {
  EXPECT_EQ(autoset::solveCoarsening(0.5), 1);
  EXPECT_EQ(autoset::solveCoarsening(3.99), 1);
  EXPECT_EQ(autoset::solveCoarsening(4.0), 2);
  EXPECT_EQ(autoset::solveCoarsening(7.9), 2);
  EXPECT_EQ(autoset::solveCoarsening(8.0), 4);
  EXPECT_EQ(autoset::solveCoarsening(1000.0), 4);  // at most 4
  EXPECT_EQ(autoset::solveCoarsening(1000.0, 2.0, 8), 8);
}

TEST(AutoRules, RichardsonAndMeasuredOrder) {
  // e(h) = C h^2: d(h, h/2) = C h^2 (1 - 1/4), so the estimate recovers C h^2.
  const double C = 3.0, h = 0.5;
  const double d1 = C * h * h * 0.75, d2 = C * h * h / 4 * 0.75;
  EXPECT_NEAR(autoset::measuredOrder(d1, d2, 2.0), 2.0, 1e-12);
  EXPECT_NEAR(autoset::richardsonError(d1, 2.0), C * h * h, 1e-12);
  EXPECT_NEAR(autoset::richardsonError(0.5, 1.0), 1.0, 1e-12);
  // Measured slower than theory: the slower order is used; faster: capped.
  EXPECT_NEAR(autoset::measuredOrder(1.0, 0.5, 2.0), 1.0, 1e-12);
  EXPECT_NEAR(autoset::measuredOrder(1.0, 1e-3, 2.0), 2.0, 1e-12);
  EXPECT_NEAR(autoset::measuredOrder(1.0, 1.0, 2.0), 0.5, 1e-12);
  EXPECT_EQ(autoset::measuredOrder(0.0, 0.0, 2.0), 2.0);
}

TEST(AutoRules, TerminationThresholdFromTheTailBound) {
  EXPECT_NEAR(autoset::terminationThreshold(1e-3, 0.5, 10.0), 5e-5, 1e-18);
  EXPECT_EQ(autoset::terminationThreshold(1e-3, 0.5, 0.0), 0.0);
  EXPECT_EQ(autoset::terminationThreshold(0.5, 1.0, 1.0), 0.1);  // capped
}

TEST(AutoRules, ProbeCameraKeepsPoseAndLens) {
  const Camera v = Camera::lookAt({1, 2, 3}, {0, 0, 0}, {0, 1, 0}, 30, 640, 480);
  const Camera p = autoset::probeCamera(v, 32);
  EXPECT_EQ(p.width, 32);
  EXPECT_EQ(p.height, 24);
  EXPECT_EQ(p.fovYDegrees, v.fovYDegrees);
  EXPECT_EQ(p.worldFromCamera, v.worldFromCamera);
  EXPECT_EQ(autoset::probeCamera(viewAt(5, 16), 32).width, 16);
}

TEST(Resample, CoarsenKeepsExtinctionMassAndTheBox) {
  const Medium fine = homogeneousBox(16, 2.0, 0.1);
  const Medium coarse = coarsenMedium(fine, 2);
  double fineMass = 0, coarseMass = 0;
  for (float s : fine.sigmaT.values) fineMass += s;
  for (float s : coarse.sigmaT.values) coarseMass += s;
  EXPECT_NEAR(coarseMass * 8, fineMass, 1e-4 * fineMass);  // each coarse voxel has 8x the volume
  // Coarse voxel 0's centre sits between fine grid-local voxels 0 and 1.
  const glm::dvec3 c0(coarse.grid.worldFromIndex() * glm::dvec4(0, 0, 0, 1));
  const glm::dvec3 f0(fine.grid.worldFromGrid() * glm::dvec4(0.5, 0.5, 0.5, 1));
  EXPECT_NEAR(glm::length(c0 - f0), 0.0, 1e-12);
}

TEST(Resample, TrilinearUpsamplingIsExactForTheBasis) {
  // A field linear in world space is reproduced exactly by the trilinear
  // basis, so the upsampled values at fine voxel centres equal the function.
  const Medium fine = homogeneousBox(24, 1.0, 0.05);
  for (int f : {2, 3, 4}) {
    const Medium coarse = coarsenMedium(fine, f);
    auto lin = [](glm::dvec3 w) { return 1.0 + 2.0 * w.x - 0.5 * w.y + 3.0 * w.z; };
    VoxelField cf(coarse.grid, 1, 0.0f);
    for (uint32_t s = 0; s < coarse.grid.slotCount(); ++s)
      cf.at(s) = float(lin(glm::dvec3(coarse.grid.worldFromGrid() * glm::dvec4(glm::dvec3(coarse.grid.voxelOfSlot(s)), 1))));
    const VoxelField up = upsampleField(coarse.grid, cf, fine.grid, f, Basis::Trilinear);
    size_t checked = 0;
    for (uint32_t s = 0; s < fine.grid.slotCount(); ++s) {
      if (!(fine.sigmaT.at(s) > 0)) continue;  // the volume (all its taps are stored)
      const glm::dvec3 w(fine.grid.worldFromGrid() * glm::dvec4(glm::dvec3(fine.grid.voxelOfSlot(s)), 1));
      ASSERT_NEAR(up.at(s), lin(w), 2e-5) << "factor " << f;
      ++checked;
    }
    EXPECT_GT(checked, 1000u);
    // Box: the covering coarse voxel.
    const VoxelField box = upsampleField(coarse.grid, cf, fine.grid, f, Basis::Box);
    for (uint32_t s = 0; s < fine.grid.slotCount(); s += 97) {
      if (!(fine.sigmaT.at(s) > 0)) continue;
      const glm::ivec3 J = fine.grid.voxelOfSlot(s) / f + 1;
      EXPECT_EQ(box.at(s), cf.at(coarse.grid.slot(J)));
    }
  }
}

TEST(Resample, RefinementSamplesTheInputsTrilinearBasisAtTheChildCentres) {
  // A linear field is the trilinear basis' own: every child whose taps are all
  // stored holds the function at its centre; a voxel's children are centred on it.
  Medium coarse = homogeneousBox(12, 1.0, 0.05);
  auto lin = [](glm::dvec3 w) { return 2.0 + 0.5 * w.x - 0.25 * w.y + 0.75 * w.z; };
  for (uint32_t s = 0; s < coarse.grid.slotCount(); ++s) {
    const glm::dvec3 w(coarse.grid.worldFromGrid() * glm::dvec4(glm::dvec3(coarse.grid.voxelOfSlot(s)), 1));
    if (coarse.sigmaT.at(s) > 0) coarse.sigmaT.at(s) = float(lin(w));
    for (int c = 0; c < 3; ++c) coarse.emission.at(s, c) = float(lin(w) + c);
  }
  for (int f : {2, 3}) {
    const Medium fine = refineMedium(coarse, f);
    size_t exact = 0, stored = 0;
    for (uint32_t s = 0; s < fine.grid.slotCount(); ++s) {
      if (!(fine.sigmaT.at(s) > 0)) continue;
      ++stored;
      const glm::dvec3 local = (glm::dvec3(fine.grid.voxelOfSlot(s)) + 0.5) / double(f) - 0.5;
      bool allTaps = true;
      for (int corner = 0; corner < 8; ++corner) {
        const glm::ivec3 tap = glm::ivec3(glm::floor(local)) + glm::ivec3(corner & 1, (corner >> 1) & 1, corner >> 2);
        const uint32_t cs = coarse.grid.slot(tap);
        allTaps = allTaps && cs != kInvalidSlot && coarse.sigmaT.at(cs) > 0;
      }
      if (!allTaps) continue;
      const glm::dvec3 w(fine.grid.worldFromGrid() * glm::dvec4(glm::dvec3(fine.grid.voxelOfSlot(s)), 1));
      ASSERT_NEAR(fine.sigmaT.at(s), lin(w), 2e-5) << "factor " << f;
      ASSERT_NEAR(fine.emission.at(s, 2), lin(w) + 2, 2e-5) << "factor " << f;
      ++exact;
    }
    size_t coarseStored = 0;
    for (float v : coarse.sigmaT.values) coarseStored += v > 0;
    EXPECT_GT(exact, 1000u);
    EXPECT_GE(stored, coarseStored * f * f * f) << "every child of a voxel with extinction keeps it";
    // The f^3 children of grid-local voxel J are centred on J.
    const glm::ivec3 J(5, 6, 7);
    glm::dvec3 mean(0.0);
    for (int k = 0; k < f * f * f; ++k)
      mean += glm::dvec3(fine.grid.worldFromGrid() *
                         glm::dvec4(glm::dvec3(J * f + glm::ivec3(k % f, (k / f) % f, k / (f * f))), 1));
    mean /= double(f * f * f);
    const glm::dvec3 centre(coarse.grid.worldFromGrid() * glm::dvec4(glm::dvec3(J), 1));
    EXPECT_NEAR(glm::length(mean - centre), 0.0, 1e-12);
  }
}

}  // namespace

namespace jobs {
namespace {

const char* kSpec = R"({"schema_version": "1.0", "job_id": "a", "task": "render", "volume": {"file": "v.vdb"},
  "views": [{"name": "v", "camera": {"position": [0, 0, 5], "look_at": [0, 0, 0], "fov_y_deg": 40, "resolution": [8, 8]}}]
  RENDER })";

ParseResult parse(const std::string& render) {
  std::string text = kSpec;
  text.replace(text.find("RENDER"), 6, render);
  ParseOptions o;
  o.checkFiles = false;
  return parseJobText(text, "a.json", o);
}

TEST(AutoSpec, DefaultsOnWithNothingPinned) {
  const ParseResult r = parse("");
  ASSERT_TRUE(r.spec) << r.report.format();
  EXPECT_TRUE(r.spec->render.automatic);
  EXPECT_EQ(r.spec->render.accuracy, 0.01);
  EXPECT_TRUE(r.spec->render.pinned.empty());
  // The resolved spec fills in every default, says nothing is pinned, and
  // parses back equal (not pinned by its own filled-in values).
  const nlohmann::json j = toJson(*r.spec);
  EXPECT_EQ(j["render"]["steps_per_voxel"], 2.0);
  EXPECT_EQ(j["lighting"]["light_directions"], 256);
  EXPECT_EQ(j["render"]["pinned"], nlohmann::json::array());
  const ParseResult back = parseJobJson(j, "resolved.json", ParseOptions{.checkFiles = false});
  ASSERT_TRUE(back.spec) << back.report.format();
  EXPECT_EQ(*back.spec, *r.spec);
}

TEST(AutoSpec, GivenFieldsArePinnedAndSurviveResolution) {
  const ParseResult r =
      parse(R"(, "lighting": {"light_directions": 64}, "render": {"steps_per_voxel": 1, "accuracy": 0.003})");
  ASSERT_TRUE(r.spec) << r.report.format();
  EXPECT_TRUE(r.spec->render.isPinned("/render/steps_per_voxel"));
  EXPECT_TRUE(r.spec->render.isPinned("/lighting/light_directions"));
  EXPECT_FALSE(r.spec->render.isPinned("/render/early_termination_transmittance"));
  EXPECT_EQ(r.spec->render.accuracy, 0.003);
  const nlohmann::json j = toJson(*r.spec);
  EXPECT_EQ(j["render"]["steps_per_voxel"], 1.0);
  EXPECT_EQ(j["lighting"]["light_directions"], 64);
  EXPECT_EQ(j["render"]["pinned"], (nlohmann::json{"/render/steps_per_voxel", "/lighting/light_directions"}));
  const ParseResult back = parseJobJson(j, "resolved.json", ParseOptions{.checkFiles = false});
  ASSERT_TRUE(back.spec) << back.report.format();
  EXPECT_EQ(*back.spec, *r.spec);
}

TEST(AutoSpec, AnExplicitPinnedListIsTheWholeList) {
  const ParseResult r = parse(R"(, "render": {"steps_per_voxel": 1, "pinned": ["/render/precision"]})");
  ASSERT_TRUE(r.spec) << r.report.format();
  EXPECT_EQ(r.spec->render.pinned, std::vector<std::string>{"/render/precision"});
  EXPECT_FALSE(r.spec->render.isPinned("/render/steps_per_voxel"));
  const ParseResult bad = parse(R"(, "render": {"pinned": ["/render/basis"]})");
  ASSERT_FALSE(bad.spec);
  EXPECT_NE(bad.report.format().find("/render/pinned/0"), std::string::npos) << bad.report.format();
}

TEST(AutoSpec, OffWritesEverySettingAndPinsNothing) {
  const ParseResult r = parse(R"(, "render": {"auto": false, "steps_per_voxel": 3})");
  ASSERT_TRUE(r.spec) << r.report.format();
  EXPECT_FALSE(r.spec->render.automatic);
  EXPECT_TRUE(r.spec->render.pinned.empty());
  const nlohmann::json j = toJson(*r.spec);
  EXPECT_EQ(j["render"]["steps_per_voxel"], 3.0);
  EXPECT_EQ(j["render"]["solve_coarsening"], 1);
  EXPECT_FALSE(j["render"].contains("pinned"));
  const ParseResult back = parseJobJson(j, "resolved.json", ParseOptions{.checkFiles = false});
  ASSERT_TRUE(back.spec);
  EXPECT_EQ(*back.spec, *r.spec);
}

TEST(AutoSpec, SolveRefinementIsCheckedAndRoundTrips) {
  // A stylize job (the base spec renders: refinement is refused there).
  auto stylize = [](const std::string& render) {
    std::string text = kSpec;
    text.replace(text.find("RENDER"), 6, render);
    text.replace(text.find("\"render\", \"volume\""), 8, "\"stylize\"");
    text.replace(text.find("\"resolution\": [8, 8]}"), 21, "\"resolution\": [8, 8]}, \"target\": {\"file\": \"t.exr\"}");
    return parseJobText(text, "a.json", ParseOptions{.checkFiles = false});
  };
  const ParseResult r = stylize(R"(, "render": {"solve_refinement": 2})");
  ASSERT_TRUE(r.spec) << r.report.format();
  EXPECT_EQ(r.spec->render.solveRefinement, 2);
  const ParseResult back = parseJobJson(toJson(*r.spec), "resolved.json", ParseOptions{.checkFiles = false});
  ASSERT_TRUE(back.spec) << back.report.format();
  EXPECT_EQ(*back.spec, *r.spec);
  for (const ParseResult& b : {stylize(R"(, "render": {"solve_refinement": 3})"),
                               stylize(R"(, "render": {"solve_refinement": 2, "solve_coarsening": 2})"),
                               parse(R"(, "render": {"solve_refinement": 2})")}) {
    ASSERT_FALSE(b.spec);
    EXPECT_NE(b.report.format().find("/render/solve_refinement"), std::string::npos) << b.report.format();
  }
}

TEST(AutoSpec, OutOfRangeValuesNameTheField) {
  const ParseResult r = parse(R"(, "render": {"accuracy": 0, "solve_coarsening": 0})");
  ASSERT_FALSE(r.spec);
  const std::string text = r.report.format();
  EXPECT_NE(text.find("/render/accuracy"), std::string::npos) << text;
  EXPECT_NE(text.find("/render/solve_coarsening"), std::string::npos) << text;
}


}  // namespace
}  // namespace jobs
}  // namespace volstyle
