#include "scene/camera.hpp"

#include "core/errors.hpp"

#include <fmt/format.h>

#include <cmath>
#include <vector>

namespace volstyle {

namespace {
void checkIntrinsics(double fov, int w, int h) {
  if (!(fov > 0.0 && fov < 179.0)) throw SettingError(fmt::format("camera fov_y_deg must be in (0, 179), got {}", fov));
  if (w <= 0 || h <= 0 || w > 16384 || h > 16384)
    throw SettingError(fmt::format("camera resolution must be in 1..16384, got {}x{}", w, h));
}
}  // namespace

Camera Camera::lookAt(glm::dvec3 eye, glm::dvec3 target, glm::dvec3 up, double fov, int w, int h) {
  checkIntrinsics(fov, w, h);
  glm::dvec3 back = eye - target;
  if (glm::length(back) < 1e-12) throw SettingError("camera position equals look_at");
  back = glm::normalize(back);
  glm::dvec3 right = glm::cross(up, back);
  if (glm::length(right) < 1e-9) throw SettingError("camera up is parallel to the viewing direction");
  right = glm::normalize(right);
  glm::dvec3 trueUp = glm::cross(back, right);
  Camera c;
  c.worldFromCamera = glm::dmat4(glm::dvec4(right, 0), glm::dvec4(trueUp, 0), glm::dvec4(back, 0), glm::dvec4(eye, 1));
  c.fovYDegrees = fov;
  c.width = w;
  c.height = h;
  return c;
}

Camera Camera::fromMatrix(const glm::dmat4& m, double fov, int w, int h) {
  checkIntrinsics(fov, w, h);
  glm::dvec3 x(m[0]), y(m[1]);
  if (glm::length(x) < 1e-12 || glm::length(y) < 1e-12) throw SettingError("camera_to_world has a degenerate rotation");
  x = glm::normalize(x);
  y = glm::normalize(y - x * glm::dot(x, y));
  glm::dvec3 z = glm::cross(x, y);
  if (glm::dot(z, glm::dvec3(m[2])) < 0)
    throw SettingError("camera_to_world is left-handed (mirrored); volstyle expects a right-handed camera");
  Camera c;
  c.worldFromCamera = glm::dmat4(glm::dvec4(x, 0), glm::dvec4(y, 0), glm::dvec4(z, 0), m[3]);
  c.fovYDegrees = fov;
  c.width = w;
  c.height = h;
  return c;
}

Camera Camera::fromFilmback(const glm::dmat4& worldFromCamera, double focalLength, double horizontalAperture,
                            std::optional<double> verticalAperture, int w, int h) {
  auto positive = [](double v) { return std::isfinite(v) && v > 0.0; };
  if (!positive(focalLength)) throw SettingError(fmt::format("camera focal_length must be > 0, got {}", focalLength));
  if (!positive(horizontalAperture))
    throw SettingError(fmt::format("camera horizontal_aperture must be > 0, got {}", horizontalAperture));
  if (verticalAperture && !positive(*verticalAperture))
    throw SettingError(fmt::format("camera vertical_aperture must be > 0, got {}", *verticalAperture));
  if (w <= 0 || h <= 0) throw SettingError(fmt::format("camera resolution must be in 1..16384, got {}x{}", w, h));
  double imageAspect = double(w) / double(h);
  if (verticalAperture) {
    // Square pixels: the film back's aspect must be the image's. A DCC resolves a
    // mismatch by a film-fit rule (USD aspectRatioConformPolicy, Maya filmFit,
    // Blender sensor_fit) or by non-square pixels; volstyle renders neither.
    double filmAspect = horizontalAperture / *verticalAperture;
    if (std::abs(filmAspect / imageAspect - 1.0) > 1e-3)
      throw SettingError(fmt::format(
          "camera film back {} x {} has aspect {:.5f} but the resolution {}x{} has aspect {:.5f} (differ by {:.2f} %, "
          "more than 0.1 %): volstyle renders square pixels and does not guess a film fit; give a resolution with the "
          "film back's aspect, or omit vertical_aperture (the horizontal aperture then spans the image width)",
          horizontalAperture, *verticalAperture, filmAspect, w, h, imageAspect,
          100.0 * std::abs(filmAspect / imageAspect - 1.0)));
  }
  double tanHalfX = horizontalAperture / (2.0 * focalLength);
  double fovY = glm::degrees(2.0 * std::atan(tanHalfX / imageAspect));
  return fromMatrix(worldFromCamera, fovY, w, h);
}

double Camera::tanHalfFovY() const { return std::tan(glm::radians(fovYDegrees) * 0.5); }

glm::dvec3 Camera::directionCamera(int px, int py) const {
  double t = tanHalfFovY();
  double aspect = double(width) / double(height);
  double nx = (px + 0.5) / width * 2.0 - 1.0;
  double ny = 1.0 - (py + 0.5) / height * 2.0;
  return {nx * t * aspect, ny * t, -1.0};
}

Ray Camera::ray(int px, int py) const {
  glm::dvec3 d = glm::dmat3(worldFromCamera) * directionCamera(px, py);
  return {position(), glm::normalize(d)};
}

std::vector<Camera> ringCameras(glm::dvec3 centre, double distance, double elevation, int count, glm::dvec3 up, double fov,
                                int w, int h, double start) {
  std::vector<Camera> cams;
  up = glm::normalize(up);
  // A horizontal frame around `up`.
  glm::dvec3 a = std::abs(up.x) < 0.9 ? glm::dvec3(1, 0, 0) : glm::dvec3(0, 1, 0);
  glm::dvec3 e1 = glm::normalize(glm::cross(up, a));
  glm::dvec3 e2 = glm::cross(up, e1);
  double el = glm::radians(elevation);
  for (int i = 0; i < count; ++i) {
    double az = glm::radians(start + 360.0 * i / count);
    glm::dvec3 dir = std::cos(el) * (std::cos(az) * e1 + std::sin(az) * e2) + std::sin(el) * up;
    cams.push_back(Camera::lookAt(centre + distance * dir, centre, up, fov, w, h));
  }
  return cams;
}

}  // namespace volstyle
