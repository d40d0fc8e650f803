// The turntable strip and its animated GIF.
#include "report/turntable.hpp"
#include "report_test_support.hpp"

#include "core/errors.hpp"

#include <OpenImageIO/imageio.h>
#include <gtest/gtest.h>

using namespace volstyle;
using namespace volstyle::report;
using namespace volstyle::report::testing;

namespace {

std::vector<TurntableFrame> colouredFrames(int n, int w, int h) {
  std::vector<TurntableFrame> frames;
  for (int i = 0; i < n; ++i)
    frames.push_back({constantImage(w, h, float(i) / n, 0.3f, 1.0f - float(i) / n), 360.0 * i / n});
  return frames;
}

}  // namespace

TEST(TurntableStrip, EightViewsMakeTwoRowsWithEveryFrameInPlace) {
  auto frames = colouredFrames(8, 48, 32);
  TurntableStrip s = renderTurntableStrip(frames, {.title = "job test \u00b7 result"});
  ASSERT_EQ(s.pictures.size(), 8u);
  EXPECT_LE(s.canvas.width(), 2048);
  EXPECT_EQ(s.pictures[5].y, s.pictures[0].y);        // six per row
  EXPECT_GT(s.pictures[6].y, s.pictures[5].bottom());  // the rest below, from the left
  EXPECT_EQ(s.pictures[6].x, s.pictures[0].x);
  for (size_t i = 0; i < frames.size(); ++i) {
    const Rect& p = s.pictures[i];
    Rgb c = s.canvas.at(p.x + p.w / 2, p.y + p.h / 2);
    const float* want = frames[i].display.rgba.data();
    EXPECT_LT(colourDistance(c, {want[0], want[1], want[2]}), 1e-6f) << "frame " << i;
  }
}

TEST(TurntableStrip, AzimuthLabelsAreDrawn) {
  VOLSTYLE_SKIP_WITHOUT_FONT();
  TurntableStrip s = renderTurntableStrip(colouredFrames(4, 48, 32), {});
  const Rgb background = s.canvas.at(1, 1);
  for (const Rect& l : s.labels) EXPECT_GT(inkedPixels(s.canvas, l, background), 80);
}

TEST(TurntableStrip, WideFramesShrinkToTheMaximumWidth) {
  TurntableStrip s = renderTurntableStrip(colouredFrames(6, 1280, 720), {});
  EXPECT_LE(s.canvas.width(), 2048);
  EXPECT_NEAR(double(s.pictures[0].w) / s.pictures[0].h, 16.0 / 9.0, 0.03);
  EXPECT_THROW(renderTurntableStrip({}, {}), SettingError);
}

TEST(TurntableGif, HoldsOneFramePerViewAndTheFrameRate) {
  auto file = outputDir() / "turntable_unit.gif";
  writeTurntableGif(file, colouredFrames(8, 48, 32), {.framesPerSecond = 5});
  EXPECT_EQ(countSubimages(file), 8);
  auto in = OIIO::ImageInput::open(file.string());
  ASSERT_TRUE(in);
  const OIIO::ImageSpec& spec = in->spec();
  EXPECT_EQ(spec.width, 5 * 48);  // enlarged 5x to the 256 px minimum: 240 px
  const OIIO::ParamValue* fps = spec.find_attribute("FramesPerSecond");
  ASSERT_NE(fps, nullptr) << "the GIF reader reports no frame rate";
  EXPECT_EQ(fps->type(), OIIO::TypeRational);
  const int* r = static_cast<const int*>(fps->data());
  EXPECT_NEAR(double(r[0]) / r[1], 5.0, 0.5);  // GIF stores delays in 1/100 s
  // The frames differ (each is its own view), read back as written.
  std::vector<float> first(size_t(spec.width) * spec.height * spec.nchannels), last(first.size());
  ASSERT_TRUE(in->read_image(0, 0, 0, spec.nchannels, OIIO::TypeDesc::FLOAT, first.data()));
  ASSERT_TRUE(in->read_image(7, 0, 0, spec.nchannels, OIIO::TypeDesc::FLOAT, last.data()));
  size_t centre = (size_t(spec.height / 3) * spec.width + spec.width / 2) * spec.nchannels;
  EXPECT_NEAR(first[centre + 2], 1.0f, 0.03f);     // frame 0: blue 1
  EXPECT_NEAR(last[centre + 2], 1.0f / 8, 0.03f);  // frame 7: blue 1/8
}
