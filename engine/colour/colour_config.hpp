// Colour management through OpenColorIO: which config is active, which colour
// space an image is in, and conversions into the working space and out to a
// display.
//
// The working space is the config's `scene_linear` role: every solve, render
// and target lives there. Conversions go through OCIO processors (OCIO caches
// them per config, so asking again is cheap; a ColourConfig is immutable and
// safe to share between threads).
//
// Default colour space of an image that declares none (defaultSpaceFor):
//   float samples (EXR half/float, Radiance .hdr, float TIFF)  -> scene_linear
//   integer samples (8/16-bit PNG, JPEG, TIFF, ...)            -> the sRGB texture space
// The sRGB texture space is the first of these the config knows (as a name or
// alias): "sRGB - Texture", "srgb_tx", "srgb_texture", "Utility - sRGB - Texture",
// "sRGB"; else the `color_picking` role. (Not `texture_paint`: the ACES studio
// configs map that to ACEScct.) A config with none of them must be told the
// space explicitly.
#pragma once

#include "colour/chromaticities.hpp"
#include "io/image_io.hpp"

#include <OpenColorIO/OpenColorIO.h>

#include <filesystem>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace volstyle {

namespace OCIO = OCIO_NAMESPACE;

// The text of the config volstyle ships (engine/colour/volstyle.ocio, embedded
// at build time), for `volstyle` to dump and a TD to extend.
std::string_view shippedOcioConfigText();

class ColourConfig {
 public:
  // $OCIO when set (InputError naming the path if it does not load or
  // validate); otherwise the shipped config, with notice() saying so.
  static ColourConfig fromEnvironment();
  // A config file (InputError naming the file if it does not load or validate).
  static ColourConfig fromFile(const std::filesystem::path& file);
  // The embedded config.
  static ColourConfig shipped();

  // Where the config came from: "$OCIO (/path/config.ocio)", "/path/config.ocio"
  // or "built-in volstyle-default-v1".
  const std::string& source() const { return source_; }
  // A warning for the log when the shipped config is in use (empty otherwise).
  const std::string& notice() const { return notice_; }
  bool isShipped() const { return shipped_; }
  const OCIO::ConstConfigRcPtr& ocio() const { return config_; }

  // Canonical colour-space names of the roles volstyle uses.
  std::string sceneLinear() const;
  std::string data() const;          // `data` role, else the first isdata space ("" if none)
  std::string srgbTexture() const;   // see the header comment; SettingError if the config has none
  // Canonical name of a colour space given by name, alias or role
  // (case-insensitive); SettingError listing the available spaces otherwise.
  std::string resolve(std::string_view name) const;
  bool isData(std::string_view name) const;
  // Colour-space names (canonical) of the config, active ones only.
  std::vector<std::string> colourSpaceNames() const;
  // Everything resolve() accepts: names, aliases and roles.
  std::vector<std::string> acceptedNames() const;

  // Default colour space (canonical name) of a file that declares none, by its
  // sample type (see the header comment).
  std::string defaultSpaceFor(const ImageFileInfo& info) const;
  // The same by extension alone (.exr .hdr -> scene_linear; .png .jpg .jpeg
  // .tif .tiff -> sRGB texture; std::nullopt otherwise), for checks that do
  // not open the file. A float TIFF is scene-linear by defaultSpaceFor(info).
  std::optional<std::string> defaultSpaceFor(const std::filesystem::path& file) const;

  // Converts img's rgb in place from `fromSpace` to scene_linear. Alpha is
  // kept; premultiplied pixels are unpremultiplied around the conversion (a
  // non-linear transform of premultiplied values would be wrong), pixels with
  // alpha 0 are converted as they are. Data spaces pass through untouched.
  void toSceneLinear(ImageRGBA& img, std::string_view fromSpace) const;
  // The same between any two spaces (a data space on either side: untouched).
  void convert(ImageRGBA& img, std::string_view fromSpace, std::string_view toSpace) const;

  // Display-encoded image (0..1 for the shipped sRGB/Standard view) of a
  // scene_linear image through an OCIO display/view transform (empty: the
  // config's default display and its default view). Premultiplied colour is
  // encoded as is (= composited over black); alpha is set to 1.
  ImageRGBA toDisplay(const ImageRGBA& sceneLinear, std::string_view display = {}, std::string_view view = {}) const;
  std::string defaultDisplay() const;
  std::string defaultView(std::string_view display = {}) const;

  // Chromaticities to write for a colour space: those of its canonical name or
  // any of its aliases when one is well known (colour/chromaticities.hpp); for
  // an unknown facility space std::nullopt, i.e. none written (not the
  // scene_linear's: a facility space of unknown primaries must not be labelled
  // with guessed ones).
  std::optional<Chromaticities> chromaticitiesFor(std::string_view space) const;
  // EXR metadata for an image in `space`: canonical name, chromaticities, strings.
  ImageMetadata exrMetadataFor(std::string_view space, std::map<std::string, std::string> strings = {}) const;

 private:
  ColourConfig(OCIO::ConstConfigRcPtr config, std::string source, std::string notice, bool shipped);
  OCIO::ConstCPUProcessorRcPtr cpuProcessor(const std::string& from, const std::string& to) const;

  OCIO::ConstConfigRcPtr config_;
  std::string source_, notice_;
  bool shipped_ = false;
};

// Reads an image in any colour space into scene_linear (e.g. an environment
// map): `declaredSpace` if not empty, else the file's own declaration
// (ImageMetadata::colourSpace) when the config knows it, else the default by
// sample type. Non-finite pixels are set to 0 with a warning appended to
// `warnings` (when given). The result keeps the file's alpha and association.
ImageRGBA loadSceneLinearImage(const std::filesystem::path& file, std::string_view declaredSpace,
                               const ColourConfig& config, std::vector<std::string>* warnings = nullptr);
// The colour space such an image is read in (the rule above), canonical name.
std::string colourSpaceOfImage(const ImageRGBA& image, std::string_view declaredSpace, const ColourConfig& config,
                               const std::filesystem::path& file, std::vector<std::string>* warnings = nullptr);

}  // namespace volstyle
