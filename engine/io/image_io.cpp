#include "io/image_io.hpp"

#include "core/errors.hpp"

#include <OpenImageIO/imageio.h>
#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <cstring>

namespace volstyle {
namespace fs = std::filesystem;

namespace {
void writeAtomically(const fs::path& file, const std::function<void(const fs::path&)>& write) {
  fs::path tmp = file.parent_path() / (file.stem().string() + ".tmp" + file.extension().string());
  write(tmp);
  fs::rename(tmp, file);
}
}  // namespace

void writeExr(const fs::path& file, const ImageRGBA& img, const ImageMetadata& metadata) {
  writeAtomically(file, [&](const fs::path& tmp) {
    auto out = OIIO::ImageOutput::create(tmp.string());
    if (!out) throw InputError(file, "cannot create image writer (" + OIIO::geterror() + ")");
    OIIO::ImageSpec spec(img.width, img.height, 4, OIIO::TypeDesc::FLOAT);
    spec.channelnames = {"R", "G", "B", "A"};
    spec.alpha_channel = 3;
    spec.attribute("compression", "zip");
    if (!metadata.colourSpace.empty()) spec.attribute("oiio:ColorSpace", metadata.colourSpace);
    if (metadata.colourSpace == "lin_rec709") {
      // Rec.709 / sRGB primaries, D65 white.
      const float chroma[8] = {0.64f, 0.33f, 0.30f, 0.60f, 0.15f, 0.06f, 0.3127f, 0.3290f};
      spec.attribute("chromaticities", OIIO::TypeDesc(OIIO::TypeDesc::FLOAT, 8), chroma);
    }
    for (const auto& [k, v] : metadata.strings) spec.attribute(k, v);
    for (const auto& [k, m] : metadata.matrices) spec.attribute(k, OIIO::TypeMatrix44, &m[0][0]);
    if (!out->open(tmp.string(), spec) || !out->write_image(OIIO::TypeDesc::FLOAT, img.rgba.data()) || !out->close())
      throw InputError(file, "cannot write EXR (" + out->geterror() + ")");
  });
}

ImageRGBA readImage(const fs::path& file) {
  std::error_code ec;
  if (!fs::exists(file, ec)) throw InputError(file, "file not found");
  auto in = OIIO::ImageInput::open(file.string());
  if (!in) throw InputError(file, "not a readable image (" + OIIO::geterror() + ")");
  const auto& spec = in->spec();
  ImageRGBA img;
  img.width = spec.width;
  img.height = spec.height;
  std::vector<float> data(size_t(spec.width) * spec.height * spec.nchannels);
  if (!in->read_image(0, 0, 0, spec.nchannels, OIIO::TypeDesc::FLOAT, data.data()))
    throw InputError(file, "cannot read pixels (" + in->geterror() + ")");
  if (const auto* cs = spec.find_attribute("oiio:ColorSpace")) img.metadata.colourSpace = cs->get_string();
  for (const auto& p : spec.extra_attribs) {
    if (p.type() == OIIO::TypeString) img.metadata.strings[p.name().string()] = p.get_string();
    if (p.type() == OIIO::TypeMatrix44) {
      glm::mat4 m;
      std::memcpy(&m[0][0], p.data(), sizeof(float) * 16);
      img.metadata.matrices[p.name().string()] = m;
    }
  }
  img.rgba.resize(size_t(spec.width) * spec.height * 4);
  for (size_t i = 0; i < size_t(spec.width) * spec.height; ++i) {
    for (int c = 0; c < 3; ++c) img.rgba[i * 4 + c] = data[i * spec.nchannels + std::min(c, spec.nchannels - 1)];
    img.rgba[i * 4 + 3] = spec.nchannels >= 4 ? data[i * spec.nchannels + 3] : 1.0f;
  }
  return img;
}

void writePngPreview(const fs::path& file, const ImageRGBA& img, float exposure) {
  std::vector<unsigned char> px(size_t(img.width) * img.height * 3);
  for (size_t i = 0; i < size_t(img.width) * img.height; ++i)
    for (int c = 0; c < 3; ++c) {
      float v = std::clamp(img.rgba[i * 4 + c] * exposure, 0.0f, 1.0f);
      float s = v <= 0.0031308f ? 12.92f * v : 1.055f * std::pow(v, 1.0f / 2.4f) - 0.055f;
      px[i * 3 + c] = (unsigned char)std::lround(s * 255.0f);
    }
  writeAtomically(file, [&](const fs::path& tmp) {
    auto out = OIIO::ImageOutput::create(tmp.string());
    if (!out) throw InputError(file, "cannot create PNG writer");
    OIIO::ImageSpec spec(img.width, img.height, 3, OIIO::TypeDesc::UINT8);
    if (!out->open(tmp.string(), spec) || !out->write_image(OIIO::TypeDesc::UINT8, px.data()) || !out->close())
      throw InputError(file, "cannot write PNG (" + out->geterror() + ")");
  });
}

}  // namespace volstyle
