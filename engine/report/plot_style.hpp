// The look shared by the report's data plots (the convergence plot, the
// speed-vs-accuracy chart): dark ink on white paper, a light grid, log-axis decade
// labels. Sheets of pictures use the dark style in raster.hpp (report::sheet).
#pragma once

#include "report/raster.hpp"

#include <string>

namespace volstyle::report::plot {

// A plot reads best dark on light; series colours are Okabe & Ito's
// colour-blind-safe set (see seriesColour in convergence_plot.hpp).
inline constexpr Rgb kPaper{1.0f, 1.0f, 1.0f};
inline constexpr Rgb kInk{0.10f, 0.10f, 0.12f};
inline constexpr Rgb kGrid{0.88f, 0.88f, 0.90f};
inline constexpr Rgb kAxis{0.35f, 0.35f, 0.38f};

inline constexpr int kMargin = 16;
inline constexpr int kTitleSize = 20, kTextSize = 15, kTickSize = 13;

// "10⁻³" with Unicode superscripts (DejaVu Sans has them).
std::string decadeLabel(int exponent);

}  // namespace volstyle::report::plot
