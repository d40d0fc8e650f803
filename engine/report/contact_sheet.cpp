#include "report/contact_sheet.hpp"

#include "core/errors.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>

namespace volstyle::report {

namespace {

using namespace sheet;  // colours and spacing shared with the turntable (raster.hpp)

constexpr int kLabelWidth = 210;
constexpr int kTitleSize = 22;
constexpr int kTextSize = 15;
constexpr int kSmallSize = 13;
constexpr int kLine = 20;  // line pitch for kTextSize

const std::array<const char*, ContactSheetLayout::kColumns> kColumnTitles = {
    "original render", "target (painted)", "result", "error |result \u2212 target|", "why (residual cause)"};

// The "why" column's palette: distinct hues, readable on the dark sheet.
constexpr std::array<Rgb, 6> kCausePalette = {Rgb{0.35f, 0.65f, 1.0f}, Rgb{0.40f, 0.85f, 0.40f},
                                              Rgb{1.0f, 0.80f, 0.20f}, Rgb{1.0f, 0.35f, 0.35f},
                                              Rgb{0.80f, 0.45f, 1.0f}, Rgb{0.30f, 0.90f, 0.90f}};

// 1, 2, 2.5 or 5 × 10^k, the smallest such value >= v (v > 0).
double niceCeil(double v) {
  double decade = std::pow(10.0, std::floor(std::log10(v)));
  for (double m : {1.0, 2.0, 2.5, 5.0, 10.0})
    if (m * decade >= v * (1 - 1e-9)) return m * decade;
  return 10 * decade;
}

std::string number(double v) { return v == 0 ? std::string("0") : fmt::format("{:.3g}", v); }

bool hasPixels(const ImageRGBA& img) { return img.width > 0 && img.height > 0; }

void checkSize(const ContactSheetRow& row, const ImageRGBA& img, const char* what, int w, int h) {
  if (img.width != w || img.height != h || img.rgba.size() != size_t(w) * h * 4)
    throw SettingError(fmt::format("contact sheet, view '{}': {} is {}x{}, the target is {}x{}", row.viewName, what,
                                   img.width, img.height, w, h));
}

float weightAt(const ContactSheetRow& row, size_t p) { return row.weight.empty() ? 1.0f : row.weight[p]; }

ViewErrorSummary summarise(const ContactSheetRow& row) {
  ViewErrorSummary s;
  s.viewName = row.viewName;
  const size_t n = size_t(row.targetLinear.width) * row.targetLinear.height;
  double num = 0, numOriginal = 0, den = 0;
  size_t masked = 0;
  const bool hasOriginal = hasPixels(row.originalLinear);
  for (size_t p = 0; p < n; ++p) {
    const float w = weightAt(row, p);
    if (!(w > 0)) {
      ++masked;
      continue;
    }
    const float* t = &row.targetLinear.rgba[p * 4];
    const float* r = &row.resultLinear.rgba[p * 4];
    for (int c = 0; c < 3; ++c) {
      num += w * double(r[c] - t[c]) * (r[c] - t[c]);
      den += w * double(t[c]) * t[c];
      if (hasOriginal) {
        const float o = row.originalLinear.rgba[p * 4 + c];
        numOriginal += w * double(o - t[c]) * (o - t[c]);
      }
    }
    s.maxPixelError = std::max<double>(s.maxPixelError, pixelError(r, t));
  }
  den = std::max(den, 1e-300);
  s.weightedRelativeRms = std::sqrt(num / den);
  if (hasOriginal) s.originalWeightedRelativeRms = std::sqrt(numOriginal / den);
  s.maskedFraction = n ? double(masked) / double(n) : 0.0;
  return s;
}

// The error that maps to the top of the colour map: the 99th percentile of the
// unmasked pixel errors (so a few hot pixels do not wash out the rest), rounded
// up to a value whose tick labels read cleanly. Also the weighted mean target
// value (mean over RGB), to express errors as a fraction of it.
struct ErrorScale {
  double max = 1;
  double meanTarget = 0;
};

ErrorScale chooseScale(const std::vector<ContactSheetRow>& rows, const ContactSheetOptions& options) {
  std::vector<float> errors;
  double sumW = 0, sumWT = 0;
  for (const auto& row : rows) {
    const size_t n = size_t(row.targetLinear.width) * row.targetLinear.height;
    for (size_t p = 0; p < n; ++p) {
      const float w = weightAt(row, p);
      if (!(w > 0)) continue;
      const float* t = &row.targetLinear.rgba[p * 4];
      float e = pixelError(&row.resultLinear.rgba[p * 4], t);
      if (std::isfinite(e)) errors.push_back(e);
      sumW += w;
      sumWT += w * (double(t[0]) + t[1] + t[2]) / 3.0;
    }
  }
  ErrorScale s;
  s.meanTarget = sumW > 0 ? sumWT / sumW : 0.0;
  if (options.errorScaleMax > 0) {
    s.max = options.errorScaleMax;
    return s;
  }
  double p99 = 0;
  if (!errors.empty()) {
    auto k = errors.begin() + std::ptrdiff_t(std::min(errors.size() - 1, size_t(0.99 * double(errors.size()))));
    std::nth_element(errors.begin(), k, errors.end());
    p99 = *k;
    if (!(p99 > 0)) p99 = *std::max_element(errors.begin(), errors.end());
  }
  // A perfect match still needs a scale: 1e-3 of the mean target (or 1e-6).
  if (!(p99 > 0)) p99 = s.meanTarget > 0 ? 1e-3 * s.meanTarget : 1e-6;
  s.max = niceCeil(p99);
  return s;
}

// The error map at picture resolution: each sheet pixel averages the error of the
// unmasked source pixels it covers (the same footprint as the pictures beside
// it); a sheet pixel that covers only masked source pixels shows the checker.
void drawErrorMap(Canvas& canvas, const ContactSheetRow& row, const Rect& dst, double scaleMax) {
  const ImageRGBA& T = row.targetLinear;
  const ImageRGBA& R = row.resultLinear;
  for (int dy = 0; dy < dst.h; ++dy) {
    SourceSpan sy = sourceSpan(dy, dst.h, T.height);
    for (int dx = 0; dx < dst.w; ++dx) {
      SourceSpan sx = sourceSpan(dx, dst.w, T.width);
      double acc = 0;
      int n = 0;
      for (int y = sy.first; y < sy.last; ++y)
        for (int x = sx.first; x < sx.last; ++x) {
          size_t p = size_t(y) * T.width + x;
          if (!(weightAt(row, p) > 0)) continue;
          float e = pixelError(&R.rgba[p * 4], &T.rgba[p * 4]);
          acc += std::isfinite(e) ? e : scaleMax;  // NaN/inf results show as off the scale
          ++n;
        }
      const int cx = dst.x + dx, cy = dst.y + dy;
      if (n == 0)
        canvas.set(cx, cy, Canvas::checkerColour(cx, cy));
      else
        canvas.set(cx, cy, heatColour(float(acc / n / scaleMax)));
    }
  }
}

// The "why" map: each sheet pixel shows the cause most of its covered source
// pixels' residual belongs to, brighter where that error is larger (a quarter
// of full brightness at no error, full at the scale's top): where the error is,
// and why.
void drawCauseMap(Canvas& canvas, const ContactSheetRow& row, const Rect& dst, double scaleMax, size_t causes) {
  const ImageRGBA& T = row.targetLinear;
  const ImageRGBA& R = row.resultLinear;
  for (int dy = 0; dy < dst.h; ++dy) {
    SourceSpan sy = sourceSpan(dy, dst.h, T.height);
    for (int dx = 0; dx < dst.w; ++dx) {
      SourceSpan sx = sourceSpan(dx, dst.w, T.width);
      std::array<double, kCausePalette.size() + 1> weightOf{};
      double acc = 0;
      int n = 0;
      for (int y = sy.first; y < sy.last; ++y)
        for (int x = sx.first; x < sx.last; ++x) {
          size_t p = size_t(y) * T.width + x;
          if (!(weightAt(row, p) > 0)) continue;
          float e = pixelError(&R.rgba[p * 4], &T.rgba[p * 4]);
          e = std::isfinite(e) ? e : float(scaleMax);
          const size_t c = p < row.cause.size() && row.cause[p] <= causes ? row.cause[p] : 0;
          weightOf[c] += double(e) * e;
          acc += e;
          ++n;
        }
      const int cx = dst.x + dx, cy = dst.y + dy;
      if (n == 0) {
        canvas.set(cx, cy, Canvas::checkerColour(cx, cy));
        continue;
      }
      size_t best = 0;
      for (size_t c = 1; c < weightOf.size(); ++c)
        if (weightOf[c] > weightOf[best]) best = c;
      if (best == 0) {
        canvas.set(cx, cy, kBackground);
        continue;
      }
      const float level = 0.25f + 0.75f * std::clamp(float(acc / n / scaleMax), 0.0f, 1.0f);
      const Rgb col = causeColour(int(best));
      canvas.set(cx, cy, {col.r * level, col.g * level, col.b * level});
    }
  }
}

}  // namespace

Rgb causeColour(int cause) {
  return cause >= 1 && cause <= int(kCausePalette.size()) ? kCausePalette[size_t(cause - 1)] : kBackground;
}

float pixelError(const float* r, const float* t) {
  return std::max({std::abs(r[0] - t[0]), std::abs(r[1] - t[1]), std::abs(r[2] - t[2])});
}

ContactSheet renderContactSheet(const std::vector<ContactSheetRow>& rows, const ContactSheetOptions& options) {
  if (rows.empty()) throw SettingError("contact sheet: no target views to show");
  int maxSrcW = 0;
  for (const auto& row : rows) {
    const int w = row.targetLinear.width, h = row.targetLinear.height;
    if (w <= 0 || h <= 0) throw SettingError(fmt::format("contact sheet, view '{}': the target image is empty", row.viewName));
    checkSize(row, row.resultLinear, "the scene-linear result", w, h);
    checkSize(row, row.originalDisplay, "the display original", w, h);
    checkSize(row, row.targetDisplay, "the display target", w, h);
    checkSize(row, row.resultDisplay, "the display result", w, h);
    if (hasPixels(row.originalLinear)) checkSize(row, row.originalLinear, "the scene-linear original", w, h);
    if (!row.weight.empty() && row.weight.size() != size_t(w) * h)
      throw SettingError(fmt::format("contact sheet, view '{}': {} weights for a {}x{} target", row.viewName,
                                     row.weight.size(), w, h));
    maxSrcW = std::max(maxSrcW, w);
  }
  const Font& font = Font::reportFont();
  const ErrorScale scale = chooseScale(rows, options);

  // ---- layout
  const bool showsCauses =
      !options.causeNames.empty() && std::any_of(rows.begin(), rows.end(), [](const auto& r) { return !r.cause.empty(); });
  const int columns = showsCauses ? 5 : 4;
  const size_t causeCount = std::min(options.causeNames.size(), kCausePalette.size());
  const int maxWidth = std::max(options.maxWidth, 2 * kMargin + kLabelWidth + columns * 64 + (columns - 1) * kGap);
  const int available = (maxWidth - 2 * kMargin - kLabelWidth - columns * kGap) / columns;
  // Pictures fill their cells: small renders grow by the largest whole factor
  // that fits (pixels stay square blocks), large ones shrink to the space.
  const int cellW = maxSrcW <= available ? maxSrcW * std::max(1, available / maxSrcW) : available;
  const int sheetW = 2 * kMargin + kLabelWidth + kGap + columns * cellW + (columns - 1) * kGap;

  ContactSheet sheet;
  ContactSheetLayout& L = sheet.layout;
  L.columns = columns;
  L.errorScaleMax = float(scale.max);
  int y = kMargin;
  const int headerLines = 1 + 1 + int(options.notes.size());
  L.header = {kMargin, y, sheetW - 2 * kMargin, kTitleSize + 8 + (headerLines - 1) * kLine};
  y = L.header.bottom() + kGap;
  const int gridX = kMargin + kLabelWidth + kGap;
  for (int c = 0; c < columns; ++c) L.columnHeaders[c] = {gridX + c * (cellW + kGap), y, cellW, kLine + 4};
  y += kLine + 4 + 4;
  for (const auto& row : rows) {
    ContactSheetLayout::Row r;
    r.sourceWidth = row.targetLinear.width;
    r.sourceHeight = row.targetLinear.height;
    int cellH = std::max(1, int(std::lround(double(cellW) * r.sourceHeight / r.sourceWidth)));
    // Fitting the widest image to cellW: a narrower one keeps its own scale factor.
    cellH = std::max(cellH, 6 * kLine);  // room for the row's figures
    r.label = {kMargin, y, kLabelWidth, cellH};
    for (int c = 0; c < columns; ++c) {
      r.cells[c] = {gridX + c * (cellW + kGap), y, cellW, cellH};
      r.pictures[c] = fitInside(r.sourceWidth, r.sourceHeight, r.cells[c]);
    }
    L.rows.push_back(r);
    y += cellH + kGap;
  }
  const int footerY = y + kGap;
  const int barW = std::min(sheetW - 2 * kMargin - 260, 640);
  L.scaleBar = {kMargin + 200, footerY + 4, std::max(barW, 200), 18};
  L.maskSwatch = {kMargin, footerY + 4 + 18 + 64, 36, 18};
  int sheetH = L.maskSwatch.bottom() + 3 * kLine + kMargin;
  if (showsCauses) {  // the legend: one swatch per cause, in a line below the notes
    const int ly = L.maskSwatch.bottom() + 3 * kLine;
    const int step = std::max(120, (sheetW - 2 * kMargin - 140) / int(causeCount));
    for (size_t c = 0; c < causeCount; ++c) L.causeSwatches.push_back({kMargin + 140 + int(c) * step, ly, 24, 16});
    sheetH += 16 + kLine;
  }

  // ---- drawing
  sheet.canvas = Canvas(sheetW, sheetH, kBackground);
  Canvas& cv = sheet.canvas;
  const int innerW = sheetW - 2 * kMargin;

  int base = L.header.y + font.ascent(kTitleSize);
  std::string title = "volstyle contact sheet";
  if (!options.jobId.empty()) title += "  \u00b7  job " + options.jobId;
  font.draw(cv, kMargin, base, font.elide(title, kTitleSize, innerW), kTitleSize, kText);
  base += kTitleSize + 8;
  std::vector<std::string> facts;
  if (!options.unknowns.empty()) facts.push_back("unknowns: " + options.unknowns);
  if (!options.iterations.empty()) facts.push_back("iterations: " + options.iterations);
  if (!options.residualBefore.empty() || !options.residualAfter.empty())
    facts.push_back("relative residual: " + (options.residualBefore.empty() ? "?" : options.residualBefore) +
                    " \u2192 " + (options.residualAfter.empty() ? "?" : options.residualAfter));
  std::string factLine;
  for (size_t i = 0; i < facts.size(); ++i) factLine += (i ? "     " : "") + facts[i];
  font.draw(cv, kMargin, base, font.elide(factLine, kTextSize, innerW), kTextSize, kText);
  for (const auto& note : options.notes) {
    base += kLine;
    font.draw(cv, kMargin, base, font.elide(note, kTextSize, innerW), kTextSize, kDimText);
  }

  for (int c = 0; c < columns; ++c) {
    const Rect& h = L.columnHeaders[c];
    font.draw(cv, h.x + h.w / 2, h.y + font.ascent(kTextSize), font.elide(kColumnTitles[c], kTextSize, h.w), kTextSize,
              kText, Align::Centre);
  }

  for (size_t v = 0; v < rows.size(); ++v) {
    const ContactSheetRow& row = rows[v];
    const ContactSheetLayout::Row& r = L.rows[v];
    ViewErrorSummary s = summarise(row);
    const std::array<const ImageRGBA*, 3> pictures = {&row.originalDisplay, &row.targetDisplay, &row.resultDisplay};
    for (int c = 0; c < 3; ++c) cv.blit(*pictures[c], r.pictures[c]);
    drawErrorMap(cv, row, r.pictures[3], scale.max);
    if (showsCauses) drawCauseMap(cv, row, r.pictures[4], scale.max, causeCount);
    for (int c = 0; c < columns; ++c) {
      const Rect& p = r.pictures[c];
      cv.strokeRect({p.x - 1, p.y - 1, p.w + 2, p.h + 2}, kFrame);
    }

    int ly = r.label.y + font.ascent(17);
    font.draw(cv, r.label.x, ly, font.elide(row.viewName, 17, r.label.w), 17, kText);
    ly += kLine + 6;
    font.draw(cv, r.label.x, ly, "rel. RMS error: original \u2192 result", kSmallSize, kDimText);
    ly += kLine;
    std::string rms = s.originalWeightedRelativeRms >= 0
                          ? fmt::format("{:.3g} \u2192 {:.3g}", s.originalWeightedRelativeRms, s.weightedRelativeRms)
                          : fmt::format("{:.3g}", s.weightedRelativeRms);
    font.draw(cv, r.label.x, ly, font.elide(rms, 17, r.label.w), 17, kText);
    ly += kLine + 4;
    font.draw(cv, r.label.x, ly, "max pixel error " + number(s.maxPixelError), kSmallSize, kDimText);
    ly += kLine;
    font.draw(cv, r.label.x, ly, fmt::format("masked {:.1f}% of pixels", 100.0 * s.maskedFraction), kSmallSize,
              kDimText);
    sheet.views.push_back(std::move(s));
  }

  // ---- footer: the scale bar, the mask swatch and what the numbers mean
  const Rect& bar = L.scaleBar;
  for (int x = 0; x < bar.w; ++x)
    cv.fillRect({bar.x + x, bar.y, 1, bar.h}, heatColour(bar.w > 1 ? float(x) / float(bar.w - 1) : 0.0f));
  cv.strokeRect({bar.x - 1, bar.y - 1, bar.w + 2, bar.h + 2}, kFrame);
  font.draw(cv, kMargin, bar.y + font.ascent(kTextSize), "error scale", kTextSize, kText);
  font.draw(cv, kMargin, bar.bottom() + 4 + font.ascent(kSmallSize), "radiance (scene-linear)", kSmallSize, kDimText);
  if (scale.meanTarget > 0)
    font.draw(cv, kMargin, bar.bottom() + 4 + kLine + font.ascent(kSmallSize), "% of mean target", kSmallSize,
              kDimText);
  const double mantissa = scale.max / std::pow(10.0, std::floor(std::log10(scale.max)));
  const int steps = (std::abs(mantissa - 1) < 1e-6 || std::abs(mantissa - 2) < 1e-6) ? 4 : 5;
  for (int i = 0; i <= steps; ++i) {
    const int tx = bar.x + int(std::lround(double(i) / steps * (bar.w - 1)));
    cv.fillRect({tx, bar.bottom() + 1, 1, 5}, kText);
    const double value = scale.max * i / steps;
    std::string label = number(value);
    if (i == steps && options.errorScaleMax <= 0) label = "\u2265 " + label;
    Align a = i == 0 ? Align::Left : i == steps ? Align::Right : Align::Centre;
    font.draw(cv, tx + (i == steps ? 1 : 0), bar.bottom() + 4 + font.ascent(kSmallSize), label, kSmallSize, kText, a);
    if (scale.meanTarget > 0)
      font.draw(cv, tx + (i == steps ? 1 : 0), bar.bottom() + 4 + kLine + font.ascent(kSmallSize),
                fmt::format("{:.3g}%", 100.0 * value / scale.meanTarget), kSmallSize, kDimText, a);
  }
  const int noteX = bar.right() + 24;
  if (noteX + 120 < sheetW - kMargin) {
    const int w = sheetW - kMargin - noteX;
    font.draw(cv, noteX, bar.y + font.ascent(kSmallSize), font.elide("one scale for all views", kSmallSize, w),
              kSmallSize, kDimText);
    font.draw(cv, noteX, bar.y + kLine + font.ascent(kSmallSize),
              font.elide(fmt::format("mean target radiance {}", number(scale.meanTarget)), kSmallSize, w), kSmallSize,
              kDimText);
  }

  cv.fillChecker(L.maskSwatch);
  cv.strokeRect({L.maskSwatch.x - 1, L.maskSwatch.y - 1, L.maskSwatch.w + 2, L.maskSwatch.h + 2}, kFrame);
  const int textX = L.maskSwatch.right() + 10;
  font.draw(cv, textX, L.maskSwatch.y + font.ascent(kSmallSize),
            font.elide("masked pixels (weight 0): not fitted, no error shown", kSmallSize, sheetW - kMargin - textX),
            kSmallSize, kText);
  int fy = L.maskSwatch.bottom() + kLine;
  font.draw(cv, kMargin, fy,
            font.elide("error = max over R, G, B of |result \u2212 target| in scene-linear radiance; pictures are "
                       "display-encoded",
                       kSmallSize, innerW),
            kSmallSize, kDimText);
  fy += kLine;
  font.draw(cv, kMargin, fy,
            font.elide("weighted rel. RMS = \u221a(\u03a3 w\u00b7|result \u2212 target|\u00b2 / \u03a3 "
                       "w\u00b7|target|\u00b2) over RGB, original \u2192 result",
                       kSmallSize, innerW),
            kSmallSize, kDimText);
  if (showsCauses) {
    const int ly = L.causeSwatches.front().y;
    font.draw(cv, kMargin, ly + font.ascent(kSmallSize), "why: residual cause", kSmallSize, kText);
    for (size_t c = 0; c < L.causeSwatches.size(); ++c) {
      const Rect& sw = L.causeSwatches[c];
      cv.fillRect(sw, causeColour(int(c + 1)));
      cv.strokeRect({sw.x - 1, sw.y - 1, sw.w + 2, sw.h + 2}, kFrame);
      const int nextX = c + 1 < L.causeSwatches.size() ? L.causeSwatches[c + 1].x : sheetW - kMargin;
      font.draw(cv, sw.right() + 6, ly + font.ascent(kSmallSize),
                font.elide(options.causeNames[c], kSmallSize, std::max(10, nextX - sw.right() - 12)), kSmallSize,
                kDimText);
    }
  }
  return sheet;
}

std::vector<ViewErrorSummary> writeContactSheet(const std::filesystem::path& file,
                                                const std::vector<ContactSheetRow>& rows,
                                                const ContactSheetOptions& options) {
  ContactSheet sheet = renderContactSheet(rows, options);
  writePng(file, sheet.canvas);
  return sheet.views;
}

}  // namespace volstyle::report
