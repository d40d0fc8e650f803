// The contact sheet: layout, error colours, mask checker, scale bar, figures.
#include "report/contact_sheet.hpp"
#include "report_test_support.hpp"

#include "core/errors.hpp"

#include <gtest/gtest.h>

using namespace volstyle;
using namespace volstyle::report;
using namespace volstyle::report::testing;

namespace {

constexpr int kW = 64, kH = 48;

// A view whose target is 0.5 grey everywhere; the result has error `e` (in the
// green channel only) on the source block x, y in [16, 32), and the weight is 0
// on the block x, y in [40, 56) x [8, 24).
ContactSheetRow knownRow(const std::string& name, float e) {
  ContactSheetRow row;
  row.viewName = name;
  row.targetLinear = constantImage(kW, kH, 0.5f, 0.5f, 0.5f);
  row.resultLinear = row.targetLinear;
  row.originalLinear = constantImage(kW, kH, 0.3f, 0.3f, 0.3f);
  for (int y = 16; y < 32; ++y)
    for (int x = 16; x < 32; ++x) row.resultLinear.rgba[(size_t(y) * kW + x) * 4 + 1] += e;
  row.weight.assign(size_t(kW) * kH, 1.0f);
  for (int y = 8; y < 24; ++y)
    for (int x = 40; x < 56; ++x) row.weight[size_t(y) * kW + x] = 0.0f;
  row.originalDisplay = constantImage(kW, kH, 0.2f, 0.2f, 0.2f);
  row.targetDisplay = constantImage(kW, kH, 0.7f, 0.7f, 0.7f);
  row.resultDisplay = constantImage(kW, kH, 0.6f, 0.6f, 0.6f);
  return row;
}

// The sheet pixel showing the centre of source pixel (sx, sy) of a picture.
std::pair<int, int> sheetPixel(const Rect& pic, int sx, int sy) {
  return {pic.x + int((sx + 0.5) * pic.w / kW), pic.y + int((sy + 0.5) * pic.h / kH)};
}

}  // namespace

TEST(ContactSheet, LayoutHasARowPerViewAndFourColumns) {
  ContactSheetOptions o;
  o.jobId = "layout";
  ContactSheet s = renderContactSheet({knownRow("front", 0.1f), knownRow("side", 0.1f)}, o);
  ASSERT_EQ(s.layout.rows.size(), 2u);
  EXPECT_LE(s.canvas.width(), o.maxWidth);
  for (const auto& r : s.layout.rows)
    for (int c = 0; c < 4; ++c) {
      // Cells of a 2048 px sheet are (2048 - 2·16 - 210 - 4·8) / 4 = 443 px wide:
      // 64 px pictures grow by the largest whole factor that fits, 6.
      EXPECT_EQ(r.pictures[c].w, 6 * kW);
      EXPECT_EQ(r.pictures[c].h, 6 * kH);
      EXPECT_LE(r.pictures[c].right(), s.canvas.width());
      EXPECT_LE(r.pictures[c].bottom(), s.layout.scaleBar.y);
      if (c > 0) {
        EXPECT_GT(r.pictures[c].x, r.pictures[c - 1].right());
      }
    }
  EXPECT_GT(s.layout.rows[1].cells[0].y, s.layout.rows[0].cells[0].bottom() - 1);
  EXPECT_LE(s.layout.scaleBar.bottom(), s.canvas.height());
}

TEST(ContactSheet, LargeImagesShrinkToTheMaximumWidth) {
  ContactSheetRow big;
  big.viewName = "wide";
  big.targetLinear = constantImage(1920, 1080, 0.5f, 0.5f, 0.5f);
  big.resultLinear = big.targetLinear;
  big.originalDisplay = big.targetDisplay = big.resultDisplay = constantImage(1920, 1080, 0.5f, 0.5f, 0.5f);
  ContactSheet s = renderContactSheet({big}, {});
  EXPECT_LE(s.canvas.width(), 2048);
  EXPECT_GT(s.canvas.width(), 1800);  // the space is used
  const Rect& p = s.layout.rows[0].pictures[0];
  EXPECT_NEAR(double(p.w) / p.h, 1920.0 / 1080.0, 0.02);
}

TEST(ContactSheet, APixelOfKnownErrorShowsTheMapsColourForIt) {
  ContactSheetOptions o;
  o.errorScaleMax = 0.4f;  // error 0.1 -> a quarter of the map
  ContactSheet s = renderContactSheet({knownRow("front", 0.1f)}, o);
  const Rect& err = s.layout.rows[0].pictures[3];
  auto [x, y] = sheetPixel(err, 20, 20);
  EXPECT_LT(colourDistance(s.canvas.at(x, y), heatColour(0.25f)), 1e-5f);
  auto [x0, y0] = sheetPixel(err, 4, 40);  // no error there
  EXPECT_LT(colourDistance(s.canvas.at(x0, y0), heatColour(0.0f)), 1e-5f);
  // Same for an error beyond the scale: clamped to the top colour.
  ContactSheet hot = renderContactSheet({knownRow("front", 1.0f)}, o);
  EXPECT_LT(colourDistance(hot.canvas.at(x, y), heatColour(1.0f)), 1e-5f);
}

TEST(ContactSheet, MaskedPixelsShowTheCheckerNotAnErrorColour) {
  ContactSheet s = renderContactSheet({knownRow("front", 0.1f)}, {});
  const Rect& err = s.layout.rows[0].pictures[3];
  auto [x0, y0] = sheetPixel(err, 40, 8);
  int checker = 0, total = 0;
  for (int y = y0; y < y0 + 60; ++y)  // inside the masked block (16 source px = 64 sheet px)
    for (int x = x0; x < x0 + 60; ++x, ++total)
      if (s.canvas.at(x, y) == Canvas::checkerColour(x, y)) ++checker;
  EXPECT_EQ(checker, total);
  // Both checker greys occur, and neither is a colour of the map.
  Rgb a = Canvas::checkerColour(0, 0), b = Canvas::checkerColour(4, 0);
  EXPECT_NE(a, b);
  for (int i = 0; i <= 255; ++i) {
    EXPECT_GT(colourDistance(a, heatColour(i / 255.0f)), 0.05f);
    EXPECT_GT(colourDistance(b, heatColour(i / 255.0f)), 0.05f);
  }
}

TEST(ContactSheet, ScaleBarEndsAreTheMapsEnds) {
  ContactSheet s = renderContactSheet({knownRow("front", 0.1f)}, {});
  const Rect& bar = s.layout.scaleBar;
  int midY = bar.y + bar.h / 2;
  EXPECT_LT(colourDistance(s.canvas.at(bar.x, midY), heatColour(0.0f)), 1e-6f);
  EXPECT_LT(colourDistance(s.canvas.at(bar.right() - 1, midY), heatColour(1.0f)), 1e-6f);
  EXPECT_LT(colourDistance(s.canvas.at(bar.x + (bar.w - 1) / 2, midY), heatColour(float((bar.w - 1) / 2) / (bar.w - 1))),
            1e-6f);
}

TEST(ContactSheet, AutomaticScaleIsTheNinetyNinthPercentileRoundedUp) {
  // 256 of 3072 pixels (8.3 %, minus none masked there) have error 0.03: the
  // 99th percentile is 0.03, rounded up to 0.05 (the 1, 2, 2.5, 5 steps).
  ContactSheet s = renderContactSheet({knownRow("front", 0.03f)}, {});
  EXPECT_FLOAT_EQ(s.layout.errorScaleMax, 0.05f);
  ContactSheet t = renderContactSheet({knownRow("front", 0.0021f)}, {});
  EXPECT_FLOAT_EQ(t.layout.errorScaleMax, 0.0025f);
}

TEST(ContactSheet, FiguresAreTheWeightedRelativeRmsOverUnmaskedPixels) {
  ContactSheet s = renderContactSheet({knownRow("front", 0.1f)}, {});
  ASSERT_EQ(s.views.size(), 1u);
  const ViewErrorSummary& v = s.views[0];
  const double unmasked = kW * kH - 16 * 16, erroneous = 16 * 16;
  // Σ w Σc d² = 256 · 0.01; Σ w Σc t² = unmasked · 3 · 0.25
  EXPECT_NEAR(v.weightedRelativeRms, std::sqrt(erroneous * 0.01 / (unmasked * 0.75)), 1e-6);
  EXPECT_NEAR(v.originalWeightedRelativeRms, std::sqrt(0.04 * 3 / 0.75), 1e-6);  // 0.3 vs 0.5 everywhere
  EXPECT_NEAR(v.maxPixelError, 0.1, 1e-6);
  EXPECT_NEAR(v.maskedFraction, 256.0 / (kW * kH), 1e-9);
}

TEST(ContactSheet, TextIsDrawnInTheHeaderAndRowLabels) {
  VOLSTYLE_SKIP_WITHOUT_FONT();
  ContactSheetOptions o;
  o.jobId = "cloud_v3";
  o.unknowns = "emission";
  o.iterations = "12";
  o.residualBefore = "0.71";
  o.residualAfter = "0.23";
  ContactSheet s = renderContactSheet({knownRow("front", 0.1f)}, o);
  const Rgb background = s.canvas.at(1, 1);
  EXPECT_GT(inkedPixels(s.canvas, s.layout.header, background), 300);
  EXPECT_GT(inkedPixels(s.canvas, s.layout.columnHeaders[3], background), 100);
  EXPECT_GT(inkedPixels(s.canvas, s.layout.rows[0].label, background), 300);
}

TEST(ContactSheet, MismatchedSizesNameTheViewAndTheImage) {
  ContactSheetRow r = knownRow("side", 0.1f);
  r.resultLinear = constantImage(10, 10, 0, 0, 0);
  try {
    renderContactSheet({r}, {});
    FAIL() << "expected SettingError";
  } catch (const SettingError& e) {
    std::string m = e.what();
    EXPECT_NE(m.find("'side'"), std::string::npos) << m;
    EXPECT_NE(m.find("scene-linear result"), std::string::npos) << m;
  }
  EXPECT_THROW(renderContactSheet({}, {}), SettingError);
}

TEST(ContactSheet, WritesAPng) {
  ContactSheetOptions o;
  o.jobId = "unit_test";
  o.unknowns = "emission";
  o.iterations = "12 (converged)";
  o.residualBefore = "0.713";
  o.residualAfter = "0.229";
  o.notes = {"display: sRGB - Display (test: constant images)"};
  auto file = outputDir() / "contact_sheet_unit.png";
  auto views = writeContactSheet(file, {knownRow("front", 0.1f), knownRow("side_with_a_long_name", 0.03f)}, o);
  EXPECT_EQ(views.size(), 2u);
  ImageRGBA back = readImage(file);
  ContactSheet s = renderContactSheet({knownRow("front", 0.1f), knownRow("side_with_a_long_name", 0.03f)}, o);
  EXPECT_EQ(back.width, s.canvas.width());
  EXPECT_EQ(back.height, s.canvas.height());
}

// The "why" column: present only when a row carries causes, coloured by the
// cause of the error's pixels (full brightness at the top of the scale),
// background where nothing is left, the checker where masked; one legend
// swatch per cause name.
TEST(ContactSheet, WhyColumnShowsEachPixelsCauseWhereTheErrorIs) {
  ContactSheetOptions o;
  o.errorScaleMax = 0.25f;
  ContactSheetRow row = knownRow("front", 0.25f);
  EXPECT_EQ(renderContactSheet({row}, o).layout.columns, 4) << "no causes: four columns";
  row.cause.assign(size_t(kW) * kH, 0);
  for (int y = 16; y < 32; ++y)
    for (int x = 16; x < 32; ++x) row.cause[size_t(y) * kW + x] = 3;
  o.causeNames = {"more iterations", "regularisation", "conflicting views"};
  ContactSheet s = renderContactSheet({row}, o);
  ASSERT_EQ(s.layout.columns, 5);
  ASSERT_EQ(s.layout.causeSwatches.size(), 3u);
  const Rect& why = s.layout.rows[0].pictures[4];
  EXPECT_GT(why.x, s.layout.rows[0].pictures[3].right());
  EXPECT_LE(why.right(), s.canvas.width());
  auto [ex, ey] = sheetPixel(why, 24, 24);
  EXPECT_EQ(s.canvas.at(ex, ey), causeColour(3)) << "the error block, at the scale's top: cause 3 at full brightness";
  auto [cx, cy] = sheetPixel(why, 4, 40);
  EXPECT_EQ(s.canvas.at(cx, cy), sheet::kBackground) << "no residual, no cause";
  auto [mx, my] = sheetPixel(why, 48, 16);
  EXPECT_EQ(s.canvas.at(mx, my), Canvas::checkerColour(mx, my)) << "masked pixels show the checker";
  const Rect& swatch = s.layout.causeSwatches[2];
  EXPECT_EQ(s.canvas.at(swatch.x + swatch.w / 2, swatch.y + swatch.h / 2), causeColour(3));
}
