#include "scene/dcc_camera.hpp"

#include "core/errors.hpp"

#include <OpenImageIO/imageio.h>
#include <fmt/format.h>
#include <glm/gtc/matrix_inverse.hpp>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstring>
#include <vector>

namespace volstyle {
namespace fs = std::filesystem;

namespace {

// OpenEXR camera space from volstyle camera space: same x (right) and y (up),
// z flipped (+z looks forward in OpenEXR / RenderMan, -z in volstyle). Its own inverse.
const glm::dmat4 kExrFromVolstyleCamera(glm::dvec4(1, 0, 0, 0), glm::dvec4(0, 1, 0, 0), glm::dvec4(0, 0, -1, 0),
                                        glm::dvec4(0, 0, 0, 1));

// Tolerances for float matrices read from a file: entries carry ~6e-8 relative
// rounding, so 1e-4 relative is far above noise and far below any real mistake.
constexpr double kRelTol = 1e-4;
constexpr double kPixelAspectTol = 1e-3;  // 0.1 %, the same rule as Camera::fromFilmback

bool allFinite(const glm::dmat4& m) {
  for (int c = 0; c < 4; ++c)
    for (int r = 0; r < 4; ++r)
      if (!std::isfinite(m[c][r])) return false;
  return true;
}

// Row r of a column-major glm matrix (the transform's row in column-vector notation).
glm::dvec4 row(const glm::dmat4& m, int r) { return {m[0][r], m[1][r], m[2][r], m[3][r]}; }

std::string fileRow(const glm::dvec4& v) { return fmt::format("({:.6g}, {:.6g}, {:.6g}, {:.6g})", v.x, v.y, v.z, v.w); }

const char* axisName(int i) { return i == 0 ? "x (right)" : i == 1 ? "y (up)" : "z (forward)"; }

}  // namespace

ExrCameraMatrices exrCameraMatrices(const Camera& camera) {
  glm::dmat4 cameraFromWorld = kExrFromVolstyleCamera * glm::affineInverse(camera.worldFromCamera);
  double tx = camera.tanHalfFovX(), ty = camera.tanHalfFovY();
  // NDC from OpenEXR camera space (rows in column-vector notation; glm is m[column][row]):
  //   X = 0.5/tx x + 0.5 z,  Y = -0.5/ty y + 0.5 z,  Z = 1,  W = z
  // so X/W = 0.5 + 0.5 (x/z)/tx: the image edges x/z = +-tx land on NDC 0 and 1 and
  // NDC y grows downward, as ImfStandardAttributes.h defines.
  glm::dmat4 ndcFromCamera(0.0);
  ndcFromCamera[0][0] = 0.5 / tx;
  ndcFromCamera[2][0] = 0.5;
  ndcFromCamera[1][1] = -0.5 / ty;
  ndcFromCamera[2][1] = 0.5;
  ndcFromCamera[3][2] = 1.0;
  ndcFromCamera[2][3] = 1.0;
  return {glm::mat4(cameraFromWorld), glm::mat4(ndcFromCamera * cameraFromWorld)};
}

void addExrCameraMatrices(ImageMetadata& metadata, const Camera& camera) {
  ExrCameraMatrices m = exrCameraMatrices(camera);
  metadata.matrices[kExrWorldToCameraAttribute] = m.worldToCamera;
  metadata.matrices[kExrWorldToNdcAttribute] = m.worldToNDC;
}

Camera cameraFromExrMatrices(const glm::mat4& worldToCameraF, const glm::mat4& worldToNdcF, int width, int height,
                             const fs::path& source) {
  auto fail = [&](const std::string& what) { throw InputError(source, what); };
  if (width <= 0 || height <= 0) fail(fmt::format("image size {}x{} is not a camera resolution", width, height));
  const glm::dmat4 w2c(worldToCameraF), w2n(worldToNdcF);
  if (!allFinite(w2c)) fail("worldToCamera has non-finite entries");
  if (!allFinite(w2n)) fail("worldToNDC has non-finite entries");

  // --- worldToCamera: affine, orthogonal axes, left-handed (OpenEXR camera space).
  glm::dvec4 last = row(w2c, 3);  // the file's last column in its row-vector layout
  double linearScale = 0.0;
  for (int c = 0; c < 3; ++c)
    for (int r = 0; r < 3; ++r) linearScale = std::max(linearScale, std::abs(w2c[c][r]));
  if (linearScale == 0.0) fail("worldToCamera is degenerate (its rotation part is zero)");
  if (std::abs(last.x) > kRelTol * linearScale || std::abs(last.y) > kRelTol * linearScale ||
      std::abs(last.z) > kRelTol * linearScale || std::abs(last.w - 1.0) > kRelTol)
    fail(fmt::format("worldToCamera is not an affine transform: its last column (row-vector layout) is {}, expected "
                     "(0, 0, 0, 1) (is a projection stored under this name?)",
                     fileRow(last)));
  glm::dvec3 axis[3];  // camera axes in world coordinates (rows of the linear part), possibly scaled
  for (int i = 0; i < 3; ++i) {
    axis[i] = glm::dvec3(row(w2c, i));
    if (glm::length(axis[i]) < 1e-9 * linearScale)
      fail(fmt::format("worldToCamera is degenerate: its camera {} axis has zero length", axisName(i)));
    axis[i] = glm::normalize(axis[i]);
  }
  for (int i = 0; i < 3; ++i)
    for (int j = i + 1; j < 3; ++j) {
      double d = glm::dot(axis[i], axis[j]);
      if (std::abs(d) > kRelTol)
        fail(fmt::format("worldToCamera is skewed: its camera {} and {} axes are {:.4f} degrees apart, not 90",
                         axisName(i), axisName(j), glm::degrees(std::acos(std::clamp(d, -1.0, 1.0)))));
    }
  if (glm::dot(glm::cross(axis[0], axis[1]), axis[2]) > 0.0)
    fail("worldToCamera is right-handed: the OpenEXR camera space is left-handed with +z the viewing direction "
         "(ImfStandardAttributes.h); this matrix probably maps to a -z-forward camera space (the Maya/Houdini/USD "
         "object convention) or mirrors the world, and volstyle does not guess which axis to flip");
  glm::dvec3 translation(w2c[3]);
  glm::dvec3 centre = -glm::inverse(glm::dmat3(w2c)) * translation;
  // volstyle camera: right = x, up = y, back = -forward = cross(right, up) (right-handed).
  glm::dvec3 right = axis[0], up = glm::normalize(axis[1] - axis[0] * glm::dot(axis[0], axis[1]));
  glm::dvec3 back = glm::cross(right, up);
  glm::dmat4 worldFromCamera(glm::dvec4(right, 0), glm::dvec4(up, 0), glm::dvec4(back, 0), glm::dvec4(centre, 1));

  // --- worldToNDC relative to that rigid camera: the projection alone.
  glm::dmat4 ndcFromCamera = w2n * worldFromCamera * kExrFromVolstyleCamera;
  glm::dvec4 w = row(ndcFromCamera, 3);
  double wScale = std::max({std::abs(w.x), std::abs(w.y), std::abs(w.z)});
  if (wScale == 0.0 || std::abs(w.z) < 1e-9 * wScale)
    fail(fmt::format("worldToNDC is degenerate: its homogeneous w does not grow with depth along worldToCamera's "
                     "viewing axis (w row in camera space {}); not a perspective projection of this camera",
                     fileRow(w)));
  ndcFromCamera /= w.z;  // now W = z + ..., X/W and Y/W unchanged
  glm::dvec4 rx = row(ndcFromCamera, 0), ry = row(ndcFromCamera, 1);
  w = row(ndcFromCamera, 3);
  if (std::hypot(w.x, w.y) > kRelTol)
    fail(fmt::format("worldToNDC and worldToCamera disagree: the NDC depth axis is tilted {:.4f} degrees from "
                     "worldToCamera's viewing axis",
                     glm::degrees(std::atan(std::hypot(w.x, w.y)))));
  if (rx.x <= 0.0 || ry.y == 0.0)
    fail(fmt::format("worldToNDC is degenerate or mirrored: NDC x must grow with camera x (right); camera-space "
                     "rows x {} y {}",
                     fileRow(rx), fileRow(ry)));
  if (std::abs(rx.y) > kRelTol * rx.x || std::abs(ry.x) > kRelTol * std::abs(ry.y))
    fail(fmt::format("worldToNDC is skewed: NDC x depends on camera y ({:.3g}) or NDC y on camera x ({:.3g}) "
                     "(relative to the diagonal); volstyle renders rectangular pixels only",
                     rx.y / rx.x, ry.x / ry.y));
  // The centre of projection the NDC matrix implies, in camera space: where X = Y = W = 0.
  glm::dmat3 lin(glm::dvec3(rx.x, ry.x, w.x), glm::dvec3(rx.y, ry.y, w.y), glm::dvec3(rx.z, ry.z, w.z));
  glm::dvec3 projectionCentre = -glm::inverse(lin) * glm::dvec3(rx.w, ry.w, w.w);
  double lengthScale = std::max(1.0, glm::length(centre));
  if (glm::length(projectionCentre) > 1e-5 * lengthScale)
    fail(fmt::format("worldToNDC and worldToCamera disagree: the NDC projection's centre lies {:.6g} units from "
                     "worldToCamera's camera position",
                     glm::length(projectionCentre)));
  // Window range: OpenEXR NDC puts the viewing axis at (0.5, 0.5) with the window
  // spanning [0, 1]; the [-1, 1] screen window (OIIO < 2.2 wrote its "worldtoscreen"
  // under this name, OIIO PR #2609) puts it at (0, 0). Anything else is a shifted window.
  double ox = rx.z, oy = ry.z, halfRange = 0.0;
  if (std::abs(ox - 0.5) < kRelTol && std::abs(oy - 0.5) < kRelTol)
    halfRange = 0.5;
  else if (std::abs(ox) < kRelTol && std::abs(oy) < kRelTol)
    halfRange = 1.0;
  else
    fail(fmt::format("worldToNDC's window is off-centre: the viewing axis lands at NDC ({:.6g}, {:.6g}), expected "
                     "(0.5, 0.5) (or (0, 0) for a [-1, 1] screen window); lens shift / film offset is not supported",
                     ox, oy));
  double tanHalfX = halfRange / rx.x, tanHalfY = halfRange / std::abs(ry.y);
  double pixelAspect = (tanHalfX / width) / (tanHalfY / height);
  if (std::abs(pixelAspect - 1.0) > kPixelAspectTol)
    fail(fmt::format("worldToNDC has non-square pixels: the window is {:.6g} x {:.6g} (tan of the half angles) for a "
                     "{}x{} image, pixel aspect {:.5f}; volstyle renders square pixels",
                     tanHalfX, tanHalfY, width, height, pixelAspect));
  // NDC y up (Houdini's own NDC, pbrt-v4) instead of the standard's y down does not
  // change the rays: the rows are stored top first either way and worldToCamera says
  // where up is. Only |ry.y| is used.
  try {
    return Camera::fromMatrix(worldFromCamera, glm::degrees(2.0 * std::atan(tanHalfY)), width, height);
  } catch (const SettingError& e) {
    fail(std::string("the camera these matrices describe is unusable: ") + e.what());
  }
  return {};  // not reached
}

namespace {

// A 4x4 matrix attribute (float or double), nullopt when absent or of another type.
std::optional<glm::mat4> matrixAttribute(const OIIO::ImageSpec& spec, const char* name) {
  const OIIO::ParamValue* p = spec.find_attribute(name);  // case-insensitive: OIIO has spelt these "worldtocamera"
  if (!p) return std::nullopt;
  const OIIO::TypeDesc t = p->type();
  size_t values = size_t(t.numelements()) * t.aggregate * p->nvalues();
  if (values != 16) return std::nullopt;
  glm::mat4 m;
  if (t.basetype == OIIO::TypeDesc::FLOAT) {
    std::memcpy(&m[0][0], p->data(), sizeof(float) * 16);
  } else if (t.basetype == OIIO::TypeDesc::DOUBLE) {
    const double* d = static_cast<const double*>(p->data());
    for (int i = 0; i < 16; ++i) (&m[0][0])[i] = float(d[i]);
  } else {
    return std::nullopt;
  }
  return m;
}

std::string lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return char(std::tolower(c)); });
  return s;
}

// What the header does hold, for the "missing" message: a Redshift, V-Ray or Nuke
// render carries its camera under other names.
std::string headerCameraSummary(const OIIO::ImageSpec& spec) {
  std::vector<std::string> matrices, cameraLike;
  for (const auto& p : spec.extra_attribs) {
    const OIIO::TypeDesc t = p.type();
    std::string name = p.name().string();
    if (size_t(t.numelements()) * t.aggregate == 16 &&
        (t.basetype == OIIO::TypeDesc::FLOAT || t.basetype == OIIO::TypeDesc::DOUBLE))
      matrices.push_back(name);
    else if (lower(name).find("camera") != std::string::npos)
      cameraLike.push_back(name);
  }
  auto list = [](const std::vector<std::string>& v) {
    if (v.empty()) return std::string("none");
    std::string s;
    for (size_t i = 0; i < v.size() && i < 20; ++i) s += (i ? ", " : "") + v[i];
    if (v.size() > 20) s += fmt::format(", ... ({} more)", v.size() - 20);
    return s;
  };
  return fmt::format("matrix attributes present: {}; other camera-related attributes: {}", list(matrices),
                     list(cameraLike));
}

}  // namespace

Camera cameraFromExr(const fs::path& file) {
  std::error_code ec;
  if (!fs::exists(file, ec)) throw InputError(file, "file not found");
  auto in = OIIO::ImageInput::open(file.string());  // opens and parses the header; no pixels are read
  if (!in) throw InputError(file, "not a readable image (" + OIIO::geterror() + ")");
  const OIIO::ImageSpec spec = in->spec();
  in->close();

  auto w2c = matrixAttribute(spec, kExrWorldToCameraAttribute);
  auto w2n = matrixAttribute(spec, kExrWorldToNdcAttribute);
  if (!w2c || !w2n) {
    std::string missing = !w2c && !w2n ? "worldToCamera and worldToNDC" : !w2c ? "worldToCamera" : "worldToNDC";
    throw InputError(file, fmt::format("no camera in the header: the standard 4x4 matrix attribute(s) {} are missing "
                                       "({}); render with the camera matrices written (e.g. Arnold's EXR driver) or "
                                       "give the camera in the job spec",
                                       missing, headerCameraSummary(spec)));
  }
  if (spec.x != spec.full_x || spec.y != spec.full_y || spec.width != spec.full_width ||
      spec.height != spec.full_height)
    throw InputError(file, fmt::format("the data window ({},{}) {}x{} differs from the display window ({},{}) {}x{} "
                                       "(crop or overscan): the camera matrices describe the display window, and "
                                       "volstyle needs the two to be the same",
                                       spec.x, spec.y, spec.width, spec.height, spec.full_x, spec.full_y,
                                       spec.full_width, spec.full_height));
  float pixelAspect = spec.get_float_attribute("PixelAspectRatio", 1.0f);
  if (std::abs(pixelAspect - 1.0f) > float(kPixelAspectTol))
    throw InputError(file, fmt::format("pixelAspectRatio is {}: volstyle renders square pixels", pixelAspect));
  if (const OIIO::ParamValue* p = spec.find_attribute("screenWindowCenter");
      p && p->type().basetype == OIIO::TypeDesc::FLOAT && size_t(p->type().numelements()) * p->type().aggregate == 2) {
    const float* c = static_cast<const float*>(p->data());
    if (std::abs(c[0]) > 1e-6f || std::abs(c[1]) > 1e-6f)
      throw InputError(file, fmt::format("screenWindowCenter is ({}, {}): an off-centre screen window is not supported",
                                         c[0], c[1]));
  }
  return cameraFromExrMatrices(*w2c, *w2n, spec.full_width, spec.full_height, file);
}

}  // namespace volstyle
