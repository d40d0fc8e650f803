// The convergence plot: objective, residual norm and projected-gradient norm of
// a solve, against iteration and against wall time, on log-scale y axes.
#pragma once

#include "report/raster.hpp"

#include <filesystem>
#include <string>
#include <vector>

namespace volstyle::report {

// One solver record (the runner's solver_log entries).
struct ConvergencePoint {
  int iteration = 0;
  double seconds = 0;                // cumulative wall time since the solve started
  double objective = 0;              // total objective (data + regularisers)
  double residualNorm = 0;           // ‖D(W a − o)‖
  double projectedGradientNorm = 0;  // ‖P g‖
};

enum class ConvergenceSeries { Objective, Residual, ProjectedGradient };
Rgb seriesColour(ConvergenceSeries s);

// One panel's axes: data (x, y) to canvas pixels. y is log10.
struct PlotPanel {
  Rect area;  // the plotting area inside the axes
  double xMin = 0, xMax = 1;
  double log10YMin = 0, log10YMax = 1;
  // Continuous canvas coordinates of a data point (y > 0).
  Canvas::Point toPixel(double x, double y) const;
};

struct ConvergencePlot {
  Canvas canvas{0, 0, {}};
  PlotPanel byIteration, byTime;
  int hiddenValues = 0;  // values not drawn because they are NaN, infinite or <= 0
};

// Values that are NaN, infinite or <= 0 cannot sit on a log axis: they break the
// line there and are counted in a footnote. One point is drawn as a marker; a
// series of equal values gets a y range of a decade either side. No points at
// all gives empty axes saying so.
ConvergencePlot renderConvergencePlot(const std::vector<ConvergencePoint>& points, const std::string& title);
void writeConvergencePlot(const std::filesystem::path& file, const std::vector<ConvergencePoint>& points,
                          const std::string& title);

}  // namespace volstyle::report
