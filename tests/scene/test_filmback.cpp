// Focal length + film back -> field of view (Camera::fromFilmback).
#include "core/errors.hpp"
#include "scene/camera.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>

namespace volstyle {
namespace {

const glm::dmat4 kIdentity(1.0);

TEST(Filmback, FullFrame50mmSpansTheImageWidth) {
  // 50 mm lens on a 36 mm wide film back: fovX = 2 atan(18 / 50) = 39.5978 degrees.
  Camera c = Camera::fromFilmback(kIdentity, 50.0, 36.0, std::nullopt, 1920, 1080);
  double fovX = glm::degrees(2.0 * std::atan(c.tanHalfFovX()));
  std::cout << "50 mm / 36 mm at 1920x1080: fovX " << fovX << " deg, fovY " << c.fovYDegrees << " deg\n";
  EXPECT_NEAR(c.tanHalfFovX(), 18.0 / 50.0, 1e-12);
  EXPECT_NEAR(fovX, glm::degrees(2.0 * std::atan(18.0 / 50.0)), 1e-10);
  EXPECT_NEAR(c.fovYDegrees, glm::degrees(2.0 * std::atan(18.0 / 50.0 * 1080.0 / 1920.0)), 1e-10);
  // The outer edge of the last pixel column lies on the film back's edge: the centre
  // of that column is half a pixel inside it.
  glm::dvec3 d = c.directionCamera(1919, 540);
  EXPECT_NEAR(d.x / -d.z, 0.36 * (1.0 - 1.0 / 1920.0), 1e-12);
}

TEST(Filmback, MatchingVerticalApertureIsAccepted) {
  Camera c = Camera::fromFilmback(kIdentity, 35.0, 36.0, 24.0, 1500, 1000);
  EXPECT_NEAR(c.tanHalfFovY(), 12.0 / 35.0, 1e-12);
  // 0.067 % off: inside the 0.1 % rule.
  EXPECT_NO_THROW(Camera::fromFilmback(kIdentity, 35.0, 36.0, 24.0, 1501, 1000));
}

TEST(Filmback, UsdTenthsOfASceneUnitCancel) {
  // USD measures focalLength and apertures in tenths of a scene unit. On a metre stage
  // (metersPerUnit = 1) a 50 mm lens is 0.5 and a 36 mm back 0.36: the same camera.
  Camera mm = Camera::fromFilmback(kIdentity, 50.0, 36.0, std::nullopt, 640, 480);
  Camera usd = Camera::fromFilmback(kIdentity, 0.5, 0.36, std::nullopt, 640, 480);
  EXPECT_NEAR(usd.fovYDegrees, mm.fovYDegrees, 1e-12);
  // The UsdGeomCamera fallbacks: focalLength 50, horizontalAperture 20.955,
  // verticalAperture 15.2908 (aspect 1.37043), at 1370x1000 (aspect 1.37, 0.03 % off).
  Camera fallback = Camera::fromFilmback(kIdentity, 50.0, 20.955, 15.2908, 1370, 1000);
  EXPECT_NEAR(fallback.tanHalfFovX(), 20.955 / 100.0, 1e-12);
}

TEST(Filmback, AspectMismatchIsASettingError) {
  // A 36 x 24 back (3:2) rendered at 1920x1080 (16:9): non-square pixels or a film fit.
  try {
    Camera::fromFilmback(kIdentity, 50.0, 36.0, 24.0, 1920, 1080);
    FAIL() << "expected SettingError";
  } catch (const SettingError& e) {
    std::string m = e.what();
    std::cout << "mismatch: " << m << "\n";
    EXPECT_NE(m.find("aspect 1.50000"), std::string::npos) << m;
    EXPECT_NE(m.find("1920x1080"), std::string::npos) << m;
    EXPECT_NE(m.find("0.1 %"), std::string::npos) << m;
  }
  EXPECT_THROW(Camera::fromFilmback(kIdentity, 35.0, 36.0, 24.0, 1503, 1000), SettingError);  // 0.2 % off
  EXPECT_THROW(Camera::fromFilmback(kIdentity, 50.0, 20.955, 15.2908, 1920, 1080), SettingError);
}

TEST(Filmback, NonPositiveValuesAreSettingErrors) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW(Camera::fromFilmback(kIdentity, 0.0, 36.0, std::nullopt, 64, 64), SettingError);
  EXPECT_THROW(Camera::fromFilmback(kIdentity, -50.0, 36.0, std::nullopt, 64, 64), SettingError);
  EXPECT_THROW(Camera::fromFilmback(kIdentity, nan, 36.0, std::nullopt, 64, 64), SettingError);
  EXPECT_THROW(Camera::fromFilmback(kIdentity, 50.0, 0.0, std::nullopt, 64, 64), SettingError);
  EXPECT_THROW(Camera::fromFilmback(kIdentity, 50.0, 36.0, -24.0, 64, 64), SettingError);
  EXPECT_THROW(Camera::fromFilmback(kIdentity, 50.0, 36.0, std::nullopt, 0, 64), SettingError);
  try {
    Camera::fromFilmback(kIdentity, 0.0, 36.0, std::nullopt, 64, 64);
  } catch (const SettingError& e) {
    EXPECT_NE(std::string(e.what()).find("focal_length"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace volstyle
