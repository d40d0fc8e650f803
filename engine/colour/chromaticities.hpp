// CIE xy chromaticities of the RGB primaries and white of a colour space, in
// the order of OpenEXR's `chromaticities` attribute, and the Color Interop
// Forum ID (OpenEXR's `colorInteropID`) of the spaces volstyle knows.
//
// OCIO does not say which primaries a colour space has (its transforms are
// opaque), so this is a table of well-known names: the spaces of the shipped
// config with their aliases, and the names the ACES studio configs use for the
// same spaces. A name not in the table has no known chromaticities: writers
// then omit the attribute rather than guess (a wrong `chromaticities` is worse
// than none: readers that honour it would convert the image wrongly).
#pragma once

#include <array>
#include <optional>
#include <string>
#include <string_view>

namespace volstyle {

// {red x, red y, green x, green y, blue x, blue y, white x, white y}
using Chromaticities = std::array<float, 8>;

inline constexpr Chromaticities kRec709D65 = {0.64f, 0.33f, 0.30f, 0.60f, 0.15f, 0.06f, 0.3127f, 0.3290f};
// ACES AP1 (ACEScg, ACEScct) and AP0 (ACES2065-1), ACES white (SMPTE ST 2065-1).
inline constexpr Chromaticities kAcesAp1 = {0.713f, 0.293f, 0.165f, 0.830f, 0.128f, 0.044f, 0.32168f, 0.33767f};
inline constexpr Chromaticities kAcesAp0 = {0.7347f, 0.2653f, 0.0f, 1.0f, 0.0001f, -0.0770f, 0.32168f, 0.33767f};

// Chromaticities of a colour space known by name or alias (case-insensitive);
// std::nullopt for data spaces and names not in the table.
std::optional<Chromaticities> knownChromaticities(std::string_view colourSpaceName);
// Color Interop Forum ID ("lin_rec709_scene", "lin_ap1_scene", "srgb_rec709_scene",
// ...) of a known name; std::nullopt when there is none.
std::optional<std::string> knownColourInteropId(std::string_view colourSpaceName);

}  // namespace volstyle
