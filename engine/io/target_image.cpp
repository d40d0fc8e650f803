#include "io/target_image.hpp"

#include "core/errors.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>

namespace volstyle {
namespace fs = std::filesystem;

namespace {

void checkSize(const std::string& what, const ImageRGBA& header, const TargetImageRequest& request) {
  if (header.width != request.cameraWidth || header.height != request.cameraHeight)
    throw SettingError(fmt::format("{} is {}x{} pixels, but its camera renders {}x{}: the painting must have the "
                                   "camera's resolution",
                                   what, header.width, header.height, request.cameraWidth, request.cameraHeight));
}

bool finitePixel(const float* p) {
  return std::isfinite(p[0]) && std::isfinite(p[1]) && std::isfinite(p[2]) && std::isfinite(p[3]);
}

// Weights from the first channel of a mask image, read as data.
std::vector<float> maskWeights(const TargetImageRequest& request, std::vector<char>& bad, TargetImage& target) {
  const std::string what = "weight mask " + request.maskFile.string();
  if (request.maskFile.empty())
    throw SettingError(fmt::format("target {}: weight source is a mask, but no mask file is given", request.file.string()));
  checkSize(what, readImageHeader(request.maskFile), request);
  const ImageRGBA mask = readImage(request.maskFile);
  std::vector<float> w(size_t(mask.width) * mask.height);
  size_t nonFinite = 0, negative = 0;
  for (size_t p = 0; p < w.size(); ++p) {
    const float v = mask.rgba[p * 4];
    if (!std::isfinite(v)) {
      ++nonFinite;
      bad[p] = 1;
      w[p] = 0.0f;
    } else if (v < 0.0f) {
      ++negative;
      w[p] = 0.0f;
    } else {
      w[p] = v;
    }
  }
  if (nonFinite) target.warnings.push_back(fmt::format("{}: {} pixels are NaN/Inf; masked (weight 0)", what, nonFinite));
  if (negative) target.warnings.push_back(fmt::format("{}: {} pixels are negative; weight set to 0", what, negative));
  return w;
}

}  // namespace

TargetImage loadTargetImage(const TargetImageRequest& request, const ColourConfig& config) {
  const std::string what = "target " + request.file.string();
  if (request.cameraWidth <= 0 || request.cameraHeight <= 0)
    throw SettingError(fmt::format("{}: camera resolution {}x{} is not positive", what, request.cameraWidth,
                                   request.cameraHeight));
  // The size check reads only the header: a wrong-sized 8K painting fails fast.
  checkSize(what, readImageHeader(request.file), request);
  ImageRGBA img = readImage(request.file);

  TargetImage target;
  target.sourceColourSpace = colourSpaceOfImage(img, request.colourSpace, config, request.file, &target.warnings);
  const size_t count = size_t(img.width) * img.height;

  // Non-finite input never reaches OCIO or the solver.
  std::vector<char> bad(count, 0);
  for (size_t p = 0; p < count; ++p)
    if (!finitePixel(&img.rgba[p * 4])) {
      bad[p] = 1;
      std::fill_n(&img.rgba[p * 4], 4, 0.0f);
    }
  config.toSceneLinear(img, target.sourceColourSpace);
  for (size_t p = 0; p < count; ++p)  // a conversion can overflow (e.g. from a log space)
    if (!bad[p] && !finitePixel(&img.rgba[p * 4])) bad[p] = 1;

  std::vector<float> weight(count, 1.0f);
  if (request.weight == TargetWeightSource::Mask) weight = maskWeights(request, bad, target);

  const bool straight = img.alpha == AlphaAssociation::Straight;
  size_t alphaOutOfRange = 0;
  ImageRGBA& colour = target.colour;
  colour.width = img.width;
  colour.height = img.height;
  colour.rgba.assign(count * 4, 0.0f);
  colour.alpha = AlphaAssociation::Straight;
  for (size_t p = 0; p < count; ++p) {
    const float* in = &img.rgba[p * 4];
    float* out = &colour.rgba[p * 4];
    const float a = in[3];
    if (bad[p]) {
      weight[p] = 0.0f;
      continue;
    }
    if (request.weight == TargetWeightSource::Alpha) {
      if (a < 0.0f || a > 1.0f) ++alphaOutOfRange;
      weight[p] = std::clamp(a, 0.0f, 1.0f);
      // The colour the painter meant, whatever the file's alpha rule (none
      // where alpha is 0: weight 0, and an EXR could not hold one anyway).
      for (int c = 0; c < 3; ++c) out[c] = a <= 0.0f ? 0.0f : straight ? in[c] : in[c] / a;
    } else {
      // Over black: premultiplied.
      for (int c = 0; c < 3; ++c) out[c] = straight ? in[c] * a : in[c];
    }
    if (!std::isfinite(out[0]) || !std::isfinite(out[1]) || !std::isfinite(out[2])) {  // rgb/a with tiny a
      bad[p] = 1;
      weight[p] = 0.0f;
      std::fill_n(out, 3, 0.0f);
    }
  }
  for (size_t p = 0; p < count; ++p) {
    target.maskedPixels += bad[p] ? 1 : 0;
    colour.rgba[p * 4 + 3] = weight[p];
  }
  if (target.maskedPixels)
    target.warnings.push_back(fmt::format("{}: {} pixels are NaN/Inf; masked (weight 0)", what, target.maskedPixels));
  if (alphaOutOfRange)
    target.warnings.push_back(
        fmt::format("{}: {} pixels have alpha outside [0, 1]; weight clamped", what, alphaOutOfRange));

  colour.metadata.colourSpace = config.sceneLinear();
  colour.metadata.chromaticities = config.chromaticitiesFor(colour.metadata.colourSpace);
  colour.metadata.strings = img.metadata.strings;
  colour.metadata.matrices = img.metadata.matrices;  // a DCC camera may live in the painting's header
  colour.file = img.file;
  target.weight = std::move(weight);
  return target;
}

}  // namespace volstyle
