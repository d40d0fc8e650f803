// The turntable: novel views of the result around the volume, as one strip/grid
// image with azimuth labels and as an animated GIF preview.
#pragma once

#include "io/image_io.hpp"
#include "report/raster.hpp"

#include <filesystem>
#include <string>
#include <vector>

namespace volstyle::report {

struct TurntableFrame {
  ImageRGBA display;      // DISPLAY-ENCODED 0..1 (through the job's display/view transform)
  double azimuthDegrees;  // around the up axis, as the novel-view ring placed the camera
};

struct TurntableOptions {
  std::string title;    // e.g. "job cloud_v3 · result · elevation 20°"
  int maxWidth = 2048;  // the strip is at most this wide
  int columns = 0;      // pictures per row; 0 = all in one row up to 6, then rows of 6
};

struct TurntableStrip {
  Canvas canvas{0, 0, {}};
  std::vector<Rect> pictures;  // where each frame landed, in frame order
  std::vector<Rect> labels;    // each frame's azimuth label box
};

// Throws SettingError when there are no frames or a frame is empty.
TurntableStrip renderTurntableStrip(const std::vector<TurntableFrame>& frames, const TurntableOptions& options);
void writeTurntableStrip(const std::filesystem::path& file, const std::vector<TurntableFrame>& frames,
                         const TurntableOptions& options);

struct TurntableGifOptions {
  double framesPerSecond = 6;
  int maxSize = 512;   // frames shrink so that neither side exceeds this
  int loopCount = 0;   // 0 = loop forever
};

// An animated GIF through OpenImageIO's GIF writer, one subimage per frame
// (azimuth burned in), "FramesPerSecond" and "oiio:LoopCount" set. GIF is
// 8-bit palettised: the writer quantises each frame to 256 colours, so this is a
// preview, not a picture to judge colours by (use the strip for that).
// Throws InputError(file, ...) when the writer cannot write several subimages.
void writeTurntableGif(const std::filesystem::path& file, const std::vector<TurntableFrame>& frames,
                       const TurntableGifOptions& options = {});
// The frames writeTurntableGif writes, before palette quantisation (all one size).
std::vector<Canvas> renderTurntableGifFrames(const std::vector<TurntableFrame>& frames,
                                             const TurntableGifOptions& options = {});

// How many subimages (frames) an image file holds, read back with OpenImageIO.
int countSubimages(const std::filesystem::path& file);

}  // namespace volstyle::report
