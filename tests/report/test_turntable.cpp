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
  EXPECT_EQ(spec.width, 10 * 48);  // enlarged 10x to fit the 512 px default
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

TEST(TurntableGif, EveryFrameReadsBackAsWrittenUpToThePalette) {
  // Frames with structure that moves (a bright disc going round), as a turntable's do.
  std::vector<TurntableFrame> frames;
  const int n = 6, w = 96, h = 64;
  for (int i = 0; i < n; ++i) {
    ImageRGBA img = constantImage(w, h, 0.6f, 0.7f, 0.85f);
    double cx = w / 2 + 25 * std::cos(2 * M_PI * i / n), cy = h / 2 + 15 * std::sin(2 * M_PI * i / n);
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x) {
        double r = std::hypot(x - cx, y - cy);
        float k = float(std::exp(-r * r / 60.0));
        float* p = &img.rgba[(size_t(y) * w + x) * 4];
        p[0] = p[0] * (1 - k) + 1.0f * k, p[1] = p[1] * (1 - k) + 0.8f * k, p[2] = p[2] * (1 - k) + 0.3f * k;
      }
    frames.push_back({img, 360.0 * i / n});
  }
  auto file = outputDir() / "turntable_moving.gif";
  writeTurntableGif(file, frames);
  std::vector<Canvas> want = renderTurntableGifFrames(frames);
  auto in = OIIO::ImageInput::open(file.string());
  ASSERT_TRUE(in);
  for (int i = 0; i < n; ++i) {
    ASSERT_TRUE(in->seek_subimage(i, 0)) << "frame " << i;
    const OIIO::ImageSpec& spec = in->spec();
    ASSERT_EQ(spec.width, want[i].width());
    ASSERT_EQ(spec.height, want[i].height());
    std::vector<float> px(size_t(spec.width) * spec.height * spec.nchannels);
    ASSERT_TRUE(in->read_image(i, 0, 0, spec.nchannels, OIIO::TypeDesc::FLOAT, px.data()));
    double sum = 0, worst = 0;
    for (int y = 0; y < spec.height; ++y)
      for (int x = 0; x < spec.width; ++x) {
        Rgb c = want[i].at(x, y);
        const float* p = &px[(size_t(y) * spec.width + x) * spec.nchannels];
        double d = colourDistance(c, {p[0], p[1], p[2]});
        sum += d;
        // The palette has few in-between greys for the antialiased label text:
        // only the picture is held to the strict bound.
        if (y < spec.height - 24) worst = std::max(worst, d);
      }
    double mean = sum / (double(spec.width) * spec.height);
    EXPECT_LT(mean, 0.02) << "frame " << i << " (mean abs difference after 256-colour quantisation)";
    EXPECT_LT(worst, 0.12) << "frame " << i << " (worst pixel of the picture; measured 0.087 here)";
  }
}
