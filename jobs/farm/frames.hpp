#pragma once
// Frame sequences: frame-range text ("1-100x2") and frame patterns in paths
// ("smoke.####.vdb", "smoke.$F4.vdb", "smoke.%04d.vdb"). Pure string work, no
// file system, no spec types: jobs/farm/frame_jobs.hpp applies it to a JobSpec.
//
// Frame ranges (the spec's top-level "frames"): a comma list of items, each
//   N        one frame                       "5"
//   A-B      every frame from A to B         "1-10"
//   A-BxS    every S-th frame from A to B    "1-100x2" = 1, 3, ..., 99
// Frames are integers >= 0 (farm array indices are); B >= A, S >= 1; spaces
// around items are ignored. The expansion is sorted ascending; a frame named
// twice (overlapping items) is an error, because two tasks of one frame would
// publish the same output directory. At most kMaxFrames frames.
//
// Frame patterns (any path of a frame job). Every token is replaced by the
// frame number, zero-padded to the token's width:
//   ####     a run of N '#' = N digits        (Nuke, Houdini ROPs, OIIO)
//   $F       the frame, unpadded              (Houdini)
//   $FN      N digits, N in 1..9: $F4 = 0007  (Houdini)
//   %0Nd %d  printf style                     (Nuke, ffmpeg)
// Numbers wider than the padding are written in full (frame 12345 in #### is
// "12345"). There is no escape: a path of a frame job cannot contain a literal
// '#', "$F" or "%d".

#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace volstyle::jobs {

inline constexpr std::size_t kMaxFrames = 1000000;

struct FrameRangeResult {
  std::vector<int> frames;  ///< ascending, unique; empty on error
  std::string error;        ///< why the text is not a frame range; empty on success
  bool ok() const { return error.empty(); }
};

/// Expand "1-100x2", "1-10", "5", "1-3,7,10-20x5" (see above).
FrameRangeResult parseFrameRange(std::string_view text);

/// Whether `s` contains at least one frame token.
bool hasFramePattern(std::string_view s);

/// `s` with every frame token replaced by `frame`.
std::string substituteFrame(std::string_view s, int frame);

/// `frame` zero-padded to 4 digits ("0007"), the default frame directory name.
std::string paddedFrame(int frame, int width = 4);

/// Compact listing of frame numbers: {7, 9, 10, 11, 12, 20} -> "7, 9-12, 20".
/// Runs of consecutive frames become A-B. `maxItems` items at most, then ", ...".
std::string compactFrameList(const std::vector<int>& frames, std::size_t maxItems = 12);

}  // namespace volstyle::jobs
