// Pinhole cameras. Camera space: looks down -Z, +Y up, +X right (the USD /
// Houdini / Blender / OpenGL convention). One ray per pixel, through the pixel
// CENTRE: pixel (px, py), row 0 at the top, maps to
//   ndc = ((px + 0.5) / width * 2 - 1, 1 - (py + 0.5) / height * 2)
//   dirCamera = (ndc.x * tan(fovY/2) * width/height, ndc.y * tan(fovY/2), -1).
#pragma once

#include <glm/glm.hpp>

#include <optional>
#include <string>
#include <vector>

namespace volstyle {

struct Ray {
  glm::dvec3 origin;
  glm::dvec3 direction;  // unit length, world space
};

struct Camera {
  glm::dmat4 worldFromCamera{1.0};  // rigid: rotation + translation only
  double fovYDegrees = 40.0;
  int width = 64;
  int height = 64;

  // Throws SettingError when eye == target, up is parallel to the view
  // direction, or fov/resolution are out of range.
  static Camera lookAt(glm::dvec3 eye, glm::dvec3 target, glm::dvec3 up, double fovYDegrees, int width, int height);
  // From a camera-to-world matrix; its rotation part is re-orthonormalised (a scale
  // in a DCC matrix would otherwise change ray lengths), translation kept.
  static Camera fromMatrix(const glm::dmat4& worldFromCamera, double fovYDegrees, int width, int height);
  // From a focal length and a film back (USD / Houdini / Maya style). focalLength and
  // the apertures share one length unit, which cancels (mm in Houdini, Maya's focal
  // length and Blender; tenths of a scene unit in USD; convert Maya's film aperture
  // from inches first). The horizontal aperture spans the image width (Houdini
  // "Aperture", USD horizontalAperture, Blender sensor fit "Horizontal"), so
  //   tan(fovX/2) = horizontalAperture / (2 focalLength),  fovY from width/height.
  // A vertical aperture, when given, must agree with width/height within 0.1 %:
  // anything else means non-square pixels or a film-fit rule volstyle does not
  // guess (SettingError saying which). See scene/CAMERAS.md.
  static Camera fromFilmback(const glm::dmat4& worldFromCamera, double focalLength, double horizontalAperture,
                             std::optional<double> verticalAperture, int width, int height);

  glm::dvec3 position() const { return glm::dvec3(worldFromCamera[3]); }
  // tan of half the field of view: the image half-height (half-width) on the plane
  // one unit in front of the camera.
  double tanHalfFovY() const;
  double tanHalfFovX() const { return tanHalfFovY() * double(width) / double(height); }
  glm::dvec3 directionCamera(int px, int py) const;  // unnormalised, z = -1
  Ray ray(int px, int py) const;
  size_t pixelCount() const { return size_t(width) * height; }
};

// Cameras on a ring around `centre` looking at it (novel views, turntables).
std::vector<Camera> ringCameras(glm::dvec3 centre, double distance, double elevationDegrees, int count, glm::dvec3 up,
                                double fovYDegrees, int width, int height, double startAzimuthDegrees = 0.0);

}  // namespace volstyle
