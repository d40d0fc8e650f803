#include "colour/colour_config.hpp"

#include "colour/shipped_config_text.hpp"  // generated from volstyle.ocio
#include "core/errors.hpp"

#include <fmt/format.h>
#include <fmt/ranges.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdlib>
#include <sstream>

namespace volstyle {
namespace fs = std::filesystem;

namespace {

std::string lower(std::string_view s) {
  std::string out(s);
  std::transform(out.begin(), out.end(), out.begin(), [](unsigned char c) { return char(std::tolower(c)); });
  return out;
}

OCIO::ConstConfigRcPtr validated(OCIO::ConstConfigRcPtr config) {
  config->validate();  // throws OCIO::Exception with OCIO's reason
  return config;
}

}  // namespace

std::string_view shippedOcioConfigText() { return generated::kShippedOcioConfig; }

ColourConfig::ColourConfig(OCIO::ConstConfigRcPtr config, std::string source, std::string notice, bool shipped)
    : config_(std::move(config)), source_(std::move(source)), notice_(std::move(notice)), shipped_(shipped) {}

ColourConfig ColourConfig::shipped() {
  std::istringstream text{std::string(shippedOcioConfigText())};
  try {
    auto config = validated(OCIO::Config::CreateFromStream(text));
    std::string name = config->getName();
    return ColourConfig(config, "built-in " + name, "", true);
  } catch (const OCIO::Exception& e) {
    // Only a broken build gets here: tests/colour validates the shipped config.
    throw std::logic_error(std::string("volstyle's built-in OpenColorIO config does not load: ") + e.what());
  }
}

ColourConfig ColourConfig::fromFile(const fs::path& file) {
  std::error_code ec;
  if (!fs::exists(file, ec)) throw InputError(file, "OpenColorIO config not found");
  try {
    return ColourConfig(validated(OCIO::Config::CreateFromFile(file.string().c_str())), file.string(), "", false);
  } catch (const OCIO::Exception& e) {
    throw InputError(file, std::string("not a valid OpenColorIO config: ") + e.what());
  }
}

ColourConfig ColourConfig::fromEnvironment() {
  const char* env = std::getenv("OCIO");
  if (env && *env) {
    ColourConfig config = [&] {
      try {
        return fromFile(env);
      } catch (const InputError& e) {
        throw InputError(e.file(), "$OCIO: " + e.problem());
      }
    }();
    config.source_ = fmt::format("$OCIO ({})", env);
    return config;
  }
  ColourConfig config = shipped();
  config.notice_ = fmt::format(
      "$OCIO is not set: using volstyle's built-in OpenColorIO config \"{}\" (scene_linear = \"{}\", 8/16-bit "
      "images default to \"{}\"); to use your facility's colour management, set OCIO=/path/to/config.ocio",
      config.config_->getName(), config.sceneLinear(), config.srgbTexture());
  return config;
}

std::string ColourConfig::sceneLinear() const {
  auto cs = config_->getColorSpace(OCIO::ROLE_SCENE_LINEAR);
  if (!cs) throw SettingError(fmt::format("OpenColorIO config {} has no scene_linear role: volstyle solves in it", source_));
  return cs->getName();
}

std::string ColourConfig::data() const {
  if (auto cs = config_->getColorSpace(OCIO::ROLE_DATA)) return cs->getName();
  for (int i = 0; i < config_->getNumColorSpaces(); ++i) {
    auto cs = config_->getColorSpace(config_->getColorSpaceNameByIndex(i));
    if (cs && cs->isData()) return cs->getName();
  }
  return "";
}

std::string ColourConfig::srgbTexture() const {
  for (const char* name : {"sRGB - Texture", "srgb_tx", "srgb_texture", "Utility - sRGB - Texture", "sRGB"})
    if (auto cs = config_->getColorSpace(name)) return cs->getName();
  if (auto cs = config_->getColorSpace(OCIO::ROLE_COLOR_PICKING)) return cs->getName();
  throw SettingError(fmt::format(
      "OpenColorIO config {} has no sRGB texture space (looked for \"sRGB - Texture\", \"srgb_tx\", \"srgb_texture\", "
      "\"Utility - sRGB - Texture\", \"sRGB\" and the color_picking role): declare the colour space of 8/16-bit images",
      source_));
}

std::vector<std::string> ColourConfig::colourSpaceNames() const {
  std::vector<std::string> names;
  const int n = config_->getNumColorSpaces(OCIO::SEARCH_REFERENCE_SPACE_ALL, OCIO::COLORSPACE_ACTIVE);
  for (int i = 0; i < n; ++i)
    names.push_back(config_->getColorSpaceNameByIndex(OCIO::SEARCH_REFERENCE_SPACE_ALL, OCIO::COLORSPACE_ACTIVE, i));
  return names;
}

std::vector<std::string> ColourConfig::acceptedNames() const {
  std::vector<std::string> names = colourSpaceNames();
  for (const auto& n : colourSpaceNames()) {
    auto cs = config_->getColorSpace(n.c_str());
    for (size_t a = 0; a < cs->getNumAliases(); ++a) names.push_back(cs->getAlias(a));
  }
  for (int r = 0; r < config_->getNumRoles(); ++r) names.push_back(config_->getRoleName(r));
  return names;
}

std::string ColourConfig::resolve(std::string_view name) const {
  const std::string n(name);
  if (auto cs = config_->getColorSpace(n.c_str())) return cs->getName();
  // volstyle's generic names (what the job spec resolves defaults to), for
  // configs that spell these spaces differently.
  if (lower(n) == "srgb_texture") return srgbTexture();
  if (lower(n) == "data" || lower(n) == "raw") {
    if (std::string d = data(); !d.empty()) return d;
  }
  std::vector<std::string> quoted;
  for (const auto& s : colourSpaceNames()) quoted.push_back("\"" + s + "\"");
  std::vector<std::string> roles;
  for (int r = 0; r < config_->getNumRoles(); ++r) roles.push_back(config_->getRoleName(r));
  throw SettingError(fmt::format("unknown colour space \"{}\" in OpenColorIO config {}; available: {} (roles: {})", n,
                                 source_, fmt::join(quoted, ", "), fmt::join(roles, ", ")));
}

bool ColourConfig::isData(std::string_view name) const {
  return config_->getColorSpace(resolve(name).c_str())->isData();
}

std::string ColourConfig::defaultSpaceFor(const ImageFileInfo& info) const {
  return info.isFloat ? sceneLinear() : srgbTexture();
}

std::optional<std::string> ColourConfig::defaultSpaceFor(const fs::path& file) const {
  const std::string ext = lower(file.extension().string());
  if (ext == ".exr" || ext == ".hdr") return sceneLinear();
  if (ext == ".png" || ext == ".jpg" || ext == ".jpeg" || ext == ".tif" || ext == ".tiff") return srgbTexture();
  return std::nullopt;
}

OCIO::ConstCPUProcessorRcPtr ColourConfig::cpuProcessor(const std::string& from, const std::string& to) const {
  try {
    return config_->getProcessor(from.c_str(), to.c_str())->getDefaultCPUProcessor();
  } catch (const OCIO::Exception& e) {
    throw SettingError(fmt::format("OpenColorIO config {}: cannot convert \"{}\" to \"{}\": {}", source_, from, to, e.what()));
  }
}

void ColourConfig::convert(ImageRGBA& img, std::string_view fromSpace, std::string_view toSpace) const {
  const std::string from = resolve(fromSpace), to = resolve(toSpace);
  if (from == to || isData(from) || isData(to)) return;
  auto cpu = cpuProcessor(from, to);
  if (cpu->isNoOp() || img.rgba.empty()) return;
  const size_t count = size_t(img.width) * img.height;
  const bool premultiplied = img.alpha == AlphaAssociation::Premultiplied;
  // Unpremultiply where alpha is neither 0 nor 1 (alpha 0 with colour is pure
  // emission: converted as it is).
  auto scaleColour = [&](bool divide) {
    for (size_t i = 0; i < count; ++i) {
      float a = img.rgba[i * 4 + 3];
      if (a == 0.0f || a == 1.0f || !std::isfinite(a)) continue;
      for (int c = 0; c < 3; ++c) img.rgba[i * 4 + c] = divide ? img.rgba[i * 4 + c] / a : img.rgba[i * 4 + c] * a;
    }
  };
  if (premultiplied) scaleColour(true);
  OCIO::PackedImageDesc desc(img.rgba.data(), img.width, img.height, 4);
  cpu->apply(desc);
  if (premultiplied) scaleColour(false);
}

void ColourConfig::toSceneLinear(ImageRGBA& img, std::string_view fromSpace) const {
  convert(img, fromSpace, sceneLinear());
}

std::string ColourConfig::defaultDisplay() const { return config_->getDefaultDisplay(); }

std::string ColourConfig::defaultView(std::string_view display) const {
  const std::string d = display.empty() ? defaultDisplay() : std::string(display);
  return config_->getDefaultView(d.c_str());
}

ImageRGBA ColourConfig::toDisplay(const ImageRGBA& sceneLinearImage, std::string_view display, std::string_view view) const {
  const std::string d = display.empty() ? defaultDisplay() : std::string(display);
  const std::string v = view.empty() ? defaultView(d) : std::string(view);
  OCIO::ConstCPUProcessorRcPtr cpu;
  try {
    cpu = config_->getProcessor(sceneLinear().c_str(), d.c_str(), v.c_str(), OCIO::TRANSFORM_DIR_FORWARD)
              ->getDefaultCPUProcessor();
  } catch (const OCIO::Exception& e) {
    throw SettingError(fmt::format("OpenColorIO config {}: no display/view \"{}\" / \"{}\": {}", source_, d, v, e.what()));
  }
  ImageRGBA out{sceneLinearImage.width, sceneLinearImage.height, sceneLinearImage.rgba};
  if (!out.rgba.empty()) {
    OCIO::PackedImageDesc desc(out.rgba.data(), out.width, out.height, 4);
    cpu->apply(desc);
  }
  for (size_t i = 3; i < out.rgba.size(); i += 4) out.rgba[i] = 1.0f;
  return out;
}

std::optional<Chromaticities> ColourConfig::chromaticitiesFor(std::string_view space) const {
  auto cs = config_->getColorSpace(resolve(space).c_str());
  if (cs->isData()) return std::nullopt;
  if (auto c = knownChromaticities(cs->getName())) return c;
  for (size_t a = 0; a < cs->getNumAliases(); ++a)
    if (auto c = knownChromaticities(cs->getAlias(a))) return c;
  return std::nullopt;
}

ImageMetadata ColourConfig::exrMetadataFor(std::string_view space, std::map<std::string, std::string> strings) const {
  ImageMetadata m;
  m.colourSpace = resolve(space);
  m.chromaticities = chromaticitiesFor(m.colourSpace);
  m.strings = std::move(strings);
  return m;
}

std::string colourSpaceOfImage(const ImageRGBA& image, std::string_view declaredSpace, const ColourConfig& config,
                               const fs::path& file, std::vector<std::string>* warnings) {
  if (!declaredSpace.empty()) {
    try {
      return config.resolve(declaredSpace);
    } catch (const SettingError& e) {
      throw SettingError(file.string() + ": " + e.what());
    }
  }
  const std::string fallback = config.defaultSpaceFor(image.file);
  if (!image.metadata.colourSpace.empty()) {
    try {
      return config.resolve(image.metadata.colourSpace);
    } catch (const SettingError&) {
      if (warnings)
        warnings->push_back(fmt::format(
            "{}: the file declares colour space \"{}\", which OpenColorIO config {} does not know; read as \"{}\" "
            "(the default for {} files); declare the colour space to override",
            file.string(), image.metadata.colourSpace, config.source(), fallback,
            image.file.isFloat ? "float" : "integer"));
    }
  }
  return fallback;
}

ImageRGBA loadSceneLinearImage(const fs::path& file, std::string_view declaredSpace, const ColourConfig& config,
                               std::vector<std::string>* warnings) {
  ImageRGBA img = readImage(file);
  const std::string space = colourSpaceOfImage(img, declaredSpace, config, file, warnings);
  size_t bad = 0;
  for (size_t i = 0; i < img.rgba.size(); i += 4) {
    bool finite = true;
    for (int c = 0; c < 4; ++c) finite = finite && std::isfinite(img.rgba[i + c]);
    if (!finite) {
      ++bad;
      std::fill_n(&img.rgba[i], 4, 0.0f);
    }
  }
  if (bad && warnings) warnings->push_back(fmt::format("{}: {} pixels are NaN/Inf; set to 0", file.string(), bad));
  config.toSceneLinear(img, space);
  img.metadata.colourSpace = config.sceneLinear();
  img.metadata.chromaticities = config.chromaticitiesFor(img.metadata.colourSpace);
  return img;
}

}  // namespace volstyle
