// volstyle_bench_regularization: which regularisation weights a default should
// be, measured on consistent recovery problems (not a test; it prints tables).
//
// Each case: a real volume from tests/data, a known ground-truth field
// (emission, albedo or both: a smooth pattern), targets rendered by volstyle
// from it from 2 training views (so a perfect solve exists; a second variant
// adds 2 % Gaussian noise), a solve from the job's start (the medium as read:
// emission 0, albedo 0.8), and a sweep of (Laplacian, prior) weights in the
// data-relative reading (StylizeSettings::RegularisationScale::Data, what
// jobs use), plus the paper's absolute 2^-9 / 2^-9 (volstyle's old default).
// Errors (relative RMS): the solved field against the truth over the voxels
// that matter; 2 held-out views (never seen by the solve) against the truth's
// renders; the target views' residual. The summary divides each weight's
// error by the best weight's on the same problem (geometric mean and worst
// case over the problems). Also, per case, the same weights with the lighting
// 8x brighter and views at twice the resolution (scale-free: a weight should
// mean the same there; the finer views also constrain more).
//
//   build/tests/bench/volstyle_bench_regularization --quick                      # ~25 min on 2 cores
//   build/tests/bench/volstyle_bench_regularization --quick --cases "gaffer albedo,hydrogen emission"
#include "stylize/stylize.hpp"
#include "vk/context.hpp"
#include "volume/vdb_io.hpp"

#include <CLI/CLI.hpp>
#include <fmt/format.h>

#include <cmath>
#include <filesystem>
#include <iostream>
#include <map>

using namespace volstyle;

namespace {

struct Case {
  std::string name, volume, environment;
  Linearisation unknowns;
  std::string densityGrid = "density";
};

double relRms(const std::vector<double>& truth, const std::vector<double>& got) {
  double num = 0, den = 0;
  for (size_t i = 0; i < truth.size(); ++i) {
    num += (got[i] - truth[i]) * (got[i] - truth[i]);
    den += truth[i] * truth[i];
  }
  return std::sqrt(num / std::max(den, 1e-300));
}

std::vector<double> rgbOf(const std::vector<ImageRGBA>& imgs) {
  std::vector<double> out;
  for (const auto& im : imgs)
    for (size_t p = 0; p < im.rgba.size() / 4; ++p)
      for (int c = 0; c < 3; ++c) out.push_back(im.rgba[p * 4 + c]);
  return out;
}

// The solved field(s) over the voxels that matter.
std::vector<double> fieldOf(const Medium& m, Linearisation lin, const std::vector<uint8_t>& matters) {
  std::vector<double> out;
  for (uint32_t s = 0; s < m.grid.slotCount(); ++s) {
    if (!matters[s]) continue;
    for (int c = 0; c < 3; ++c) {
      if (lin == Linearisation::Emission || lin == Linearisation::Joint) out.push_back(m.emission.at(s, c));
      if (lin == Linearisation::Albedo || lin == Linearisation::Joint) out.push_back(m.albedo.at(s, c));
    }
  }
  return out;
}

// A smooth ground truth: warm emission bands, albedo cooler on one side.
Medium truthOf(const Medium& m, Linearisation lin) {
  Medium t = m;
  glm::dvec3 d(m.grid.dims());
  for (uint32_t s = 0; s < m.grid.slotCount(); ++s) {
    glm::dvec3 u = glm::dvec3(m.grid.voxelOfSlot(s)) / d;
    if (lin == Linearisation::Emission || lin == Linearisation::Joint) {
      const double band = 0.5 + 0.5 * std::sin(6.0 * u.x + 4.0 * u.y);
      t.emission.at(s, 0) = float(0.6 * band);
      t.emission.at(s, 1) = float(0.25 * band);
      t.emission.at(s, 2) = float(0.05 * band);
    }
    if (lin == Linearisation::Albedo || lin == Linearisation::Joint) {
      const double side = 0.45 + 0.5 * u.z;
      t.albedo.at(s, 0) = float(0.95 * side);
      t.albedo.at(s, 1) = float(0.85 * side);
      t.albedo.at(s, 2) = float(0.9);
    }
  }
  return t;
}

struct Outcome {
  double field = NAN, heldout = NAN, target = NAN;
  int iterations = 0;
};


// Adds Gaussian noise of σ = `relative` × the mean target value (fixed seed).
void addNoise(std::vector<ImageRGBA>& imgs, double relative, uint32_t seed) {
  double sum = 0;
  size_t n = 0;
  for (const auto& im : imgs)
    for (size_t p = 0; p < im.rgba.size() / 4; ++p)
      for (int c = 0; c < 3; ++c) sum += im.rgba[p * 4 + c], ++n;
  const double sigma = relative * sum / double(std::max<size_t>(n, 1));
  uint64_t state = seed * 0x9E3779B97F4A7C15ull + 1;
  auto uniform = [&] {
    state = state * 6364136223846793005ull + 1442695040888963407ull;
    return (double((state >> 11) & ((1ull << 53) - 1)) + 0.5) / double(1ull << 53);
  };
  for (auto& im : imgs)
    for (size_t p = 0; p < im.rgba.size() / 4; ++p)
      for (int c = 0; c < 3; ++c) {
        const double g = std::sqrt(-2.0 * std::log(uniform())) * std::cos(2.0 * M_PI * uniform());
        im.rgba[p * 4 + c] = float(std::max(0.0, im.rgba[p * 4 + c] + sigma * g));
      }
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"volstyle regularisation weights on consistent recovery problems"};
  const std::string data = VOLSTYLE_TEST_DATA;
  bool quick = false;
  int iterations = 40;
  double noise = 0.02;
  std::string device, only;
  app.add_flag("--quick", quick, "24-voxel grids, 32^2 views");
  app.add_option("--cases", only, "comma-separated case names to run (default: all)");
  app.add_option("--iterations", iterations, "solver iteration limit (tolerance 1e-4)")->capture_default_str();
  app.add_option("--noise", noise, "noise of the noisy variants, relative to the mean target value")->capture_default_str();
  app.add_option("--device", device, "Vulkan device selector");
  CLI11_PARSE(app, argc, argv);
  std::cout.setf(std::ios::unitbuf);

  const std::vector<Case> cases = {
      {"smoke albedo", data + "/usd_smoke_000002.vdb", data + "/rooftop_small.hdr", Linearisation::Albedo, "density"},
      {"fire emission", data + "/usd_densityAndHeat.vdb", data + "/rooftop_small.hdr", Linearisation::Emission, "density"},
      {"cloud joint", data + "/arnold_grids_3xdensity.vdb", data + "/StinsonBeach.hdr", Linearisation::Joint, "density#1"},
      {"gaffer albedo", data + "/gaffer_smoke.vdb", data + "/StinsonBeach.hdr", Linearisation::Albedo, "density"},
      {"hydrogen emission", data + "/scivis_hydrogen_posdensity.vdb", data + "/StinsonBeach.hdr", Linearisation::Emission, "posdensity"},
  };
  // (Laplacian, prior) pairs: the Laplacian alone along its range, then the
  // prior added to the paper's Laplacian weight.
  const double p9 = std::ldexp(1.0, -9);
  const std::vector<std::pair<double, double>> pairs{
      {0, 0}, {std::ldexp(1.0, -12), 0}, {p9, 0}, {std::ldexp(1.0, -6), 0}, {std::ldexp(1.0, -3), 0},
      {p9, std::ldexp(1.0, -15)}, {p9, std::ldexp(1.0, -12)}, {p9, p9}};
  const int res = quick ? 24 : 32, px = quick ? 32 : 64;
  volstyle::vk::Context ctx(volstyle::vk::ContextOptions{.deviceSelector = device});
  std::cout << fmt::format("{} iterations at most (tolerance 1e-4), grids of longest side {}, 2 training + 2 held-out "
                           "views of {}^2; noisy variants: +{:.0f}% Gaussian noise on the targets\n",
                           iterations, res, px, 100 * noise);
  std::cout << "case                      scale     laplacian  prior      field_err  heldout_err  target_res  iters\n";

  // (scale, laplacian, prior) -> per problem held-out error; the best per problem.
  using Key = std::tuple<std::string, double, double>;
  std::map<Key, std::vector<double>> heldoutOf, fieldOf_;
  std::vector<double> bestHeld, bestField;
  std::vector<std::string> problems;
  std::vector<std::string> invariance;
  for (const Case& c : cases) {
    if (!only.empty() && ("," + only + ",").find("," + c.name + ",") == std::string::npos) continue;
    if (!std::filesystem::exists(c.volume)) {
      std::cout << c.name << ": " << c.volume << " not found, skipped\n";
      continue;
    }
    Medium m = readVdb(c.volume, {.densityGrid = c.densityGrid, .maxResolution = res});
    glm::dvec3 d(m.grid.dims());
    glm::dvec3 lo(m.grid.worldFromGrid() * glm::dvec4(0, 0, 0, 1)), hi(m.grid.worldFromGrid() * glm::dvec4(d, 1));
    const double radius = glm::length(hi - lo) * 0.5, dist = radius / std::sin(glm::radians(20.0));
    const Medium truth = truthOf(m, c.unknowns);
    const Medium& start = m;  // the job's start: the medium as read (emission 0, default albedo 0.8)
    const auto matters = voxelsThatMatter(m, Basis::Trilinear);
    const auto truthField = fieldOf(truth, c.unknowns, matters);

    auto run = [&](float envScale, int viewPx, bool noisy, StylizeSettings::RegularisationScale scale, double lap,
                   double prior) {
      const EnvironmentMap env = EnvironmentMap::load(c.environment, envScale, 0.0, UpAxis::Y);
      auto train = ringCameras((lo + hi) * 0.5, dist, 15.0, 2, {0, 1, 0}, 40.0, viewPx, viewPx, 30.0);
      auto held = ringCameras((lo + hi) * 0.5, dist, 40.0, 2, {0, 1, 0}, 40.0, viewPx, viewPx, 75.0);
      StylizeSettings s;
      s.unknowns = c.unknowns;
      s.maxIterations = iterations;
      s.tolerance = 1e-4;
      s.regularisation = {lap, 0.0, prior};
      s.regularisationScale = scale;
      auto trainImgs = renderViews(ctx, truth, env, {}, train, s.march, s.lightDirections);
      if (noisy) addNoise(trainImgs, noise, 7);
      std::vector<TargetView> targets;
      for (size_t i = 0; i < train.size(); ++i) targets.push_back({"v" + std::to_string(i), train[i], trainImgs[i], {}});
      StylizeResult r = stylize(ctx, start, env, {}, targets, s);
      Outcome o;
      o.field = relRms(truthField, fieldOf(r.medium, c.unknowns, matters));
      o.target = r.finalTargetResidual;
      o.iterations = int(r.report.log.size()) - 1;
      o.heldout = relRms(rgbOf(renderViews(ctx, truth, env, {}, held, s.march, s.lightDirections)),
                         rgbOf(renderViews(ctx, r.medium, env, {}, held, s.march, s.lightDirections)));
      return o;
    };
    for (bool noisy : {false, true}) {
      const std::string problem = c.name + (noisy ? " +noise" : "");
      problems.push_back(problem);
      double bh = INFINITY, bf = INFINITY;
      for (auto scale : {StylizeSettings::RegularisationScale::Data, StylizeSettings::RegularisationScale::Absolute}) {
        const std::string scaleName = scale == StylizeSettings::RegularisationScale::Data ? "data" : "absolute";
        for (const auto& [lap, prior] : pairs) {
            // Absolute: the old default and its neighbours only (the sweep is for the data reading).
            if (scale == StylizeSettings::RegularisationScale::Absolute &&
                !(lap == prior && lap == std::ldexp(1.0, -9)))
              continue;
            const Outcome o = run(1.0f, px, noisy, scale, lap, prior);
            std::cout << fmt::format("{:<25} {:<9} {:<10.3g} {:<10.3g} {:<10.4f} {:<12.4f} {:<11.4f} {}\n", problem,
                                     scaleName, lap, prior, o.field, o.heldout, o.target, o.iterations);
            heldoutOf[{scaleName, lap, prior}].push_back(o.heldout);
            fieldOf_[{scaleName, lap, prior}].push_back(o.field);
            bh = std::min(bh, o.heldout);
            bf = std::min(bf, o.field);
            // Scale-free: the same weights with 8x the light and views at twice the resolution.
            if (!noisy && lap == p9 && prior == p9) {
              const Outcome o2 = run(8.0f, 2 * px, false, scale, lap, prior);
              invariance.push_back(fmt::format("{:<18} {:<9} 2^-9/2^-9: field error {:.4f} -> {:.4f} ({:+.1f}%), "
                                               "held-out {:.4f} -> {:.4f} ({:+.1f}%)",
                                               c.name, scaleName, o.field, o2.field, 100.0 * (o2.field / o.field - 1.0),
                                               o.heldout, o2.heldout, 100.0 * (o2.heldout / o.heldout - 1.0)));
            }
        }
      }
      bestHeld.push_back(bh);
      bestField.push_back(bf);
    }
  }
  std::cout << "\nscale-free check (8x light, views at 2x resolution, same weights):\n";
  for (const auto& line : invariance) std::cout << "  " << line << "\n";
  std::cout << "\nper weight, over the " << problems.size()
            << " problems: held-out error / the best weight's (geometric mean, worst), field error likewise\n";
  std::cout << "  scale     laplacian  prior      heldout_gmean heldout_worst field_gmean field_worst\n";
  for (const auto& [key, held] : heldoutOf) {
    const auto& field = fieldOf_[key];
    double lh = 0, wh = 0, lf = 0, wf = 0;
    for (size_t i = 0; i < held.size(); ++i) {
      lh += std::log(held[i] / bestHeld[i]);
      wh = std::max(wh, held[i] / bestHeld[i]);
      lf += std::log(field[i] / bestField[i]);
      wf = std::max(wf, field[i] / bestField[i]);
    }
    std::cout << fmt::format("  {:<9} {:<10.3g} {:<10.3g} {:<13.3f} {:<13.3f} {:<11.3f} {:.3f}\n", std::get<0>(key),
                             std::get<1>(key), std::get<2>(key), std::exp(lh / held.size()), wh,
                             std::exp(lf / field.size()), wf);
  }
  return 0;
}
