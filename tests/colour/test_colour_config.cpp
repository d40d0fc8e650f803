// The colour configs (shipped and $OCIO), name resolution and the ACES matrix.
#include "colour/colour_config.hpp"
#include "core/errors.hpp"
#include "temp_dir.hpp"

#include <Eigen/Dense>
#include <gtest/gtest.h>

#include <cstdlib>
#include <fstream>

namespace volstyle {
namespace {

// Restores $OCIO after a test that changes it.
class OcioEnv {
 public:
  OcioEnv() {
    if (const char* v = std::getenv("OCIO")) saved_ = v, had_ = true;
  }
  ~OcioEnv() {
    if (had_) setenv("OCIO", saved_.c_str(), 1);
    else unsetenv("OCIO");
  }

 private:
  std::string saved_;
  bool had_ = false;
};

TEST(ColourConfig, ShippedConfigValidatesAndHasTheDocumentedSpaces) {
  ColourConfig c = ColourConfig::shipped();
  EXPECT_NO_THROW(c.ocio()->validate());
  EXPECT_TRUE(c.isShipped());
  EXPECT_EQ(c.sceneLinear(), "Linear Rec.709 (sRGB)");
  EXPECT_EQ(c.srgbTexture(), "sRGB - Texture");
  EXPECT_EQ(c.data(), "Raw");
  EXPECT_TRUE(c.isData("Raw"));
  EXPECT_FALSE(c.isData("ACEScg"));
  EXPECT_EQ(c.defaultDisplay(), "sRGB");
  EXPECT_EQ(c.defaultView(), "Standard");
  EXPECT_NE(shippedOcioConfigText().find("ocio_profile_version: 2.1"), std::string_view::npos);
  // What the job spec resolves to and what existing callers write.
  EXPECT_EQ(c.resolve("scene_linear"), "Linear Rec.709 (sRGB)");
  EXPECT_EQ(c.resolve("SRGB_TEXTURE"), "sRGB - Texture");
  EXPECT_EQ(c.resolve("lin_rec709"), "Linear Rec.709 (sRGB)");
  EXPECT_EQ(c.resolve("data"), "Raw");
  EXPECT_EQ(c.resolve("lin_ap1_scene"), "ACEScg");
}

TEST(ColourConfig, EveryShippedColourSpaceHasKnownChromaticitiesUnlessData) {
  ColourConfig c = ColourConfig::shipped();
  for (const auto& name : c.colourSpaceNames()) {
    auto cs = c.ocio()->getColorSpace(name.c_str());
    if (cs->isData()) {
      EXPECT_FALSE(c.chromaticitiesFor(name)) << name;
      continue;
    }
    EXPECT_TRUE(knownChromaticities(name)) << name;
    for (size_t a = 0; a < cs->getNumAliases(); ++a) EXPECT_TRUE(knownChromaticities(cs->getAlias(a))) << cs->getAlias(a);
  }
  EXPECT_EQ(*c.chromaticitiesFor("ACEScg"), kAcesAp1);
  EXPECT_EQ(*c.chromaticitiesFor("scene_linear"), kRec709D65);
}

TEST(ColourConfig, WithoutOcioTheShippedConfigIsUsedWithANotice) {
  OcioEnv keep;
  unsetenv("OCIO");
  ColourConfig c = ColourConfig::fromEnvironment();
  EXPECT_TRUE(c.isShipped());
  EXPECT_NE(c.notice().find("volstyle-default-v1"), std::string::npos) << c.notice();
  EXPECT_NE(c.notice().find("OCIO="), std::string::npos) << c.notice();
  EXPECT_EQ(c.source(), "built-in volstyle-default-v1");
}

constexpr const char* kFacilityConfig = R"(ocio_profile_version: 2
name: facility-test
roles:
  scene_linear: lin_facility
  default: lin_facility
  data: facility_raw
  color_picking: facility_srgb
displays:
  monitor:
    - !<View> {name: Plain, colorspace: facility_srgb}
colorspaces:
  - !<ColorSpace>
    name: lin_facility
    isdata: false
  - !<ColorSpace>
    name: facility_srgb
    isdata: false
    to_reference: !<ExponentWithLinearTransform> {gamma: 2.4, offset: 0.055}
  - !<ColorSpace>
    name: facility_raw
    isdata: true
)";

TEST(ColourConfig, OcioEnvironmentVariableIsHonoured) {
  OcioEnv keep;
  const auto dir = test::freshTempDir();
  const auto file = dir / "facility.ocio";
  std::ofstream(file) << kFacilityConfig;
  setenv("OCIO", file.c_str(), 1);
  ColourConfig c = ColourConfig::fromEnvironment();
  EXPECT_FALSE(c.isShipped());
  EXPECT_TRUE(c.notice().empty());
  EXPECT_EQ(c.sceneLinear(), "lin_facility");
  EXPECT_EQ(c.srgbTexture(), "facility_srgb");  // by the color_picking role
  EXPECT_EQ(c.resolve("srgb_texture"), "facility_srgb");
  EXPECT_EQ(c.data(), "facility_raw");
  EXPECT_EQ(c.defaultDisplay(), "monitor");
  EXPECT_NE(c.source().find(file.string()), std::string::npos);
  // A facility space of unknown primaries gets no chromaticities.
  EXPECT_FALSE(c.chromaticitiesFor("lin_facility"));
}

TEST(ColourConfig, BrokenOcioConfigIsAnInputErrorNamingThePath) {
  OcioEnv keep;
  const auto dir = test::freshTempDir();
  setenv("OCIO", (dir / "missing.ocio").c_str(), 1);
  try {
    ColourConfig::fromEnvironment();
    FAIL() << "no error";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find((dir / "missing.ocio").string()), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("$OCIO"), std::string::npos) << e.what();
  }
  const auto bad = dir / "bad.ocio";
  std::ofstream(bad) << "ocio_profile_version: 2\nroles:\n  scene_linear: nowhere\ncolorspaces: []\n";
  setenv("OCIO", bad.c_str(), 1);
  try {
    ColourConfig::fromEnvironment();
    FAIL() << "no error";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find(bad.string()), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("not a valid OpenColorIO config"), std::string::npos) << e.what();
  }
}

TEST(ColourConfig, UnknownColourSpaceErrorListsTheAvailableSpaces) {
  ColourConfig c = ColourConfig::shipped();
  try {
    c.resolve("Rec.2020 Gamma 9");
    FAIL() << "no error";
  } catch (const SettingError& e) {
    const std::string m = e.what();
    for (const char* s : {"\"Rec.2020 Gamma 9\"", "\"ACEScg\"", "\"Linear Rec.709 (sRGB)\"", "\"sRGB - Texture\"",
                          "\"Raw\"", "scene_linear", "volstyle-default-v1"})
      EXPECT_NE(m.find(s), std::string::npos) << s << " missing from: " << m;
  }
}

// RGB -> XYZ of a colour space from its chromaticities.
Eigen::Matrix3d rgbToXyz(const Chromaticities& c) {
  auto xyz = [](double x, double y) { return Eigen::Vector3d(x / y, 1.0, (1.0 - x - y) / y); };
  Eigen::Matrix3d p;
  p << xyz(c[0], c[1]), xyz(c[2], c[3]), xyz(c[4], c[5]);
  const Eigen::Vector3d s = p.inverse() * xyz(c[6], c[7]);
  return p * s.asDiagonal();
}

TEST(ColourConfig, AcesCgToLinearRec709MatchesThePublishedMatrix) {
  // Reference from the primaries: AP1 -> XYZ, Bradford from the ACES white to
  // D65, XYZ -> Rec.709.
  Eigen::Matrix3d bradford;
  bradford << 0.8951, 0.2664, -0.1614, -0.7502, 1.7135, 0.0367, 0.0389, -0.0685, 1.0296;
  auto white = [](const Chromaticities& c) { return Eigen::Vector3d(c[6] / c[7], 1.0, (1.0 - c[6] - c[7]) / c[7]); };
  const Eigen::Vector3d src = bradford * white(kAcesAp1), dst = bradford * white(kRec709D65);
  const Eigen::Matrix3d cat = bradford.inverse() * dst.cwiseQuotient(src).asDiagonal() * bradford;
  const Eigen::Matrix3d reference = rgbToXyz(kRec709D65).inverse() * cat * rgbToXyz(kAcesAp1);
  // The matrix as published (e.g. the ACES / Colour-Science AP1 -> sRGB matrix).
  Eigen::Matrix3d published;
  published << 1.70505, -0.62179, -0.08326, -0.13026, 1.14080, -0.01055, -0.02400, -0.12897, 1.15297;
  EXPECT_LT((reference - published).cwiseAbs().maxCoeff(), 1e-4) << reference;

  ColourConfig c = ColourConfig::shipped();
  ImageRGBA img{3, 1, {1, 0, 0, 1, 0, 1, 0, 1, 0, 0, 1, 1}};
  c.toSceneLinear(img, "ACEScg");
  double maxDiff = 0;
  for (int col = 0; col < 3; ++col)
    for (int row = 0; row < 3; ++row) maxDiff = std::max(maxDiff, std::abs(img.rgba[col * 4 + row] - reference(row, col)));
  std::printf("ACEScg -> Linear Rec.709 (OCIO, shipped config) vs matrix from primaries: max |diff| = %.3g\n", maxDiff);
  EXPECT_LT(maxDiff, 1e-4);
}

TEST(ColourConfig, DataSpacesPassThrough) {
  ColourConfig c = ColourConfig::shipped();
  ImageRGBA img{2, 1, {0.5f, 0.25f, 2.0f, 1.0f, -1.0f, 0.0f, 0.75f, 0.5f}};
  const auto before = img.rgba;
  c.toSceneLinear(img, "Raw");
  EXPECT_EQ(img.rgba, before);
  c.convert(img, "ACEScg", "data");
  EXPECT_EQ(img.rgba, before);
}

TEST(ColourConfig, PremultipliedPixelsAreUnpremultipliedAroundANonLinearConversion) {
  ColourConfig c = ColourConfig::shipped();
  // Straight sRGB-encoded 0.5 at alpha 0.5, stored premultiplied (0.25).
  ImageRGBA premul{1, 1, {0.25f, 0.25f, 0.25f, 0.5f}};
  c.toSceneLinear(premul, "sRGB - Texture");
  const float linearHalf = std::pow((0.5f + 0.055f) / 1.055f, 2.4f);
  EXPECT_NEAR(premul.rgba[0], linearHalf * 0.5f, 1e-6);
  ImageRGBA straight{1, 1, {0.5f, 0.5f, 0.5f, 0.5f}, {}, AlphaAssociation::Straight};
  c.toSceneLinear(straight, "sRGB - Texture");
  EXPECT_NEAR(straight.rgba[0], linearHalf, 1e-6);
}

TEST(ColourConfig, DefaultSpaceBySampleTypeAndExtension) {
  ColourConfig c = ColourConfig::shipped();
  ImageFileInfo half{.format = "openexr", .isFloat = true, .bitsPerSample = 16};
  ImageFileInfo png16{.format = "png", .isFloat = false, .bitsPerSample = 16};
  EXPECT_EQ(c.defaultSpaceFor(half), "Linear Rec.709 (sRGB)");
  EXPECT_EQ(c.defaultSpaceFor(png16), "sRGB - Texture");
  EXPECT_EQ(c.defaultSpaceFor(std::filesystem::path("a/b.EXR")), "Linear Rec.709 (sRGB)");
  EXPECT_EQ(c.defaultSpaceFor(std::filesystem::path("sky.hdr")), "Linear Rec.709 (sRGB)");
  EXPECT_EQ(c.defaultSpaceFor(std::filesystem::path("paint.jpeg")), "sRGB - Texture");
  EXPECT_FALSE(c.defaultSpaceFor(std::filesystem::path("paint.psd")));
}

}  // namespace
}  // namespace volstyle
