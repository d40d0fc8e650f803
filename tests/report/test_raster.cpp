// The canvas, its resampling, text and the heat colour map.
#include "report/raster.hpp"
#include "report_test_support.hpp"

#include <OpenImageIO/imageio.h>
#include <gtest/gtest.h>

using namespace volstyle;
using namespace volstyle::report;
using namespace volstyle::report::testing;

TEST(FitInside, ShrinksKeepingAspectAndCentres) {
  Rect r = fitInside(1000, 500, {10, 20, 200, 200});
  EXPECT_EQ(r.w, 200);
  EXPECT_EQ(r.h, 100);
  EXPECT_EQ(r.x, 10);
  EXPECT_EQ(r.y, 70);
}

TEST(FitInside, GrowsOnlyByWholeFactors) {
  Rect r = fitInside(64, 48, {0, 0, 256, 256});
  EXPECT_EQ(r.w, 256);  // 4x
  EXPECT_EQ(r.h, 192);
  Rect s = fitInside(100, 100, {0, 0, 256, 256});
  EXPECT_EQ(s.w, 200);  // 2x, not 2.56x
  EXPECT_EQ(s.x, 28);
}

TEST(SourceSpan, CoversEverySourcePixelWhenShrinking) {
  // 10 source pixels onto 3: spans together cover 0..10 without gaps.
  int covered = 0;
  for (int d = 0; d < 3; ++d) {
    SourceSpan s = sourceSpan(d, 3, 10);
    EXPECT_LE(s.first, covered);
    EXPECT_GT(s.last, s.first);
    covered = std::max(covered, s.last);
  }
  EXPECT_EQ(covered, 10);
  SourceSpan g = sourceSpan(7, 16, 4);  // growing 4x: nearest
  EXPECT_EQ(g.first, 1);
  EXPECT_EQ(g.last, 2);
}

TEST(Canvas, BlitBoxAveragesWhenShrinking) {
  ImageRGBA img = constantImage(4, 2, 0, 0, 0);
  for (int y = 0; y < 2; ++y) img.rgba[(size_t(y) * 4 + 1) * 4] = 1.0f;  // column 1 red
  Canvas c(2, 1, {});
  c.blit(img, {0, 0, 2, 1});
  EXPECT_NEAR(c.at(0, 0).r, 0.5f, 1e-6f);  // columns 0,1 -> mean 0.5
  EXPECT_NEAR(c.at(1, 0).r, 0.0f, 1e-6f);
}

TEST(Canvas, LineCoversItsPixelsAndNotOthers) {
  Canvas c(20, 20, {0, 0, 0});
  c.line(2, 10, 18, 10, {1, 1, 1}, 2.0);  // horizontal, rows 9 and 10 fully covered
  EXPECT_NEAR(c.at(10, 9).r, 1.0f, 1e-6f);
  EXPECT_NEAR(c.at(10, 10).r, 1.0f, 1e-6f);
  EXPECT_EQ(c.at(10, 5).r, 0.0f);
  EXPECT_EQ(c.at(10, 14).r, 0.0f);
}

TEST(Canvas, PngRoundTripIsEightBitOfTheCanvas) {
  Canvas c(3, 2, {0.0f, 0.5f, 1.0f});
  c.set(2, 1, {1.0f, 0.0f, 0.25f});
  auto file = outputDir() / "raster_roundtrip.png";
  writePng(file, c);
  ImageRGBA back = readImage(file);
  ASSERT_EQ(back.width, 3);
  ASSERT_EQ(back.height, 2);
  EXPECT_NEAR(back.rgba[1], 128.0f / 255.0f, 1e-6f);  // no colour transform on the way
  EXPECT_NEAR(back.rgba[(1 * 3 + 2) * 4 + 2], 64.0f / 255.0f, 1e-6f);
}

TEST(Canvas, WritingToAMissingDirectoryNamesTheFile) {
  Canvas c(2, 2, {});
  try {
    writePng("/nonexistent_dir_volstyle/x.png", c);
    FAIL() << "expected InputError";
  } catch (const std::exception& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent_dir_volstyle/x.png"), std::string::npos) << e.what();
  }
}

TEST(Text, RendersInkInsideItsBox) {
  VOLSTYLE_SKIP_WITHOUT_FONT();
  const Font& f = Font::reportFont();
  Canvas c(300, 40, {0, 0, 0});
  int w = f.draw(c, 10, 28, "Azimuth 30\u00b0 \u2192 10\u207b\u00b3", 18, {1, 1, 1});
  EXPECT_GT(w, 80);
  EXPECT_EQ(w, f.textWidth("Azimuth 30\u00b0 \u2192 10\u207b\u00b3", 18));
  Rect box{10, 28 - f.ascent(18), w, f.ascent(18) + f.descent(18)};
  int ink = inkedPixels(c, box, {0, 0, 0});
  EXPECT_GT(ink, 100);
  // Nothing drawn outside the text's box (one pixel of slack for antialiasing).
  int total = inkedPixels(c, {0, 0, 300, 40}, {0, 0, 0});
  int inBox = inkedPixels(c, {box.x - 1, box.y - 1, box.w + 2, box.h + 2}, {0, 0, 0});
  EXPECT_EQ(total, inBox);
}

TEST(Text, CentredAndRightAlignedTextEndWhereAsked) {
  VOLSTYLE_SKIP_WITHOUT_FONT();
  const Font& f = Font::reportFont();
  Canvas c(200, 30, {0, 0, 0});
  f.draw(c, 100, 20, "IIII", 16, {1, 1, 1}, Align::Right);
  EXPECT_EQ(inkedPixels(c, {102, 0, 98, 30}, {0, 0, 0}), 0);  // nothing right of x = 100 (+slack)
  EXPECT_GT(inkedPixels(c, {60, 0, 42, 30}, {0, 0, 0}), 20);
}

TEST(Text, VerticalTextIsTallerThanWide) {
  VOLSTYLE_SKIP_WITHOUT_FONT();
  Canvas c(60, 200, {0, 0, 0});
  Font::reportFont().drawVertical(c, 30, 100, "value (log)", 15, {1, 1, 1});
  int minX = 60, maxX = 0, minY = 200, maxY = 0;
  for (int y = 0; y < 200; ++y)
    for (int x = 0; x < 60; ++x)
      if (c.at(x, y).r > 0.1f) minX = std::min(minX, x), maxX = std::max(maxX, x), minY = std::min(minY, y), maxY = std::max(maxY, y);
  EXPECT_GT(maxY - minY, 2 * (maxX - minX));
  EXPECT_NEAR((minY + maxY) / 2.0, 100.0, 6.0);
}

TEST(Text, ElideShortensToTheWidth) {
  VOLSTYLE_SKIP_WITHOUT_FONT();
  const Font& f = Font::reportFont();
  std::string s = f.elide("a_very_long_view_name_that_does_not_fit", 15, 120);
  EXPECT_LE(f.textWidth(s, 15), 120);
  EXPECT_EQ(s.substr(s.size() - 3), "\u2026");
  EXPECT_EQ(f.elide("short", 15, 120), "short");
}

TEST(Text, AMissingFontDrawsNothing) {
  Font missing("/nonexistent/font.ttf");
  EXPECT_FALSE(missing.available());
  Canvas c(50, 20, {0, 0, 0});
  EXPECT_EQ(missing.draw(c, 0, 15, "text", 15, {1, 1, 1}), 0);
  EXPECT_EQ(inkedPixels(c, {0, 0, 50, 20}, {0, 0, 0}), 0);
}

TEST(HeatColour, LightnessRisesMonotonicallyOverAWideRange) {
  float previous = -1;
  for (int i = 0; i <= 100; ++i) {
    float L = oklabLightness(heatColour(i / 100.0f));
    EXPECT_GT(L, previous) << "at t = " << i / 100.0f;
    previous = L;
  }
  EXPECT_NEAR(oklabLightness(heatColour(0)), 0.25f, 0.01f);
  EXPECT_NEAR(oklabLightness(heatColour(1)), 0.94f, 0.01f);
  EXPECT_NEAR(oklabLightness({1, 1, 1}), 1.0f, 1e-3f);  // the OKLab matrices: white is L = 1
}

TEST(HeatColour, EndsAreVioletAndYellowAndOutOfRangeClamps) {
  Rgb lo = heatColour(0), hi = heatColour(1);
  EXPECT_GT(lo.b, lo.g);  // violet: blue over green
  EXPECT_GT(hi.r, hi.b);  // yellow: red and green over blue
  EXPECT_GT(hi.g, hi.b);
  EXPECT_EQ(heatColour(-3), lo);
  EXPECT_EQ(heatColour(7), hi);
  EXPECT_EQ(heatColour(std::nanf("")), lo);
}
