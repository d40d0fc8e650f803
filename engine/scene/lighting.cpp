#include "scene/lighting.hpp"

#include "core/errors.hpp"

#include <OpenImageIO/imageio.h>
#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <numbers>
#include <random>

namespace volstyle {

namespace {
constexpr double kPi = std::numbers::pi;

glm::dmat3 upBasis(UpAxis up) {
  if (up == UpAxis::Z) return glm::dmat3(1.0);
  // Y-up world -> Z-up map: map = (x, -z, y). glm is column-major: columns are
  // the images of the world axes.
  return glm::dmat3(glm::dvec3(1, 0, 0), glm::dvec3(0, 0, 1), glm::dvec3(0, -1, 0));
}

glm::dmat3 rotateZ(double degrees) {
  double a = glm::radians(degrees), c = std::cos(a), s = std::sin(a);
  return glm::dmat3(glm::dvec3(c, s, 0), glm::dvec3(-s, c, 0), glm::dvec3(0, 0, 1));
}

glm::dvec3 mapDirection(double s, double t) {
  double phi = (0.5 - s) * 2.0 * kPi;  // inverse of s = 0.5 - atan2(y, x) / 2pi
  double theta = t * kPi;
  return {std::sin(theta) * std::cos(phi), std::sin(theta) * std::sin(phi), std::cos(theta)};
}
}  // namespace

double luminance(glm::dvec3 c) { return 0.2126 * c.r + 0.7152 * c.g + 0.0722 * c.b; }

UpAxis parseUpAxis(const std::string& s) {
  if (s == "y" || s == "Y") return UpAxis::Y;
  if (s == "z" || s == "Z") return UpAxis::Z;
  throw SettingError("up_axis must be \"y\" or \"z\", got \"" + s + "\"");
}

EnvironmentMap EnvironmentMap::constant(glm::vec3 c, UpAxis up) {
  EnvironmentMap e;
  e.constant_ = c;
  e.mapFromWorld_ = upBasis(up);
  return e;
}

EnvironmentMap EnvironmentMap::fromPixels(int w, int h, std::vector<glm::vec3> rgb, float intensity, double rotation,
                                          UpAxis up) {
  if (w <= 0 || h <= 0 || rgb.size() != size_t(w) * h) throw SettingError("environment map pixel count mismatch");
  EnvironmentMap e;
  e.width_ = w;
  e.height_ = h;
  e.pixels_ = std::move(rgb);
  for (auto& p : e.pixels_) p *= intensity;
  e.mapFromWorld_ = rotateZ(-rotation) * upBasis(up);
  return e;
}

EnvironmentMap EnvironmentMap::load(const std::filesystem::path& file, float intensity, double rotation, UpAxis up) {
  std::error_code ec;
  if (!std::filesystem::exists(file, ec)) throw InputError(file, "file not found");
  auto in = OIIO::ImageInput::open(file.string());
  if (!in) throw InputError(file, "not a readable image (" + OIIO::geterror() + ")");
  const auto& spec = in->spec();
  if (spec.width < 2 || spec.height < 1 || spec.nchannels < 3)
    throw InputError(file, fmt::format("environment map must be RGB lat-long, got {}x{} with {} channels", spec.width,
                                       spec.height, spec.nchannels));
  std::vector<float> data(size_t(spec.width) * spec.height * spec.nchannels);
  if (!in->read_image(0, 0, 0, spec.nchannels, OIIO::TypeDesc::FLOAT, data.data()))
    throw InputError(file, "cannot read pixels (" + in->geterror() + ")");
  std::vector<glm::vec3> rgb(size_t(spec.width) * spec.height);
  for (size_t i = 0; i < rgb.size(); ++i) {
    glm::vec3 c(data[i * spec.nchannels], data[i * spec.nchannels + 1], data[i * spec.nchannels + 2]);
    if (!std::isfinite(c.r) || !std::isfinite(c.g) || !std::isfinite(c.b) || c.r < 0 || c.g < 0 || c.b < 0)
      throw InputError(file, fmt::format("pixel {} holds a negative or non-finite value", i));
    rgb[i] = c;
  }
  return fromPixels(spec.width, spec.height, std::move(rgb), intensity, rotation, up);
}

EnvironmentMap EnvironmentMap::fromImage(const ImageRGBA& img, float intensity, double rotation, UpAxis up,
                                         size_t* negativeTexels) {
  std::vector<glm::vec3> rgb(size_t(img.width) * img.height);
  size_t negative = 0;
  for (size_t i = 0; i < rgb.size(); ++i) {
    const glm::vec3 c(img.rgba[i * 4], img.rgba[i * 4 + 1], img.rgba[i * 4 + 2]);
    if (c.r < 0 || c.g < 0 || c.b < 0) ++negative;
    rgb[i] = glm::max(c, glm::vec3(0.0f));
  }
  if (negativeTexels) *negativeTexels = negative;
  return fromPixels(img.width, img.height, std::move(rgb), intensity, rotation, up);
}

glm::dvec3 EnvironmentMap::radianceMapFrame(glm::dvec3 d) const {
  if (isConstant()) return glm::dvec3(constant_);
  d = glm::normalize(d);
  double s = 0.5 - std::atan2(d.y, d.x) / (2.0 * kPi);
  double t = std::acos(std::clamp(d.z, -1.0, 1.0)) / kPi;
  double x = s * width_ - 0.5, y = t * height_ - 0.5;
  double fx = std::floor(x), fy = std::floor(y);
  double ax = x - fx, ay = y - fy;
  int x0 = int(fx), y0 = int(fy);
  int xa = ((x0 % width_) + width_) % width_, xb = (xa + 1) % width_;
  int ya = std::clamp(y0, 0, height_ - 1), yb = std::clamp(y0 + 1, 0, height_ - 1);
  auto px = [&](int xx, int yy) { return glm::dvec3(pixels_[size_t(yy) * width_ + xx]); };
  return glm::mix(glm::mix(px(xa, ya), px(xb, ya), ax), glm::mix(px(xa, yb), px(xb, yb), ax), ay);
}

glm::dvec3 EnvironmentMap::radiance(glm::dvec3 worldDir) const { return radianceMapFrame(mapFromWorld_ * worldDir); }

std::vector<LightDirection> sampleLightDirections(const EnvironmentMap& env, const std::vector<DirectionalLight>& lights,
                                                  int count, uint64_t seed) {
  std::vector<LightDirection> out;
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> uni(0.0, 1.0);
  const double phase = 1.0 / (4.0 * kPi);
  glm::dmat3 worldFromMap = glm::transpose(env.mapFromWorld());

  if (count > 0 && env.isConstant()) {
    // Stratified in cos(theta), jittered azimuth: pdf = 1/(4pi), so the weight is c/N.
    for (int k = 0; k < count; ++k) {
      double z = 1.0 - 2.0 * (k + uni(rng)) / count;
      double phi = 2.0 * kPi * uni(rng);
      double r = std::sqrt(std::max(0.0, 1.0 - z * z));
      glm::dvec3 d(r * std::cos(phi), r * std::sin(phi), z);
      if (glm::length(glm::dvec3(env.constantRadiance())) > 0)
        out.push_back({worldFromMap * d, glm::dvec3(env.constantRadiance()) / double(count)});
    }
  } else if (count > 0) {
    const int w = env.width(), h = env.height();
    std::vector<double> cdf(size_t(w) * h + 1, 0.0);
    double mean = 0.0;
    for (const auto& p : env.pixels()) mean += luminance(glm::dvec3(p));
    mean /= double(env.pixels().size());
    for (int y = 0; y < h; ++y) {
      double sinTheta = std::sin((y + 0.5) / h * kPi);
      for (int x = 0; x < w; ++x) {
        size_t i = size_t(y) * w + x;
        // A floor of 1% of the mean keeps the pdf positive everywhere (unbiased).
        cdf[i + 1] = cdf[i] + (luminance(glm::dvec3(env.pixels()[i])) + 0.01 * mean + 1e-12) * sinTheta;
      }
    }
    const double total = cdf.back();
    for (int k = 0; k < count; ++k) {
      double u = (k + uni(rng)) / count * total;
      size_t i = std::min<size_t>(std::upper_bound(cdf.begin(), cdf.end(), u) - cdf.begin() - 1, size_t(w) * h - 1);
      int x = int(i % w), y = int(i / w);
      double s = (x + uni(rng)) / w, t = (y + uni(rng)) / h;
      glm::dvec3 dMap = mapDirection(s, t);
      double sinTheta = std::sin(t * kPi);
      if (sinTheta < 1e-9) continue;
      double pixelProb = (cdf[i + 1] - cdf[i]) / total;
      double pdfOmega = pixelProb * w * h / (2.0 * kPi * kPi * sinTheta);
      glm::dvec3 L = env.radianceMapFrame(dMap);
      out.push_back({worldFromMap * dMap, L * (phase / (pdfOmega * count))});
    }
  }
  for (const auto& l : lights) {
    if (glm::length(l.towardLight) < 1e-12) throw SettingError("directional light has a zero direction");
    out.push_back({glm::normalize(l.towardLight), l.irradiance * phase});
  }
  return out;
}

}  // namespace volstyle
