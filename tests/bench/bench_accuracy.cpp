// volstyle_bench_accuracy: the speed-vs-accuracy chart (issue 7 item 5). Not a
// test; it measures every knob that trades speed for accuracy on a real volume
// in one run and writes a CSV and a chart (x: time, y: error, log-log; each point
// labelled, the default ringed, the Pareto front drawn).
//
// Scene: tests/data/gaffer_smoke.vdb resampled to a longest side of 40 voxels
// (--quick: 24), environment rooftop_small.hdr, 4 training views and 2 held-out
// views (48^2; --quick 32^2).
//
// Knobs swept: traversal (march | exact), basis (trilinear | box), steps per
// voxel, light directions, solver iterations, storage precision (fp32 | fp16:
// every field and the unknowns as halves, forced, engine/operators/storage_precision.hpp).
// Errors (relative RMS over RGB):
//  forward   the device render (the config's own in-scatter and march) against
//            the converged reference of the same basis: the double-precision CPU
//            twin with exact traversal (trilinear: 16 Gauss parts per cell),
//            in-scatter from 1024 light directions (4x the default) with exact traversal (computed
//            on the device: it matches the twin to ~1e-7, tests/accuracy);
//            also, as march_error, the config's camera march in the double twin
//            with the reference's in-scatter: the quadrature error alone, whose
//            fitted order in h is printed;
//            time = in-scatter + 20 x (W + Wᵀ), joint emission+albedo, medians of
//            --repeats runs;
//  target    the solve's final target-view residual (stylize's finalTargetResidual);
//  held-out  consistent synthetic targets: a ground-truth volume (the smoke with
//            a patterned emission and albedo) rendered by the reference from the
//            training views is solved for from the original smoke; the result is
//            rendered by the reference from 2 views the solve never saw and
//            compared with the ground truth's renders. time = stylize wall time.
//
//   build/tests/bench/volstyle_bench_accuracy --out docs            # full: ~10 min on 2 cores
//   build/tests/bench/volstyle_bench_accuracy --quick --out /tmp/q  # ~2 min
#include "operators/cpu_twin.hpp"
#include "operators/device_scene.hpp"
#include "operators/ray_operator.hpp"
#include "report/pareto_chart.hpp"
#include "stylize/stylize.hpp"
#include "vk/buffer.hpp"
#include "vk/context.hpp"
#include "volume/vdb_io.hpp"

#include <CLI/CLI.hpp>
#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iostream>

using namespace volstyle;

namespace {

enum Group { MarchTrilinear, ExactTrilinear, MarchBox, ExactBox };
const std::vector<std::string> kGroupNames = {"march, trilinear", "exact, trilinear", "march, box", "exact, box"};

struct Config {
  Traversal traversal = Traversal::March;
  Basis basis = Basis::Trilinear;
  double stepsPerVoxel = 2.0;
  int lights = 256;
  int iterations = 20;
  Precision precision = Precision::Fp32;
  bool isDefault() const {  // what a job gets without a render section (jobs/spec/spec.hpp RenderSettings, StylizeSettings)
    return traversal == Traversal::March && basis == Basis::Trilinear && stepsPerVoxel == 2.0 && lights == 256 &&
           iterations == 20 && precision == Precision::Fp32;
  }
  int group() const {
    return basis == Basis::Trilinear ? (traversal == Traversal::March ? MarchTrilinear : ExactTrilinear)
                                     : (traversal == Traversal::March ? MarchBox : ExactBox);
  }
  MarchSettings march() const {
    MarchSettings m{.stepsPerVoxel = stepsPerVoxel, .basis = basis, .traversal = traversal};
    m.storage = StoragePrecision::uniform(precision);
    return m;
  }
  std::string label(bool withIterations) const {
    std::string s = traversal == Traversal::Exact && basis == Basis::Box ? "exact" : fmt::format("{:g} spv", stepsPerVoxel);
    if (lights != 256) s += fmt::format(", {} lights", lights);
    if (withIterations && iterations != 20) s += fmt::format(", {} it", iterations);
    if (precision == Precision::Fp16) s += ", fp16";
    return s;
  }
};

struct Row {
  std::string sweep;
  Config c;
  double inscatter = 0, w = 0, wt = 0, time = 0;
  double forward = NAN, target = NAN, heldout = NAN;
  double marchOnly = NAN;  // twin, reference in-scatter: the camera march's quadrature error alone
};

double seconds(auto&& f) {
  auto t0 = std::chrono::steady_clock::now();
  f();
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? NAN : (v.size() % 2 ? v[v.size() / 2] : 0.5 * (v[v.size() / 2 - 1] + v[v.size() / 2]));
}

// Relative RMS over RGB (the 4th component, transmittance, is left out).
double relRmsRgb(const std::vector<double>& ref, const std::vector<double>& x) {
  double num = 0, den = 0;
  for (size_t i = 0; i < ref.size(); ++i) {
    if (i % 4 == 3) continue;
    num += (x[i] - ref[i]) * (x[i] - ref[i]);
    den += ref[i] * ref[i];
  }
  return std::sqrt(num / den);
}

std::vector<ImageRGBA> toImages(const std::vector<double>& pixels, const std::vector<Camera>& cams) {
  std::vector<ImageRGBA> out;
  size_t k = 0;
  for (const auto& c : cams) {
    ImageRGBA im;
    im.width = c.width;
    im.height = c.height;
    im.rgba.assign(pixels.begin() + k, pixels.begin() + k + size_t(c.width) * c.height * 4);
    k += im.rgba.size();
    out.push_back(std::move(im));
  }
  return out;
}

// Light directions of the reference in-scatter: 4x the default (256).
constexpr int kReferenceLights = 1024;

// The converged reference renderer of one basis.
struct Reference {
  MarchSettings settings;
  std::vector<double> lscat;  // depends on sigma_t only (unchanged by an emission+albedo solve)
  std::vector<double> render(const Medium& m, const EnvironmentMap& env, const std::vector<Camera>& cams) const {
    CpuTwin twin(m, env, cams, settings);
    twin.setInscatter(lscat);
    return twin.render();
  }
};

Reference makeReference(const volstyle::vk::Context& ctx, const Medium& m, const EnvironmentMap& env, Basis basis,
                        double gaussParts) {
  Reference r;
  r.settings = {.stepsPerVoxel = gaussParts, .basis = basis, .traversal = Traversal::Exact};
  DeviceScene scene(ctx, m, env);
  scene.computeInscatter(sampleLightDirections(env, {}, kReferenceLights, 1000), r.settings);
  auto ls = scene.downloadInscatter();
  r.lscat.assign(ls.begin(), ls.end());
  return r;
}

// The ground truth of the held-out sweep: the smoke with a patterned emission
// (warm, in bands across the volume) and albedo (cooler on one side).
Medium groundTruth(const Medium& m) {
  Medium t = m;
  glm::dvec3 d(m.grid.dims());
  for (uint32_t s = 0; s < m.grid.slotCount(); ++s) {
    glm::dvec3 u = glm::dvec3(m.grid.voxelOfSlot(s)) / d;
    double band = 0.5 + 0.5 * std::sin(6.0 * u.x + 4.0 * u.y);
    t.emission.at(s, 0) = float(0.6 * band);
    t.emission.at(s, 1) = float(0.25 * band);
    t.emission.at(s, 2) = float(0.05 * band);
    double side = 0.55 + 0.4 * u.z;
    t.albedo.at(s, 0) = float(0.9 * side);
    t.albedo.at(s, 1) = float(0.8 * side);
    t.albedo.at(s, 2) = float(0.95);
  }
  return t;
}

Row forwardRow(const volstyle::vk::Context& ctx, DeviceScene& scene, const Medium& m, const std::vector<Camera>& cams,
               const Config& c, const std::vector<double>& ref, const std::vector<double>& refLscat, int repeats) {
  Row row{"forward", c};
  const EnvironmentMap& env = scene.environment();
  auto dirs = sampleLightDirections(env, {}, c.lights, 1);
  MarchSettings ms = c.march();
  std::vector<double> tIn, tW, tWt;
  scene.computeInscatter(dirs, ms);  // warm-up (pipeline creation)
  for (int r = 0; r < repeats; ++r) tIn.push_back(seconds([&] { scene.computeInscatter(dirs, ms); }));
  RayOperator op(scene, cams, ms);
  volstyle::vk::DeviceBuffer pixels(ctx, op.residualSize() * 4, "render");
  op.render(pixels);
  auto dev = pixels.view<const float>();
  row.forward = relRmsRgb(ref, std::vector<double>(dev.begin(), dev.end()));
  {
    // The camera march alone, in the double-precision twin with the reference's
    // in-scatter: quadrature error only, no float rounding and no light sampling.
    CpuTwin twin(m, env, cams, ms);
    twin.setInscatter(refLscat);
    row.marchOnly = relRmsRgb(ref, twin.render());
  }
  std::vector<float> a(m.emission.values);
  a.insert(a.end(), m.albedo.values.begin(), m.albedo.values.end());
  volstyle::vk::DeviceBuffer x(ctx, a.size() * 4, "a"), y(ctx, op.residualSize() * 4, "Wa"), xt(ctx, a.size() * 4, "Wty");
  x.upload(a.data(), a.size() * 4);
  op.applyW(Linearisation::Joint, x, y);
  op.applyWt(Linearisation::Joint, y, xt);
  for (int r = 0; r < repeats; ++r) {
    tW.push_back(seconds([&] { op.applyW(Linearisation::Joint, x, y); }));
    tWt.push_back(seconds([&] { op.applyWt(Linearisation::Joint, y, xt); }));
  }
  row.inscatter = median(tIn);
  row.w = median(tW);
  row.wt = median(tWt);
  row.time = row.inscatter + 20 * (row.w + row.wt);
  return row;
}

Row solveRow(const volstyle::vk::Context& ctx, const Medium& start, const EnvironmentMap& env,
             const std::vector<TargetView>& targets, const std::vector<Camera>& heldout,
             const std::vector<double>& heldoutTruth, const Reference& ref, const Config& c) {
  Row row{"solve", c};
  StylizeSettings s;
  s.march = c.march();
  s.lightDirections = c.lights;
  s.maxIterations = c.iterations;
  s.tolerance = 1e-9;  // iterations are the knob here
  StylizeResult r;
  row.time = seconds([&] { r = stylize(ctx, start, env, {}, targets, s); });
  row.inscatter = r.inscatterSeconds;
  row.target = r.finalTargetResidual;
  row.heldout = relRmsRgb(heldoutTruth, ref.render(r.medium, env, heldout));
  return row;
}

// log-log least-squares slope of error against step length.
double fittedOrder(const std::vector<Row>& rows, int group, bool forward) {
  double n = 0, sx = 0, sy = 0, sxx = 0, sxy = 0;
  for (const auto& r : rows) {
    if (r.c.group() != group || r.c.lights != 256 || r.c.iterations != 20 || r.c.precision != Precision::Fp32) continue;
    double e = forward ? r.marchOnly : r.heldout;
    if (!(e > 0)) continue;
    double x = std::log(1.0 / r.c.stepsPerVoxel), y = std::log(e);
    n += 1, sx += x, sy += y, sxx += x * x, sxy += x * y;
  }
  return n >= 3 ? (n * sxy - sx * sy) / (n * sxx - sx * sx) : NAN;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"volstyle speed-vs-accuracy chart: every knob that trades speed for accuracy, measured in one run"};
  std::string volume = std::string(VOLSTYLE_TEST_DATA) + "/gaffer_smoke.vdb";
  std::string hdr = std::string(VOLSTYLE_TEST_DATA) + "/rooftop_small.hdr";
  std::string out = "docs", device;
  bool quick = false;
  int repeats = 3;
  app.add_flag("--quick", quick, "~2 min: 24-voxel grid, 32^2 views, fewer configurations, 1 repeat");
  app.add_option("--out", out, "directory for accuracy_chart.csv and accuracy_chart.png")->capture_default_str();
  app.add_option("--volume", volume, "VDB (density grid 'density')")->capture_default_str();
  app.add_option("--environment", hdr, "environment map")->capture_default_str();
  app.add_option("--repeats", repeats, "timing repeats per configuration (median)")->capture_default_str();
  app.add_option("--device", device, "Vulkan device selector");
  CLI11_PARSE(app, argc, argv);
  std::cout.setf(std::ios::unitbuf);  // progress lines as they happen (runs take minutes)
  if (quick) repeats = std::min(repeats, 1);
  if (!std::filesystem::exists(volume)) {
    std::cerr << "volume not found: " << volume << "\n";
    return 3;
  }
  std::filesystem::create_directories(out);

  const int res = quick ? 24 : 40, px = quick ? 32 : 48;
  volstyle::vk::Context ctx(volstyle::vk::ContextOptions{.deviceSelector = device});
  Medium m = readVdb(volume, {.densityScale = 1.0, .maxResolution = res});
  EnvironmentMap env = EnvironmentMap::load(hdr, 1.0f, 0.0, UpAxis::Y);
  glm::dvec3 d(m.grid.dims());
  glm::dvec3 lo(m.grid.worldFromGrid() * glm::dvec4(0, 0, 0, 1)), hi(m.grid.worldFromGrid() * glm::dvec4(d, 1));
  double radius = glm::length(hi - lo) * 0.5, dist = radius / std::sin(glm::radians(20.0));
  auto train = ringCameras((lo + hi) * 0.5, dist, 15.0, 4, {0, 1, 0}, 40.0, px, px, 30.0);
  auto heldout = ringCameras((lo + hi) * 0.5, dist, 40.0, 2, {0, 1, 0}, 40.0, px, px, 75.0);
  std::cout << fmt::format("volume {} ({}x{}x{}, {} slots), {} training + {} held-out views of {}^2\n", volume,
                           m.grid.dims().x, m.grid.dims().y, m.grid.dims().z, m.grid.slotCount(), train.size(),
                           heldout.size(), px);

  // Configurations.
  std::vector<Config> forward, solves;
  const std::vector<double> marchSteps = quick ? std::vector<double>{0.5, 1, 2, 4} : std::vector<double>{0.5, 1, 2, 4, 8};
  for (double s : marchSteps) forward.push_back({Traversal::March, Basis::Trilinear, s});
  for (double s : quick ? std::vector<double>{1, 2} : std::vector<double>{1, 2, 4})
    forward.push_back({Traversal::Exact, Basis::Trilinear, s});
  for (double s : marchSteps)
    if (s >= 1) forward.push_back({Traversal::March, Basis::Box, s});
  forward.push_back({Traversal::Exact, Basis::Box, 1});
  for (int l : {16, 64}) forward.push_back({Traversal::March, Basis::Trilinear, 2, l});
  forward.push_back({Traversal::Exact, Basis::Trilinear, 1, 64});
  // fp16 storage beside the fp32 points of the same settings.
  for (double s : quick ? std::vector<double>{1, 2} : std::vector<double>{1, 2, 4})
    forward.push_back({.stepsPerVoxel = s, .precision = Precision::Fp16});
  forward.push_back({.traversal = Traversal::Exact, .stepsPerVoxel = 1, .precision = Precision::Fp16});
  forward.push_back({.basis = Basis::Box, .stepsPerVoxel = 2, .precision = Precision::Fp16});

  solves.push_back({});  // the default
  for (int it : quick ? std::vector<int>{5, 10} : std::vector<int>{5, 10, 40}) solves.push_back({.iterations = it});
  for (double s : quick ? std::vector<double>{1} : std::vector<double>{0.5, 1, 4})
    solves.push_back({Traversal::March, Basis::Trilinear, s});
  solves.push_back({Traversal::Exact, Basis::Trilinear, 1});
  if (!quick) solves.push_back({Traversal::Exact, Basis::Trilinear, 2});
  solves.push_back({Traversal::March, Basis::Box, 2});
  solves.push_back({Traversal::Exact, Basis::Box, 1});
  for (int l : quick ? std::vector<int>{64} : std::vector<int>{32, 64}) solves.push_back({.lights = l});
  solves.push_back({.precision = Precision::Fp16});
  solves.push_back({.iterations = 10, .precision = Precision::Fp16});

  std::vector<Row> rows;
  auto t0 = std::chrono::steady_clock::now();
  auto elapsed = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(); };

  // Forward sweep, one reference per basis.
  {
    DeviceScene scene(ctx, m, env), sceneHalf(ctx, m, env, StoragePrecision::uniform(Precision::Fp16));
    for (Basis b : {Basis::Trilinear, Basis::Box}) {
      Reference ref = makeReference(ctx, m, env, b, b == Basis::Box ? 1.0 : (quick ? 8.0 : 16.0));
      std::vector<double> truth = ref.render(m, env, train);
      std::cout << fmt::format("[{:6.1f} s] reference ({}) ready\n", elapsed(), b == Basis::Box ? "box" : "trilinear");
      for (const auto& c : forward) {
        if (c.basis != b) continue;
        rows.push_back(forwardRow(ctx, c.precision == Precision::Fp16 ? sceneHalf : scene, m, train, c, truth, ref.lscat,
                                  repeats));
        const Row& r = rows.back();
        std::cout << fmt::format("[{:6.1f} s] forward {:>6} {:>9} {:>22}: error {:.3e} (march alone {:.3e})  in-scatter {:.4f} s  W {:.4f} s  Wt {:.4f} s  time {:.3f} s\n",
                                 elapsed(), name(c.traversal), b == Basis::Box ? "box" : "trilinear", c.label(false),
                                 r.forward, r.marchOnly, r.inscatter, r.w, r.wt, r.time);
      }
    }
  }

  // Solve sweep on consistent synthetic targets.
  {
    Medium truth = groundTruth(m);
    Reference refTri = makeReference(ctx, m, env, Basis::Trilinear, quick ? 8.0 : 16.0);
    Reference refBox = makeReference(ctx, m, env, Basis::Box, 1.0);
    auto trainImgs = toImages(refTri.render(truth, env, train), train);
    std::vector<TargetView> targets;
    for (size_t i = 0; i < train.size(); ++i) targets.push_back({"train" + std::to_string(i), train[i], trainImgs[i], {}});
    std::vector<double> heldTruth = refTri.render(truth, env, heldout);
    for (const auto& c : solves) {
      rows.push_back(solveRow(ctx, m, env, targets, heldout, heldTruth, c.basis == Basis::Box ? refBox : refTri, c));
      const Row& r = rows.back();
      std::cout << fmt::format("[{:6.1f} s] solve {:>6} {:>9} {:>28}: target residual {:.3e}  held-out {:.3e}  time {:.2f} s\n",
                               elapsed(), name(c.traversal), c.basis == Basis::Box ? "box" : "trilinear",
                               c.label(true), r.target, r.heldout, r.time);
    }
  }

  // Panels and fronts.
  auto panelOf = [&](const std::string& sweep, auto errorOf, std::string title, std::string xTitle, std::string yTitle) {
    report::ParetoPanel p{std::move(title), std::move(xTitle), std::move(yTitle), {}};
    for (const auto& r : rows)
      if (r.sweep == sweep) p.points.push_back({r.c.label(sweep == "solve"), r.time, errorOf(r), r.c.group(), r.c.isDefault()});
    return p;
  };
  std::vector<report::ParetoPanel> panels = {
      panelOf("forward", [](const Row& r) { return r.forward; }, "forward operator vs converged reference",
              "in-scatter + 20 \u00d7 (W + W\u1d40)  (s)", "relative RMS error"),
      panelOf("solve", [](const Row& r) { return r.target; }, "final target-view residual",
              "stylize wall time (s)", "relative RMS residual"),
      panelOf("solve", [](const Row& r) { return r.heldout; }, "held-out views vs ground truth",
              "stylize wall time (s)", "relative RMS error")};

  const std::filesystem::path csvPath = std::filesystem::path(out) / "accuracy_chart.csv";
  std::ofstream csv(csvPath);
  csv << "sweep,label,traversal,basis,steps_per_voxel,light_directions,iterations,precision,inscatter_s,w_s,wt_s,time_s,"
         "forward_error,march_error,target_residual,heldout_error,is_default,on_front,near_front\n";
  size_t k[2] = {0, 0};
  for (const auto& r : rows) {
    bool solve = r.sweep == "solve";
    // Front membership in this row's own panel (solve rows: the held-out panel).
    const auto& pts = panels[solve ? 2 : 0].points;
    size_t i = k[solve]++;
    auto front = report::paretoFront(pts);
    bool on = std::find(front.begin(), front.end(), i) != front.end();
    csv << fmt::format("{},\"{}\",{},{},{},{},{},{},{:.6g},{:.6g},{:.6g},{:.6g},{:.6g},{:.6g},{:.6g},{:.6g},{},{},{}\n", r.sweep,
                       r.c.label(solve), name(r.c.traversal), r.c.basis == Basis::Box ? "box" : "trilinear",
                       r.c.stepsPerVoxel, r.c.lights, r.c.iterations, name(r.c.precision), r.inscatter, r.w, r.wt, r.time, r.forward,
                       r.marchOnly, r.target, r.heldout, r.c.isDefault() ? 1 : 0, on ? 1 : 0,
                       report::nearFront(pts, i, 1.25) ? 1 : 0);
  }
  csv.close();

  double oTri = fittedOrder(rows, MarchTrilinear, true), oBox = fittedOrder(rows, MarchBox, true);
  std::string foot = fmt::format(
      "{}: longest side {} voxels, {} training + {} held-out views of {}^2, lavapipe, medians of {}.  Camera-march error alone vs step h: "
      "march trilinear h^{:.2f}, march box h^{:.2f}.  Box points are measured against the box reference.",
      std::filesystem::path(volume).filename().string(), res, train.size(), heldout.size(), px, repeats, oTri, oBox);
  const std::filesystem::path pngPath = std::filesystem::path(out) / "accuracy_chart.png";
  report::writeParetoChart(pngPath, panels, kGroupNames,
                           "volstyle: speed vs accuracy (every knob, one run; lower left is better)", foot);
  std::cout << fmt::format("fitted order of the camera-march error (reference in-scatter) in the step length: march trilinear {:.2f}, march box {:.2f}\n",
                           oTri, oBox);
  for (int p = 0; p < 3; ++p)
    for (size_t i = 0; i < panels[p].points.size(); ++i)
      if (panels[p].points[i].isDefault)
        std::cout << fmt::format("default in panel \"{}\": on front {}, within 25% of it {}\n", panels[p].title,
                                 [&] { auto f = report::paretoFront(panels[p].points);
                                       return std::find(f.begin(), f.end(), i) != f.end(); }() ? "yes" : "no",
                                 report::nearFront(panels[p].points, i, 1.25) ? "yes" : "no");
  std::cout << "wrote " << csvPath.string() << " and " << pngPath.string() << fmt::format(" ({:.0f} s)\n", elapsed());
  return 0;
}
