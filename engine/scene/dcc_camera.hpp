// Cameras that travel inside EXR renders: the OpenEXR standard attributes
// worldToCamera and worldToNDC (ImfStandardAttributes.h), which Arnold, RenderMan
// and other renderers write so that a painted-over render brings its own camera.
//
// What volstyle reads and writes (scene/CAMERAS.md has the table and the sources):
//   * worldToCamera maps world points to the OpenEXR / RenderMan camera space:
//     LEFT-handed, +x right, +y up, +z the viewing direction (objects in front
//     have z > 0). volstyle's own camera space looks down -z, so
//     exrCamera = diag(1, 1, -1) * volstyleCamera.
//   * worldToNDC maps world points to NDC after the homogeneous divide: (0, 0) is
//     the top-left corner and (1, 1) the bottom-right corner of the display window,
//     y pointing down; z is discarded. Pixel (px, py) has its centre at
//     ((px + 0.5) / width, (py + 0.5) / height), exactly as volstyle traces it.
//   * Both are row-vector (Imath) matrices, p' = p * M; held as glm::mat4 they are
//     the column-vector transform itself (see ImageMetadata in io/image_io.hpp).
//
// Reading is strict where a guess would silently give the wrong camera (mirrored
// or right-handed camera spaces, skew, off-centre windows, non-square pixels,
// matrices that disagree about the camera) and lenient where the variant cannot
// change the rays (uniform or axis scale in worldToCamera, the sign of NDC y, the
// [-1, 1] screen-window range that OpenImageIO < 2.2 wrote under this name).
#pragma once

#include "io/image_io.hpp"
#include "scene/camera.hpp"

#include <glm/mat4x4.hpp>

#include <filesystem>
#include <string>

namespace volstyle {

inline constexpr const char* kExrWorldToCameraAttribute = "worldToCamera";
inline constexpr const char* kExrWorldToNdcAttribute = "worldToNDC";

struct ExrCameraMatrices {
  glm::mat4 worldToCamera{1.0f};  // ImageMetadata layout (Imath row-vector memory = glm column-vector transform)
  glm::mat4 worldToNDC{1.0f};
};

// The two standard matrices of `camera`, so that volstyle's own renders carry it.
// worldToNDC's z row holds 1/depth (the standard discards z; this keeps the
// matrix invertible for readers that invert it).
ExrCameraMatrices exrCameraMatrices(const Camera& camera);
// Adds both matrices to `metadata.matrices` under their standard names.
void addExrCameraMatrices(ImageMetadata& metadata, const Camera& camera);

// The camera that produced an image of width x height whose header holds these
// matrices. Position and orientation come from worldToCamera (scale removed), the
// field of view from worldToNDC; the two must describe the same camera. Throws
// InputError(source, what is wrong) for degenerate, non-affine, skewed, mirrored or
// right-handed worldToCamera, and for worldToNDC with skew, an off-centre window,
// non-square pixels, or a projection centre or axis other than worldToCamera's.
Camera cameraFromExrMatrices(const glm::mat4& worldToCamera, const glm::mat4& worldToNDC, int width, int height,
                             const std::filesystem::path& source);

// Reads only the header of `file` (no pixels). Width and height are the display
// window's. Throws InputError naming the file when it is unreadable, when either
// attribute is missing (the message lists the matrix attributes that do exist),
// when the data window differs from the display window (crop / overscan), or when
// pixelAspectRatio or screenWindowCenter describe non-square pixels or an
// off-centre window.
Camera cameraFromExr(const std::filesystem::path& file);

}  // namespace volstyle
