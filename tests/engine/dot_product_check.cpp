#include "dot_product_check.hpp"

#include "device_fixture.hpp"

#include "operators/cpu_twin.hpp"
#include "operators/device_scene.hpp"
#include "vk/buffer.hpp"
#include "volume/generate.hpp"

#include <cmath>
#include <iostream>
#include <random>

namespace volstyle::test {
namespace {

double dot(const std::vector<double>& a, const std::vector<double>& b) {
  double s = 0;
  for (size_t i = 0; i < a.size(); ++i) s += a[i] * b[i];
  return s;
}

std::vector<double> toDouble(std::span<const float> v) { return {v.begin(), v.end()}; }

}  // namespace

DotProductScene standardDotProductScene() {
  return {proceduralCloud(20, 4.0, 3), EnvironmentMap::constant({1.0f, 0.9f, 0.8f}),
          ringCameras({0, 0, 0}, 3.5, 25.0, 2, {0, 1, 0}, 40.0, 24, 20, 17.0)};
}

DotProductErrors checkDotProduct(const DotProductScene& s, const MarchSettings& settings, Linearisation lin) {
  const uint64_t seed = testSeed();
  std::cout << "seed " << seed << " (replay with VOLSTYLE_SEED=" << seed << ")\n";
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);

  DeviceScene scene(context(), s.medium, s.environment);
  scene.computeInscatter(sampleLightDirections(s.environment, {}, s.lightDirections, 2), settings, s.views);
  if (!s.multipleScattering.empty()) scene.setMultipleScattering(s.multipleScattering, s.multipleScatteringMoment);
  RayOperator op(scene, s.views, settings);
  CpuTwin twin(s.medium, s.environment, s.views, settings);
  twin.setInscatter(toDouble(scene.downloadInscatter()));

  std::vector<float> xf(op.unknownSize(lin)), yf(op.residualSize());
  for (auto& v : xf) v = float(u(rng));
  for (size_t i = 0; i < yf.size(); ++i) yf[i] = (i % 4 == 3) ? 0.0f : float(u(rng));
  const std::vector<double> x(xf.begin(), xf.end()), y(yf.begin(), yf.end());

  DotProductErrors e;
  const auto Wx = twin.applyW(lin, x);
  const auto Wty = twin.applyWt(lin, y);
  e.scale = std::sqrt(dot(Wx, Wx)) * std::sqrt(dot(y, y));
  e.twin = std::abs(dot(Wx, y) - dot(x, Wty)) / e.scale;

  vk::DeviceBuffer xb(context(), xf.size() * 4, "x"), yb(context(), yf.size() * 4, "y");
  vk::DeviceBuffer wxb(context(), yf.size() * 4, "Wx"), wtyb(context(), xf.size() * 4, "Wty");
  xb.upload(xf.data(), xf.size() * 4);
  yb.upload(yf.data(), yf.size() * 4);
  op.applyW(lin, xb, wxb);
  op.applyWt(lin, yb, wtyb);
  const auto wx = toDouble(wxb.view<const float>());
  const auto wty = toDouble(wtyb.view<const float>());
  e.device = std::abs(dot(wx, y) - dot(x, wty)) / (std::sqrt(dot(wx, wx)) * std::sqrt(dot(y, y)));
  // The device operators are the twin's, not just some self-consistent pair.
  e.wDeviceVsTwin = relativeRms(Wx, wx);
  e.wtDeviceVsTwin = relativeRms(Wty, wty);

  std::cout << caseName(lin, settings.basis) << (settings.naive ? " naive" : " fast") << ": dot-product twin "
            << e.twin << ", device " << e.device << "; device vs twin: W " << e.wDeviceVsTwin << ", Wt "
            << e.wtDeviceVsTwin << "\n";
  return e;
}

std::string caseName(Linearisation lin, Basis basis) {
  std::string n = name(lin);
  for (auto& c : n)
    if (c == '+') c = '_';
  return n + (basis == Basis::Box ? "_box" : "_trilinear");
}

}  // namespace volstyle::test
