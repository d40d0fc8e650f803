// Where the job spec (which links no engine) and the engine compute the same
// thing twice, they must agree: the film-back field of view the spec uses for
// its visibility checks is the one the engine renders with.
#include "jobs/run/engine_bridge.hpp"
#include "jobs/spec/spec.hpp"

#include <gtest/gtest.h>

namespace {
using namespace volstyle;

TEST(SpecMeetsEngine, FilmbackFieldOfViewAgrees) {
  struct Case {
    double focal, aperture;
    int w, h;
  };
  for (const Case c : {Case{50, 36, 1920, 1080}, Case{35, 36, 96, 64}, Case{18, 24.576, 64, 128}, Case{500, 10, 7, 3}}) {
    SCOPED_TRACE(testing::Message() << c.focal << "/" << c.aperture << " " << c.w << "x" << c.h);
    jobs::CameraSpec spec;
    spec.filmback = jobs::FilmbackSpec{c.focal, c.aperture, std::nullopt};
    spec.width = c.w;
    spec.height = c.h;
    const Camera engine = jobs::toCamera(spec);
    EXPECT_NEAR(jobs::fovYDegFromFilmback(*spec.filmback, c.w, c.h), engine.fovYDegrees, 1e-10);
  }
}

TEST(SpecMeetsEngine, LookAtFrameAgrees) {
  jobs::CameraSpec spec;  // look-at form
  spec.position = {1.0, 2.0, 5.0};
  spec.lookAt = {0.0, 0.5, 0.0};
  spec.fovYDeg = 33.0;
  spec.width = 40;
  spec.height = 30;
  const Camera fromSpec = jobs::toCamera(spec);
  const Camera direct = Camera::lookAt({1, 2, 5}, {0, 0.5, 0}, {0, 1, 0}, 33.0, 40, 30);
  for (int py : {0, 14, 29})
    for (int px : {0, 20, 39}) {
      const Ray a = fromSpec.ray(px, py), b = direct.ray(px, py);
      EXPECT_NEAR(glm::length(a.origin - b.origin), 0.0, 1e-12);
      EXPECT_NEAR(glm::length(a.direction - b.direction), 0.0, 1e-12);
    }
}

}  // namespace
