// The speed-vs-accuracy chart's front and drawing (engine/report/pareto_chart).
#include "report/pareto_chart.hpp"

#include <gtest/gtest.h>

#include <cmath>

namespace volstyle::report {
namespace {

TEST(ParetoFront, KeepsExactlyTheNonDominatedPointsByTime) {
  std::vector<ParetoPoint> p = {
      {"a", 1.0, 1e-1}, {"b", 2.0, 1e-2}, {"c", 3.0, 5e-2},  // c: slower and worse than b
      {"d", 4.0, 1e-3}, {"e", 0.5, 1.0},  {"f", 2.0, 2e-2},  // f: as fast as b, worse
      {"nan", NAN, 1e-9}, {"zero", 1.0, 0.0},               // never plottable
  };
  auto front = paretoFront(p);
  std::vector<std::string> names;
  for (size_t i : front) names.push_back(p[i].label);
  EXPECT_EQ(names, (std::vector<std::string>{"e", "a", "b", "d"}));
  EXPECT_TRUE(nearFront(p, 1, 1.0));
  EXPECT_FALSE(nearFront(p, 2, 1.25));  // c: 5x b's error, 1.5x its time
  EXPECT_TRUE(nearFront(p, 5, 2.5));    // f: 2x b's error at b's time
  EXPECT_FALSE(nearFront(p, 6, 10.0));
}

TEST(ParetoChart, DrawsPanelsWithMarkedDefault) {
  ParetoPanel panel{"forward", "time (s)", "error", {{"x", 0.01, 1e-2, 0}, {"def", 0.1, 1e-3, 1, true}, {"y", 1.0, 1e-4, 2}}};
  auto chart = renderParetoChart({panel, panel}, {"one", "two", "three"}, "title", "foot");
  ASSERT_EQ(chart.areas.size(), 2u);
  EXPECT_GT(chart.canvas.width(), chart.areas[1].right());
  // The default point sits at the centre of its panel (decades 10^-2..10^0 and
  // 10^-4..10^-2) and is ringed in ink: a dark pixel 8 px left of it, paper
  // between the ring and the dot.
  const Rect& A = chart.areas[0];
  int cx = A.x + A.w / 2, cy = A.y + A.h / 2;
  Rgb ring = chart.canvas.at(cx - 8, cy), gap = chart.canvas.at(cx - 6, cy), dot = chart.canvas.at(cx, cy);
  EXPECT_LT(ring.r + ring.g + ring.b, 1.0f);
  EXPECT_GT(gap.r + gap.g + gap.b, 2.0f);
  EXPECT_NEAR(dot.r, 0.835f, 0.05f);  // group 1's colour
}

}  // namespace
}  // namespace volstyle::report
