#include "report/turntable.hpp"

#include "core/errors.hpp"

#include <OpenImageIO/imageio.h>
#include <fmt/format.h>

#include <algorithm>
#include <cmath>

namespace volstyle::report {

namespace {

using namespace sheet;  // colours and spacing shared with the contact sheet (raster.hpp)
constexpr int kTitleSize = 20;
constexpr int kLabelSize = 15;
constexpr int kLabelBand = 24;
constexpr int kMinCell = 160;

std::string azimuthLabel(double degrees) {
  double d = std::fmod(degrees, 360.0);
  if (d < 0) d += 360.0;
  double rounded = std::round(d * 10.0) / 10.0;
  if (rounded >= 360.0) rounded -= 360.0;
  return fmt::format("azimuth {:g}\u00b0", rounded);
}

void checkFrames(const std::vector<TurntableFrame>& frames, const char* what) {
  if (frames.empty()) throw SettingError(fmt::format("{}: no novel views to show", what));
  for (size_t i = 0; i < frames.size(); ++i) {
    const ImageRGBA& img = frames[i].display;
    if (img.width <= 0 || img.height <= 0 || img.rgba.size() != size_t(img.width) * img.height * 4)
      throw SettingError(fmt::format("{}: novel view {} (azimuth {:g}) has no pixels", what, i, frames[i].azimuthDegrees));
  }
}

}  // namespace

TurntableStrip renderTurntableStrip(const std::vector<TurntableFrame>& frames, const TurntableOptions& options) {
  checkFrames(frames, "turntable strip");
  const int n = int(frames.size());
  const int columns = std::clamp(options.columns > 0 ? options.columns : std::min(n, 6), 1, n);
  const int rows = (n + columns - 1) / columns;
  int maxW = 0, maxH = 0;
  for (const auto& f : frames) maxW = std::max(maxW, f.display.width), maxH = std::max(maxH, f.display.height);
  const int available = std::max(32, (options.maxWidth - 2 * kMargin - (columns - 1) * kGap) / columns);
  const int cellW = std::min(available, std::max(maxW, kMinCell));
  const int cellH = std::max(1, int(std::lround(double(cellW) * maxH / maxW)));
  const int titleH = options.title.empty() ? 0 : kTitleSize + 12;
  const int width = 2 * kMargin + columns * cellW + (columns - 1) * kGap;
  const int height = 2 * kMargin + titleH + rows * (cellH + kLabelBand) + (rows - 1) * kGap;

  const Font& font = Font::reportFont();
  TurntableStrip strip;
  strip.canvas = Canvas(width, height, kBackground);
  if (!options.title.empty())
    font.draw(strip.canvas, kMargin, kMargin + font.ascent(kTitleSize),
              font.elide(options.title, kTitleSize, width - 2 * kMargin), kTitleSize, kText);
  for (int i = 0; i < n; ++i) {
    const int col = i % columns, row = i / columns;
    Rect cell{kMargin + col * (cellW + kGap), kMargin + titleH + row * (cellH + kLabelBand + kGap), cellW, cellH};
    Rect pic = fitInside(frames[i].display.width, frames[i].display.height, cell);
    strip.canvas.blit(frames[i].display, pic);
    strip.canvas.strokeRect({pic.x - 1, pic.y - 1, pic.w + 2, pic.h + 2}, kFrame);
    Rect label{cell.x, cell.bottom(), cell.w, kLabelBand};
    font.draw(strip.canvas, label.x + label.w / 2, label.y + 4 + font.ascent(kLabelSize),
              font.elide(azimuthLabel(frames[i].azimuthDegrees), kLabelSize, label.w), kLabelSize, kText, Align::Centre);
    strip.pictures.push_back(pic);
    strip.labels.push_back(label);
  }
  return strip;
}

void writeTurntableStrip(const std::filesystem::path& file, const std::vector<TurntableFrame>& frames,
                         const TurntableOptions& options) {
  writePng(file, renderTurntableStrip(frames, options).canvas);
}

std::vector<Canvas> renderTurntableGifFrames(const std::vector<TurntableFrame>& frames,
                                             const TurntableGifOptions& options) {
  checkFrames(frames, "turntable GIF");
  int maxW = 0, maxH = 0;
  for (const auto& f : frames) maxW = std::max(maxW, f.display.width), maxH = std::max(maxH, f.display.height);
  // Every frame of a GIF has the size of the first: one size for all, as large
  // as fits in maxSize (small renders grow by whole factors).
  const int size = std::max(64, options.maxSize);
  const Rect fit = fitInside(maxW, maxH, {0, 0, size, size});
  const int width = fit.w, height = fit.h + kLabelBand;
  const Font& font = Font::reportFont();
  std::vector<Canvas> out;
  for (const auto& f : frames) {
    Canvas frame(width, height, kBackground);
    frame.blit(f.display, fitInside(f.display.width, f.display.height, {0, 0, width, fit.h}));
    font.draw(frame, width / 2, fit.h + 4 + font.ascent(kLabelSize), azimuthLabel(f.azimuthDegrees), kLabelSize, kText,
              Align::Centre);
    out.push_back(std::move(frame));
  }
  return out;
}

void writeTurntableGif(const std::filesystem::path& file, const std::vector<TurntableFrame>& frames,
                       const TurntableGifOptions& options) {
  const std::vector<Canvas> canvases = renderTurntableGifFrames(frames, options);
  auto out = OIIO::ImageOutput::create(file.string());
  if (!out) throw OutputError(file, "cannot create an image writer: " + OIIO::geterror());
  if (canvases.size() > 1 && !out->supports("multiimage"))
    throw OutputError(file, fmt::format("the {} writer cannot hold several frames", out->format_name()));
  OIIO::ImageSpec spec(canvases[0].width(), canvases[0].height(), 3, OIIO::TypeDesc::UINT8);
  // GIF stores a delay per frame in 1/100 s; a rational of hundredths keeps it exact.
  const int fps[2] = {std::max(1, int(std::lround(options.framesPerSecond * 100.0))), 100};
  spec.attribute("FramesPerSecond", OIIO::TypeRational, fps);
  spec.attribute("oiio:Movie", 1);
  spec.attribute("oiio:LoopCount", std::clamp(options.loopCount, 0, 65535));
  for (size_t i = 0; i < canvases.size(); ++i) {
    std::vector<uint8_t> px = canvases[i].toRgb8();
    const bool opened = i == 0 ? out->open(file.string(), spec)
                               : out->open(file.string(), spec, OIIO::ImageOutput::AppendSubimage);
    if (!opened || !out->write_image(OIIO::TypeDesc::UINT8, px.data()))
      throw OutputError(file, fmt::format("cannot write frame {}: {}", i, out->geterror()));
  }
  if (!out->close()) throw OutputError(file, "cannot finish the GIF: " + out->geterror());
}

int countSubimages(const std::filesystem::path& file) {
  auto in = OIIO::ImageInput::open(file.string());
  if (!in) throw InputError(file, "cannot open: " + OIIO::geterror());
  int n = 0;
  while (in->seek_subimage(n, 0)) ++n;
  return n;
}

}  // namespace volstyle::report
