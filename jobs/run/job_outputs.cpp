#include "jobs/run/job_outputs.hpp"

#include "core/version.hpp"
#include "report/turntable.hpp"
#include "scene/dcc_camera.hpp"
#include "volume/vdb_io.hpp"

#include <fmt/format.h>

#include <fstream>

namespace volstyle::jobs {
namespace fs = std::filesystem;

JobOutputs::JobOutputs(const JobSpec& spec, fs::path outDir, const ColourConfig& colour)
    : spec_(spec), outDir_(std::move(outDir)), colour_(colour) {}

fs::path JobOutputs::file(const std::string& dir, const std::string& name) const {
  fs::path d = dir.empty() ? outDir_ : outDir_ / dir;
  fs::create_directories(d);
  return d / name;
}

std::string JobOutputs::displayDescription() const {
  return fmt::format("display {} / view {} (OCIO {})", colour_.defaultDisplay(), colour_.defaultView(), colour_.source());
}

void JobOutputs::writeRender(const std::string& dir, const std::string& name, const ImageRGBA& sceneLinear,
                             const Camera& camera) {
  std::map<std::string, std::string> strings = {{"volstyle:job_id", spec_.jobId},
                                                {"volstyle:software", softwareVersion()}};
  if (spec_.frame) strings["volstyle:frame"] = std::to_string(*spec_.frame);
  ImageMetadata meta = colour_.exrMetadataFor(colour_.sceneLinear(), strings);
  addExrCameraMatrices(meta, camera);
  const fs::path f = file(dir, name + ".exr");
  writeExr(f, sceneLinear, meta);
  written_.push_back(f);
}

void JobOutputs::writePreview(const std::string& dir, const std::string& name, const ImageRGBA& sceneLinear) {
  const fs::path f = file(dir, name + ".png");
  writePng(f, display(sceneLinear));
  written_.push_back(f);
}

void JobOutputs::writeNovelViews(const std::vector<ImageRGBA>& renders, const std::vector<Camera>& cameras,
                                 const std::vector<double>& azimuthsDeg, const std::string& what) {
  std::vector<report::TurntableFrame> frames;
  for (size_t i = 0; i < renders.size(); ++i) {
    writeRender("novel", fmt::format("novel_{:02d}", i), renders[i], cameras[i]);
    frames.push_back({display(renders[i]), azimuthsDeg[i]});
  }
  if (frames.empty()) return;
  report::TurntableOptions opt;
  opt.title = fmt::format("job {} · {} · elevation {:g}° · {}", spec_.jobId, what, spec_.outputs.novelViews.elevationDeg,
                          displayDescription());
  report::writeTurntableStrip(file("", "turntable.png"), frames, opt);
  written_.push_back(outDir_ / "turntable.png");
  report::writeTurntableGif(file("", "turntable.gif"), frames);
  written_.push_back(outDir_ / "turntable.gif");
}

std::vector<report::ViewErrorSummary> JobOutputs::writeContactSheet(const std::vector<report::ContactSheetRow>& rows,
                                                                    report::ContactSheetOptions options) {
  options.jobId = spec_.jobId;
  options.notes.push_back(displayDescription());
  auto summary = report::writeContactSheet(file("", "contact_sheet.png"), rows, options);
  written_.push_back(outDir_ / "contact_sheet.png");
  return summary;
}

void JobOutputs::writeConvergencePlot(const std::vector<report::ConvergencePoint>& points, const std::string& title) {
  if (points.empty()) return;
  report::writeConvergencePlot(file("", "convergence.png"), points, title);
  written_.push_back(outDir_ / "convergence.png");
}

void JobOutputs::writeVolume(const Medium& medium, const std::string& unknowns) {
  VdbWriteOptions wo;
  wo.jobId = spec_.jobId;
  wo.colourSpace = colour_.sceneLinear();
  wo.metadata = {{"volstyle:unknowns", unknowns}, {"volstyle:ocio_config", colour_.source()}};
  if (spec_.frame) wo.metadata["volstyle:frame"] = std::to_string(*spec_.frame);
  const fs::path f = file("", "volume.vdb");
  writeVdb(f, medium, wo);
  written_.push_back(f);
}

void JobOutputs::writeCameras(const std::vector<std::string>& names, const std::vector<Camera>& cameras) {
  nlohmann::json list = nlohmann::json::array();
  for (size_t i = 0; i < cameras.size(); ++i) {
    const Camera& c = cameras[i];
    std::vector<double> m(16);
    for (int r = 0; r < 4; ++r)
      for (int col = 0; col < 4; ++col) m[r * 4 + col] = c.worldFromCamera[col][r];
    list.push_back({{"name", names[i]},
                    {"camera_to_world", m},
                    {"fov_y_deg", c.fovYDegrees},
                    {"resolution", {c.width, c.height}}});
  }
  writeJson("cameras.json", {{"convention", "camera_to_world: row-major, column vectors, camera looks down -z, +y up"},
                             {"cameras", list}});
}

void JobOutputs::writeJson(const std::string& name, const nlohmann::json& j) {
  const fs::path f = file("", name);
  std::ofstream o(f);
  o << j.dump(2) << "\n";
  if (!o) throw std::runtime_error("cannot write " + f.string());
  written_.push_back(f);
}

}  // namespace volstyle::jobs
