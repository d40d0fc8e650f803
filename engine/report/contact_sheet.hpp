// The contact sheet: one image that tells a TD how a stylization job went.
// One row per target view: original render | target | result | error heat map
// [| why: the residual's cause per pixel, when the job measured it], with the
// view's weighted relative RMS error, one error scale for all views and a
// labelled scale bar, and a header with the job's figures.
#pragma once

#include "io/image_io.hpp"
#include "report/raster.hpp"

#include <array>
#include <filesystem>
#include <string>
#include <vector>

namespace volstyle::report {

struct ContactSheetRow {
  std::string viewName;
  // Pictures, DISPLAY-ENCODED 0..1 (already through the job's display/view
  // transform). Shown as they are.
  ImageRGBA originalDisplay, targetDisplay, resultDisplay;
  // SCENE-LINEAR images the errors are computed from (same size as the pictures).
  ImageRGBA targetLinear, resultLinear;
  ImageRGBA originalLinear;   // optional: gives the "before" error; empty = not shown
  std::vector<float> weight;  // per pixel D² (row-major, top row first); empty = 1; 0 = masked
  // Optional, per pixel: 0 = no cause, i > 0 = ContactSheetOptions::causeNames[i - 1]
  // (the cause holding most of that pixel's residual). Any row with one adds the "why" column.
  std::vector<uint8_t> cause;
};

struct ContactSheetOptions {
  // Header figures, printed as given (the runner formats them).
  std::string jobId;
  std::string unknowns;        // "emission", "albedo", ...
  std::string iterations;      // "12 (converged)"
  std::string residualBefore;  // relative residual of the original volume
  std::string residualAfter;   // ... of the result
  std::vector<std::string> notes;  // more header lines (display transform, stop reason, ...)
  int maxWidth = 2048;         // the sheet is at most this wide (pictures shrink to fit)
  // Error that maps to the top of the colour map (scene-linear radiance).
  // <= 0: automatic, the 99th percentile of unmasked pixel errors over all views,
  // rounded up to 1, 2, 2.5 or 5 × 10^k.
  float errorScaleMax = 0.0f;
  // Names of the causes in ContactSheetRow::cause, for the "why" column's legend (at most 6).
  std::vector<std::string> causeNames;
};

// Figures per view, in scene-linear radiance over the pixels with weight > 0.
struct ViewErrorSummary {
  std::string viewName;
  // sqrt(Σ_p w_p Σ_c (result − target)² / Σ_p w_p Σ_c target²), the same
  // measure as the stylizer's target residual.
  double weightedRelativeRms = 0;
  double originalWeightedRelativeRms = -1;  // < 0 when no original was given
  double maxPixelError = 0;                 // max over pixels of the per-pixel error below
  double maskedFraction = 0;                // pixels with weight 0
};

// Where things are on the sheet (for tests and for anyone compositing it).
struct ContactSheetLayout {
  static constexpr int kColumns = 5;  // original, target, result, error [, why]
  int columns = 4;                    // 5 when a row carries causes
  struct Row {
    Rect label;                           // view name and figures
    std::array<Rect, kColumns> cells;     // the cell of each column
    std::array<Rect, kColumns> pictures;  // where each picture landed inside its cell
    int sourceWidth = 0, sourceHeight = 0;
  };
  Rect header;
  std::array<Rect, kColumns> columnHeaders;
  std::vector<Row> rows;
  Rect scaleBar;      // the colour ramp alone: left column = 0, right column = errorScaleMax
  Rect maskSwatch;    // the checker sample explaining masked pixels
  std::vector<Rect> causeSwatches;  // the "why" column's legend, one per cause name (empty without it)
  float errorScaleMax = 0;
};

struct ContactSheet {
  Canvas canvas{0, 0, {}};
  ContactSheetLayout layout;
  std::vector<ViewErrorSummary> views;
};

// Per-pixel error shown on the sheet: the largest absolute difference over R, G, B
// (scene-linear), so a shift in one channel is not averaged away.
float pixelError(const float* resultRgba, const float* targetRgba);

// The colour of cause i (1-based) in the "why" column.
Rgb causeColour(int cause);

// Builds the sheet. Throws SettingError naming the view and the image when
// sizes disagree or a row has no pictures.
ContactSheet renderContactSheet(const std::vector<ContactSheetRow>& rows, const ContactSheetOptions& options);

// renderContactSheet, written as an 8-bit PNG. Returns the per-view figures
// (for the JSON report).
std::vector<ViewErrorSummary> writeContactSheet(const std::filesystem::path& file,
                                                const std::vector<ContactSheetRow>& rows,
                                                const ContactSheetOptions& options);

}  // namespace volstyle::report
