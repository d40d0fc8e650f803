#include "colour/chromaticities.hpp"

#include <algorithm>
#include <cctype>

namespace volstyle {
namespace {

struct KnownSpace {
  std::string_view name;      // lower case
  const Chromaticities* primaries;
  std::string_view interopId;  // "" = none
};

// Names are matched lower-cased. Every alias of the shipped config's spaces is
// here (tests/colour checks that), plus the ACES studio config's names.
constexpr KnownSpace kKnown[] = {
    {"linear rec.709 (srgb)", &kRec709D65, "lin_rec709_scene"},
    {"lin_rec709", &kRec709D65, "lin_rec709_scene"},
    {"lin_srgb", &kRec709D65, "lin_rec709_scene"},
    {"lin_rec709_scene", &kRec709D65, "lin_rec709_scene"},
    {"linear", &kRec709D65, "lin_rec709_scene"},
    {"utility - linear - srgb", &kRec709D65, "lin_rec709_scene"},
    {"scene-linear rec.709-srgb", &kRec709D65, "lin_rec709_scene"},
    {"srgb - texture", &kRec709D65, "srgb_rec709_scene"},
    {"srgb_tx", &kRec709D65, "srgb_rec709_scene"},
    {"srgb_texture", &kRec709D65, "srgb_rec709_scene"},
    {"srgb_rec709_scene", &kRec709D65, "srgb_rec709_scene"},
    {"srgb", &kRec709D65, "srgb_rec709_scene"},
    {"utility - srgb - texture", &kRec709D65, "srgb_rec709_scene"},
    {"srgb - display", &kRec709D65, "srgb_rec709_display"},
    {"srgb_display", &kRec709D65, "srgb_rec709_display"},
    {"acescg", &kAcesAp1, "lin_ap1_scene"},
    {"lin_ap1", &kAcesAp1, "lin_ap1_scene"},
    {"lin_ap1_scene", &kAcesAp1, "lin_ap1_scene"},
    {"aces - acescg", &kAcesAp1, "lin_ap1_scene"},
    {"acescct", &kAcesAp1, "acescct_ap1_scene"},
    {"aces - acescct", &kAcesAp1, "acescct_ap1_scene"},
    {"aces2065-1", &kAcesAp0, "lin_ap0_scene"},
    {"lin_ap0", &kAcesAp0, "lin_ap0_scene"},
    {"lin_ap0_scene", &kAcesAp0, "lin_ap0_scene"},
    {"aces - aces2065-1", &kAcesAp0, "lin_ap0_scene"},
};

const KnownSpace* find(std::string_view name) {
  std::string lower(name);
  std::transform(lower.begin(), lower.end(), lower.begin(), [](unsigned char c) { return char(std::tolower(c)); });
  for (const auto& k : kKnown)
    if (k.name == lower) return &k;
  return nullptr;
}

}  // namespace

std::optional<Chromaticities> knownChromaticities(std::string_view colourSpaceName) {
  if (const auto* k = find(colourSpaceName)) return *k->primaries;
  return std::nullopt;
}

std::optional<std::string> knownColourInteropId(std::string_view colourSpaceName) {
  if (const auto* k = find(colourSpaceName); k && !k->interopId.empty()) return std::string(k->interopId);
  return std::nullopt;
}

}  // namespace volstyle
