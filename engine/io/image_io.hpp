// Float images in and out through OpenImageIO. No colour conversion happens
// here (colour/colour_config.hpp does that); this module reads what a file
// holds and says what it is, and writes what it is given with the metadata
// that says what it is.
#pragma once

#include "colour/chromaticities.hpp"

#include <cstdint>
#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include <glm/mat4x4.hpp>

namespace volstyle {

// What an image file says about its pixels besides the pixels.
struct ImageMetadata {
  // Colour space the file declares ("" = none). On read: the EXR attribute
  // `volstyle:colourSpace` (an OCIO colour-space name), else `colorInteropID`
  // (OpenEXR 3.4's Color Interop Forum ID, e.g. "lin_ap1_scene"). OIIO's own
  // `oiio:ColorSpace` is NOT used: OIIO 2.4 never writes it to an EXR and on
  // read reports "Linear" for every EXR and "sRGB" for every PNG, whatever the
  // file holds (ImageFileInfo::oiioColourSpaceGuess keeps that guess).
  std::string colourSpace;
  std::map<std::string, std::string> strings;   // string attributes (volstyle:job_id, ...)
  // 4x4 matrix attributes (worldToCamera, worldToNDC). Imath (OpenEXR) stores
  // row-vector matrices, p' = p * M; glm stores column-vector matrices,
  // p' = M * p, column-major. The 16 floats of the same transform are identical
  // in memory, so a glm::mat4 here is the transform itself, copied float by float.
  std::map<std::string, glm::mat4> matrices;
  // OpenEXR `chromaticities`. On write, when unset, those of a well-known
  // colourSpace name are written (colour/chromaticities.hpp), none otherwise.
  std::optional<Chromaticities> chromaticities;
};

// What the pixels in memory mean for alpha. Premultiplied (associated): rgb is
// already multiplied by alpha (EXR's rule, and what our renders hold).
// Straight (unassociated): rgb is the colour, alpha its coverage (PNG's rule).
enum class AlphaAssociation { Premultiplied, Straight };

// What the file was, as read (readImage fills it; default: a float RGBA image).
struct ImageFileInfo {
  std::string format;           // OIIO format name: "openexr", "png", "jpeg", "tiff", "hdr", ...
  bool isFloat = true;          // half/float/double samples; false: integer samples
  int bitsPerSample = 32;       // 8, 16 (integer) or 16, 32 (float)
  int channels = 4;             // channels in the file
  bool hasAlpha = false;        // the file has an alpha channel
  std::string oiioColourSpaceGuess;  // OIIO's `oiio:ColorSpace` on read (a guess by format, see above)
};

struct ImageRGBA {
  int width = 0, height = 0;
  std::vector<float> rgba;  // row-major, top row first, 4 floats per pixel
  ImageMetadata metadata;   // filled by readImage; written by writeExr(file, image, metadata)
  AlphaAssociation alpha = AlphaAssociation::Premultiplied;  // how rgba's alpha relates to its rgb
  ImageFileInfo file;       // filled by readImage
};

// Writes a float RGBA EXR (zip). `metadata` goes into the header:
//   volstyle:colourSpace  the colour-space name (OIIO 2.4 drops oiio:ColorSpace on EXR output)
//   colorInteropID        the Color Interop Forum ID when the name is well known
//   chromaticities        metadata.chromaticities, else those of a well-known name, else none
//   strings and matrices  as given; volstyle:software defaults to softwareVersion()
// Pixels are written as given (premultiplied, the EXR convention: a Straight
// image is premultiplied on the way out).
void writeExr(const std::filesystem::path& file, const ImageRGBA& image, const ImageMetadata& metadata);
// Same, with image.metadata.
void writeExr(const std::filesystem::path& file, const ImageRGBA& image);

// Reads any OIIO-readable image as float RGBA, values as stored (integer
// samples scaled to 0..1; no colour conversion). Channels are found by name
// (R, G, B, A, or Y for grey) and else by position; alpha = 1 when absent.
// Alpha: OIIO premultiplies unassociated-alpha files (PNG, most TIFFs) on read
// by default; we ask it not to (the `oiio:UnassociatedAlpha` read hint), so the
// pixels are what the file holds and `alpha` says which rule they follow:
// Straight where the file is unassociated (OIIO sets oiio:UnassociatedAlpha=1:
// PNG, TIFF with unassociated extra samples), Premultiplied otherwise (EXR).
// Missing file, undecodable pixels, a volume (depth > 1) image, or one whose
// pixels would take more than maxImageBytes(): InputError naming the file.
ImageRGBA readImage(const std::filesystem::path& file);
// Only the header: size, ImageFileInfo and metadata; rgba stays empty.
ImageRGBA readImageHeader(const std::filesystem::path& file);

// The most memory readImage may allocate for one image's pixels: the file's
// pixels in their own formats plus the RGBA float result, width * height *
// (file pixel bytes + 16), plus one tile of a tiled file. It is checked against the header before anything is allocated, so a
// corrupt or hostile header claiming e.g. 30000 x 30000 pixels is an InputError
// rather than an exhausted node. The default, 4 GiB, admits a 16384 x 8192
// RGBA float image (a 16K latlong environment map; RGB: 3.5 GiB).
inline constexpr uint64_t kDefaultMaxImageBytes = uint64_t(16384) * 8192 * (4 + 4) * sizeof(float);
// Process-wide; the fuzz target lowers it so that any other large allocation
// hits libFuzzer's -malloc_limit_mb. Not for use while images are being read.
void setMaxImageBytes(uint64_t bytes);
uint64_t maxImageBytes();

// PNG of a display-encoded image (e.g. ColourConfig::toDisplay): values are
// clamped to [0, 1] and quantised (round to nearest) to 8 or 16 bits, RGB, no
// transform. Alpha is not written (previews are composited over black).
void writePng(const std::filesystem::path& file, const ImageRGBA& displayEncoded, int bitsPerSample = 8);

}  // namespace volstyle
