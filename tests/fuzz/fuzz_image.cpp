// Fuzz target: image loading as jobs do it (engine/io image_io readImageHeader /
// readImage, and target_image loadTargetImage: colour conversion, weights,
// NaN masking), through OpenImageIO from a temp file.
// The first byte picks the extension (OIIO chooses its reader by it, then
// tries the others); the rest is the file.
// Contract: a loader returns a consistent image (width, height > 0, width *
// height * 4 floats; target weights finite and >= 0, one per pixel) or throws
// volstyle::InputError naming the file. Any other exception is a finding: it
// would reach the farm as exit 1 (crash, retry) instead of 3 (bad input).
#include "colour/colour_config.hpp"
#include "core/errors.hpp"
#include "fuzz_support.hpp"
#include "io/image_io.hpp"
#include "io/target_image.hpp"

#include <OpenImageIO/imageio.h>

#include <cmath>

using namespace volstyle;

namespace {
const char* const kExtensions[] = {".exr", ".hdr", ".png", ".tif"};

const ColourConfig& colour() {
  static const ColourConfig config = ColourConfig::shipped();
  return config;
}

void checkImage(const ImageRGBA& img, bool pixels, const std::string& where) {
  if (img.width <= 0 || img.height <= 0) fuzz::violated(where + ": non-positive size accepted");
  if (pixels && img.rgba.size() != size_t(img.width) * size_t(img.height) * 4)
    fuzz::violated(where + ": pixel count does not match the size");
}
}  // namespace

// readImage's own limit, lowered from 4 GiB: an input whose header claims more
// pixels is rejected before anything is allocated (the check under test), and
// any other allocation of more than -malloc_limit_mb (2 GiB in ci_fuzz.sh and
// run_fuzzers.sh) is then a finding, in OIIO or elsewhere. 64 MiB is a 2M
// pixel RGBA image: inputs are at most 64 KB (-max_len), and the decoding paths
// past this check are the same for larger images.
constexpr uint64_t kFuzzMaxImageBytes = uint64_t(64) << 20;

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  OIIO::attribute("threads", 1);  // reproducible, and libFuzzer's -timeout applies to one thread
  setMaxImageBytes(kFuzzMaxImageBytes);
  (void)colour();
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 1) return 0;
  const std::string ext = kExtensions[data[0] % std::size(kExtensions)];
  const auto file = fuzz::writeInput(data + 1, size - 1, ext);
  try {
    checkImage(readImageHeader(file), false, "readImageHeader");
  } catch (const InputError&) {
    return 0;  // rejected with a message naming the file: the contract
  }
  try {
    const ImageRGBA img = readImage(file);
    checkImage(img, true, "readImage");
    TargetImageRequest req;
    req.file = file;
    req.cameraWidth = img.width;
    req.cameraHeight = img.height;
    req.weight = TargetWeightSource::Alpha;
    const TargetImage t = loadTargetImage(req, colour());
    checkImage(t.colour, true, "loadTargetImage");
    if (t.weight.size() != size_t(img.width) * size_t(img.height)) fuzz::violated("target weight count != pixels");
    for (float w : t.weight)
      if (!std::isfinite(w) || w < 0) fuzz::violated("target weight not finite and >= 0");
  } catch (const InputError&) {
  } catch (const SettingError&) {
    // loadTargetImage rejects e.g. an unknown declared colour space as a setting
  }
  return 0;
}
