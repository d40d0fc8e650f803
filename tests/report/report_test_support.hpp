// Helpers shared by the report tests.
#pragma once

#include "io/image_io.hpp"
#include "report/raster.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <string>

namespace volstyle::report::testing {

// Where tests write their files: $VOLSTYLE_REPORT_SAMPLES when set (to keep and
// look at them), else GoogleTest's temporary directory.
inline std::filesystem::path outputDir() {
  if (const char* d = std::getenv("VOLSTYLE_REPORT_SAMPLES")) {
    std::filesystem::create_directories(d);
    return d;
  }
  return ::testing::TempDir();
}

inline ImageRGBA constantImage(int w, int h, float r, float g, float b) {
  ImageRGBA img{w, h, std::vector<float>(size_t(w) * h * 4)};
  for (size_t p = 0; p < size_t(w) * h; ++p) {
    img.rgba[p * 4 + 0] = r;
    img.rgba[p * 4 + 1] = g;
    img.rgba[p * 4 + 2] = b;
    img.rgba[p * 4 + 3] = 1.0f;
  }
  return img;
}

inline float colourDistance(Rgb a, Rgb b) {
  return std::max({std::abs(a.r - b.r), std::abs(a.g - b.g), std::abs(a.b - b.b)});
}

// Pixels in `r` that differ from `background` by more than 0.1 (e.g. ink of text).
inline int inkedPixels(const Canvas& c, const Rect& r, Rgb background) {
  int n = 0;
  for (int y = r.y; y < r.bottom(); ++y)
    for (int x = r.x; x < r.right(); ++x)
      if (colourDistance(c.at(x, y), background) > 0.1f) ++n;
  return n;
}

#define VOLSTYLE_SKIP_WITHOUT_FONT()                                                                       \
  if (!::volstyle::report::Font::reportFont().available())                                               \
  GTEST_SKIP() << "font " << ::volstyle::report::Font::kDefaultFontPath                                  \
               << " is missing (Debian package fonts-dejavu-core): text is not drawn, nothing to check"

}  // namespace volstyle::report::testing
