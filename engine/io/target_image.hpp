// Painted target images: read, checked against the camera, converted into the
// working space (the OCIO config's scene_linear) and split into a colour to
// match and a per-pixel weight, with nothing non-finite left for the solver.
//
// The rules:
// * Size: the image must be exactly the camera's width x height (SettingError
//   naming the file, its size and the camera's otherwise). So must a mask.
// * Colour space: request.colourSpace when given; else the file's own
//   declaration (EXR volstyle:colourSpace / colorInteropID) when the config
//   knows it; else the default by sample type (float: scene_linear; 8/16-bit
//   integer: the sRGB texture space; ColourConfig::defaultSpaceFor).
// * Weight source:
//   - Alpha: weight = the painting's alpha, and the colour is the
//     UNPREMULTIPLIED colour (rgb/alpha where alpha > 0; 0 where alpha = 0). An
//     alpha-weighted painting means "match this colour with this confidence":
//     a straight-alpha PNG and the same painting as a premultiplied EXR give
//     the same colour and weight. Alpha outside [0, 1] is clamped (warning).
//   - None: weight 1; the colour is the painting composited over black
//     (premultiplied rgb; a straight PNG is premultiplied by its alpha).
//   - Mask: weight = the first channel (R, or the grey channel) of a separate
//     image, read as data (never colour converted: an 8-bit PNG value v is
//     weight v/255); the mask's alpha is ignored. The colour is as for None.
//     Negative weights are set to 0 (warning).
// * Non-finite pixels (NaN/Inf in the painting's rgb or alpha, or in the mask,
//   or produced by the colour conversion) get weight 0 and colour 0, with one
//   warning per file: "target shots/front.exr: 12 pixels are NaN/Inf; masked
//   (weight 0)".
#pragma once

#include "colour/colour_config.hpp"
#include "io/image_io.hpp"

#include <filesystem>
#include <string>
#include <vector>

namespace volstyle {

enum class TargetWeightSource { Alpha, None, Mask };

struct TargetImageRequest {
  std::filesystem::path file;
  std::string colourSpace;            // "" = the file's declaration, else the default by sample type
  int cameraWidth = 0, cameraHeight = 0;
  TargetWeightSource weight = TargetWeightSource::Alpha;
  std::filesystem::path maskFile;     // TargetWeightSource::Mask only
};

struct TargetImage {
  // scene_linear, straight colour (see the rules above); alpha = weight.
  ImageRGBA colour;
  std::vector<float> weight;          // per pixel, row-major, top row first, >= 0, finite
  std::string sourceColourSpace;      // the colour space the painting was converted from
  size_t maskedPixels = 0;            // pixels given weight 0 because they were NaN/Inf
  std::vector<std::string> warnings;  // for the job log / report
};

TargetImage loadTargetImage(const TargetImageRequest& request, const ColourConfig& config);

}  // namespace volstyle
