// Dot-product test <W x, y> = <x, Wᵀ y> for every linearisation and both bases,
// on the device (float, atomics) and on the CPU twin (double).
#include "device_fixture.hpp"

#include "operators/cpu_twin.hpp"
#include "operators/device_scene.hpp"
#include "operators/ray_operator.hpp"
#include "volume/generate.hpp"

#include <cmath>
#include <random>

namespace volstyle::test {
namespace {

struct DotCase {
  Linearisation lin;
  Basis basis;
};

class DotProductTest : public DeviceTest, public ::testing::WithParamInterface<DotCase> {};

double dotD(const std::vector<double>& a, const std::vector<double>& b) {
  double s = 0;
  for (size_t i = 0; i < a.size(); ++i) s += a[i] * b[i];
  return s;
}

TEST_P(DotProductTest, AdjointIsExactTranspose) {
  const auto [lin, basis] = GetParam();
  const uint64_t seed = testSeed();
  std::cout << "seed " << seed << " (replay with VOLSTYLE_SEED=" << seed << ")\n";
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);

  Medium m = proceduralCloud(20, 4.0, 3);
  EnvironmentMap env = EnvironmentMap::constant({1.0f, 0.9f, 0.8f});
  MarchSettings settings{.stepsPerVoxel = 1.5, .basis = basis};
  auto views = ringCameras({0, 0, 0}, 3.5, 25.0, 2, {0, 1, 0}, 40.0, 24, 20, 17.0);

  DeviceScene scene(context(), m, env);
  auto dirs = sampleLightDirections(env, {}, 16, 2);
  scene.computeInscatter(dirs, settings);
  RayOperator op(scene, views, settings);
  CpuTwin twin(m, env, views, settings);
  auto lscat = scene.downloadInscatter();
  twin.setInscatter(std::vector<double>(lscat.begin(), lscat.end()));

  std::vector<double> x(op.unknownSize(lin)), y(op.residualSize());
  for (auto& v : x) v = u(rng);
  for (size_t i = 0; i < y.size(); ++i) y[i] = (i % 4 == 3) ? 0.0 : u(rng);

  // Twin, double precision.
  auto Wx = twin.applyW(lin, x);
  auto Wty = twin.applyWt(lin, y);
  double lhs = dotD(Wx, y), rhs = dotD(x, Wty);
  double scale = std::sqrt(dotD(Wx, Wx)) * std::sqrt(dotD(y, y));
  double twinErr = std::abs(lhs - rhs) / scale;

  // Device, float with atomic accumulation.
  std::vector<float> xf(x.begin(), x.end()), yf(y.begin(), y.end());
  vk::DeviceBuffer xb(context(), xf.size() * 4, "x"), yb(context(), yf.size() * 4, "y");
  vk::DeviceBuffer wxb(context(), yf.size() * 4, "Wx"), wtyb(context(), xf.size() * 4, "Wty");
  xb.upload(xf.data(), xf.size() * 4);
  yb.upload(yf.data(), yf.size() * 4);
  op.applyW(lin, xb, wxb);
  op.applyWt(lin, yb, wtyb);
  auto wx = wxb.view<const float>();
  auto wty = wtyb.view<const float>();
  double dl = 0, dr = 0, nwx = 0;
  for (size_t i = 0; i < y.size(); ++i) {
    dl += double(wx[i]) * yf[i];
    nwx += double(wx[i]) * wx[i];
  }
  for (size_t i = 0; i < x.size(); ++i) dr += double(xf[i]) * wty[i];
  double devErr = std::abs(dl - dr) / (std::sqrt(nwx) * std::sqrt(dotD(y, y)));

  std::cout << name(lin) << (basis == Basis::Box ? " box" : " trilinear") << ": twin " << twinErr << ", device "
            << devErr << "\n";
  EXPECT_GT(scale, 0.0);
  EXPECT_LE(twinErr, 1e-12);
  EXPECT_LE(devErr, 1e-5);
}

INSTANTIATE_TEST_SUITE_P(AllLinearisations, DotProductTest,
                         ::testing::Values(DotCase{Linearisation::Emission, Basis::Trilinear},
                                           DotCase{Linearisation::Emission, Basis::Box},
                                           DotCase{Linearisation::Albedo, Basis::Trilinear},
                                           DotCase{Linearisation::Albedo, Basis::Box},
                                           DotCase{Linearisation::Joint, Basis::Trilinear},
                                           DotCase{Linearisation::Joint, Basis::Box},
                                           DotCase{Linearisation::Extinction, Basis::Trilinear},
                                           DotCase{Linearisation::Extinction, Basis::Box}),
                         [](const auto& info) {
                           std::string n = name(info.param.lin);
                           for (auto& c : n)
                             if (c == '+') c = '_';
                           return n + (info.param.basis == Basis::Box ? "_box" : "_trilinear");
                         });

}  // namespace
}  // namespace volstyle::test
