// The convergence plot: lines where the values are, log axes, odd inputs.
#include "report/convergence_plot.hpp"
#include "report_test_support.hpp"

#include <gtest/gtest.h>

using namespace volstyle;
using namespace volstyle::report;
using namespace volstyle::report::testing;

namespace {

// Three parallel geometric series two decades apart (they never cross).
std::vector<ConvergencePoint> monotone(int n) {
  std::vector<ConvergencePoint> pts;
  for (int i = 0; i < n; ++i) {
    double d = std::pow(10.0, -0.5 * i);
    pts.push_back({i, 0.25 * i, 100.0 * d, 1.0 * d, 0.01 * d});
  }
  return pts;
}

// Whether some pixel within `radius` of (x, y) has colour c (within tol).
bool colourNear(const Canvas& cv, Canvas::Point p, Rgb c, int radius = 1, float tol = 0.06f) {
  for (int dy = -radius; dy <= radius; ++dy)
    for (int dx = -radius; dx <= radius; ++dx)
      if (colourDistance(cv.at(int(p.x) + dx, int(p.y) + dy), c) < tol) return true;
  return false;
}

}  // namespace

TEST(ConvergencePlot, AMonotoneSeriesPutsLinePixelsWhereTheValuesAre) {
  auto pts = monotone(11);
  ConvergencePlot plot = renderConvergencePlot(pts, "monotone");
  EXPECT_EQ(plot.hiddenValues, 0);
  // y spans the data's decades: 10^2 down to 0.01·10^-5 = 10^-7.
  EXPECT_DOUBLE_EQ(plot.byIteration.log10YMax, 2.0);
  EXPECT_DOUBLE_EQ(plot.byIteration.log10YMin, -7.0);
  const std::array<ConvergenceSeries, 3> series = {ConvergenceSeries::Objective, ConvergenceSeries::Residual,
                                                   ConvergenceSeries::ProjectedGradient};
  const std::array<double, 3> scale = {100.0, 1.0, 0.01};
  for (int s = 0; s < 3; ++s)
    for (int i = 0; i + 1 < 11; ++i) {
      // Midway between records: on a log axis the line passes the geometric mean.
      double x = i + 0.5, y = scale[s] * std::pow(10.0, -0.5 * x);
      EXPECT_TRUE(colourNear(plot.canvas, plot.byIteration.toPixel(x, y), seriesColour(ConvergenceSeries(series[s]))))
          << "series " << s << " by iteration, between " << i << " and " << i + 1;
      EXPECT_TRUE(colourNear(plot.canvas, plot.byTime.toPixel(0.25 * x, y), seriesColour(series[s])))
          << "series " << s << " by time, between " << i << " and " << i + 1;
      // A decade above the objective line: no series there.
      if (s == 0) {
        EXPECT_FALSE(colourNear(plot.canvas, plot.byIteration.toPixel(x, 10 * y), seriesColour(series[s]), 2));
      }
    }
  // Panels side by side, the time panel right of the iteration panel.
  EXPECT_GT(plot.byTime.area.x, plot.byIteration.area.right());
}

TEST(ConvergencePlot, OnePointIsAVisibleMarker) {
  std::vector<ConvergencePoint> one = {{0, 0.0, 5.0, 2.0, 0.5}};
  ConvergencePlot plot = renderConvergencePlot(one, "one point");
  writePng(outputDir() / "convergence_one_point.png", plot.canvas);
  EXPECT_LT(plot.byIteration.log10YMin, std::log10(0.5));
  EXPECT_GT(plot.byIteration.log10YMax, std::log10(5.0));
  EXPECT_LT(plot.byIteration.xMin, 0.0);
  EXPECT_GT(plot.byIteration.xMax, 0.0);
  EXPECT_TRUE(colourNear(plot.canvas, plot.byIteration.toPixel(0, 5.0), seriesColour(ConvergenceSeries::Objective), 0));
  EXPECT_TRUE(colourNear(plot.canvas, plot.byTime.toPixel(0, 0.5), seriesColour(ConvergenceSeries::ProjectedGradient), 0));
}

TEST(ConvergencePlot, NanAndZeroValuesAreCountedNotDrawn) {
  auto pts = monotone(6);
  pts[2].residualNorm = std::nan("");
  pts[3].projectedGradientNorm = 0.0;
  pts[4].objective = -1.0;
  ConvergencePlot plot = renderConvergencePlot(pts, "holes");
  writePng(outputDir() / "convergence_holes.png", plot.canvas);
  EXPECT_EQ(plot.hiddenValues, 3);
  // The residual line is broken at record 2: nothing midway between 1 and 2.
  double x = 1.5, y = std::pow(10.0, -0.5 * x);
  EXPECT_FALSE(colourNear(plot.canvas, plot.byIteration.toPixel(x, y), seriesColour(ConvergenceSeries::Residual), 0));
  // ... but it is drawn between 0 and 1.
  x = 0.5, y = std::pow(10.0, -0.5 * x);
  EXPECT_TRUE(colourNear(plot.canvas, plot.byIteration.toPixel(x, y), seriesColour(ConvergenceSeries::Residual)));
}

TEST(ConvergencePlot, AllEqualValuesGetARangeAroundThem) {
  std::vector<ConvergencePoint> flat;
  for (int i = 0; i < 5; ++i) flat.push_back({i, double(i), 1.0, 1.0, 1.0});
  ConvergencePlot plot = renderConvergencePlot(flat, "flat");
  writePng(outputDir() / "convergence_flat.png", plot.canvas);
  EXPECT_LT(plot.byIteration.log10YMin, 0.0);
  EXPECT_GT(plot.byIteration.log10YMax, 0.0);
  auto p = plot.byIteration.toPixel(2, 1.0);
  EXPECT_GT(p.y, plot.byIteration.area.y + 10);
  EXPECT_LT(p.y, plot.byIteration.area.bottom() - 10);
  EXPECT_TRUE(colourNear(plot.canvas, p, seriesColour(ConvergenceSeries::ProjectedGradient)));
}

TEST(ConvergencePlot, NoPointsOrNoPositiveValuesStillMakeAPicture) {
  ConvergencePlot empty = renderConvergencePlot({}, "empty");
  EXPECT_GT(empty.canvas.width(), 0);
  std::vector<ConvergencePoint> zeros = {{0, 0, 0, 0, 0}, {1, 1, 0, 0, 0}};
  ConvergencePlot z = renderConvergencePlot(zeros, "zeros");
  EXPECT_EQ(z.hiddenValues, 6);
}

TEST(ConvergencePlot, AxisLabelsAndLegendAreDrawn) {
  VOLSTYLE_SKIP_WITHOUT_FONT();
  ConvergencePlot plot = renderConvergencePlot(monotone(11), "labels");
  const Rect& a = plot.byIteration.area;
  // Decade labels left of the axis, tick labels below it, the legend above.
  EXPECT_GT(inkedPixels(plot.canvas, {a.x - 60, a.y, 50, a.h}, {1, 1, 1}), 200);
  EXPECT_GT(inkedPixels(plot.canvas, {a.x, a.bottom() + 8, a.w, 20}, {1, 1, 1}), 100);
  EXPECT_GT(inkedPixels(plot.canvas, {a.x, a.y - 30, a.w, 28}, {1, 1, 1}), 300);
}

TEST(ConvergencePlot, WritesAPng) {
  auto file = outputDir() / "convergence_unit.png";
  writeConvergencePlot(file, monotone(21), "job unit_test \u00b7 bounded solve");
  ImageRGBA back = readImage(file);
  EXPECT_GT(back.width, 1000);
}
