// cameraFromExr: the camera from an EXR header, and what a header must hold.
#include "core/errors.hpp"
#include "io/image_io.hpp"
#include "scene/dcc_camera.hpp"

#include <OpenImageIO/imageio.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <random>

namespace volstyle {
namespace {
namespace fs = std::filesystem;

class ExrHeader : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("volstyle_test_scene_" + std::to_string(std::random_device{}()));
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  fs::path dir_;
};

ImageRGBA blank(int w, int h) {
  ImageRGBA img;
  img.width = w;
  img.height = h;
  img.rgba.assign(size_t(w) * h * 4, 0.25f);
  return img;
}

std::string errorOf(const fs::path& file) {
  try {
    cameraFromExr(file);
  } catch (const InputError& e) {
    EXPECT_EQ(e.file(), file);
    std::cout << "  " << e.what() << "\n";
    return e.what();
  }
  ADD_FAILURE() << "expected an InputError for " << file;
  return "";
}

// Writes an EXR straight through OIIO, for headers writeExr does not produce.
void writeRaw(const fs::path& file, OIIO::ImageSpec spec, const ExrCameraMatrices& m) {
  spec.attribute("worldToCamera", OIIO::TypeMatrix44, &m.worldToCamera[0][0]);
  spec.attribute("worldToNDC", OIIO::TypeMatrix44, &m.worldToNDC[0][0]);
  auto out = OIIO::ImageOutput::create(file.string());
  ASSERT_TRUE(out);
  std::vector<float> px(size_t(spec.width) * spec.height * spec.nchannels, 0.5f);
  ASSERT_TRUE(out->open(file.string(), spec));
  ASSERT_TRUE(out->write_image(OIIO::TypeDesc::FLOAT, px.data()));
  ASSERT_TRUE(out->close());
}

TEST_F(ExrHeader, VolstyleRendersCarryTheirCamera) {
  Camera c = Camera::lookAt({2.0, 1.0, -3.0}, {0, 0.2, 0}, {0, 1, 0}, 33.0, 80, 45);
  ImageMetadata md;
  addExrCameraMatrices(md, c);
  fs::path file = dir_ / "front.exr";
  writeExr(file, blank(c.width, c.height), md);
  Camera back = cameraFromExr(file);
  ASSERT_EQ(back.width, 80);
  ASSERT_EQ(back.height, 45);
  double worst = 0;
  for (int py = 0; py < c.height; ++py)
    for (int px = 0; px < c.width; ++px) {
      Ray a = c.ray(px, py), b = back.ray(px, py);
      worst = std::max({worst, glm::length(a.origin - b.origin), glm::length(a.direction - b.direction)});
    }
  std::cout << "EXR header camera: max ray difference " << worst << "\n";
  EXPECT_LT(worst, 1e-6 * glm::length(c.position()));
}

TEST_F(ExrHeader, MissingMatricesNameTheFileAndListWhatExists) {
  Camera c = Camera::lookAt({0, 0, 4}, {0, 0, 0}, {0, 1, 0}, 40.0, 16, 16);
  ImageMetadata onlyCamera;
  onlyCamera.matrices[kExrWorldToCameraAttribute] = exrCameraMatrices(c).worldToCamera;
  onlyCamera.strings["CameraFocalLength"] = "50";
  fs::path half = dir_ / "half.exr";
  writeExr(half, blank(16, 16), onlyCamera);
  std::string m = errorOf(half);
  EXPECT_NE(m.find(half.string() + ": "), std::string::npos) << m;
  EXPECT_NE(m.find("worldToNDC are missing"), std::string::npos) << m;
  EXPECT_NE(m.find("matrix attributes present: worldToCamera"), std::string::npos) << m;
  EXPECT_NE(m.find("CameraFocalLength"), std::string::npos) << m;

  fs::path none = dir_ / "none.exr";
  writeExr(none, blank(16, 16), {});
  m = errorOf(none);
  EXPECT_NE(m.find("worldToCamera and worldToNDC are missing"), std::string::npos) << m;
  EXPECT_NE(m.find("matrix attributes present: none"), std::string::npos) << m;

  EXPECT_NE(errorOf(dir_ / "absent.exr").find("file not found"), std::string::npos);
  fs::path junk = dir_ / "junk.exr";
  { std::ofstream(junk) << "not an image"; }
  EXPECT_NE(errorOf(junk).find("not a readable image"), std::string::npos);
}

TEST_F(ExrHeader, NonSquarePixelsCropsAndShiftedWindowsAreRejected) {
  Camera c = Camera::lookAt({0, 0, 4}, {0, 0, 0}, {0, 1, 0}, 40.0, 32, 24);
  ExrCameraMatrices m = exrCameraMatrices(c);

  OIIO::ImageSpec anamorphic(32, 24, 4, OIIO::TypeDesc::FLOAT);
  anamorphic.attribute("PixelAspectRatio", 2.0f);
  writeRaw(dir_ / "anamorphic.exr", anamorphic, m);
  EXPECT_NE(errorOf(dir_ / "anamorphic.exr").find("pixelAspectRatio is 2"), std::string::npos);

  OIIO::ImageSpec crop(16, 12, 4, OIIO::TypeDesc::FLOAT);
  crop.x = 4;
  crop.y = 3;
  crop.full_x = 0;
  crop.full_y = 0;
  crop.full_width = 32;
  crop.full_height = 24;
  writeRaw(dir_ / "crop.exr", crop, m);
  EXPECT_NE(errorOf(dir_ / "crop.exr").find("differs from the display window"), std::string::npos);

  OIIO::ImageSpec shifted(32, 24, 4, OIIO::TypeDesc::FLOAT);
  const float centre[2] = {0.25f, 0.0f};
  shifted.attribute("screenWindowCenter", OIIO::TypeDesc(OIIO::TypeDesc::FLOAT, OIIO::TypeDesc::VEC2), centre);
  writeRaw(dir_ / "shifted.exr", shifted, m);
  EXPECT_NE(errorOf(dir_ / "shifted.exr").find("screenWindowCenter"), std::string::npos);

  // A header whose matrices were written for another resolution.
  OIIO::ImageSpec wrongSize(32, 32, 4, OIIO::TypeDesc::FLOAT);
  writeRaw(dir_ / "wrong_size.exr", wrongSize, m);
  EXPECT_NE(errorOf(dir_ / "wrong_size.exr").find("non-square pixels"), std::string::npos);
}

}  // namespace
}  // namespace volstyle
