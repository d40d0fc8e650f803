// worldToCamera / worldToNDC <-> Camera: conventions, round trips, a camera written
// the way Arnold writes it, tolerated variants and rejected matrices.
#include "core/errors.hpp"
#include "scene/dcc_camera.hpp"

#include <glm/gtc/matrix_inverse.hpp>
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>

namespace volstyle {
namespace {

struct RayDifference {
  double origin = 0.0, direction = 0.0;
};

// Largest difference between the rays of two cameras over every pixel.
RayDifference rayDifference(const Camera& a, const Camera& b) {
  EXPECT_EQ(a.width, b.width);
  EXPECT_EQ(a.height, b.height);
  RayDifference d;
  for (int py = 0; py < a.height; ++py)
    for (int px = 0; px < a.width; ++px) {
      Ray ra = a.ray(px, py), rb = b.ray(px, py);
      d.origin = std::max(d.origin, glm::length(ra.origin - rb.origin));
      d.direction = std::max(d.direction, glm::length(ra.direction - rb.direction));
    }
  return d;
}

// p * M with M read the way Imath lays it out: 16 floats, row-major, M[i][j] = f[4i + j].
glm::dvec4 rowVectorTimesImath(glm::dvec4 p, const glm::mat4& m) {
  float f[16];
  std::memcpy(f, &m[0][0], sizeof f);
  glm::dvec4 r(0.0);
  for (int j = 0; j < 4; ++j)
    for (int i = 0; i < 4; ++i) r[j] += p[i] * f[4 * i + j];
  return r;
}

glm::dvec2 ndcOf(const glm::mat4& worldToNDC, glm::dvec3 world) {
  glm::dvec4 h = rowVectorTimesImath(glm::dvec4(world, 1.0), worldToNDC);
  return {h.x / h.w, h.y / h.w};
}

std::string errorOf(const glm::mat4& w2c, const glm::mat4& w2n, int w, int h) {
  try {
    cameraFromExrMatrices(w2c, w2n, w, h, "shots/front.exr");
  } catch (const InputError& e) {
    EXPECT_EQ(e.file(), std::filesystem::path("shots/front.exr"));
    return e.what();
  }
  ADD_FAILURE() << "expected an InputError";
  return "";
}

Camera sampleCamera() { return Camera::lookAt({1.2, 0.7, 3.1}, {0.1, -0.2, 0.0}, {0, 1, 0}, 37.0, 48, 32); }

// The standard's camera space, checked on raw floats (no glm in the way):
// left-handed, +z forward, +x right, +y up; NDC (0, 0) top-left, y down.
TEST(ExrMatrices, FollowTheOpenExrConventions) {
  Camera c = Camera::lookAt({0, 0, 5}, {0, 0, 0}, {0, 1, 0}, 40.0, 64, 48);
  ExrCameraMatrices m = exrCameraMatrices(c);
  glm::dvec4 target = rowVectorTimesImath({0, 0, 0, 1}, m.worldToCamera);
  EXPECT_NEAR(target.z, 5.0, 1e-6) << "objects in front of the camera have positive z";
  glm::dvec4 rightUp = rowVectorTimesImath({1, 1, 0, 1}, m.worldToCamera);  // world +x is the camera's right here
  EXPECT_NEAR(rightUp.x, 1.0, 1e-6);
  EXPECT_NEAR(rightUp.y, 1.0, 1e-6);
  glm::dvec2 centre = ndcOf(m.worldToNDC, {0, 0, 0});
  EXPECT_NEAR(centre.x, 0.5, 1e-6);
  EXPECT_NEAR(centre.y, 0.5, 1e-6);
  glm::dvec2 ru = ndcOf(m.worldToNDC, {0.5, 0.5, 0});
  EXPECT_GT(ru.x, 0.5);
  EXPECT_LT(ru.y, 0.5) << "NDC y points down";
  // Every pixel centre: a point on its ray lands at ((px + 0.5) / W, (py + 0.5) / H).
  double worst = 0.0;
  for (int py = 0; py < c.height; ++py)
    for (int px = 0; px < c.width; ++px) {
      Ray r = c.ray(px, py);
      glm::dvec2 ndc = ndcOf(m.worldToNDC, r.origin + 3.7 * r.direction);
      worst = std::max({worst, std::abs(ndc.x - (px + 0.5) / c.width), std::abs(ndc.y - (py + 0.5) / c.height)});
    }
  std::cout << "pixel centres through worldToNDC: max NDC error " << worst << "\n";
  EXPECT_LT(worst, 1e-6);
}

TEST(ExrMatrices, LookAtCamerasRoundTripEveryPixelRay) {
  struct Case {
    glm::dvec3 eye, target, up;
    double fov;
    int w, h;
  };
  const Case cases[] = {
      {{0.4, 0.5, 3.0}, {0, 0, 0}, {0, 1, 0}, 38.0, 96, 64},      // Y up (Houdini, Maya, USD)
      {{3.0, -2.0, 1.5}, {0, 0, 0.2}, {0, 0, 1}, 55.0, 37, 91},   // Z up (Blender), portrait, odd sizes
      {{-20.0, 7.0, -12.0}, {1, 2, 3}, {0, 1, 0}, 12.0, 120, 80}, // far away, narrow
      {{0.0, 4.0, 0.0}, {0, 0, 0}, {0, 0, -1}, 100.0, 50, 50},    // looking straight down, wide
      {{1, 1, 1}, {2, 2, 2}, {0, 1, 0}, 40.0, 1, 1},              // a single pixel
  };
  for (const Case& k : cases) {
    Camera c = Camera::lookAt(k.eye, k.target, k.up, k.fov, k.w, k.h);
    ExrCameraMatrices m = exrCameraMatrices(c);
    Camera back = cameraFromExrMatrices(m.worldToCamera, m.worldToNDC, k.w, k.h, "round_trip");
    RayDifference d = rayDifference(c, back);
    std::cout << k.w << "x" << k.h << " fov " << k.fov << ": max ray origin difference " << d.origin
              << ", direction " << d.direction << ", fov " << back.fovYDegrees - k.fov << " deg\n";
    EXPECT_LT(d.origin, 1e-6 * std::max(1.0, glm::length(k.eye)));
    EXPECT_LT(d.direction, 1e-6);
  }
}

// A camera as Arnold writes it, taken from public material:
//  * the camera: Nuke's own metadata example (Nuke Python developers guide, "Metadata":
//    exr/nuke/camera/matrix, focal 50, haperture 24.576, vaperture 18.672, 2048x1556),
//    a Nuke camera world matrix (column vectors, listed row by row, -z forward);
//  * the worldToCamera layout: the inverse of the metadataToCamera Nuke gizmo
//    (MrLixm/nuke-tools-lxm, for Arnold's exr/worldToCamera), which builds the Nuke
//    camera-to-world matrix as [[m0 m1 -m2 C.x] [m4 m5 -m6 C.y] [m8 m9 -m10 C.z]] with
//    C = -(M3 * (m12, m13, m14)): row-vector layout, z negated (+z forward);
//  * worldToNDC by the OpenEXR definition, with Nuke's tan(fovX/2) = haperture / (2 focal).
TEST(ExrMatrices, ArnoldStyleMatricesGiveTheNukeCamerasRays) {
  const double nuke[16] = {-0.30901703238487244, -0.16514922678470612, 0.93660777807235718,  9.5105648040771484,
                           0.0,                  0.98480772972106934,  0.1736481785774231,   2.0,
                           -0.95105648040771484, 0.05366024374961853,  -0.30432236194610596, -3.0901703834533691,
                           0.0,                  0.0,                  0.0,                  1.0};
  const double focal = 50.0, hap = 24.576, vap = 18.672;
  const int width = 2048, height = 1556;
  auto N = [&](int r, int c) { return nuke[4 * r + c]; };
  glm::dvec3 centre(N(0, 3), N(1, 3), N(2, 3));
  // Arnold's 16 floats, m[0..15] in file order.
  double m[16] = {N(0, 0), N(0, 1), -N(0, 2), 0, N(1, 0), N(1, 1), -N(1, 2), 0, N(2, 0), N(2, 1), -N(2, 2), 0,
                  0,       0,       0,        1};
  for (int j = 0; j < 3; ++j)  // t = -M3^T C: the translation row that puts C at the origin
    m[12 + j] = -(centre.x * m[0 + j] + centre.y * m[4 + j] + centre.z * m[8 + j]);
  glm::mat4 worldToCamera;
  for (int i = 0; i < 16; ++i) (&worldToCamera[0][0])[i] = float(m[i]);
  // worldToNDC = worldToCamera * P in row-vector form: NDC x = 0.5 + 0.5 (x/z) / tx, y = 0.5 - 0.5 (y/z) / ty.
  const double tx = hap / (2 * focal), ty = vap / (2 * focal);
  const double P[16] = {0.5 / tx, 0, 0, 0, 0, -0.5 / ty, 0, 0, 0.5, 0.5, 0, 1, 0, 0, 1, 0};
  glm::mat4 worldToNDC;
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j) {
      double s = 0;
      for (int k = 0; k < 4; ++k) s += m[4 * i + k] * P[4 * k + j];
      (&worldToNDC[0][0])[4 * i + j] = float(s);
    }

  Camera cam = cameraFromExrMatrices(worldToCamera, worldToNDC, width, height, "arnold.exr");
  // The Nuke camera's own rays: film point (x_f, y_f, -focal) in its camera space.
  double worstOrigin = 0, worstDirection = 0;
  for (int py = 0; py < height; py += 3)
    for (int px = 0; px < width; px += 3) {
      glm::dvec3 film(((px + 0.5) / width - 0.5) * hap, (0.5 - (py + 0.5) / height) * vap, -focal);
      glm::dvec3 dir(N(0, 0) * film.x + N(0, 1) * film.y + N(0, 2) * film.z,
                     N(1, 0) * film.x + N(1, 1) * film.y + N(1, 2) * film.z,
                     N(2, 0) * film.x + N(2, 1) * film.y + N(2, 2) * film.z);
      Ray r = cam.ray(px, py);
      worstOrigin = std::max(worstOrigin, glm::length(r.origin - centre));
      worstDirection = std::max(worstDirection, glm::length(r.direction - glm::normalize(dir)));
    }
  std::cout << "Arnold-style matrices vs the Nuke camera: max origin difference " << worstOrigin
            << " (camera 10 units from the origin, float matrices), direction " << worstDirection << "; fovY "
            << cam.fovYDegrees << " deg\n";
  EXPECT_LT(worstOrigin, 1e-5);  // float entries: ~1e-7 relative of a 10-unit translation
  EXPECT_LT(worstDirection, 1e-6);
  EXPECT_NEAR(cam.fovYDegrees, glm::degrees(2 * std::atan(ty)), 1e-4);
}

TEST(ExrMatrices, TolerableVariantsGiveTheSameRays) {
  Camera c = sampleCamera();
  ExrCameraMatrices m = exrCameraMatrices(c);
  glm::mat4 ndcFromCamera = m.worldToNDC * glm::inverse(m.worldToCamera);
  auto check = [&](const char* what, const glm::mat4& w2c, const glm::mat4& w2n) {
    Camera back = cameraFromExrMatrices(w2c, w2n, c.width, c.height, what);
    RayDifference d = rayDifference(c, back);
    std::cout << what << ": max ray origin difference " << d.origin << ", direction " << d.direction << "\n";
    EXPECT_LT(d.origin, 1e-5) << what;
    EXPECT_LT(d.direction, 1e-6) << what;
  };
  // A scaled camera (a scaled parent in the DCC): worldToCamera carries the scale,
  // worldToNDC = P * worldToCamera still describes the same projection.
  glm::mat4 scaled = glm::mat4(glm::dmat4(glm::dvec4(2, 0, 0, 0), glm::dvec4(0, 3, 0, 0), glm::dvec4(0, 0, 0.5, 0),
                                          glm::dvec4(0, 0, 0, 1))) *
                     m.worldToCamera;
  check("axis-scaled worldToCamera", scaled, m.worldToNDC);
  // Houdini's own NDC (and pbrt-v4's) has y up: the rows are still stored top first.
  glm::mat4 flipY(glm::vec4(1, 0, 0, 0), glm::vec4(0, -1, 0, 0), glm::vec4(0, 0, 1, 0), glm::vec4(0, 1, 0, 1));
  check("NDC y up", m.worldToCamera, flipY * m.worldToNDC);
  // The [-1, 1] screen window OIIO < 2.2 wrote under the worldToNDC name.
  glm::mat4 toScreen(glm::vec4(2, 0, 0, 0), glm::vec4(0, -2, 0, 0), glm::vec4(0, 0, 1, 0), glm::vec4(-1, 1, 0, 1));
  check("[-1, 1] screen window", m.worldToCamera, toScreen * m.worldToNDC);
  // A different depth row (z is discarded) and an overall homogeneous scale.
  glm::mat4 otherZ = ndcFromCamera;
  otherZ[2][2] = 0.7f;
  otherZ[3][2] = -0.2f;
  check("other z row, scaled by -3", m.worldToCamera, -3.0f * otherZ * m.worldToCamera);
}

TEST(ExrMatrices, BadMatricesAreInputErrorsSayingWhatIsWrong) {
  Camera c = sampleCamera();
  ExrCameraMatrices m = exrCameraMatrices(c);
  const int w = c.width, h = c.height;
  glm::mat4 ndcFromCamera = m.worldToNDC * glm::inverse(m.worldToCamera);
  auto expectMessage = [](const std::string& msg, const char* part) {
    std::cout << "  " << msg << "\n";
    EXPECT_NE(msg.find("shots/front.exr: "), std::string::npos) << msg;
    EXPECT_NE(msg.find(part), std::string::npos) << msg;
  };

  // A -z-forward (volstyle / Maya / USD object space) matrix written without the flip.
  expectMessage(errorOf(glm::mat4(glm::affineInverse(c.worldFromCamera)), m.worldToNDC, w, h), "right-handed");
  // Shear in worldToCamera.
  glm::mat4 shear(1.0f);
  shear[1][0] = 0.05f;  // x += 0.05 y
  expectMessage(errorOf(shear * m.worldToCamera, m.worldToNDC, w, h), "worldToCamera is skewed");
  // Degenerate and non-affine.
  expectMessage(errorOf(glm::mat4(0.0f), m.worldToNDC, w, h), "degenerate");
  expectMessage(errorOf(m.worldToNDC, m.worldToNDC, w, h), "not an affine transform");
  expectMessage(errorOf(m.worldToCamera, glm::mat4(0.0f), w, h), "worldToNDC is degenerate");
  glm::mat4 nan = m.worldToNDC;
  nan[1][1] = std::nanf("");
  expectMessage(errorOf(m.worldToCamera, nan, w, h), "non-finite");
  // Skew, off-centre window, non-square pixels, mirrored x in worldToNDC.
  glm::mat4 skew = ndcFromCamera;
  skew[1][0] = 0.01f * skew[0][0];  // NDC x depends on camera y
  expectMessage(errorOf(m.worldToCamera, skew * m.worldToCamera, w, h), "worldToNDC is skewed");
  glm::mat4 shifted = ndcFromCamera;
  shifted[2][0] = 0.6f;  // the axis lands at NDC x = 0.6
  expectMessage(errorOf(m.worldToCamera, shifted * m.worldToCamera, w, h), "off-centre");
  glm::mat4 squeezed = ndcFromCamera;
  squeezed[1][1] *= 1.1f;
  expectMessage(errorOf(m.worldToCamera, squeezed * m.worldToCamera, w, h), "non-square pixels");
  glm::mat4 mirrored = ndcFromCamera;
  mirrored[0][0] *= -1.0f;
  expectMessage(errorOf(m.worldToCamera, mirrored * m.worldToCamera, w, h), "mirrored");
  // The two matrices from different cameras: moved, and turned.
  Camera moved = Camera::lookAt({1.3, 0.7, 3.1}, {0.2, -0.2, 0.0}, {0, 1, 0}, 37.0, w, h);
  expectMessage(errorOf(m.worldToCamera, exrCameraMatrices(moved).worldToNDC, w, h), "disagree");
  Camera turned = Camera::lookAt({1.2, 0.7, 3.1}, {0.3, -0.2, 0.0}, {0, 1, 0}, 37.0, w, h);
  expectMessage(errorOf(m.worldToCamera, exrCameraMatrices(turned).worldToNDC, w, h), "disagree");
  // Resolution that is not the one the matrices were written for: non-square pixels.
  expectMessage(errorOf(m.worldToCamera, m.worldToNDC, w, h + 3), "non-square pixels");
}

}  // namespace
}  // namespace volstyle
