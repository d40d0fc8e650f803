// A small raster canvas for report images people look at (contact sheet,
// turntable strip, convergence plot): rectangles, image blits, anti-aliased
// lines, text (FreeType) and a perceptual colour map.
//
// Every colour here is DISPLAY-ENCODED (0..1, already through the display/view
// transform, e.g. sRGB). Nothing in this module converts colour: the canvas is
// written to an 8-bit PNG as is.
#pragma once

#include "io/image_io.hpp"

#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

namespace volstyle::report {

// A display-encoded RGB colour, 0..1 per channel.
struct Rgb {
  float r = 0, g = 0, b = 0;
  bool operator==(const Rgb&) const = default;
};

// The dark sheet style shared by the contact sheet and the turntable
// (display-encoded): a neutral surround like a viewer's, so renders on black and
// the grey mask checker both stand apart from it; and its layout spacing.
namespace sheet {
inline constexpr Rgb kBackground{0.14f, 0.14f, 0.15f};
inline constexpr Rgb kFrame{0.32f, 0.32f, 0.34f};
inline constexpr Rgb kText{0.93f, 0.93f, 0.93f};
inline constexpr Rgb kDimText{0.70f, 0.70f, 0.72f};
inline constexpr int kMargin = 16;
inline constexpr int kGap = 8;
}  // namespace sheet

// An axis-aligned rectangle in canvas pixels (x right, y down, top-left origin).
struct Rect {
  int x = 0, y = 0, w = 0, h = 0;
  int right() const { return x + w; }
  int bottom() const { return y + h; }
  bool contains(int px, int py) const { return px >= x && px < x + w && py >= y && py < y + h; }
};

// Where an image of srcW x srcH lands inside `cell`: as large as fits, aspect kept,
// centred. Larger images shrink (any factor); smaller ones grow by a whole factor
// only, so enlarged pixels stay square blocks a TD can count.
Rect fitInside(int srcW, int srcH, const Rect& cell);

// The half-open range of source pixels [first, last) that destination pixel `d`
// of a `dstSize` axis covers when `srcSize` source pixels map onto it (box filter
// when shrinking, nearest when growing). Shared by every resampler in the reports
// so that the error map and the pictures next to it cover the same pixels.
struct SourceSpan {
  int first, last;
};
SourceSpan sourceSpan(int d, int dstSize, int srcSize);

class Canvas {
 public:
  Canvas(int width, int height, Rgb background);

  int width() const { return width_; }
  int height() const { return height_; }
  Rgb at(int x, int y) const;
  void set(int x, int y, Rgb c);  // ignored outside the canvas
  // c over the current pixel with coverage `alpha` (0..1); ignored outside.
  void blend(int x, int y, Rgb c, float alpha);

  void fillRect(const Rect& r, Rgb c);
  void strokeRect(const Rect& r, Rgb c, int thickness = 1);  // inside the rectangle
  // A grey checker marking "no data here" (masked pixels): the same pattern wherever
  // it is drawn, anchored to canvas coordinates.
  void fillChecker(const Rect& r, int squarePx = 4);
  static Rgb checkerColour(int x, int y, int squarePx = 4);

  // Draws a display-encoded RGBA image (alpha ignored, values clamped to 0..1)
  // resampled into `dst` (use fitInside to keep the aspect).
  void blit(const ImageRGBA& displayImage, const Rect& dst);

  // Anti-aliased line of the given width (pixels), endpoints in continuous
  // pixel coordinates (pixel (i, j) covers [i, i+1) x [j, j+1)).
  void line(double x0, double y0, double x1, double y1, Rgb c, double width = 1.0);
  struct Point {
    double x, y;
  };
  void polyline(const std::vector<Point>& points, Rgb c, double width = 1.0);
  void disc(double cx, double cy, double radius, Rgb c);  // anti-aliased filled circle

  // 8 bits per channel, RGB interleaved, top row first (round to nearest).
  std::vector<uint8_t> toRgb8() const;
  // As a float RGBA image (alpha 1), e.g. to place one canvas inside another.
  ImageRGBA toImage() const;

 private:
  int width_, height_;
  std::vector<Rgb> pixels_;
};

// Writes the canvas as an 8-bit RGB PNG with OpenImageIO, no colour transform.
// Throws InputError(file, ...) when the file cannot be written.
void writePng(const std::filesystem::path& file, const Canvas& canvas);

// ---------------------------------------------------------------- text

enum class Align { Left, Centre, Right };

// A TrueType font through FreeType. The reports use DejaVu Sans, installed by the
// Debian package fonts-dejavu-core at kDefaultFontPath. When that file is missing
// the reports still get written, without text, after one warning.
class Font {
 public:
  static constexpr const char* kDefaultFontPath = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";
  // Opens `file`; an unusable font gives a Font with available() == false.
  explicit Font(const std::filesystem::path& file);
  ~Font();
  Font(const Font&) = delete;
  Font& operator=(const Font&) = delete;

  // The font every report uses (opened once per process; warns once if absent).
  static const Font& reportFont();

  bool available() const;
  // Width in pixels of `utf8` set at `pixelSize` (0 when the font is unavailable).
  int textWidth(std::string_view utf8, int pixelSize) const;
  // Ascender and descender (positive, below the baseline) at `pixelSize`.
  int ascent(int pixelSize) const;
  int descent(int pixelSize) const;

  // Draws `utf8` with its baseline at y = baselineY, starting at x (Left), centred
  // on x (Centre) or ending at x (Right). Returns the drawn width.
  int draw(Canvas& canvas, int x, int baselineY, std::string_view utf8, int pixelSize, Rgb colour,
           Align align = Align::Left) const;
  // The same text rotated 90° counter-clockwise (reads bottom to top, for y-axis
  // titles), centred on (centreX, centreY).
  void drawVertical(Canvas& canvas, int centreX, int centreY, std::string_view utf8, int pixelSize, Rgb colour) const;
  // `utf8` shortened with a trailing "…" so that it is at most maxWidth wide.
  std::string elide(std::string_view utf8, int pixelSize, int maxWidth) const;

 private:
  struct Face;
  std::unique_ptr<Face> face_;
};

// ---------------------------------------------------------------- colour map

// The heat-map colour for t in [0, 1] (clamped; NaN gives the t = 0 colour),
// display-encoded sRGB. A perceptual map derived here, not copied: a path
// through OKLab (Björn Ottosson 2020) whose lightness rises linearly from 0.25
// to 0.94 while the hue turns from violet (h = 300°) through blue and teal to
// yellow (h = 105°), viridis-like; chroma is 0.13, reduced per entry just enough
// to stay inside the sRGB gamut. Monotone lightness means brighter = larger
// error also in greyscale print, and the path avoids red/green-only contrast.
Rgb heatColour(float t);
// OKLab lightness of a display-encoded sRGB colour (for tests of the map).
float oklabLightness(Rgb srgb);

}  // namespace volstyle::report
