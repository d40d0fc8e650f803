// Image files: the sRGB round trip through the working space, EXR metadata,
// what readImage says about alpha and sample types.
#include "colour/colour_config.hpp"
#include "core/errors.hpp"
#include "io/image_io.hpp"
#include "temp_dir.hpp"

#include <OpenImageIO/imageio.h>
#include <fmt/format.h>
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <fstream>
#include <iterator>

namespace volstyle {
namespace {
namespace fs = std::filesystem;

void writeRaw8(const fs::path& file, int w, int h, int channels, const std::vector<uint8_t>& px) {
  auto out = OIIO::ImageOutput::create(file.string());
  ASSERT_TRUE(out);
  OIIO::ImageSpec spec(w, h, channels, OIIO::TypeDesc::UINT8);
  // Our buffers are straight: without this OIIO's PNG writer takes them as
  // premultiplied and divides colour by alpha on the way out.
  spec.attribute("oiio:UnassociatedAlpha", 1);
  ASSERT_TRUE(out->open(file.string(), spec) && out->write_image(OIIO::TypeDesc::UINT8, px.data()) && out->close());
}

std::vector<uint8_t> readRaw8(const fs::path& file, int channels) {
  auto in = OIIO::ImageInput::open(file.string());
  EXPECT_TRUE(in);
  const auto& s = in->spec();
  EXPECT_EQ(s.nchannels, channels);
  std::vector<uint8_t> px(size_t(s.width) * s.height * s.nchannels);
  EXPECT_TRUE(in->read_image(0, 0, 0, s.nchannels, OIIO::TypeDesc::UINT8, px.data()));
  return px;
}

TEST(ImageIO, SrgbPngToWorkingSpaceToPreviewKeepsEvery8BitLevel) {
  const auto dir = test::freshTempDir();
  // 256 x 3: every level in every channel, in different orders per channel.
  const int w = 256, h = 3;
  std::vector<uint8_t> px(size_t(w) * h * 3);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      uint8_t* p = &px[(size_t(y) * w + x) * 3];
      p[(0 + y) % 3] = uint8_t(x), p[(1 + y) % 3] = uint8_t(255 - x), p[(2 + y) % 3] = uint8_t((x * 7) % 256);
    }
  writeRaw8(dir / "in.png", w, h, 3, px);

  ColourConfig config = ColourConfig::shipped();
  ImageRGBA img = readImage(dir / "in.png");
  EXPECT_FALSE(img.file.isFloat);
  EXPECT_EQ(img.file.bitsPerSample, 8);
  EXPECT_FALSE(img.file.hasAlpha);
  const std::string space = config.defaultSpaceFor(img.file);
  EXPECT_EQ(space, "sRGB - Texture");
  config.toSceneLinear(img, space);
  // The working space holds the decoded values: code 128 -> 0.2158605 (IEC 61966-2-1).
  EXPECT_NEAR(img.rgba[128 * 4], 0.2158605f, 1e-6f);
  // Linear toe. OCIO derives the sRGB toe from continuity (slope 12.923, break
  // 0.03929) rather than IEC 61966-2-1's rounded 12.92 / 0.04045: 2.5e-4 relative.
  EXPECT_NEAR(img.rgba[10 * 4], 10.0f / 255.0f / 12.92f, 1e-6f);

  writePng(dir / "preview.png", config.toDisplay(img));
  const auto back = readRaw8(dir / "preview.png", 3);
  int maxDiff = 0;
  for (size_t i = 0; i < px.size(); ++i) maxDiff = std::max(maxDiff, std::abs(int(back[i]) - int(px[i])));
  std::printf("sRGB PNG -> %s -> %s/%s -> PNG: max difference %d/255 over all 256 levels x 3 channels\n",
              config.sceneLinear().c_str(), config.defaultDisplay().c_str(), config.defaultView().c_str(), maxDiff);
  EXPECT_LE(maxDiff, 1);
}

TEST(ImageIO, ExrKeepsFloatsBitExactAndColourMetadata) {
  const auto dir = test::freshTempDir();
  ColourConfig config = ColourConfig::shipped();
  ImageRGBA img{3, 2, {}};
  const float awkward[] = {1.0f / 3.0f, -0.0f, 1e-40f /* denormal */, 3.4e38f, -2.5f, 0.1f, 65504.5f, 1e-8f};
  for (int i = 0; i < 24; ++i) img.rgba.push_back(awkward[i % 8] * float(1 + i / 8));
  ImageMetadata md = config.exrMetadataFor("lin_ap1", {{"volstyle:job_id", "shot010_cloud"}});
  glm::mat4 worldToCamera(1.0f);
  for (int i = 0; i < 16; ++i) (&worldToCamera[0][0])[i] = 0.25f * float(i) - 1.0f / 7.0f;
  md.matrices["worldToCamera"] = worldToCamera;
  EXPECT_EQ(md.colourSpace, "ACEScg");
  writeExr(dir / "a.exr", img, md);

  ImageRGBA back = readImage(dir / "a.exr");
  ASSERT_EQ(back.rgba.size(), img.rgba.size());
  EXPECT_EQ(std::memcmp(back.rgba.data(), img.rgba.data(), img.rgba.size() * sizeof(float)), 0);
  EXPECT_TRUE(back.file.isFloat);
  EXPECT_EQ(back.file.format, "openexr");
  EXPECT_EQ(back.alpha, AlphaAssociation::Premultiplied);
  EXPECT_EQ(back.metadata.colourSpace, "ACEScg");
  ASSERT_TRUE(back.metadata.chromaticities);
  EXPECT_EQ(*back.metadata.chromaticities, kAcesAp1);
  EXPECT_EQ(back.metadata.strings.at("volstyle:job_id"), "shot010_cloud");
  EXPECT_EQ(back.metadata.strings.at("volstyle:software").rfind("volstyle ", 0), 0u);
  ASSERT_TRUE(back.metadata.matrices.count("worldToCamera"));
  EXPECT_EQ(std::memcmp(&back.metadata.matrices.at("worldToCamera")[0][0], &worldToCamera[0][0], 64), 0);
  // OIIO's "oiio:ColorSpace" on read is a guess ("Linear" for any EXR): kept apart.
  EXPECT_EQ(back.file.oiioColourSpaceGuess, "Linear");
  EXPECT_FALSE(back.metadata.strings.count("oiio:ColorSpace"));

  // The raw header: OIIO 2.4 drops oiio:ColorSpace, so ours and the standard ID are there.
  auto in = OIIO::ImageInput::open((dir / "a.exr").string());
  EXPECT_EQ(in->spec().get_string_attribute("volstyle:colourSpace"), "ACEScg");
  EXPECT_EQ(in->spec().get_string_attribute("colorInteropID"), "lin_ap1_scene");
}

TEST(ImageIO, OldCallersLinRec709StillGetRec709Chromaticities) {
  const auto dir = test::freshTempDir();
  writeExr(dir / "r.exr", ImageRGBA{1, 1, {1, 2, 3, 1}}, ImageMetadata{.colourSpace = "lin_rec709", .strings = {}});
  ImageRGBA back = readImage(dir / "r.exr");
  EXPECT_EQ(back.metadata.colourSpace, "lin_rec709");
  EXPECT_EQ(*back.metadata.chromaticities, kRec709D65);
  EXPECT_EQ(ColourConfig::shipped().resolve(back.metadata.colourSpace), "Linear Rec.709 (sRGB)");
}

TEST(ImageIO, UnknownFacilitySpaceIsRecordedWithoutChromaticities) {
  const auto dir = test::freshTempDir();
  writeExr(dir / "f.exr", ImageRGBA{1, 1, {1, 2, 3, 1}}, ImageMetadata{.colourSpace = "Facility Log v3"});
  ImageRGBA back = readImage(dir / "f.exr");
  EXPECT_EQ(back.metadata.colourSpace, "Facility Log v3");
  EXPECT_FALSE(back.metadata.chromaticities);
}

TEST(ImageIO, ColorInteropIdAloneDeclaresTheColourSpace) {
  const auto dir = test::freshTempDir();
  const auto file = dir / "interop.exr";
  auto out = OIIO::ImageOutput::create(file.string());
  OIIO::ImageSpec spec(1, 1, 3, OIIO::TypeDesc::FLOAT);
  spec.attribute("colorInteropID", "lin_ap1_scene");
  const float px[3] = {1, 0, 0};
  ASSERT_TRUE(out->open(file.string(), spec) && out->write_image(OIIO::TypeDesc::FLOAT, px) && out->close());
  ImageRGBA back = readImage(file);
  EXPECT_EQ(back.metadata.colourSpace, "lin_ap1_scene");
  EXPECT_EQ(ColourConfig::shipped().resolve(back.metadata.colourSpace), "ACEScg");
  EXPECT_EQ(back.rgba[3], 1.0f);  // no alpha in the file
}

TEST(ImageIO, PngAlphaIsReadStraightNotPremultipliedByOiio) {
  const auto dir = test::freshTempDir();
  writeRaw8(dir / "a.png", 2, 1, 4, {200, 100, 50, 128, 10, 20, 30, 255});
  ImageRGBA img = readImage(dir / "a.png");
  EXPECT_TRUE(img.file.hasAlpha);
  EXPECT_EQ(img.alpha, AlphaAssociation::Straight);
  EXPECT_FLOAT_EQ(img.rgba[0], 200.0f / 255.0f);  // OIIO's default read would give 200*128/255
  EXPECT_FLOAT_EQ(img.rgba[3], 128.0f / 255.0f);
  // Writing it as EXR premultiplies (the EXR rule).
  writeExr(dir / "a.exr", img, ImageMetadata{.colourSpace = "sRGB - Texture"});
  ImageRGBA exr = readImage(dir / "a.exr");
  EXPECT_EQ(exr.alpha, AlphaAssociation::Premultiplied);
  EXPECT_FLOAT_EQ(exr.rgba[0], 200.0f / 255.0f * 128.0f / 255.0f);
}

TEST(ImageIO, SixteenBitPngIsIntegerAndGreyPngFillsRgb) {
  const auto dir = test::freshTempDir();
  {
    auto out = OIIO::ImageOutput::create((dir / "g.png").string());
    OIIO::ImageSpec spec(2, 1, 1, OIIO::TypeDesc::UINT16);
    const uint16_t px[2] = {0, 65535};
    ASSERT_TRUE(out->open((dir / "g.png").string(), spec) && out->write_image(OIIO::TypeDesc::UINT16, px) && out->close());
  }
  ImageRGBA img = readImage(dir / "g.png");
  EXPECT_FALSE(img.file.isFloat);
  EXPECT_EQ(img.file.bitsPerSample, 16);
  EXPECT_EQ(img.file.channels, 1);
  EXPECT_EQ(ColourConfig::shipped().defaultSpaceFor(img.file), "sRGB - Texture");
  EXPECT_EQ(img.rgba, (std::vector<float>{0, 0, 0, 1, 1, 1, 1, 1}));
}

TEST(ImageIO, SixteenBitPngWriterKeepsFineCodes) {
  const auto dir = test::freshTempDir();
  ImageRGBA img{2, 1, {1000.0f / 65535.0f, 0.5f, 2.0f, 1.0f, std::nanf(""), -1.0f, 1.0f, 1.0f}};
  writePng(dir / "p16.png", img, 16);
  auto in = OIIO::ImageInput::open((dir / "p16.png").string());
  uint16_t px[6];
  ASSERT_TRUE(in->read_image(0, 0, 0, 3, OIIO::TypeDesc::UINT16, px));
  EXPECT_EQ(px[0], 1000);
  EXPECT_EQ(px[1], 32768);
  EXPECT_EQ(px[2], 65535);  // clamped
  EXPECT_EQ(px[3], 0);      // NaN -> 0
  EXPECT_EQ(px[4], 0);
}

// A Radiance HDR header claiming width x height pixels, with no pixels after it.
void writeHdrHeaderOnly(const fs::path& file, int width, int height) {
  std::ofstream out(file, std::ios::binary);
  out << "#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y " << height << " +X " << width << "\n";
}

// Restores readImage's limit when a test that lowered it ends.
struct MaxImageBytesGuard {
  uint64_t saved = maxImageBytes();
  ~MaxImageBytesGuard() { setMaxImageBytes(saved); }
};

TEST(ImageIO, HeaderClaimingHugeImageIsRejectedBeforeAllocating) {
  const auto dir = test::freshTempDir();
  const fs::path file = dir / "huge.hdr";
  writeHdrHeaderOnly(file, 30000, 30000);  // 3 channels: 30000^2 * 7 floats = 23.5 GiB
  EXPECT_EQ(readImageHeader(file).width, 30000);  // the header alone is fine
  ASSERT_EQ(maxImageBytes(), kDefaultMaxImageBytes);
  try {
    readImage(file);
    FAIL() << "readImage accepted a header claiming 30000 x 30000 pixels";
  } catch (const InputError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find(file.string()), std::string::npos) << what;
    EXPECT_NE(what.find("30000 x 30000 pixels with 3 channels"), std::string::npos) << what;
    EXPECT_NE(what.find("23.5 GiB, over the 4.0 GiB limit"), std::string::npos) << what;
  }
}

TEST(ImageIO, ImageLimitAdmitsExactlyItsBytes) {
  // A real 4 x 4 8-bit RGB image needs 16 * (3 + 4 * 4) = 304 bytes in
  // readImage: the file's pixels as stored, and the RGBA float result.
  const auto dir = test::freshTempDir();
  std::vector<uint8_t> px(4 * 4 * 3, 128);
  writeRaw8(dir / "s.png", 4, 4, 3, px);
  MaxImageBytesGuard guard;
  setMaxImageBytes(304);
  EXPECT_EQ(readImage(dir / "s.png").rgba.size(), 64u);
  setMaxImageBytes(303);
  EXPECT_THROW(readImage(dir / "s.png"), InputError);
}

TEST(ImageIO, ChannelsOfDifferentFormatsAndOrderConvertEachFromItsOwn) {
  // readImage reads the file's own formats and converts channel by channel: an
  // EXR with half colour, a float alpha and a 16-bit integer extra channel
  // stored first must come back value for value.
  const auto dir = test::freshTempDir();
  const fs::path file = dir / "mixed.exr";
  const int w = 5, h = 3;
  OIIO::ImageSpec spec(w, h, 5, OIIO::TypeDesc::FLOAT);
  spec.channelnames = {"Z", "B", "G", "R", "A"};
  spec.channelformats = {OIIO::TypeDesc::UINT, OIIO::TypeDesc::HALF, OIIO::TypeDesc::HALF, OIIO::TypeDesc::HALF,
                         OIIO::TypeDesc::FLOAT};
  spec.alpha_channel = 4;
  std::vector<float> px(size_t(w) * h * 5);
  for (size_t i = 0; i < size_t(w) * h; ++i) {
    px[i * 5 + 0] = float(1000 + i);
    px[i * 5 + 1] = 0.25f * float(i);         // B: exact in half
    px[i * 5 + 2] = 0.5f + 0.125f * float(i);  // G
    px[i * 5 + 3] = 2.0f + float(i);           // R
    px[i * 5 + 4] = 1.0f / 3.0f + float(i);    // A: float, not exact in half
  }
  auto out = OIIO::ImageOutput::create(file.string());
  ASSERT_TRUE(out);
  ASSERT_TRUE(out->open(file.string(), spec) && out->write_image(OIIO::TypeDesc::FLOAT, px.data()) && out->close());
  const ImageRGBA img = readImage(file);
  ASSERT_EQ(img.width, w);
  ASSERT_EQ(img.height, h);
  for (size_t i = 0; i < size_t(w) * h; ++i) {
    EXPECT_EQ(img.rgba[i * 4 + 0], 2.0f + float(i)) << i;
    EXPECT_EQ(img.rgba[i * 4 + 1], 0.5f + 0.125f * float(i)) << i;
    EXPECT_EQ(img.rgba[i * 4 + 2], 0.25f * float(i)) << i;
    EXPECT_EQ(img.rgba[i * 4 + 3], 1.0f / 3.0f + float(i)) << i;
  }
}

TEST(ImageIO, ColourChannelsWithoutTheNamesRGBAreRefusedNamingThem) {
  // oiiotool edits can leave "A, channel1, channel2, channel3": EXR sorts
  // channels by name, so by position they would be B, G, R, read shuffled.
  const auto dir = test::freshTempDir();
  const fs::path file = dir / "unnamed.exr";
  OIIO::ImageSpec spec(4, 2, 4, OIIO::TypeDesc::FLOAT);
  spec.channelnames = {"A", "channel1", "channel2", "channel3"};
  spec.alpha_channel = 0;
  std::vector<float> px(4 * 2 * 4, 0.5f);
  auto out = OIIO::ImageOutput::create(file.string());
  ASSERT_TRUE(out);
  ASSERT_TRUE(out->open(file.string(), spec) && out->write_image(OIIO::TypeDesc::FLOAT, px.data()) && out->close());
  try {
    readImage(file);
    ADD_FAILURE() << "read without R, G, B names";
  } catch (const InputError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("unnamed.exr"), std::string::npos) << what;
    EXPECT_NE(what.find("channel1"), std::string::npos) << what;
    EXPECT_NE(what.find("not R, G, B"), std::string::npos) << what;
  }
  // One unnamed channel stays a grey image; a named Y too.
  OIIO::ImageSpec grey(4, 2, 1, OIIO::TypeDesc::FLOAT);
  grey.channelnames = {"mask"};
  std::vector<float> g(8, 0.25f);
  auto out2 = OIIO::ImageOutput::create((dir / "grey.exr").string());
  ASSERT_TRUE(out2->open((dir / "grey.exr").string(), grey) && out2->write_image(OIIO::TypeDesc::FLOAT, g.data()) &&
              out2->close());
  const ImageRGBA img = readImage(dir / "grey.exr");
  EXPECT_EQ(img.rgba[0], 0.25f);
  EXPECT_EQ(img.rgba[2], 0.25f);
}

TEST(ImageIO, TiledExrWithPartialEdgeTilesReadsEveryPixel) {
  // Tiled files read through one tile buffer (counted against the limit);
  // 7 x 5 in 4 x 4 tiles leaves partial tiles on two edges.
  const auto dir = test::freshTempDir();
  const fs::path file = dir / "tiled.exr";
  const int w = 7, h = 5;
  OIIO::ImageSpec spec(w, h, 4, OIIO::TypeDesc::HALF);
  spec.tile_width = spec.tile_height = 4;
  std::vector<float> px(size_t(w) * h * 4);
  for (size_t i = 0; i < px.size(); ++i) px[i] = float(i % 97) * 0.5f;
  auto out = OIIO::ImageOutput::create(file.string());
  ASSERT_TRUE(out);
  ASSERT_TRUE(out->open(file.string(), spec) && out->write_image(OIIO::TypeDesc::FLOAT, px.data()) && out->close());
  const ImageRGBA img = readImage(file);
  ASSERT_EQ(img.rgba.size(), px.size());
  for (size_t i = 0; i < px.size(); ++i) EXPECT_EQ(img.rgba[i], px[i]) << i;
  MaxImageBytesGuard guard;
  setMaxImageBytes(uint64_t(w) * h * (8 + 16) + 4 * 4 * 8);  // pixels as stored + RGBA float + one tile
  EXPECT_NO_THROW(readImage(file));
  setMaxImageBytes(uint64_t(w) * h * (8 + 16) + 4 * 4 * 8 - 1);
  EXPECT_THROW(readImage(file), InputError);
}

std::string readBytes(const fs::path& file) {
  std::ifstream in(file, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

void writeBytes(const fs::path& file, const std::string& bytes) {
  std::ofstream(file, std::ios::binary | std::ios::trunc) << bytes;
}

TEST(ImageIO, ExrAttributeLargerThanTheFileIsRejectedBeforeOpenExrAllocatesIt) {
  // OpenEXR would allocate (and zero) the 2 GiB string before finding the file too short.
  const auto dir = test::freshTempDir();
  writeExr(dir / "ok.exr", ImageRGBA{1, 1, {1, 2, 3, 1}}, ImageMetadata{.colourSpace = "ACEScg", .strings = {{"note", "abc"}}});
  EXPECT_EQ(readImage(dir / "ok.exr").metadata.strings.at("note"), "abc");  // the walk accepts what we write
  std::string bytes = readBytes(dir / "ok.exr");
  const std::string attr("note\0string\0", 12);
  const size_t at = bytes.find(attr);
  ASSERT_NE(at, std::string::npos);
  ASSERT_EQ(bytes.substr(at + attr.size(), 4), std::string("\x03\0\0\0", 4));
  bytes.replace(at + attr.size(), 4, std::string("\xf0\xff\xff\x7f", 4));  // 2147483632 bytes
  writeBytes(dir / "bad.exr", bytes);
  try {
    readImageHeader(dir / "bad.exr");
    FAIL() << "accepted an EXR attribute of 2 GiB in a file of " << bytes.size() << " bytes";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("corrupt EXR header: attribute 'note' (string) claims 2147483632 bytes"),
              std::string::npos)
        << e.what();
  }
}

TEST(ImageIO, TruncatedPngIsRejectedNamingWhereItEnds) {
  // OIIO 2.4 leaks its error message on a PNG that ends early; ours says where it ends.
  const auto dir = test::freshTempDir();
  writeRaw8(dir / "whole.png", 4, 4, 3, std::vector<uint8_t>(48, 7));
  std::string bytes = readBytes(dir / "whole.png");
  EXPECT_EQ(readImage(dir / "whole.png").rgba.size(), 64u);
  auto rejection = [&](size_t keep) {
    writeBytes(dir / "cut.png", bytes.substr(0, keep));
    try {
      readImageHeader(dir / "cut.png");
    } catch (const InputError& e) {
      return std::string(e.what());
    }
    return std::string("accepted");
  };
  // Into the 12-byte IEND chunk, then into the CRC of the IDAT chunk before it.
  EXPECT_NE(rejection(bytes.size() - 6).find(fmt::format("truncated PNG: it ends at byte {}, before its IEND chunk",
                                                         bytes.size() - 6)),
            std::string::npos);
  EXPECT_NE(rejection(bytes.size() - 14).find("truncated PNG: chunk 'IDAT' at byte "), std::string::npos)
      << rejection(bytes.size() - 14);
}

TEST(ImageIO, ShippedHdrEnvironmentMapLoadsAsSceneLinear) {
  const fs::path file = fs::path(VOLSTYLE_TEST_DATA) / "rooftop_small.hdr";
  if (!fs::exists(file)) GTEST_FAIL() << file << " is missing: the checkout is incomplete";
  std::vector<std::string> warnings;
  ImageRGBA env = loadSceneLinearImage(file, "", ColourConfig::shipped(), &warnings);
  ImageRGBA raw = readImage(file);
  EXPECT_TRUE(raw.file.isFloat);
  EXPECT_EQ(env.metadata.colourSpace, "Linear Rec.709 (sRGB)");
  EXPECT_EQ(env.rgba, raw.rgba);  // scene_linear already: untouched
  EXPECT_TRUE(warnings.empty());
}

}  // namespace
}  // namespace volstyle
