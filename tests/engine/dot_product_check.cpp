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
  scene.computeInscatter(sampleLightDirections(s.environment, {}, s.lightDirections, 2), settings);
  RayOperator op(scene, s.views, settings);
  CpuTwin twin(s.medium, s.environment, s.views, settings);
  twin.setInscatter(toDouble(scene.downloadInscatter()));

  std::vector<double> x(op.unknownSize(lin)), y(op.residualSize());
  for (auto& v : x) v = u(rng);
  for (size_t i = 0; i < y.size(); ++i) y[i] = (i % 4 == 3) ? 0.0 : u(rng);

  DotProductErrors e;
  const auto Wx = twin.applyW(lin, x);
  const auto Wty = twin.applyWt(lin, y);
  e.scale = std::sqrt(dot(Wx, Wx)) * std::sqrt(dot(y, y));
  e.twin = std::abs(dot(Wx, y) - dot(x, Wty)) / e.scale;

  // The device sees x and y rounded to float; its check uses the rounded values.
  std::vector<float> xf(x.begin(), x.end()), yf(y.begin(), y.end());
  vk::DeviceBuffer xb(context(), xf.size() * 4, "x"), yb(context(), yf.size() * 4, "y");
  vk::DeviceBuffer wxb(context(), yf.size() * 4, "Wx"), wtyb(context(), xf.size() * 4, "Wty");
  xb.upload(xf.data(), xf.size() * 4);
  yb.upload(yf.data(), yf.size() * 4);
  op.applyW(lin, xb, wxb);
  op.applyWt(lin, yb, wtyb);
  const auto wx = toDouble(wxb.view<const float>());
  const auto wty = toDouble(wtyb.view<const float>());
  const std::vector<double> xr(xf.begin(), xf.end()), yr(yf.begin(), yf.end());
  e.device = std::abs(dot(wx, yr) - dot(xr, wty)) / (std::sqrt(dot(wx, wx)) * std::sqrt(dot(yr, yr)));
  // The device W is the twin's W, not just some self-consistent pair.
  e.wDeviceVsTwin = relativeRms(Wx, wx);

  std::cout << caseName(lin, settings.basis) << (settings.naive ? " naive" : " fast") << ": dot-product twin "
            << e.twin << ", device " << e.device << "; W device vs twin " << e.wDeviceVsTwin << "\n";
  return e;
}

std::string caseName(Linearisation lin, Basis basis) {
  std::string n = name(lin);
  for (auto& c : n)
    if (c == '+') c = '_';
  return n + (basis == Basis::Box ? "_box" : "_trilinear");
}

}  // namespace volstyle::test
