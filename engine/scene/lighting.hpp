// Lighting from outside the volume: a lat-long environment map and optional
// directional lights, reduced to a list of light samples for the in-scatter
// field (isotropic phase function).
//
// Environment-map convention (the map's own frame, which is Blender's):
//   +Z is up, the image centre looks toward +X, and direction d maps to
//   s = 0.5 - atan2(d.y, d.x) / 2pi (left to right), t = acos(d.z) / pi (top row = +Z).
// World to map frame: first the up axis ("y": Houdini/Maya/USD default,
// "z": Blender) is rotated onto the map's +Z (for "y": map = (x, -z, y)), then
// the map is turned by `rotationDegrees` about its up axis (positive turns the
// map's content counter-clockwise seen from above). Texels are looked up
// bilinearly between texel centres, wrapping horizontally.
#pragma once

#include "io/image_io.hpp"

#include <glm/glm.hpp>

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

namespace volstyle {

enum class UpAxis { Y, Z };
UpAxis parseUpAxis(const std::string& s);  // "y" | "z"

class EnvironmentMap {
 public:
  // A constant environment (no image): radiance `c` in every direction.
  static EnvironmentMap constant(glm::vec3 c, UpAxis up = UpAxis::Y);
  // An equirectangular HDR/EXR file, read through OpenImageIO (linear values).
  static EnvironmentMap load(const std::filesystem::path& file, float intensity, double rotationDegrees, UpAxis up);
  // From a scene-linear image (e.g. ColourConfig-converted; alpha ignored).
  // Negative components (a gamut conversion can produce a little) are not
  // light: clamped to 0 and counted in *negativeTexels when given.
  static EnvironmentMap fromImage(const ImageRGBA& sceneLinear, float intensity, double rotationDegrees, UpAxis up,
                                  size_t* negativeTexels = nullptr);
  // From pixels (rgb, row-major, top row first).
  static EnvironmentMap fromPixels(int width, int height, std::vector<glm::vec3> rgb, float intensity,
                                   double rotationDegrees, UpAxis up);

  bool isConstant() const { return width_ == 0; }
  int width() const { return width_; }
  int height() const { return height_; }
  glm::vec3 constantRadiance() const { return constant_; }
  // Pixels already multiplied by the intensity.
  const std::vector<glm::vec3>& pixels() const { return pixels_; }
  // World direction -> map frame (rotation only).
  const glm::dmat3& mapFromWorld() const { return mapFromWorld_; }

  // Radiance arriving from world direction d (double precision; the device's
  // lookup does the same in float).
  glm::dvec3 radiance(glm::dvec3 worldDir) const;
  glm::dvec3 radianceMapFrame(glm::dvec3 mapDir) const;

 private:
  int width_ = 0, height_ = 0;
  std::vector<glm::vec3> pixels_;
  glm::vec3 constant_{0.0f};
  glm::dmat3 mapFromWorld_{1.0};
};

// Rec.709 luminance of scene-linear RGB (the weights every luminance here uses).
double luminance(glm::dvec3 rgb);

struct DirectionalLight {
  glm::dvec3 towardLight;  // world direction from the volume toward the light
  glm::dvec3 irradiance;   // RGB irradiance on a surface facing the light
};

// One incident direction with its Monte Carlo weight, already multiplied by the
// isotropic phase function 1/(4pi): Lscat(x) = sum weight * Tr(x, direction).
struct LightDirection {
  glm::dvec3 direction;  // world, unit, toward the light
  glm::dvec3 weight;     // RGB
};

// `count` environment directions, importance-sampled by luminance * sin(theta)
// (stratified over the CDF, jittered with `seed`), plus one per directional light.
std::vector<LightDirection> sampleLightDirections(const EnvironmentMap& env, const std::vector<DirectionalLight>& lights,
                                                  int count, uint64_t seed = 1);

}  // namespace volstyle
