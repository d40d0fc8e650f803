// report_samples: draws the contact sheet, turntable (strip + GIF) and
// convergence plot from a finished stylize job's output directory, so the
// report images can be looked at and iterated on without running a solve.
//
//   report_samples JOB_OUT_DIR TARGET_DIR OUT_DIR
//
// JOB_OUT_DIR holds report.json, views/<name>_{original,result}.exr and
// novel/novel_NN.exr (what jobs/run/runner.cpp writes); TARGET_DIR holds
// <name>_painted.exr (the demo's targets, alpha = weight). The display transform
// here is a plain sRGB encode with clamping, standing in for the job's OCIO
// display/view transform. Not a test: a tool for people.
#include "io/image_io.hpp"
#include "report/contact_sheet.hpp"
#include "report/convergence_plot.hpp"
#include "report/turntable.hpp"

#include <OpenImageIO/imageio.h>
#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <cmath>
#include <fstream>
#include <iostream>

using namespace volstyle;
namespace fs = std::filesystem;

namespace {

ImageRGBA toDisplaySrgb(ImageRGBA img) {
  for (size_t i = 0; i < img.rgba.size(); ++i) {
    if (i % 4 == 3) continue;
    float v = std::clamp(img.rgba[i], 0.0f, 1.0f);
    img.rgba[i] = v <= 0.0031308f ? 12.92f * v : 1.055f * std::pow(v, 1.0f / 2.4f) - 0.055f;
  }
  return img;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 4) {
    std::cerr << "usage: report_samples JOB_OUT_DIR TARGET_DIR OUT_DIR\n";
    return 2;
  }
  const fs::path job = argv[1], targets = argv[2], out = argv[3];
  try {
    fs::create_directories(out);
    nlohmann::json report;
    std::ifstream(job / "report.json") >> report;
    const auto& m = report["metrics"];

    std::vector<report::ContactSheetRow> rows;
    for (const auto& entry : fs::directory_iterator(job / "views")) {
      std::string stem = entry.path().stem().string();
      if (!stem.ends_with("_result")) continue;
      std::string view = stem.substr(0, stem.size() - 7);
      report::ContactSheetRow row;
      row.viewName = view;
      row.resultLinear = readImage(entry.path());
      row.originalLinear = readImage(job / "views" / (view + "_original.exr"));
      row.targetLinear = readImage(targets / (view + "_painted.exr"));
      for (size_t p = 0; p < row.targetLinear.rgba.size() / 4; ++p) row.weight.push_back(row.targetLinear.rgba[p * 4 + 3]);
      row.originalDisplay = toDisplaySrgb(row.originalLinear);
      row.targetDisplay = toDisplaySrgb(row.targetLinear);
      row.resultDisplay = toDisplaySrgb(row.resultLinear);
      rows.push_back(std::move(row));
    }
    std::sort(rows.begin(), rows.end(), [](const auto& a, const auto& b) { return a.viewName < b.viewName; });
    report::ContactSheetOptions o;
    o.jobId = report.value("job_id", "");
    o.unknowns = "emission";
    o.iterations = fmt::format("{} ({})", m.value("iterations", 0), m.value("stop_reason", ""));
    o.residualBefore = fmt::format("{:.3g}", m.value("initial_relative_residual", 0.0));
    o.residualAfter = fmt::format("{:.3g}", m.value("final_relative_residual", 0.0));
    o.notes = {fmt::format("{} of {} unknowns free · {:.1f} s in total · display: sRGB (report_samples stand-in)",
                           m.value("free_unknowns", 0), m.value("total_unknowns", 0), m.value("seconds_total", 0.0))};
    auto views = report::writeContactSheet(out / "contact_sheet.png", rows, o);
    for (const auto& v : views)
      std::cout << fmt::format("view {}: weighted rel. RMS {:.4g} -> {:.4g}, max pixel error {:.3g}, masked {:.1f}%\n",
                               v.viewName, v.originalWeightedRelativeRms, v.weightedRelativeRms, v.maxPixelError,
                               100 * v.maskedFraction);

    std::vector<report::TurntableFrame> frames;
    for (int i = 0;; ++i) {
      fs::path f = job / "novel" / fmt::format("novel_{:02d}.exr", i);
      if (!fs::exists(f)) break;
      frames.push_back({toDisplaySrgb(readImage(f)), 0.0});
    }
    for (size_t i = 0; i < frames.size(); ++i) frames[i].azimuthDegrees = 360.0 * double(i) / double(frames.size());
    if (!frames.empty()) {
      report::writeTurntableStrip(out / "turntable.png", frames, {.title = "job " + o.jobId + " · result, novel views"});
      report::writeTurntableGif(out / "turntable.gif", frames);
      std::cout << fmt::format("turntable: {} frames, GIF holds {}\n", frames.size(),
                               report::countSubimages(out / "turntable.gif"));
      // How far each GIF frame, read back, is from what was drawn (palette quantisation).
      auto want = report::renderTurntableGifFrames(frames);
      auto in = OIIO::ImageInput::open((out / "turntable.gif").string());
      for (int i = 0; in && i < int(want.size()) && in->seek_subimage(i, 0); ++i) {
        const OIIO::ImageSpec& spec = in->spec();
        std::vector<float> px(size_t(spec.width) * spec.height * spec.nchannels);
        in->read_image(i, 0, 0, spec.nchannels, OIIO::TypeDesc::FLOAT, px.data());
        double sum = 0, worst = 0;
        int off = 0;  // picture pixels more than 0.25 away (wrong palette entries)
        for (int y = 0; y < spec.height; ++y)
          for (int x = 0; x < spec.width; ++x) {
            report::Rgb c = want[i].at(x, y);
            const float* p = &px[(size_t(y) * spec.width + x) * spec.nchannels];
            double d = std::max({std::abs(c.r - p[0]), std::abs(c.g - p[1]), std::abs(c.b - p[2])});
            sum += d;
            if (y < spec.height - 24) worst = std::max(worst, d), off += d > 0.25;  // the picture, not the label band
          }
        std::cout << fmt::format(
            "  GIF frame {}: mean |read back - drawn| {:.4f}, worst in the picture {:.3f}, {} of {} pixels off by > 0.25\n",
            i, sum / (double(spec.width) * spec.height), worst, off, spec.width * (spec.height - 24));
      }
    }

    // The solver log records operator seconds per iteration; their running sum
    // stands in for wall time here.
    std::vector<report::ConvergencePoint> points;
    double t = 0;
    for (const auto& r : report["solver_log"]) {
      t += r.value("seconds_W", 0.0) + r.value("seconds_Wt", 0.0) + r.value("seconds_laplacian", 0.0) +
           r.value("seconds_vector", 0.0);
      points.push_back({r.value("iteration", 0), t, r.value("objective", 0.0), r.value("residual_norm", 0.0),
                        r.value("projected_gradient_norm", 0.0)});
    }
    report::writeConvergencePlot(out / "convergence.png", points, "job " + o.jobId + " · solver convergence");
  } catch (const std::exception& e) {
    std::cerr << "report_samples: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
