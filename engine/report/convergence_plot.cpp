#include "report/convergence_plot.hpp"

#include "core/errors.hpp"
#include "report/plot_style.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>

namespace volstyle::report {

namespace {

// Paper, ink, grid and text sizes: report/plot_style.hpp; series colours are
// Okabe & Ito's colour-blind-safe set (blue, vermillion, bluish green).
using namespace plot;

constexpr int kWidth = 1400, kHeight = 580;
constexpr int kLeftAxis = 78, kBottomAxis = 56, kPanelGap = 40;

constexpr std::array<ConvergenceSeries, 3> kSeries = {ConvergenceSeries::Objective, ConvergenceSeries::Residual,
                                                      ConvergenceSeries::ProjectedGradient};

const char* seriesName(ConvergenceSeries s) {
  switch (s) {
    case ConvergenceSeries::Objective: return "objective (data + regularisers)";
    case ConvergenceSeries::Residual: return "residual norm \u2016D(Wa \u2212 o)\u2016";
    case ConvergenceSeries::ProjectedGradient: return "projected gradient norm \u2016Pg\u2016";
  }
  return "";
}

double valueOf(const ConvergencePoint& p, ConvergenceSeries s) {
  switch (s) {
    case ConvergenceSeries::Objective: return p.objective;
    case ConvergenceSeries::Residual: return p.residualNorm;
    case ConvergenceSeries::ProjectedGradient: return p.projectedGradientNorm;
  }
  return 0;
}

bool plottable(double v) { return std::isfinite(v) && v > 0; }

// A tick step of 1, 2 or 5 × 10^k giving about `target` intervals over `range`.
double niceStep(double range, int target) {
  double raw = range / target;
  double decade = std::pow(10.0, std::floor(std::log10(raw)));
  for (double m : {1.0, 2.0, 5.0})
    if (m * decade >= raw) return m * decade;
  return 10.0 * decade;
}

std::string tickLabel(double v, double step) {
  if (std::abs(v) < step * 1e-6) return "0";
  int decimals = std::max(0, -int(std::floor(std::log10(step) + 1e-9)));
  return fmt::format("{:.{}f}", v, decimals);
}

struct YRange {
  double lo = 0, hi = 1;  // log10
  bool any = false;
};

YRange yRangeOf(const std::vector<ConvergencePoint>& points) {
  double lo = std::numeric_limits<double>::infinity(), hi = -lo;
  for (const auto& p : points)
    for (auto s : kSeries)
      if (double v = valueOf(p, s); plottable(v)) {
        lo = std::min(lo, std::log10(v));
        hi = std::max(hi, std::log10(v));
      }
  YRange r;
  if (!std::isfinite(lo)) return r;
  r.any = true;
  r.lo = std::floor(lo);
  r.hi = std::ceil(hi);
  if (hi - lo < 1e-9) {  // all values equal: a decade either side, the values in the middle
    r.lo = lo - 1;
    r.hi = hi + 1;
  }
  return r;
}

void drawPanel(Canvas& cv, const Font& font, const PlotPanel& P, const std::vector<ConvergencePoint>& points,
               bool byTime, const char* xTitle, bool any) {
  const Rect& A = P.area;
  // y: decades (labelled; thinned so at most ~8 labels) and minor ticks 2..9.
  const int decades = int(std::lround(P.log10YMax - P.log10YMin));
  const int every = std::max(1, (decades + 7) / 8);
  const int firstDecade = int(std::ceil(P.log10YMin - 1e-9)), lastDecade = int(std::floor(P.log10YMax + 1e-9));
  for (int e = firstDecade; e <= lastDecade; ++e) {
    double py = P.toPixel(P.xMin, std::pow(10.0, e)).y;
    int iy = std::clamp(int(std::floor(py)), A.y, A.bottom() - 1);
    cv.fillRect({A.x, iy, A.w, 1}, kGrid);
    cv.fillRect({A.x - 6, iy, 6, 1}, kAxis);
    if ((e - firstDecade) % every == 0)
      font.draw(cv, A.x - 9, iy + font.ascent(kTickSize) / 2, decadeLabel(e), kTickSize, kInk, Align::Right);
  }
  if (decades <= 6)
    for (int e = int(std::floor(P.log10YMin)); e <= lastDecade; ++e)
      for (int m = 2; m <= 9; ++m) {
        double ly = e + std::log10(m);
        if (ly <= P.log10YMin || ly >= P.log10YMax) continue;
        int iy = int(std::floor(P.toPixel(P.xMin, std::pow(10.0, ly)).y));
        cv.fillRect({A.x - 3, iy, 3, 1}, kAxis);
      }
  // A half-decade range (equal values) has no decade inside it: label its ends.
  if (firstDecade > lastDecade)
    for (double ly : {P.log10YMin, P.log10YMax}) {
      int iy = std::clamp(int(std::floor(P.toPixel(P.xMin, std::pow(10.0, ly)).y)), A.y, A.bottom() - 1);
      font.draw(cv, A.x - 9, iy + font.ascent(kTickSize) / 2, fmt::format("{:.3g}", std::pow(10.0, ly)), kTickSize,
                kInk, Align::Right);
    }

  // x: 1, 2, 5 steps (whole iterations).
  double step = niceStep(P.xMax - P.xMin, 8);
  if (!byTime) step = std::max(1.0, std::round(step));
  for (double x = std::ceil(P.xMin / step - 1e-9) * step; x <= P.xMax + step * 1e-9; x += step) {
    int ix = std::clamp(int(std::floor(P.toPixel(x, 1.0).x)), A.x, A.right() - 1);
    cv.fillRect({ix, A.y, 1, A.h}, kGrid);
    cv.fillRect({ix, A.bottom(), 1, 6}, kAxis);
    font.draw(cv, ix, A.bottom() + 8 + font.ascent(kTickSize), tickLabel(x, step), kTickSize, kInk, Align::Centre);
  }
  cv.strokeRect({A.x - 1, A.y - 1, A.w + 2, A.h + 2}, kAxis);
  font.draw(cv, A.x + A.w / 2, A.bottom() + 30 + font.ascent(kTextSize), xTitle, kTextSize, kInk, Align::Centre);
  font.drawVertical(cv, A.x - kLeftAxis + 12, A.y + A.h / 2, "value (log scale)", kTextSize, kInk);
  if (!any) {
    font.draw(cv, A.x + A.w / 2, A.y + A.h / 2, points.empty() ? "no solver records" : "no positive finite values",
              kTextSize, kInk, Align::Centre);
    return;
  }

  // Series: lines broken at values that cannot be plotted; markers while sparse.
  const bool markers = points.size() <= 40;
  for (auto s : kSeries) {
    const Rgb colour = seriesColour(s);
    std::vector<Canvas::Point> run;
    auto flush = [&] {
      if (run.size() > 1) cv.polyline(run, colour, 2.0);
      if (run.size() == 1 && !markers) cv.disc(run[0].x, run[0].y, 3.0, colour);
      run.clear();
    };
    for (const auto& p : points) {
      double v = valueOf(p, s);
      double x = byTime ? p.seconds : p.iteration;
      if (!plottable(v) || !std::isfinite(x)) {
        flush();
        continue;
      }
      run.push_back(P.toPixel(x, v));
      if (markers) cv.disc(run.back().x, run.back().y, 3.0, colour);
    }
    flush();
  }
}

}  // namespace

Rgb seriesColour(ConvergenceSeries s) {
  switch (s) {
    case ConvergenceSeries::Objective: return {0.0f, 0.447f, 0.698f};           // #0072B2
    case ConvergenceSeries::Residual: return {0.835f, 0.369f, 0.0f};            // #D55E00
    case ConvergenceSeries::ProjectedGradient: return {0.0f, 0.620f, 0.451f};   // #009E73
  }
  return {};
}

Canvas::Point PlotPanel::toPixel(double x, double y) const {
  double u = xMax > xMin ? (x - xMin) / (xMax - xMin) : 0.5;
  double v = log10YMax > log10YMin ? (std::log10(y) - log10YMin) / (log10YMax - log10YMin) : 0.5;
  return {area.x + u * area.w, area.y + (1.0 - v) * area.h};
}

ConvergencePlot renderConvergencePlot(const std::vector<ConvergencePoint>& points, const std::string& title) {
  const Font& font = Font::reportFont();
  ConvergencePlot plot;
  plot.canvas = Canvas(kWidth, kHeight, kPaper);
  Canvas& cv = plot.canvas;

  for (const auto& p : points)
    for (auto s : kSeries)
      if (!plottable(valueOf(p, s))) ++plot.hiddenValues;
  const YRange yr = yRangeOf(points);

  // x ranges: iterations as recorded; time from 0 (the solve's start).
  double itMin = 0, itMax = 1, tMax = 1;
  if (!points.empty()) {
    itMin = itMax = points.front().iteration;
    tMax = 0;
    for (const auto& p : points) {
      itMin = std::min<double>(itMin, p.iteration);
      itMax = std::max<double>(itMax, p.iteration);
      if (std::isfinite(p.seconds)) tMax = std::max(tMax, p.seconds);
    }
    if (itMax == itMin) itMin -= 1, itMax += 1;
    if (!(tMax > 0)) tMax = 1;
  }

  int y = kMargin;
  font.draw(cv, kMargin, y + font.ascent(kTitleSize), font.elide(title, kTitleSize, kWidth - 2 * kMargin), kTitleSize,
            kInk);
  y += kTitleSize + 14;
  // Legend: a line sample and the name of each series.
  int lx = kMargin + kLeftAxis;
  const int legendBaseline = y + font.ascent(kTextSize);
  for (auto s : kSeries) {
    double ly = legendBaseline - font.ascent(kTextSize) / 2.5;
    cv.line(lx, ly, lx + 28, ly, seriesColour(s), 2.0);
    cv.disc(lx + 14, ly, 3.0, seriesColour(s));
    lx += 36;
    lx += font.draw(cv, lx, legendBaseline, seriesName(s), kTextSize, kInk) + 28;
  }
  y += kTextSize + 16;

  const int footer = 26;
  const int panelW = (kWidth - 2 * kMargin - 2 * kLeftAxis - kPanelGap) / 2;
  const int panelH = kHeight - y - kBottomAxis - footer - kMargin;
  plot.byIteration = {{kMargin + kLeftAxis, y, panelW, panelH}, itMin, itMax, yr.lo, yr.hi};
  plot.byTime = {{kMargin + 2 * kLeftAxis + panelW + kPanelGap, y, panelW, panelH}, 0.0, tMax * 1.02, yr.lo, yr.hi};
  drawPanel(cv, font, plot.byIteration, points, false, "iteration", yr.any);
  drawPanel(cv, font, plot.byTime, points, true, "wall time since the solve started (s)", yr.any);

  std::string note;
  if (!points.empty()) {
    const auto& last = points.back();
    note = fmt::format("last record: iteration {}, {:.3g} s, objective {:.4g}, residual {:.4g}, \u2016Pg\u2016 {:.4g}",
                       last.iteration, last.seconds, last.objective, last.residualNorm, last.projectedGradientNorm);
  }
  if (plot.hiddenValues > 0)
    note += fmt::format("{}{} value{} NaN, infinite or \u2264 0: not drawn", note.empty() ? "" : "   \u00b7   ",
                        plot.hiddenValues, plot.hiddenValues == 1 ? "" : "s");
  font.draw(cv, kMargin, kHeight - kMargin - 4, font.elide(note, kTickSize, kWidth - 2 * kMargin), kTickSize, kAxis);
  return plot;
}

void writeConvergencePlot(const std::filesystem::path& file, const std::vector<ConvergencePoint>& points,
                          const std::string& title) {
  writePng(file, renderConvergencePlot(points, title).canvas);
}

}  // namespace volstyle::report
