// Everything a job writes under its output directory, in the conventions the
// pipeline expects (see jobs/README.md, "Outputs"):
//   views/<view>.exr, _original.exr, _result.exr   scene-linear EXR renders: colour
//       space + chromaticities, job id, software version, and the camera as the
//       standard worldToCamera / worldToNDC attributes (so they re-import anywhere)
//   views/<view>_result.png                         OCIO display/view previews
//   novel/novel_NN.exr, turntable.png, turntable.gif   the novel-view ring
//   contact_sheet.png, convergence.png              reports a TD looks at
//   volume.vdb                                      the stylized volume (DCC-ready grids)
//   cameras.json                                    every camera as a matrix camera
//                                                   (what jobs/recipes/ scripts take)
// It records every file it wrote, for the result manifest.
#pragma once

#include "colour/colour_config.hpp"
#include "io/image_io.hpp"
#include "jobs/spec/spec.hpp"
#include "report/contact_sheet.hpp"
#include "report/convergence_plot.hpp"
#include "scene/camera.hpp"
#include "volume/medium.hpp"

#include <nlohmann/json.hpp>

#include <filesystem>
#include <string>
#include <vector>

namespace volstyle::jobs {

class JobOutputs {
 public:
  JobOutputs(const JobSpec& spec, std::filesystem::path outDir, const ColourConfig& colour);

  // A scene-linear render from `camera`, as <dir>/<name>.exr.
  void writeRender(const std::string& dir, const std::string& name, const ImageRGBA& sceneLinear, const Camera& camera);
  // Its display preview, <dir>/<name>.png.
  void writePreview(const std::string& dir, const std::string& name, const ImageRGBA& sceneLinear);
  // The novel-view ring: EXRs, a labelled strip and an animated GIF.
  void writeNovelViews(const std::vector<ImageRGBA>& renders, const std::vector<Camera>& cameras,
                       const std::vector<double>& azimuthsDeg, const std::string& what);
  // The contact sheet; returns the per-view figures for the JSON report.
  std::vector<report::ViewErrorSummary> writeContactSheet(const std::vector<report::ContactSheetRow>& rows,
                                                          report::ContactSheetOptions options);
  void writeConvergencePlot(const std::vector<report::ConvergencePoint>& points, const std::string& title);
  void writeVolume(const Medium& medium, const std::string& unknowns);
  void writeCameras(const std::vector<std::string>& names, const std::vector<Camera>& cameras);
  void writeJson(const std::string& name, const nlohmann::json& j);

  // Display encoding of a scene-linear image through the config's default display/view.
  ImageRGBA display(const ImageRGBA& sceneLinear) const { return colour_.toDisplay(sceneLinear); }
  std::string displayDescription() const;
  const std::vector<std::filesystem::path>& written() const { return written_; }

 private:
  std::filesystem::path file(const std::string& dir, const std::string& name) const;

  const JobSpec& spec_;
  std::filesystem::path outDir_;
  const ColourConfig& colour_;
  std::vector<std::filesystem::path> written_;
};

}  // namespace volstyle::jobs
