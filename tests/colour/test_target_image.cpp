// Painted targets: alpha rules, weights, NaN/Inf masking, size checks.
#include "colour/colour_config.hpp"
#include "core/errors.hpp"
#include "io/target_image.hpp"
#include "temp_dir.hpp"

#include <OpenImageIO/imageio.h>
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

namespace volstyle {
namespace {
namespace fs = std::filesystem;

float srgbDecode(float v) { return v <= 0.04045f ? v / 12.92f : std::pow((v + 0.055f) / 1.055f, 2.4f); }

void writeRaw8(const fs::path& file, int w, int h, int channels, const std::vector<uint8_t>& px) {
  auto out = OIIO::ImageOutput::create(file.string());
  ASSERT_TRUE(out);
  OIIO::ImageSpec spec(w, h, channels, OIIO::TypeDesc::UINT8);
  // Our buffers are straight: without this OIIO's PNG writer takes them as
  // premultiplied and divides colour by alpha on the way out.
  spec.attribute("oiio:UnassociatedAlpha", 1);
  if (channels == 4) spec.alpha_channel = 3;
  ASSERT_TRUE(out->open(file.string(), spec) && out->write_image(OIIO::TypeDesc::UINT8, px.data()) && out->close());
}

TargetImageRequest request(const fs::path& file, int w, int h, TargetWeightSource weight = TargetWeightSource::Alpha) {
  TargetImageRequest r;
  r.file = file;
  r.cameraWidth = w;
  r.cameraHeight = h;
  r.weight = weight;
  return r;
}

// The same painting, straight sRGB PNG and premultiplied scene-linear EXR.
struct Painting {
  static constexpr int w = 16, h = 16;
  std::vector<uint8_t> png;  // RGBA8, straight
  ImageRGBA exr{w, h, {}};    // premultiplied, linear
  Painting() {
    for (int i = 0; i < w * h; ++i) {
      const uint8_t rgb[3] = {uint8_t(i % 256), uint8_t((i * 37) % 256), uint8_t(255 - i % 256)};
      const uint8_t a = uint8_t((i * 11) % 256);  // includes 0 and 255
      for (int c = 0; c < 3; ++c) png.push_back(rgb[c]);
      png.push_back(a);
      const float alpha = a / 255.0f;
      for (int c = 0; c < 3; ++c) exr.rgba.push_back(srgbDecode(rgb[c] / 255.0f) * alpha);
      exr.rgba.push_back(alpha);
    }
  }
};

TEST(TargetImage, PremultipliedExrAndStraightPngGiveTheSameColourAndWeight) {
  const auto dir = test::freshTempDir();
  ColourConfig config = ColourConfig::shipped();
  Painting p;
  writeRaw8(dir / "paint.png", p.w, p.h, 4, p.png);
  writeExr(dir / "paint.exr", p.exr, ImageMetadata{.colourSpace = "lin_rec709"});

  for (auto mode : {TargetWeightSource::Alpha, TargetWeightSource::None}) {
    TargetImage fromPng = loadTargetImage(request(dir / "paint.png", p.w, p.h, mode), config);
    TargetImage fromExr = loadTargetImage(request(dir / "paint.exr", p.w, p.h, mode), config);
    EXPECT_EQ(fromPng.sourceColourSpace, "sRGB - Texture");
    EXPECT_EQ(fromExr.sourceColourSpace, "Linear Rec.709 (sRGB)");
    EXPECT_TRUE(fromPng.warnings.empty());
    EXPECT_TRUE(fromExr.warnings.empty());
    double maxColour = 0, maxWeight = 0;
    for (int i = 0; i < p.w * p.h; ++i) {
      const float a = p.png[i * 4 + 3] / 255.0f;
      maxWeight = std::max(maxWeight, double(std::abs(fromPng.weight[i] - fromExr.weight[i])));
      EXPECT_FLOAT_EQ(fromPng.weight[i], mode == TargetWeightSource::Alpha ? a : 1.0f);
      for (int c = 0; c < 3; ++c) {
        const float straight = srgbDecode(p.png[i * 4 + c] / 255.0f);
        const float expected = mode == TargetWeightSource::Alpha ? (a > 0 ? straight : 0.0f) : straight * a;
        EXPECT_NEAR(fromPng.colour.rgba[i * 4 + c], expected, 2e-6f) << i;
        maxColour = std::max(maxColour, double(std::abs(fromPng.colour.rgba[i * 4 + c] - fromExr.colour.rgba[i * 4 + c])));
      }
    }
    std::printf("weight %s: straight PNG vs premultiplied EXR target: max |colour diff| %.3g, max |weight diff| %.3g\n",
                mode == TargetWeightSource::Alpha ? "alpha" : "none", maxColour, maxWeight);
    EXPECT_LT(maxColour, 2e-6);
    // OIIO turns an 8-bit code k into k * (1/255.f), we wrote k / 255.f: one ulp apart.
    EXPECT_LE(maxWeight, 1.2e-7);
  }
}

TEST(TargetImage, NanAndInfPixelsAreMaskedWithAWarning) {
  const auto dir = test::freshTempDir();
  const float nan = std::numeric_limits<float>::quiet_NaN(), inf = std::numeric_limits<float>::infinity();
  ImageRGBA img{4, 2, std::vector<float>(32, 0.5f)};
  img.rgba[0 * 4 + 0] = nan;
  img.rgba[1 * 4 + 1] = inf;
  img.rgba[2 * 4 + 2] = -inf;
  img.rgba[5 * 4 + 3] = nan;  // in alpha
  img.rgba[7 * 4 + 0] = 1e10f, img.rgba[7 * 4 + 3] = 1e-40f;  // rgb/alpha overflows to Inf
  writeExr(dir / "front.exr", img, ImageMetadata{.colourSpace = "scene_linear"});
  const fs::path shown = dir / "front.exr";
  TargetImage t = loadTargetImage(request(shown, 4, 2), ColourConfig::shipped());
  EXPECT_EQ(t.maskedPixels, 5u);
  for (int i : {0, 1, 2, 5, 7}) EXPECT_EQ(t.weight[i], 0.0f) << i;
  for (int i : {3, 4, 6}) EXPECT_EQ(t.weight[i], 0.5f) << i;
  for (float v : t.colour.rgba) EXPECT_TRUE(std::isfinite(v));
  for (float v : t.weight) EXPECT_TRUE(std::isfinite(v));
  ASSERT_EQ(t.warnings.size(), 1u);
  EXPECT_EQ(t.warnings[0], "target " + shown.string() + ": 5 pixels are NaN/Inf; masked (weight 0)");
}

TEST(TargetImage, MaskIsDataItsNanIsMaskedAndItsSizeChecked) {
  const auto dir = test::freshTempDir();
  writeRaw8(dir / "paint.png", 3, 1, 3, {255, 255, 255, 128, 128, 128, 0, 0, 0});
  // An EXR mask with NaN, and an 8-bit PNG mask that must not be sRGB-decoded.
  writeExr(dir / "mask.exr", ImageRGBA{3, 1, {0.25f, 9, 9, 1, std::nanf(""), 0, 0, 1, -2.0f, 0, 0, 1}},
           ImageMetadata{.colourSpace = "Raw"});
  writeRaw8(dir / "mask.png", 3, 1, 1, {128, 255, 0});
  ColourConfig config = ColourConfig::shipped();

  auto r = request(dir / "paint.png", 3, 1, TargetWeightSource::Mask);
  r.maskFile = dir / "mask.png";
  TargetImage png = loadTargetImage(r, config);
  EXPECT_EQ(png.weight, (std::vector<float>{128.0f / 255.0f, 1.0f, 0.0f}));
  EXPECT_NEAR(png.colour.rgba[4], srgbDecode(128.0f / 255.0f), 1e-6f);

  r.maskFile = dir / "mask.exr";
  TargetImage exr = loadTargetImage(r, config);
  EXPECT_EQ(exr.weight, (std::vector<float>{0.25f, 0.0f, 0.0f}));
  EXPECT_EQ(exr.maskedPixels, 1u);
  ASSERT_EQ(exr.warnings.size(), 3u);
  EXPECT_EQ(exr.warnings[0], "weight mask " + r.maskFile.string() + ": 1 pixels are NaN/Inf; masked (weight 0)");
  EXPECT_NE(exr.warnings[1].find("1 pixels are negative"), std::string::npos);

  r.cameraWidth = 4;
  EXPECT_THROW(loadTargetImage(r, config), SettingError);  // painting is 3x1
  writeRaw8(dir / "wide_mask.png", 4, 1, 1, {1, 2, 3, 4});
  writeRaw8(dir / "wide.png", 4, 1, 3, std::vector<uint8_t>(12, 9));
  r.file = dir / "wide.png";
  r.maskFile = dir / "mask.png";
  try {
    loadTargetImage(r, config);
    FAIL() << "no error";
  } catch (const SettingError& e) {
    EXPECT_EQ(std::string(e.what()), "weight mask " + r.maskFile.string() +
                                         " is 3x1 pixels, but its camera renders 4x1: the painting must have the "
                                         "camera's resolution");
  }
}

TEST(TargetImage, ResolutionMismatchNamesTheFileAndBothSizes) {
  const auto dir = test::freshTempDir();
  writeRaw8(dir / "front.png", 4, 3, 3, std::vector<uint8_t>(36, 7));
  try {
    loadTargetImage(request(dir / "front.png", 512, 256), ColourConfig::shipped());
    FAIL() << "no error";
  } catch (const SettingError& e) {
    EXPECT_EQ(std::string(e.what()), "target " + (dir / "front.png").string() +
                                         " is 4x3 pixels, but its camera renders 512x256: the painting must have the "
                                         "camera's resolution");
  }
}

TEST(TargetImage, DeclaredColourSpaceWinsAndUnknownOnesAreListed) {
  const auto dir = test::freshTempDir();
  ColourConfig config = ColourConfig::shipped();
  writeExr(dir / "cg.exr", ImageRGBA{1, 1, {1, 0, 0, 1}}, ImageMetadata{.colourSpace = "ACEScg"});
  // The file's own tag.
  TargetImage t = loadTargetImage(request(dir / "cg.exr", 1, 1), config);
  EXPECT_EQ(t.sourceColourSpace, "ACEScg");
  EXPECT_NEAR(t.colour.rgba[0], 1.70505f, 1e-4f);
  // A declaration overrides the file.
  auto r = request(dir / "cg.exr", 1, 1);
  r.colourSpace = "lin_rec709";
  EXPECT_EQ(loadTargetImage(r, config).colour.rgba[0], 1.0f);
  r.colourSpace = "Rec.2020 Gamma 9";
  try {
    loadTargetImage(r, config);
    FAIL() << "no error";
  } catch (const SettingError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find((dir / "cg.exr").string()), std::string::npos) << m;
    EXPECT_NE(m.find("\"sRGB - Texture\""), std::string::npos) << m;
  }
  // A tag the config does not know: warning, default by sample type.
  writeExr(dir / "odd.exr", ImageRGBA{1, 1, {0.5f, 0, 0, 1}}, ImageMetadata{.colourSpace = "Facility Log v3"});
  TargetImage odd = loadTargetImage(request(dir / "odd.exr", 1, 1), config);
  EXPECT_EQ(odd.sourceColourSpace, "Linear Rec.709 (sRGB)");
  ASSERT_EQ(odd.warnings.size(), 1u);
  EXPECT_NE(odd.warnings[0].find("\"Facility Log v3\""), std::string::npos) << odd.warnings[0];
}

}  // namespace
}  // namespace volstyle
