// Scene pieces shared by the stylize tests: a sky with a bright patch (so the
// in-scatter field has a direction to it), a ring of cameras around the unit
// volume at the origin, and targets from rendered images.
#pragma once

#include "scene/camera.hpp"
#include "scene/lighting.hpp"
#include "stylize/stylize.hpp"

#include <string>
#include <vector>

namespace volstyle::test {

inline EnvironmentMap skyMap() {
  const int w = 32, h = 16;
  std::vector<glm::vec3> px(w * h);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      px[y * w + x] = y < h / 2 ? glm::vec3(0.9f, 0.95f, 1.2f) * (1.0f + 2.0f * (x > 10 && x < 14 && y < 4))
                                : glm::vec3(0.3f, 0.25f, 0.2f);
  return EnvironmentMap::fromPixels(w, h, px, 1.0f, 0.0, UpAxis::Y);
}

// `count` cameras at distance 3.2 on a ring about +y, the first at `startDeg`.
inline std::vector<Camera> ringViews(int count, int res, double elevationDeg = 15.0, double fovDeg = 42.0,
                                     double startDeg = 25.0) {
  return ringCameras({0, 0, 0}, 3.2, elevationDeg, count, {0, 1, 0}, fovDeg, res, res, startDeg);
}

inline std::vector<TargetView> targetsFrom(const std::vector<ImageRGBA>& imgs, const std::vector<Camera>& cams) {
  std::vector<TargetView> t;
  for (size_t i = 0; i < cams.size(); ++i) t.push_back({"view" + std::to_string(i), cams[i], imgs[i], {}});
  return t;
}

}  // namespace volstyle::test
