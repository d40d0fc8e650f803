// The Henyey–Greenstein phase (medium.anisotropy): the formula itself, the
// view-dependent in-scatter fields on the device against the CPU twin, a render
// that follows the scattering angle, and W / Wᵀ staying exact transposes.
#include "device_fixture.hpp"
#include "dot_product_check.hpp"

#include "operators/cpu_twin.hpp"
#include "operators/device_scene.hpp"
#include "operators/ray_operator.hpp"
#include "scene/phase.hpp"
#include "volume/generate.hpp"
#include "volume/resample.hpp"
#include "volume/vdb_io.hpp"
#include "vdb_read_error.hpp"

#include <openvdb/openvdb.h>

#include <cmath>
#include <filesystem>
#include <numbers>

namespace volstyle::test {
namespace {

std::vector<double> toDouble(std::span<const float> v) { return {v.begin(), v.end()}; }

// Over the sphere, 4pi p_HG averages to 1 and its mean cosine is g (the
// definition of the asymmetry): the sphere's mean is the mean over cos theta
// uniform in [-1, 1] (d omega = d phi d cos theta), midpoint rule, 20000 bands.
TEST(Phase, HenyeyGreensteinIsNormalisedAndItsMeanCosineIsG) {
  for (double g : {-0.5, 0.0, 0.3, 0.8, 0.9}) {
    const int n = 20000;
    double mean = 0, meanCos = 0;
    for (int i = 0; i < n; ++i) {
      const double c = -1.0 + (i + 0.5) * 2.0 / n;
      mean += hgOverIsotropic(g, c) / n;
      meanCos += c * hgOverIsotropic(g, c) / n;
    }
    std::cout << "g " << g << ": mean of 4pi p " << mean << ", mean cosine " << meanCos << "\n";
    EXPECT_NEAR(mean, 1.0, 1e-4);
    EXPECT_NEAR(meanCos, g, 1e-4);
  }
  // Looking into the light (1 + g) / (1 - g)², away from it (1 - g) / (1 + g)².
  EXPECT_NEAR(hgOverIsotropic(0.7, 1.0), 1.7 / 0.09, 1e-12);
  EXPECT_NEAR(hgOverIsotropic(0.7, -1.0), 0.3 / 2.89, 1e-12);
  EXPECT_FALSE(validAnisotropy(1.0));
  EXPECT_FALSE(validAnisotropy(-1.0));
  EXPECT_FALSE(validAnisotropy(std::nan("")));
  EXPECT_TRUE(validAnisotropy(0.95));
}

std::vector<Camera> ring(const Medium& m, int count, int res) {
  glm::dvec3 lo(m.grid.worldFromGrid() * glm::dvec4(0, 0, 0, 1));
  glm::dvec3 hi(m.grid.worldFromGrid() * glm::dvec4(glm::dvec3(m.grid.dims()), 1));
  const double r = glm::length(hi - lo) * 0.5;
  return ringCameras((lo + hi) * 0.5, r * 2.4, 20.0, count, {0, 1, 0}, 45.0, res, res, 10.0);
}

// Ten viewers (two device passes of kViewersPerPass) with g = 0.7, fp32 and
// fp16 in-scatter storage: every field as the twin computes it, and the fields
// really differ between viewers.
TEST_F(DeviceTest, AnisotropicInscatterMatchesTwinPerViewer) {
  Medium m = proceduralCloud(24, 5.0);
  m.anisotropy = 0.7;
  std::vector<glm::vec3> px(32 * 16);
  for (size_t i = 0; i < px.size(); ++i) px[i] = glm::vec3(0.2f + 0.01f * (i % 32), 0.5f, 1.0f - 0.03f * (i / 32));
  const EnvironmentMap env = EnvironmentMap::fromPixels(32, 16, px, 1.5f, 0.0, UpAxis::Y);
  const auto dirs = sampleLightDirections(env, {{{1, 1, 0}, {2, 2, 2}}}, 24, 5);
  const std::vector<Camera> viewers = ring(m, 10, 8);
  for (Precision lscatStorage : {Precision::Fp32, Precision::Fp16}) {
    MarchSettings settings;
    settings.storage.lscat = lscatStorage;
    DeviceScene scene(context(), m, env, settings.storage);
    scene.computeInscatter(dirs, settings, viewers);
    ASSERT_EQ(scene.inscatterFieldCount(), viewers.size());
    CpuTwin twin(m, env, viewers, settings);
    const auto ref = twin.computeInscatter(dirs);
    const auto dev = toDouble(scene.downloadInscatter());
    ASSERT_EQ(ref.size(), dev.size());
    const double err = relativeRms(ref, dev);
    const size_t field = m.grid.slotCount() * 3;
    const std::vector<double> first(ref.begin(), ref.begin() + field), last(ref.end() - field, ref.end());
    const double spread = relativeRms(first, last);
    std::cout << "anisotropic in-scatter (" << (lscatStorage == Precision::Fp16 ? "fp16" : "fp32")
              << "), 10 viewers: relative RMS device vs twin " << err << "; viewer 0 vs viewer 9 " << spread << "\n";
    EXPECT_LE(err, lscatStorage == Precision::Fp16 ? 1e-3 : 1e-5);
    EXPECT_GT(spread, 0.05);
    EXPECT_EQ(scene.inscatterFieldOf(viewers[9]), 9u);
  }
}

// A thin box lit by one directional light, seen from far away at scattering
// angles 20°, 90° and 160°: the centre pixel's in-scattered radiance with g = 0.6
// over the same with g = 0 is 4pi p_HG(cos theta) (the shadowing cancels; the
// voxels on the ray all see the camera along it). Device and twin.
TEST_F(DeviceTest, AnisotropicRenderFollowsTheScatteringAngle) {
  Medium m = homogeneousBox(8, 0.5, 0.1);  // optical depth 0.4 across
  m.setConstantAlbedo(glm::vec3(1.0f));
  const EnvironmentMap black = EnvironmentMap::constant(glm::vec3(0.0f));
  const glm::dvec3 towardLight = glm::normalize(glm::dvec3(0.0, 0.0, 1.0));
  const std::vector<DirectionalLight> sun = {{towardLight, {3.0, 3.0, 3.0}}};
  const auto dirs = sampleLightDirections(black, sun, 0, 1);
  for (double thetaDeg : {20.0, 90.0, 160.0}) {
    const double th = glm::radians(thetaDeg);
    // The camera ray's direction d has dot(towardLight, d) = cos theta.
    const glm::dvec3 d(std::sin(th), 0.0, std::cos(th));
    const std::vector<Camera> cam = {Camera::lookAt(-d * 40.0, {0, 0, 0}, {0, 1, 0}, 1.0, 1, 1)};
    auto centre = [&](double g, bool device) {
      Medium mg = m;
      mg.anisotropy = g;
      MarchSettings s{.stepsPerVoxel = 8.0};
      if (!device) {
        CpuTwin twin(mg, black, cam, s);
        twin.computeInscatter(dirs);
        return twin.render()[0];
      }
      DeviceScene scene(context(), mg, black);
      scene.computeInscatter(dirs, s, cam);
      RayOperator op(scene, cam, s);
      vk::DeviceBuffer out(context(), op.residualSize() * 4, "px");
      op.render(out);
      return double(out.view<const float>()[0]);
    };
    const double expected = hgOverIsotropic(0.6, std::cos(th));
    const double twin = centre(0.6, false) / centre(0.0, false);
    const double dev = centre(0.6, true) / centre(0.0, true);
    std::cout << "scattering angle " << thetaDeg << " deg: L(g=0.6)/L(g=0) twin " << twin << ", device " << dev
              << ", 4pi p_HG " << expected << "\n";
    EXPECT_NEAR(twin / expected, 1.0, 2e-3);
    EXPECT_NEAR(dev / expected, 1.0, 2e-3);
  }
}

// W and Wᵀ with g = 0.7 (fixed fields per view): exact transposes on the twin
// and the device, and the device's W and Wᵀ those of the twin. Fast path (texel
// loads of each view's field, the cell gather reading each view's corners)
// and naive.
TEST_F(DeviceTest, AnisotropicAdjointIsExactTranspose) {
  DotProductScene s = standardDotProductScene();
  s.medium.anisotropy = 0.7;
  {
    DeviceScene scene(context(), s.medium, s.environment);
    scene.computeInscatter(sampleLightDirections(s.environment, {}, 4, 2), {}, s.views);
    RayOperator op(scene, s.views, {.stepsPerVoxel = 1.5});
    std::cout << "fast path with g = 0.7: texel loads " << op.texelLoads() << ", gathered Wt "
              << op.gathersAdjoint(Linearisation::Albedo) << "\n";
    if (context().texelFieldLoads()) {  // lavapipe and the GPUs we know offer them
      EXPECT_TRUE(op.texelLoads());
      EXPECT_TRUE(op.gathersAdjoint(Linearisation::Albedo));
    }
  }
  for (bool naive : {false, true})
    for (Linearisation lin : {Linearisation::Albedo, Linearisation::Joint, Linearisation::Emission}) {
      const DotProductErrors e = checkDotProduct(s, {.stepsPerVoxel = 1.5, .naive = naive}, lin);
      EXPECT_GT(e.scale, 0.0);
      EXPECT_LE(e.twin, 1e-12);
      EXPECT_LE(e.device, 1e-5);
      EXPECT_LE(e.wDeviceVsTwin, 1e-4);
      EXPECT_LE(e.wtDeviceVsTwin, 1e-4);
    }
}

// The phase really reaches W: with g = 0.7 the albedo operator differs from the
// isotropic one by far more than the device/twin gap.
TEST_F(DeviceTest, AnisotropyChangesTheAlbedoOperator) {
  DotProductScene iso = standardDotProductScene(), aniso = standardDotProductScene();
  aniso.medium.anisotropy = 0.7;
  MarchSettings s{.stepsPerVoxel = 1.5};
  auto wOfOnes = [&](const DotProductScene& sc) {
    CpuTwin twin(sc.medium, sc.environment, sc.views, s);
    twin.computeInscatter(sampleLightDirections(sc.environment, {{{1, 1, 0}, {2, 2, 2}}}, sc.lightDirections, 2));
    return twin.applyW(Linearisation::Albedo, std::vector<double>(twin.unknownSize(Linearisation::Albedo), 1.0));
  };
  const double change = relativeRms(wOfOnes(iso), wOfOnes(aniso));
  std::cout << "W(albedo = 1): g = 0.7 vs isotropic, relative RMS " << change << "\n";
  EXPECT_GT(change, 0.05);
}


// volume.anisotropy_grid: g per voxel. Device and twin agree on a field that
// varies from -0.6 to 0.8 across the cloud; a constant field is the scalar g;
// the solve grids' resampling keeps it.
TEST_F(DeviceTest, AnisotropyGridMatchesTheTwinAndAConstantGridIsTheScalar) {
  Medium m = proceduralCloud(24, 5.0);
  m.anisotropyField = VoxelField(m.grid, 1, 0.0f);
  for (uint32_t s = 0; s < m.grid.slotCount(); ++s)
    m.anisotropyField.at(s) = float(0.1 + 0.7 * std::sin(0.4 * m.grid.voxelOfSlot(s).x));
  ASSERT_TRUE(m.anisotropic());
  const EnvironmentMap env = EnvironmentMap::constant(glm::vec3(0.4f, 0.5f, 0.7f));
  const auto dirs = sampleLightDirections(env, {{{1, 1, 0}, {2, 2, 2}}}, 24, 5);
  const std::vector<Camera> viewers = ring(m, 3, 8);
  MarchSettings settings;
  DeviceScene scene(context(), m, env, settings.storage);
  scene.computeInscatter(dirs, settings, viewers);
  ASSERT_EQ(scene.inscatterFieldCount(), viewers.size());
  CpuTwin twin(m, env, viewers, settings);
  const auto ref = twin.computeInscatter(dirs);
  const double err = relativeRms(ref, toDouble(scene.downloadInscatter()));
  // The same medium with one g everywhere (the field's mean): how much the grid matters.
  Medium uniform = m;
  double mean = 0;
  for (float g : m.anisotropyField.values) mean += g / double(m.anisotropyField.values.size());
  uniform.anisotropyField = {};
  uniform.anisotropy = mean;
  const double fromMean = relativeRms(ref, CpuTwin(uniform, env, viewers, settings).computeInscatter(dirs));
  std::cout << "anisotropy grid (g " << -0.6 << " .. " << 0.8 << "): relative RMS device vs twin " << err
            << "; vs one g = " << mean << " everywhere " << fromMean << "\n";
  EXPECT_LE(err, 1e-5);
  EXPECT_GT(fromMean, 0.02);

  Medium constant = m, scalar = m;
  constant.anisotropyField.values.assign(m.grid.slotCount(), 0.7f);
  scalar.anisotropyField = {};
  scalar.anisotropy = 0.7f;  // the float the field holds
  DeviceScene a(context(), constant, env, settings.storage), b(context(), scalar, env, settings.storage);
  a.computeInscatter(dirs, settings, viewers);
  b.computeInscatter(dirs, settings, viewers);
  EXPECT_EQ(a.downloadInscatter(), b.downloadInscatter());

  for (const Medium& r : {coarsenMedium(constant, 2), refineMedium(constant, 2)}) {
    ASSERT_EQ(r.anisotropyField.values.size(), r.grid.slotCount());
    for (uint32_t s = 0; s < r.grid.slotCount(); ++s)
      if (r.sigmaT.at(s) > 0) {
        ASSERT_NEAR(r.anisotropyField.at(s), 0.7f, 1e-6f);
      }
  }
  const Medium coarse = coarsenMedium(m, 2);
  const auto [lo, hi] = std::minmax_element(coarse.anisotropyField.values.begin(), coarse.anisotropyField.values.end());
  EXPECT_GE(*lo, -0.6f - 1e-6f);
  EXPECT_LE(*hi, 0.8f + 1e-6f);
}

// The grid written with the result reads back as the same g; a grid of the
// wrong type, a g outside (-1, 1) and a missing grid are refused naming the grid.
TEST(AnisotropyGrid, RoundTripsThroughVdbAndBadGridsAreRefused) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / ("volstyle_phase_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  Medium m = proceduralCloud(16, 5.0);
  m.anisotropyField = VoxelField(m.grid, 1, 0.0f);
  for (uint32_t s = 0; s < m.grid.slotCount(); ++s) m.anisotropyField.at(s) = 0.05f * float(s % 13);
  const fs::path file = dir / "phase.vdb";
  writeVdb(file, m);
  const Medium back = readVdb(file, {.anisotropyGrid = "anisotropy"});
  size_t compared = 0;
  for (uint32_t s = 0; s < m.grid.slotCount(); ++s) {
    if (!(m.sigmaT.at(s) > 0)) continue;
    const uint32_t t = back.grid.slot(m.grid.voxelOfSlot(s) + m.grid.indexOrigin() - back.grid.indexOrigin());
    ASSERT_NE(t, kInvalidSlot);
    ASSERT_EQ(back.anisotropyField.at(t), m.anisotropyField.at(s));
    ++compared;
  }
  EXPECT_GT(compared, 100u);

  const std::string wrongType = readVdbError(file, {.anisotropyGrid = "albedo"});
  EXPECT_NE(wrongType.find("grid 'albedo' (vec3s) for the anisotropy must be a float, double or half scalar grid"),
            std::string::npos)
      << wrongType;
  const std::string outOfRange = readVdbError(file, {.densityScale = 1.0, .anisotropyGrid = "density"});
  EXPECT_NE(outOfRange.find("grid 'density' (anisotropy) is"), std::string::npos) << outOfRange;
  EXPECT_NE(outOfRange.find("must be finite and in (-1, 1)"), std::string::npos) << outOfRange;
  const std::string missing = readVdbError(file, {.anisotropyGrid = "phase"});
  EXPECT_NE(missing.find("no grid named 'phase'"), std::string::npos) << missing;
  std::cout << wrongType << "\n" << outOfRange << "\n" << missing << "\n";
  fs::remove_all(dir);
}

}  // namespace
}  // namespace volstyle::test
