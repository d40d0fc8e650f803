#include "report/pareto_chart.hpp"

#include "report/plot_style.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>

namespace volstyle::report {

namespace {

using namespace plot;

constexpr int kPanelHeight = 520, kPanelMinWidth = 420;
constexpr int kLeftAxis = 74, kBottomAxis = 56, kPanelGap = 34, kPanelTitle = 26;
constexpr int kLabelSize = 11;
constexpr Rgb kFront{0.55f, 0.55f, 0.58f};

// Okabe & Ito's colour-blind-safe set, in the order groups are named.
Rgb groupColour(int g) {
  static constexpr Rgb c[] = {{0.0f, 0.447f, 0.698f},   {0.835f, 0.369f, 0.0f},   {0.0f, 0.620f, 0.451f},
                              {0.800f, 0.475f, 0.655f}, {0.902f, 0.624f, 0.0f},   {0.337f, 0.706f, 0.914f},
                              {0.941f, 0.894f, 0.259f}, {0.0f, 0.0f, 0.0f}};
  return c[std::clamp(g, 0, 7)];
}

bool plottable(const ParetoPoint& p) {
  return std::isfinite(p.seconds) && p.seconds > 0 && std::isfinite(p.error) && p.error > 0;
}

struct LogRange {
  double lo = 0, hi = 1;  // log10, whole decades
};

LogRange decadesAround(double lo, double hi) {
  if (!(hi >= lo)) return {};
  LogRange r{std::floor(std::log10(lo)), std::ceil(std::log10(hi))};
  if (r.hi - r.lo < 1) r.hi = r.lo + 1;
  return r;
}

struct LogLogPanel {
  Rect area;
  LogRange x, y;
  Canvas::Point toPixel(double sx, double ey) const {
    double u = (std::log10(sx) - x.lo) / (x.hi - x.lo), v = (std::log10(ey) - y.lo) / (y.hi - y.lo);
    return {area.x + u * area.w, area.y + (1.0 - v) * area.h};
  }
};

void drawAxes(Canvas& cv, const Font& font, const LogLogPanel& P) {
  const Rect& A = P.area;
  for (int e = int(P.y.lo); e <= int(P.y.hi); ++e) {
    int iy = std::clamp(int(std::floor(P.toPixel(std::pow(10.0, P.x.lo), std::pow(10.0, e)).y)), A.y, A.bottom() - 1);
    cv.fillRect({A.x, iy, A.w, 1}, kGrid);
    cv.fillRect({A.x - 6, iy, 6, 1}, kAxis);
    font.draw(cv, A.x - 9, iy + font.ascent(kTickSize) / 2, decadeLabel(e), kTickSize, kInk, Align::Right);
  }
  for (int e = int(P.x.lo); e <= int(P.x.hi); ++e) {
    int ix = std::clamp(int(std::floor(P.toPixel(std::pow(10.0, e), std::pow(10.0, P.y.lo)).x)), A.x, A.right() - 1);
    cv.fillRect({ix, A.y, 1, A.h}, kGrid);
    cv.fillRect({ix, A.bottom(), 1, 6}, kAxis);
    font.draw(cv, ix, A.bottom() + 8 + font.ascent(kTickSize), decadeLabel(e), kTickSize, kInk, Align::Centre);
  }
  // Minor ticks 2..9 on both axes.
  for (int e = int(P.y.lo); e < int(P.y.hi); ++e)
    for (int m = 2; m <= 9; ++m) {
      int iy = int(std::floor(P.toPixel(std::pow(10.0, P.x.lo), m * std::pow(10.0, e)).y));
      cv.fillRect({A.x - 3, iy, 3, 1}, kAxis);
    }
  for (int e = int(P.x.lo); e < int(P.x.hi); ++e)
    for (int m = 2; m <= 9; ++m) {
      int ix = int(std::floor(P.toPixel(m * std::pow(10.0, e), std::pow(10.0, P.y.lo)).x));
      cv.fillRect({ix, A.bottom(), 1, 3}, kAxis);
    }
  cv.strokeRect({A.x - 1, A.y - 1, A.w + 2, A.h + 2}, kAxis);
}

}  // namespace

std::vector<size_t> paretoFront(const std::vector<ParetoPoint>& points) {
  std::vector<size_t> idx;
  for (size_t i = 0; i < points.size(); ++i)
    if (plottable(points[i])) idx.push_back(i);
  std::sort(idx.begin(), idx.end(), [&](size_t a, size_t b) {
    if (points[a].seconds != points[b].seconds) return points[a].seconds < points[b].seconds;
    return points[a].error < points[b].error;
  });
  // Sweep by time: a point is on the front when its error beats every faster one.
  std::vector<size_t> front;
  double best = std::numeric_limits<double>::infinity();
  for (size_t i : idx)
    if (points[i].error < best) {
      front.push_back(i);
      best = points[i].error;
    }
  return front;
}

bool nearFront(const std::vector<ParetoPoint>& points, size_t i, double factor) {
  if (!plottable(points[i])) return false;
  // Multiplicative epsilon-dominance: p, made `factor` faster AND `factor` more
  // accurate, would be dominated by no point.
  const double x = points[i].seconds / factor, y = points[i].error / factor;
  for (const auto& q : points)
    if (plottable(q) && q.seconds <= x && q.error <= y && (q.seconds < x || q.error < y)) return false;
  return true;
}

ParetoChart renderParetoChart(const std::vector<ParetoPanel>& panels, const std::vector<std::string>& groupNames,
                              const std::string& title, const std::string& footnote) {
  const Font& font = Font::reportFont();
  const int n = std::max<int>(1, int(panels.size()));
  const int panelW = kPanelMinWidth + 60;
  const int width = 2 * kMargin + n * (kLeftAxis + panelW) + (n - 1) * kPanelGap;
  const int legendH = kTextSize + 16;
  const int top = kMargin + kTitleSize + 14 + legendH;
  const int height = top + kPanelTitle + kPanelHeight + kBottomAxis + 26 + kMargin;
  ParetoChart chart;
  chart.canvas = Canvas(width, height, kPaper);
  Canvas& cv = chart.canvas;

  font.draw(cv, kMargin, kMargin + font.ascent(kTitleSize), font.elide(title, kTitleSize, width - 2 * kMargin),
            kTitleSize, kInk);
  // Legend: groups, the default's ring, the front.
  int lx = kMargin + kLeftAxis;
  const int base = kMargin + kTitleSize + 14 + font.ascent(kTextSize);
  const double ly = base - font.ascent(kTextSize) / 2.5;
  for (size_t g = 0; g < groupNames.size(); ++g) {
    cv.disc(lx + 6, ly, 4.5, groupColour(int(g)));
    lx += 16;
    lx += font.draw(cv, lx, base, groupNames[g], kTextSize, kInk) + 22;
  }
  cv.disc(lx + 8, ly, 9.0, kInk);
  cv.disc(lx + 8, ly, 7.0, kPaper);
  cv.disc(lx + 8, ly, 4.5, kAxis);
  lx += 22;
  lx += font.draw(cv, lx, base, "default", kTextSize, kInk) + 22;
  cv.line(lx, ly, lx + 28, ly, kFront, 2.0);
  lx += 34;
  font.draw(cv, lx, base, "Pareto front", kTextSize, kInk);

  for (int k = 0; k < int(panels.size()); ++k) {
    const ParetoPanel& panel = panels[k];
    LogLogPanel P;
    P.area = {kMargin + kLeftAxis + k * (kLeftAxis + panelW + kPanelGap), top + kPanelTitle, panelW, kPanelHeight};
    chart.areas.push_back(P.area);
    double xlo = std::numeric_limits<double>::infinity(), xhi = -xlo, ylo = xlo, yhi = -xlo;
    for (const auto& p : panel.points)
      if (plottable(p)) {
        xlo = std::min(xlo, p.seconds), xhi = std::max(xhi, p.seconds);
        ylo = std::min(ylo, p.error), yhi = std::max(yhi, p.error);
      }
    P.x = decadesAround(xlo, xhi);
    P.y = decadesAround(ylo, yhi);
    font.draw(cv, P.area.x, top + font.ascent(kTextSize), font.elide(panel.title, kTextSize, panelW), kTextSize, kInk);
    drawAxes(cv, font, P);
    font.draw(cv, P.area.x + panelW / 2, P.area.bottom() + 30 + font.ascent(kTextSize), panel.xTitle, kTextSize, kInk,
              Align::Centre);
    font.drawVertical(cv, P.area.x - kLeftAxis + 12, P.area.y + P.area.h / 2, panel.yTitle, kTextSize, kInk);
    if (!std::isfinite(xlo)) {
      font.draw(cv, P.area.x + panelW / 2, P.area.y + P.area.h / 2, "no measurements", kTextSize, kInk, Align::Centre);
      continue;
    }
    // Front: a staircase (each front point holds until a faster-to-better one).
    auto front = paretoFront(panel.points);
    std::vector<Canvas::Point> stairs;
    for (size_t j = 0; j < front.size(); ++j) {
      auto q = P.toPixel(panel.points[front[j]].seconds, panel.points[front[j]].error);
      if (j > 0) stairs.push_back({q.x, stairs.back().y});
      stairs.push_back(q);
    }
    if (!stairs.empty()) stairs.push_back({double(P.area.right()), stairs.back().y});
    cv.polyline(stairs, kFront, 2.0);
    for (const auto& p : panel.points) {
      if (!plottable(p)) continue;
      auto q = P.toPixel(p.seconds, p.error);
      if (p.isDefault) {
        cv.disc(q.x, q.y, 9.0, kInk);
        cv.disc(q.x, q.y, 7.0, kPaper);
      }
      cv.disc(q.x, q.y, 4.5, groupColour(p.group));
    }
    // Labels right of their point (left of it near the right edge), moved up or
    // down by whole lines until they overlap no label placed before them.
    std::vector<Rect> placed;
    auto overlaps = [&](const Rect& r) {
      for (const auto& o : placed)
        if (r.x < o.right() && o.x < r.right() && r.y < o.bottom() && o.y < r.bottom()) return true;
      return false;
    };
    const int lineH = kLabelSize + 2;
    for (const auto& p : panel.points) {
      if (!plottable(p)) continue;
      auto q = P.toPixel(p.seconds, p.error);
      const int w = font.textWidth(p.label, kLabelSize);
      const bool left = q.x + 8 + w > P.area.right();
      const int x = left ? int(q.x) - 8 - w : int(q.x) + 8;
      Rect r{x, int(q.y) - lineH / 2, w, lineH};
      for (int k : {0, 1, -1, 2, -2, 3, -3}) {
        Rect t{r.x, r.y + k * lineH, r.w, r.h};
        if (!overlaps(t)) {
          r = t;
          break;
        }
      }
      placed.push_back(r);
      font.draw(cv, r.x, r.y + lineH / 2 + font.ascent(kLabelSize) / 2, p.label, kLabelSize, kInk);
    }
  }
  font.draw(cv, kMargin, height - kMargin - 4, font.elide(footnote, kTickSize, width - 2 * kMargin), kTickSize, kAxis);
  return chart;
}

void writeParetoChart(const std::filesystem::path& file, const std::vector<ParetoPanel>& panels,
                      const std::vector<std::string>& groupNames, const std::string& title,
                      const std::string& footnote) {
  writePng(file, renderParetoChart(panels, groupNames, title, footnote).canvas);
}

}  // namespace volstyle::report
