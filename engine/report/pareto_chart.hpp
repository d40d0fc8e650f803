// The speed-vs-accuracy chart (issue 7 item 5): one or more log-log panels of
// error against time, one point per configuration, each labelled, the default
// configuration ringed and the Pareto front (the configurations no other one
// beats on both time and error) drawn as a staircase. Style: report/plot_style.hpp.
#pragma once

#include "report/raster.hpp"

#include <filesystem>
#include <string>
#include <vector>

namespace volstyle::report {

struct ParetoPoint {
  std::string label;
  double seconds = 0;  // x (log scale)
  double error = 0;    // y (log scale)
  int group = 0;       // colour (index into the chart's group names)
  bool isDefault = false;
};

struct ParetoPanel {
  std::string title;
  std::string xTitle;
  std::string yTitle;
  std::vector<ParetoPoint> points;
};

// Indices of the non-dominated points, by increasing time: no other point has
// time <= and error <= with one of them strictly smaller. Points whose time or
// error is not finite and positive are never on the front.
std::vector<size_t> paretoFront(const std::vector<ParetoPoint>& points);

// Whether point i is on or near the front: divided by `factor` (e.g. 1.25) in both
// time and error, no point would dominate it (factor 1: on the front).
bool nearFront(const std::vector<ParetoPoint>& points, size_t i, double factor);

// Canvas pixels of the panels' plotting areas, for tests.
struct ParetoChart {
  Canvas canvas{0, 0, {}};
  std::vector<Rect> areas;
};

ParetoChart renderParetoChart(const std::vector<ParetoPanel>& panels, const std::vector<std::string>& groupNames,
                              const std::string& title, const std::string& footnote);
void writeParetoChart(const std::filesystem::path& file, const std::vector<ParetoPanel>& panels,
                      const std::vector<std::string>& groupNames, const std::string& title,
                      const std::string& footnote);

}  // namespace volstyle::report
