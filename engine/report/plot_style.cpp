#include "report/plot_style.hpp"

#include <cstdlib>

namespace volstyle::report::plot {

std::string decadeLabel(int e) {
  static const char* digits[] = {"\u2070", "\u00b9", "\u00b2", "\u00b3", "\u2074",
                                 "\u2075", "\u2076", "\u2077", "\u2078", "\u2079"};
  std::string exponent;
  for (char c : std::to_string(std::abs(e))) exponent += digits[c - '0'];
  return "10" + std::string(e < 0 ? "\u207b" : "") + exponent;
}

}  // namespace volstyle::report::plot
