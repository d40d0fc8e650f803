// Float images in and out through OpenImageIO.
#pragma once

#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include <glm/mat4x4.hpp>

namespace volstyle {

// What an image file says about its pixels besides the pixels.
struct ImageMetadata {
  std::string colourSpace;                      // colour space the file declares ("" = none)
  std::map<std::string, std::string> strings;   // string attributes (volstyle:job_id, ...)
  // 4x4 matrix attributes (worldToCamera, worldToNDC). Imath (OpenEXR) stores
  // row-vector matrices, p' = p * M; glm stores column-vector matrices,
  // p' = M * p, column-major. The 16 floats of the same transform are identical
  // in memory, so a glm::mat4 here is the transform itself, copied float by float.
  std::map<std::string, glm::mat4> matrices;
};

struct ImageRGBA {
  int width = 0, height = 0;
  std::vector<float> rgba;  // row-major, top row first, 4 floats per pixel
  ImageMetadata metadata;   // filled by readImage; written by writeExr(file, image, metadata)
};

// Writes `metadata` (colour space, strings, matrices) into the EXR header.
void writeExr(const std::filesystem::path& file, const ImageRGBA& image, const ImageMetadata& metadata);
// Reads any OIIO-readable image as float RGBA (alpha = 1 when absent). No colour
// conversion here: the caller decides what the values mean.
ImageRGBA readImage(const std::filesystem::path& file);
// 8-bit sRGB-encoded PNG preview of a linear image (simple exposure, clamp).
void writePngPreview(const std::filesystem::path& file, const ImageRGBA& image, float exposure = 1.0f);

}  // namespace volstyle
