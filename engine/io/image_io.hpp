// Float images in and out through OpenImageIO.
#pragma once

#include <filesystem>
#include <map>
#include <string>
#include <vector>

namespace volstyle {

struct ImageRGBA {
  int width = 0, height = 0;
  std::vector<float> rgba;  // row-major, top row first, 4 floats per pixel
};

// Linear float EXR (half=false keeps full float). `attributes` are written as
// string attributes (e.g. volstyle:job_id); the colour space is recorded as
// oiio:ColorSpace and the Rec.709 primaries as chromaticities.
void writeExr(const std::filesystem::path& file, const ImageRGBA& image,
              const std::map<std::string, std::string>& attributes = {}, const std::string& colorSpace = "lin_rec709");
// Reads any OIIO-readable image as float RGBA (alpha = 1 when absent). No colour
// conversion here: the caller decides what the values mean.
ImageRGBA readImage(const std::filesystem::path& file);
// 8-bit sRGB-encoded PNG preview of a linear image (simple exposure, clamp).
void writePngPreview(const std::filesystem::path& file, const ImageRGBA& image, float exposure = 1.0f);

}  // namespace volstyle
