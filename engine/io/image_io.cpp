#include "io/image_io.hpp"

#include "core/errors.hpp"
#include "core/version.hpp"
#include "io/image_preflight.hpp"

#include <OpenImageIO/imageio.h>
#include <fmt/format.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstring>
#include <functional>

namespace volstyle {
namespace fs = std::filesystem;

namespace {

// EXR header attribute with the OCIO colour-space name (ours: OIIO 2.4 drops
// oiio:ColorSpace on EXR output, see the header) and OpenEXR 3.4's standard ID.
constexpr const char* kColourSpaceAttr = "volstyle:colourSpace";
constexpr const char* kInteropIdAttr = "colorInteropID";

std::atomic<uint64_t> gMaxImageBytes{kDefaultMaxImageBytes};

void writeAtomically(const fs::path& file, const std::function<void(const fs::path&)>& write) {
  fs::path tmp = file.parent_path() / (file.stem().string() + ".tmp" + file.extension().string());
  write(tmp);
  fs::rename(tmp, file);
}

std::unique_ptr<OIIO::ImageInput> openForRead(const fs::path& file) {
  std::error_code ec;
  if (!fs::exists(file, ec)) throw InputError(file, "file not found");
  preflightImageFile(file);  // image_preflight.hpp: structure vs file size, before OIIO allocates
  // Keep unassociated alpha as stored: OIIO would otherwise premultiply PNG /
  // TIFF pixels on read, in whatever (non-linear) encoding they are.
  OIIO::ImageSpec config;
  config.attribute("oiio:UnassociatedAlpha", 1);
  auto in = OIIO::ImageInput::open(file.string(), &config);
  if (!in) throw InputError(file, "not a readable image (" + OIIO::geterror() + ")");
  return in;
}

// The header of an open image; one with no pixels is an InputError here, so
// that readImageHeader (what validation and targets check sizes with) refuses
// it as readImage does.
ImageRGBA headerFrom(const OIIO::ImageInput& in, const fs::path& file) {
  const OIIO::ImageSpec& spec = in.spec();
  if (spec.width <= 0 || spec.height <= 0 || spec.nchannels <= 0)
    throw InputError(file, fmt::format("has no pixels ({} x {}, {} channels)", spec.width, spec.height, spec.nchannels));
  ImageRGBA img;
  img.width = spec.width;
  img.height = spec.height;
  img.file.format = in.format_name();
  img.file.isFloat = spec.format.is_floating_point();
  img.file.bitsPerSample = spec.get_int_attribute("oiio:BitsPerSample", int(spec.format.size() * 8));
  img.file.channels = spec.nchannels;
  img.file.hasAlpha = spec.alpha_channel >= 0;
  img.file.oiioColourSpaceGuess = spec.get_string_attribute("oiio:ColorSpace");
  img.alpha = img.file.hasAlpha && spec.get_int_attribute("oiio:UnassociatedAlpha", 0) != 0
                  ? AlphaAssociation::Straight
                  : AlphaAssociation::Premultiplied;

  std::string interopId;
  for (const auto& p : spec.extra_attribs) {
    const std::string name = p.name().string();
    if (p.type() == OIIO::TypeString) {
      if (name == kColourSpaceAttr) img.metadata.colourSpace = p.get_string();
      else if (name == kInteropIdAttr) interopId = p.get_string();
      else if (name != "oiio:ColorSpace") img.metadata.strings[name] = p.get_string();
    } else if (p.type() == OIIO::TypeMatrix44) {
      glm::mat4 m;
      std::memcpy(&m[0][0], p.data(), sizeof(float) * 16);
      img.metadata.matrices[name] = m;
    } else if (name == "chromaticities" && p.type() == OIIO::TypeDesc(OIIO::TypeDesc::FLOAT, 8)) {
      Chromaticities c;
      std::memcpy(c.data(), p.data(), sizeof(float) * 8);
      img.metadata.chromaticities = c;
    }
  }
  if (img.metadata.colourSpace.empty()) img.metadata.colourSpace = interopId;
  return img;
}

// "28.8 GiB", "64.0 MiB".
std::string byteSize(double bytes) {
  return bytes >= double(1ull << 30) ? fmt::format("{:.1f} GiB", bytes / double(1ull << 30))
                                     : fmt::format("{:.1f} MiB", bytes / double(1ull << 20));
}

// Index of the channel called `name` (case-insensitive), or -1.
int channelNamed(const OIIO::ImageSpec& spec, std::string_view name) {
  for (int c = 0; c < spec.nchannels; ++c) {
    const std::string& n = spec.channelnames[c];
    if (n.size() == name.size() &&
        std::equal(n.begin(), n.end(), name.begin(), [](char a, char b) { return std::tolower(a) == std::tolower(b); }))
      return c;
  }
  return -1;
}

}  // namespace

void writeExr(const fs::path& file, const ImageRGBA& img, const ImageMetadata& metadata) {
  if (img.width <= 0 || img.height <= 0 || img.rgba.size() != size_t(img.width) * img.height * 4)
    throw SettingError(fmt::format("{}: image to write is {}x{} with {} floats (want width*height*4)", file.string(),
                                   img.width, img.height, img.rgba.size()));
  // EXR holds premultiplied colour.
  const std::vector<float>* pixels = &img.rgba;
  std::vector<float> premultiplied;
  if (img.alpha == AlphaAssociation::Straight) {
    premultiplied = img.rgba;
    for (size_t i = 0; i < premultiplied.size(); i += 4)
      for (int c = 0; c < 3; ++c) premultiplied[i + c] *= premultiplied[i + 3];
    pixels = &premultiplied;
  }
  writeAtomically(file, [&](const fs::path& tmp) {
    auto out = OIIO::ImageOutput::create(tmp.string());
    if (!out) throw OutputError(file, "cannot create image writer (" + OIIO::geterror() + ")" + writeErrnoText());
    OIIO::ImageSpec spec(img.width, img.height, 4, OIIO::TypeDesc::FLOAT);
    spec.channelnames = {"R", "G", "B", "A"};
    spec.alpha_channel = 3;
    spec.attribute("compression", "zip");
    for (const auto& [k, v] : metadata.strings) spec.attribute(k, v);
    if (!metadata.strings.count("volstyle:software")) spec.attribute("volstyle:software", softwareVersion());
    if (!metadata.colourSpace.empty()) {
      spec.attribute(kColourSpaceAttr, metadata.colourSpace);
      spec.attribute("oiio:ColorSpace", metadata.colourSpace);  // for OIIO versions that write it (>= 2.5)
      if (auto id = knownColourInteropId(metadata.colourSpace)) spec.attribute(kInteropIdAttr, *id);
    }
    std::optional<Chromaticities> chroma = metadata.chromaticities;
    if (!chroma && !metadata.colourSpace.empty()) chroma = knownChromaticities(metadata.colourSpace);
    if (chroma) spec.attribute("chromaticities", OIIO::TypeDesc(OIIO::TypeDesc::FLOAT, 8), chroma->data());
    for (const auto& [k, m] : metadata.matrices) spec.attribute(k, OIIO::TypeMatrix44, &m[0][0]);
    if (!out->open(tmp.string(), spec) || !out->write_image(OIIO::TypeDesc::FLOAT, pixels->data()) || !out->close())
      throw OutputError(file, "cannot write EXR (" + out->geterror() + ")" + writeErrnoText());
  });
}

void writeExr(const fs::path& file, const ImageRGBA& img) { writeExr(file, img, img.metadata); }

ImageRGBA readImageHeader(const fs::path& file) {
  auto in = openForRead(file);
  return headerFrom(*in, file);
}

void setMaxImageBytes(uint64_t bytes) { gMaxImageBytes.store(bytes, std::memory_order_relaxed); }
uint64_t maxImageBytes() { return gMaxImageBytes.load(std::memory_order_relaxed); }

ImageRGBA readImage(const fs::path& file) {
  auto in = openForRead(file);
  ImageRGBA img = headerFrom(*in, file);
  const OIIO::ImageSpec& spec = in->spec();
  const int n = spec.nchannels;
  // From the header, before allocating (headerFrom refused no pixels):
  // read_image fills width * height * depth pixels, so a volume image would
  // overrun a 2D buffer.
  if (spec.depth != 1) throw InputError(file, fmt::format("is a volume image (depth {}), not a 2D image", spec.depth));
  // The pixels are read in the file's own formats and converted here. Asking
  // OIIO 2.4 for float instead makes ImageInput::read_scanlines convert through
  // a buffer of at least 64 rows (a multiple of tiff:RowsPerStrip, which a TIFF
  // header sets) whatever the image's height: a 1-row EXR 1M pixels wide took
  // 2 GiB for 8 MiB of pixels (fuzz_image; tests/fuzz/regressions/image). Read
  // natively, the rows go straight into our buffer; a tiled file still reads
  // through one tile buffer, so a tile counts against the limit too.
  const uint64_t pixels = uint64_t(spec.width) * uint64_t(spec.height);  // < 2^62
  const uint64_t filePixelBytes = spec.pixel_bytes(true);                // n * <= 8 bytes, < 2^34
  // In double: no product overflows (a tile claims up to 2^93 bytes), and the
  // rounding does not matter at a limit of gigabytes.
  const double tileBytes =
      spec.tile_width > 0 ? double(spec.tile_width) * spec.tile_height * std::max(1, spec.tile_depth) * filePixelBytes : 0;
  const double bytes = double(pixels) * double(filePixelBytes + 4 * sizeof(float)) + tileBytes;  // file's + ours (RGBA float)
  if (bytes > double(maxImageBytes()))
    throw InputError(file, fmt::format("is {} x {} pixels with {} channels{}: reading it would take {}, over the {} "
                                       "limit on one image",
                                       spec.width, spec.height, n,
                                       spec.tile_width > 0 ? fmt::format(" in {} x {} tiles", spec.tile_width, spec.tile_height)
                                                           : std::string(),
                                       byteSize(bytes), byteSize(double(maxImageBytes()))));
  std::vector<unsigned char> native(size_t(pixels * filePixelBytes));
  if (!in->read_image(0, 0, 0, n, OIIO::TypeDesc::UNKNOWN, native.data()))
    throw InputError(file, "cannot read pixels (" + in->geterror() + ")");

  // Which file channel feeds R, G, B, A: named R, G, B; else a named Y (grey);
  // else one unnamed channel as grey. Several colour channels without the
  // names R, G, B are refused: their order says nothing (EXR stores channels
  // sorted by name, so "A, channel1, channel2, channel3" from an oiiotool edit
  // of an RGBA painting holds B, G, R, and was read shuffled without a word).
  int src[4] = {channelNamed(spec, "R"), channelNamed(spec, "G"), channelNamed(spec, "B"), spec.alpha_channel};
  if (src[0] < 0 || src[1] < 0 || src[2] < 0) {
    std::vector<int> colour;
    for (int c = 0; c < n; ++c)
      if (c != spec.alpha_channel) colour.push_back(c);
    const int grey = channelNamed(spec, "Y");
    if (grey >= 0) src[0] = src[1] = src[2] = grey;
    else if (colour.size() == 1) src[0] = src[1] = src[2] = colour[0];
    else if (colour.empty()) throw InputError(file, "has no colour channel (only alpha)");
    else {
      std::string names;
      for (int c = 0; c < n; ++c) names += (c ? ", " : "") + spec.channelnames[c];
      throw InputError(file, fmt::format("has {} colour channels named {}, not R, G, B: which is which is unknown "
                                         "(rename them, e.g. oiiotool in.exr --chnames R,G,B,A -o out.exr)",
                                         colour.size(), names));
    }
  }
  // Each output channel converted from its file channel (channels may differ
  // in format: an EXR with half colour and float alpha), with the file pixel's
  // stride; no alpha: 1.
  img.rgba.assign(size_t(pixels) * 4, 1.0f);
  const OIIO::stride_t outPixel = 4 * sizeof(float);
  for (int k = 0; k < 4; ++k) {
    if (src[k] < 0) continue;
    const size_t offset = spec.pixel_bytes(0, src[k], true);
    const OIIO::TypeDesc type = spec.channelformat(src[k]);
    if (!OIIO::convert_image(1, spec.width, spec.height, 1, native.data() + offset, type, OIIO::stride_t(filePixelBytes),
                             OIIO::stride_t(filePixelBytes) * spec.width, OIIO::AutoStride, img.rgba.data() + k,
                             OIIO::TypeDesc::FLOAT, outPixel, outPixel * spec.width, OIIO::AutoStride))
      throw InputError(file, fmt::format("cannot convert channel '{}' ({}) to float", spec.channelnames[src[k]],
                                         type.c_str()));
  }
  return img;
}

void writePng(const fs::path& file, const ImageRGBA& img, int bitsPerSample) {
  if (bitsPerSample != 8 && bitsPerSample != 16)
    throw SettingError(fmt::format("{}: PNG bits per sample must be 8 or 16, not {}", file.string(), bitsPerSample));
  const size_t count = size_t(img.width) * img.height;
  const float maxCode = bitsPerSample == 8 ? 255.0f : 65535.0f;
  auto code = [&](size_t i, int c) {
    float v = img.rgba[i * 4 + c];
    v = std::isfinite(v) ? std::clamp(v, 0.0f, 1.0f) : 0.0f;  // NaN would give an arbitrary code
    return std::lround(v * maxCode);
  };
  std::vector<uint8_t> px8;
  std::vector<uint16_t> px16;
  if (bitsPerSample == 8) px8.resize(count * 3);
  else px16.resize(count * 3);
  for (size_t i = 0; i < count; ++i)
    for (int c = 0; c < 3; ++c) {
      if (bitsPerSample == 8) px8[i * 3 + c] = uint8_t(code(i, c));
      else px16[i * 3 + c] = uint16_t(code(i, c));
    }
  writeAtomically(file, [&](const fs::path& tmp) {
    auto out = OIIO::ImageOutput::create(tmp.string());
    if (!out) throw OutputError(file, "cannot create PNG writer" + writeErrnoText());
    const auto type = bitsPerSample == 8 ? OIIO::TypeDesc::UINT8 : OIIO::TypeDesc::UINT16;
    OIIO::ImageSpec spec(img.width, img.height, 3, type);
    const void* data = bitsPerSample == 8 ? static_cast<const void*>(px8.data()) : px16.data();
    if (!out->open(tmp.string(), spec) || !out->write_image(type, data) || !out->close())
      throw OutputError(file, "cannot write PNG (" + out->geterror() + ")" + writeErrnoText());
  });
}

}  // namespace volstyle
