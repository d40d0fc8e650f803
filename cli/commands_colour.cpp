#include "commands_colour.hpp"

#include "colour/colour_config.hpp"

#include <fmt/format.h>

#include <iostream>
#include <memory>

namespace volstyle::cli {

namespace {
struct ColourArgs {
  bool printConfig = false;
};

void runColour(const ColourArgs& a) {
  if (a.printConfig) {
    std::cout << shippedOcioConfigText();
    return;
  }
  const ColourConfig c = ColourConfig::fromEnvironment();
  std::cout << fmt::format("config: {}\n", c.source());
  if (!c.notice().empty()) std::cout << fmt::format("note: {}\n", c.notice());
  std::cout << fmt::format("working space (scene_linear): {}\n", c.sceneLinear());
  try {
    std::cout << fmt::format("8/16-bit images default to: {}\n", c.srgbTexture());
  } catch (const std::exception& e) {
    std::cout << fmt::format("8/16-bit images default to: nothing ({})\n", e.what());
  }
  std::cout << fmt::format("previews: display {} / view {}\n", c.defaultDisplay(), c.defaultView());
  std::cout << "colour spaces:\n";
  for (const auto& n : c.colourSpaceNames()) std::cout << "  " << n << (c.isData(n) ? "  (data)" : "") << "\n";
}
}  // namespace

void addColourCommand(CLI::App& app) {
  auto a = std::make_shared<ColourArgs>();
  auto* c = app.add_subcommand("colour", "Show the active OpenColorIO config: working space, defaults, colour spaces");
  c->alias("color");
  c->add_flag("--print-config", a->printConfig, "print volstyle's built-in OCIO config (to start a facility config)");
  c->footer("The config is $OCIO when set, otherwise volstyle's built-in one. Solving and every EXR happen in its\n"
            "scene_linear role. Image inputs without a declared colour space: float EXR/HDR are scene_linear,\n"
            "8/16-bit PNG/JPEG/TIFF the sRGB texture space. Previews use the default display and view.");
  c->callback([a] { runColour(*a); });
}

}  // namespace volstyle::cli
