#include "report/raster.hpp"

#include "core/errors.hpp"

#include <OpenImageIO/imageio.h>
#include <ft2build.h>
#include FT_FREETYPE_H
#include <spdlog/spdlog.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <mutex>

namespace volstyle::report {

namespace {

float clamp01(float v) { return std::isfinite(v) ? std::clamp(v, 0.0f, 1.0f) : 0.0f; }

}  // namespace

// ---------------------------------------------------------------- geometry

Rect fitInside(int srcW, int srcH, const Rect& cell) {
  if (srcW <= 0 || srcH <= 0 || cell.w <= 0 || cell.h <= 0) return {cell.x, cell.y, 0, 0};
  double scale = std::min(double(cell.w) / srcW, double(cell.h) / srcH);
  int w, h;
  if (scale >= 1.0) {
    int k = int(std::floor(scale));  // whole-factor enlargement only
    w = srcW * k;
    h = srcH * k;
  } else {
    w = std::clamp(int(std::lround(srcW * scale)), 1, cell.w);
    h = std::clamp(int(std::lround(srcH * scale)), 1, cell.h);
  }
  return {cell.x + (cell.w - w) / 2, cell.y + (cell.h - h) / 2, w, h};
}

SourceSpan sourceSpan(int d, int dstSize, int srcSize) {
  int64_t first = int64_t(d) * srcSize / dstSize;
  if (dstSize >= srcSize) return {int(first), int(first) + 1};  // growing: nearest
  int64_t last = (int64_t(d + 1) * srcSize + dstSize - 1) / dstSize;  // shrinking: box
  return {int(first), int(std::clamp<int64_t>(last, first + 1, srcSize))};
}

// ---------------------------------------------------------------- canvas

Canvas::Canvas(int width, int height, Rgb background)
    : width_(std::max(width, 0)), height_(std::max(height, 0)), pixels_(size_t(width_) * height_, background) {}

Rgb Canvas::at(int x, int y) const {
  if (x < 0 || y < 0 || x >= width_ || y >= height_) return {};
  return pixels_[size_t(y) * width_ + x];
}

void Canvas::set(int x, int y, Rgb c) {
  if (x < 0 || y < 0 || x >= width_ || y >= height_) return;
  pixels_[size_t(y) * width_ + x] = c;
}

void Canvas::blend(int x, int y, Rgb c, float alpha) {
  if (x < 0 || y < 0 || x >= width_ || y >= height_ || !(alpha > 0.0f)) return;
  alpha = std::min(alpha, 1.0f);
  Rgb& p = pixels_[size_t(y) * width_ + x];
  p.r += (c.r - p.r) * alpha;
  p.g += (c.g - p.g) * alpha;
  p.b += (c.b - p.b) * alpha;
}

void Canvas::fillRect(const Rect& r, Rgb c) {
  int x0 = std::max(r.x, 0), y0 = std::max(r.y, 0);
  int x1 = std::min(r.right(), width_), y1 = std::min(r.bottom(), height_);
  for (int y = y0; y < y1; ++y)
    for (int x = x0; x < x1; ++x) pixels_[size_t(y) * width_ + x] = c;
}

void Canvas::strokeRect(const Rect& r, Rgb c, int t) {
  fillRect({r.x, r.y, r.w, t}, c);
  fillRect({r.x, r.bottom() - t, r.w, t}, c);
  fillRect({r.x, r.y, t, r.h}, c);
  fillRect({r.right() - t, r.y, t, r.h}, c);
}

Rgb Canvas::checkerColour(int x, int y, int squarePx) {
  // Two mid greys, far from both ends of the heat map's lightness range and
  // without chroma, so masked pixels never read as "zero error" or "large error".
  bool odd = ((x / squarePx) + (y / squarePx)) % 2 != 0;
  return odd ? Rgb{0.50f, 0.50f, 0.50f} : Rgb{0.68f, 0.68f, 0.68f};
}

void Canvas::fillChecker(const Rect& r, int squarePx) {
  for (int y = std::max(r.y, 0); y < std::min(r.bottom(), height_); ++y)
    for (int x = std::max(r.x, 0); x < std::min(r.right(), width_); ++x) set(x, y, checkerColour(x, y, squarePx));
}

void Canvas::blit(const ImageRGBA& img, const Rect& dst) {
  if (img.width <= 0 || img.height <= 0 || dst.w <= 0 || dst.h <= 0) return;
  for (int dy = 0; dy < dst.h; ++dy) {
    SourceSpan sy = sourceSpan(dy, dst.h, img.height);
    for (int dx = 0; dx < dst.w; ++dx) {
      SourceSpan sx = sourceSpan(dx, dst.w, img.width);
      double acc[3] = {0, 0, 0};
      int n = 0;
      for (int y = sy.first; y < sy.last; ++y)
        for (int x = sx.first; x < sx.last; ++x, ++n) {
          const float* p = &img.rgba[(size_t(y) * img.width + x) * 4];
          for (int c = 0; c < 3; ++c) acc[c] += clamp01(p[c]);
        }
      set(dst.x + dx, dst.y + dy, {float(acc[0] / n), float(acc[1] / n), float(acc[2] / n)});
    }
  }
}

namespace {

double distanceToSegment(double px, double py, double x0, double y0, double x1, double y1) {
  double dx = x1 - x0, dy = y1 - y0;
  double len2 = dx * dx + dy * dy;
  double t = len2 > 0 ? std::clamp(((px - x0) * dx + (py - y0) * dy) / len2, 0.0, 1.0) : 0.0;
  double ex = x0 + t * dx - px, ey = y0 + t * dy - py;
  return std::sqrt(ex * ex + ey * ey);
}

}  // namespace

void Canvas::polyline(const std::vector<Point>& pts, Rgb c, double width) {
  if (pts.empty()) return;
  // Coverage is the maximum over segments (not a sum), so joints between
  // segments are not drawn twice as dark.
  double half = width * 0.5;
  double minX = pts[0].x, maxX = pts[0].x, minY = pts[0].y, maxY = pts[0].y;
  for (const auto& p : pts) {
    minX = std::min(minX, p.x), maxX = std::max(maxX, p.x);
    minY = std::min(minY, p.y), maxY = std::max(maxY, p.y);
  }
  int bx0 = std::max(0, int(std::floor(minX - half - 1))), by0 = std::max(0, int(std::floor(minY - half - 1)));
  int bx1 = std::min(width_, int(std::ceil(maxX + half + 1))), by1 = std::min(height_, int(std::ceil(maxY + half + 1)));
  if (bx1 <= bx0 || by1 <= by0) return;
  int bw = bx1 - bx0;
  std::vector<float> coverage(size_t(bw) * (by1 - by0), 0.0f);
  for (size_t s = 0; s + 1 < std::max<size_t>(pts.size(), 2); ++s) {
    const Point& a = pts[s];
    const Point& b = pts.size() > 1 ? pts[s + 1] : pts[s];
    int x0 = std::max(bx0, int(std::floor(std::min(a.x, b.x) - half - 1)));
    int x1 = std::min(bx1, int(std::ceil(std::max(a.x, b.x) + half + 1)));
    int y0 = std::max(by0, int(std::floor(std::min(a.y, b.y) - half - 1)));
    int y1 = std::min(by1, int(std::ceil(std::max(a.y, b.y) + half + 1)));
    for (int y = y0; y < y1; ++y)
      for (int x = x0; x < x1; ++x) {
        double d = distanceToSegment(x + 0.5, y + 0.5, a.x, a.y, b.x, b.y);
        float cov = float(std::clamp(half + 0.5 - d, 0.0, 1.0));
        float& slot = coverage[size_t(y - by0) * bw + (x - bx0)];
        slot = std::max(slot, cov);
      }
  }
  for (int y = by0; y < by1; ++y)
    for (int x = bx0; x < bx1; ++x) blend(x, y, c, coverage[size_t(y - by0) * bw + (x - bx0)]);
}

void Canvas::line(double x0, double y0, double x1, double y1, Rgb c, double width) {
  polyline({{x0, y0}, {x1, y1}}, c, width);
}

void Canvas::disc(double cx, double cy, double radius, Rgb c) {
  for (int y = int(std::floor(cy - radius - 1)); y <= int(std::ceil(cy + radius + 1)); ++y)
    for (int x = int(std::floor(cx - radius - 1)); x <= int(std::ceil(cx + radius + 1)); ++x) {
      double d = std::hypot(x + 0.5 - cx, y + 0.5 - cy);
      blend(x, y, c, float(std::clamp(radius + 0.5 - d, 0.0, 1.0)));
    }
}

std::vector<uint8_t> Canvas::toRgb8() const {
  std::vector<uint8_t> out(pixels_.size() * 3);
  for (size_t i = 0; i < pixels_.size(); ++i) {
    out[i * 3 + 0] = uint8_t(std::lround(clamp01(pixels_[i].r) * 255.0f));
    out[i * 3 + 1] = uint8_t(std::lround(clamp01(pixels_[i].g) * 255.0f));
    out[i * 3 + 2] = uint8_t(std::lround(clamp01(pixels_[i].b) * 255.0f));
  }
  return out;
}

ImageRGBA Canvas::toImage() const {
  ImageRGBA img{width_, height_, std::vector<float>(pixels_.size() * 4)};
  for (size_t i = 0; i < pixels_.size(); ++i) {
    img.rgba[i * 4 + 0] = pixels_[i].r;
    img.rgba[i * 4 + 1] = pixels_[i].g;
    img.rgba[i * 4 + 2] = pixels_[i].b;
    img.rgba[i * 4 + 3] = 1.0f;
  }
  return img;
}

void writePng(const std::filesystem::path& file, const Canvas& canvas) {
  if (canvas.width() <= 0 || canvas.height() <= 0) throw OutputError(file, "nothing to write: the image is empty");
  auto out = OIIO::ImageOutput::create(file.string());
  if (!out) throw OutputError(file, "cannot create an image writer: " + OIIO::geterror());
  OIIO::ImageSpec spec(canvas.width(), canvas.height(), 3, OIIO::TypeDesc::UINT8);
  std::vector<uint8_t> px = canvas.toRgb8();
  if (!out->open(file.string(), spec) || !out->write_image(OIIO::TypeDesc::UINT8, px.data()) || !out->close())
    throw OutputError(file, "cannot write the image: " + out->geterror() + writeErrnoText());
}

// ---------------------------------------------------------------- text

struct Font::Face {
  FT_Library library = nullptr;
  FT_Face face = nullptr;
  mutable std::mutex mutex;  // an FT_Face is not thread-safe; reportFont() is shared
  ~Face() {
    if (face) FT_Done_Face(face);
    if (library) FT_Done_FreeType(library);
  }
};

Font::Font(const std::filesystem::path& file) : face_(std::make_unique<Face>()) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(file, ec) || FT_Init_FreeType(&face_->library) != 0 ||
      FT_New_Face(face_->library, file.c_str(), 0, &face_->face) != 0) {
    face_.reset();
  }
}

Font::~Font() = default;

const Font& Font::reportFont() {
  static const Font font(kDefaultFontPath);
  static std::once_flag warned;
  if (!font.available())
    std::call_once(warned, [] {
      spdlog::warn("{}: font not found or unreadable (Debian package fonts-dejavu-core); report images are written "
                   "without text",
                   kDefaultFontPath);
    });
  return font;
}

bool Font::available() const { return face_ != nullptr; }

namespace {

// UTF-8 to code points; a malformed byte becomes U+FFFD.
std::vector<char32_t> decodeUtf8(std::string_view s) {
  std::vector<char32_t> out;
  for (size_t i = 0; i < s.size();) {
    auto b = static_cast<unsigned char>(s[i]);
    int n = b < 0x80 ? 0 : (b >> 5) == 6 ? 1 : (b >> 4) == 14 ? 2 : (b >> 3) == 30 ? 3 : -1;
    if (n < 0 || i + n >= s.size()) {
      out.push_back(0xFFFD);
      ++i;
      continue;
    }
    char32_t cp = n == 0 ? b : n == 1 ? (b & 0x1F) : n == 2 ? (b & 0x0F) : (b & 0x07);
    bool ok = true;
    for (int k = 1; k <= n && ok; ++k) {
      auto c = static_cast<unsigned char>(s[i + k]);
      ok = (c >> 6) == 2;
      cp = (cp << 6) | (c & 0x3F);
    }
    out.push_back(ok ? cp : char32_t(0xFFFD));
    i += ok ? n + 1 : 1;
  }
  return out;
}

// Lays out `text` along a baseline at y = 0 starting at x = 0 and calls
// plot(x, y, coverage) for every inked pixel; returns the advance width.
template <class Plot>
int layOut(FT_Face face, std::string_view text, int pixelSize, Plot&& plot) {
  if (FT_Set_Pixel_Sizes(face, 0, FT_UInt(std::max(pixelSize, 1))) != 0) return 0;
  long pen = 0;  // 26.6 fixed point
  FT_UInt previous = 0;
  for (char32_t cp : decodeUtf8(text)) {
    FT_UInt glyph = FT_Get_Char_Index(face, cp);
    if (previous && glyph && FT_HAS_KERNING(face)) {
      FT_Vector k;
      if (FT_Get_Kerning(face, previous, glyph, FT_KERNING_DEFAULT, &k) == 0) pen += k.x;
    }
    if (FT_Load_Glyph(face, glyph, FT_LOAD_RENDER) != 0) continue;
    FT_GlyphSlot slot = face->glyph;
    const FT_Bitmap& bm = slot->bitmap;
    int originX = int((pen + 32) >> 6) + slot->bitmap_left;
    int originY = -slot->bitmap_top;
    if (bm.pixel_mode == FT_PIXEL_MODE_GRAY)
      for (unsigned r = 0; r < bm.rows; ++r)
        for (unsigned c = 0; c < bm.width; ++c) {
          unsigned char v = bm.buffer[int(r) * bm.pitch + int(c)];
          if (v) plot(originX + int(c), originY + int(r), v / 255.0f);
        }
    pen += slot->advance.x;
    previous = glyph;
  }
  return int((pen + 32) >> 6);
}

}  // namespace

int Font::textWidth(std::string_view utf8, int pixelSize) const {
  if (!face_) return 0;
  std::lock_guard lock(face_->mutex);
  return layOut(face_->face, utf8, pixelSize, [](int, int, float) {});
}

int Font::ascent(int pixelSize) const {
  if (!face_) return 0;
  std::lock_guard lock(face_->mutex);
  FT_Set_Pixel_Sizes(face_->face, 0, FT_UInt(std::max(pixelSize, 1)));
  return int(face_->face->size->metrics.ascender >> 6);
}

int Font::descent(int pixelSize) const {
  if (!face_) return 0;
  std::lock_guard lock(face_->mutex);
  FT_Set_Pixel_Sizes(face_->face, 0, FT_UInt(std::max(pixelSize, 1)));
  return int(-(face_->face->size->metrics.descender >> 6));
}

int Font::draw(Canvas& canvas, int x, int baselineY, std::string_view utf8, int pixelSize, Rgb colour,
               Align align) const {
  if (!face_) return 0;
  int width = textWidth(utf8, pixelSize);
  int x0 = align == Align::Left ? x : align == Align::Centre ? x - width / 2 : x - width;
  std::lock_guard lock(face_->mutex);
  layOut(face_->face, utf8, pixelSize,
         [&](int px, int py, float a) { canvas.blend(x0 + px, baselineY + py, colour, a); });
  return width;
}

void Font::drawVertical(Canvas& canvas, int centreX, int centreY, std::string_view utf8, int pixelSize,
                        Rgb colour) const {
  if (!face_) return;
  int width = textWidth(utf8, pixelSize);
  int asc = ascent(pixelSize), desc = descent(pixelSize);
  int height = asc + desc;
  std::lock_guard lock(face_->mutex);
  // Horizontal layout (u along the text, v down from the top of the line), then
  // rotated 90° counter-clockwise: u runs up the canvas, v runs right.
  layOut(face_->face, utf8, pixelSize, [&](int u, int vBaseline, float a) {
    int v = vBaseline + asc;
    canvas.blend(centreX - height / 2 + v, centreY + width / 2 - u, colour, a);
  });
}

std::string Font::elide(std::string_view utf8, int pixelSize, int maxWidth) const {
  std::string text(utf8);
  if (!face_ || textWidth(text, pixelSize) <= maxWidth) return text;
  while (!text.empty()) {
    // Drop one whole UTF-8 code point (continuation bytes are 10xxxxxx).
    while (!text.empty() && (static_cast<unsigned char>(text.back()) >> 6) == 2) text.pop_back();
    if (!text.empty()) text.pop_back();
    if (textWidth(text + "\u2026", pixelSize) <= maxWidth) return text + "\u2026";
  }
  return text;
}

// ---------------------------------------------------------------- colour map

namespace {

struct Vec3f {
  float x, y, z;
};

// OKLab -> linear sRGB (the matrices of Ottosson's definition of OKLab).
Vec3f oklabToLinearSrgb(float L, float a, float b) {
  float l_ = L + 0.3963377774f * a + 0.2158037573f * b;
  float m_ = L - 0.1055613458f * a - 0.0638541728f * b;
  float s_ = L - 0.0894841775f * a - 1.2914855480f * b;
  float l = l_ * l_ * l_, m = m_ * m_ * m_, s = s_ * s_ * s_;
  return {+4.0767416621f * l - 3.3077115913f * m + 0.2309699292f * s,
          -1.2684380046f * l + 2.6097574011f * m - 0.3413193965f * s,
          -0.0041960863f * l - 0.7034186147f * m + 1.7076147010f * s};
}

float srgbEncode(float v) { return v <= 0.0031308f ? 12.92f * v : 1.055f * std::pow(v, 1.0f / 2.4f) - 0.055f; }
float srgbDecode(float v) { return v <= 0.04045f ? v / 12.92f : std::pow((v + 0.055f) / 1.055f, 2.4f); }

constexpr int kMapEntries = 256;

std::array<Rgb, kMapEntries> buildHeatMap() {
  constexpr float kPi = 3.14159265358979f;
  std::array<Rgb, kMapEntries> map{};
  for (int i = 0; i < kMapEntries; ++i) {
    float t = float(i) / (kMapEntries - 1);
    float L = 0.25f + 0.69f * t;
    float hue = (300.0f - 195.0f * t) * kPi / 180.0f;
    auto inGamut = [&](float C) {
      Vec3f c = oklabToLinearSrgb(L, C * std::cos(hue), C * std::sin(hue));
      constexpr float e = 1e-5f;
      return c.x >= -e && c.x <= 1 + e && c.y >= -e && c.y <= 1 + e && c.z >= -e && c.z <= 1 + e;
    };
    // The largest chroma <= 0.13 inside the gamut (bisection; chroma 0 is grey, always inside).
    float lo = 0.0f, hi = 0.13f;
    if (!inGamut(hi))
      for (int k = 0; k < 30; ++k) {
        float mid = 0.5f * (lo + hi);
        (inGamut(mid) ? lo : hi) = mid;
      }
    else
      lo = hi;
    Vec3f c = oklabToLinearSrgb(L, lo * std::cos(hue), lo * std::sin(hue));
    map[i] = {srgbEncode(clamp01(c.x)), srgbEncode(clamp01(c.y)), srgbEncode(clamp01(c.z))};
  }
  return map;
}

}  // namespace

Rgb heatColour(float t) {
  static const std::array<Rgb, kMapEntries> map = buildHeatMap();
  if (!std::isfinite(t)) t = std::isnan(t) ? 0.0f : (t > 0 ? 1.0f : 0.0f);
  float u = std::clamp(t, 0.0f, 1.0f) * (kMapEntries - 1);
  int i = std::min(int(u), kMapEntries - 2);
  float f = u - float(i);
  const Rgb &a = map[i], &b = map[i + 1];
  return {a.r + (b.r - a.r) * f, a.g + (b.g - a.g) * f, a.b + (b.b - a.b) * f};
}

float oklabLightness(Rgb c) {
  float r = srgbDecode(c.r), g = srgbDecode(c.g), b = srgbDecode(c.b);
  float l = 0.4122214708f * r + 0.5363325363f * g + 0.0514459929f * b;
  float m = 0.2119034982f * r + 0.6806995451f * g + 0.1073969566f * b;
  float s = 0.0883024619f * r + 0.2817188376f * g + 0.6299787005f * b;
  return 0.2104542553f * std::cbrt(l) + 0.7936177850f * std::cbrt(m) - 0.0040720468f * std::cbrt(s);
}

}  // namespace volstyle::report
