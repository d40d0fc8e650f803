// Frame-range parsing and frame-pattern substitution (jobs/farm/frames.hpp): pure.
#include <gtest/gtest.h>

#include "jobs/farm/frames.hpp"

namespace volstyle::jobs {
namespace {

std::vector<int> expand(const std::string& text) {
  auto r = parseFrameRange(text);
  EXPECT_TRUE(r.ok()) << text << ": " << r.error;
  return r.frames;
}

std::string errorOf(const std::string& text) {
  auto r = parseFrameRange(text);
  EXPECT_FALSE(r.ok()) << text << " parsed as " << r.frames.size() << " frames";
  EXPECT_TRUE(r.frames.empty());
  return r.error;
}

TEST(FrameRange, SingleFrame) { EXPECT_EQ(expand("5"), std::vector<int>{5}); }
TEST(FrameRange, FrameZero) { EXPECT_EQ(expand("0"), std::vector<int>{0}); }

TEST(FrameRange, InclusiveRange) { EXPECT_EQ(expand("1-10"), (std::vector<int>{1, 2, 3, 4, 5, 6, 7, 8, 9, 10})); }

TEST(FrameRange, SteppedRangeStopsAtOrBeforeTheEnd) {
  const auto f = expand("1-100x2");
  ASSERT_EQ(f.size(), 50u);
  EXPECT_EQ(f.front(), 1);
  EXPECT_EQ(f[1], 3);
  EXPECT_EQ(f.back(), 99);
  EXPECT_EQ(expand("1-10x3"), (std::vector<int>{1, 4, 7, 10}));
  EXPECT_EQ(expand("1-11x3"), (std::vector<int>{1, 4, 7, 10}));
}

TEST(FrameRange, DegenerateRangeIsOneFrame) { EXPECT_EQ(expand("7-7"), std::vector<int>{7}); }

TEST(FrameRange, CommaListIsSortedAndSpacesIgnored) {
  EXPECT_EQ(expand("20, 1-3 ,10-15x5"), (std::vector<int>{1, 2, 3, 10, 15, 20}));
}

TEST(FrameRange, DuplicatesAreErrorsNamingTheFrame) {
  EXPECT_NE(errorOf("1-10,5").find("frame 5 is named twice"), std::string::npos);
  EXPECT_NE(errorOf("1-10x2,3").find("frame 3"), std::string::npos);
}

TEST(FrameRange, MalformedTextIsRejectedWithTheItem) {
  EXPECT_NE(errorOf("").find("empty"), std::string::npos);
  EXPECT_NE(errorOf("1,,3").find("empty item"), std::string::npos);
  EXPECT_NE(errorOf("a-b").find("\"a-b\""), std::string::npos);
  EXPECT_NE(errorOf("10-1").find("ends (1) before it starts (10)"), std::string::npos);
  EXPECT_NE(errorOf("1-10x0").find("step"), std::string::npos);
  EXPECT_NE(errorOf("1-10x").find("step"), std::string::npos);
  EXPECT_NE(errorOf("-5").find("negative"), std::string::npos);
  EXPECT_NE(errorOf("1--5").find("negative"), std::string::npos);
  EXPECT_NE(errorOf("1.5").find("not a frame number"), std::string::npos);
  EXPECT_NE(errorOf("99999999999").find("not a frame number"), std::string::npos);
}

TEST(FrameRange, HugeRangesAreRefusedBeforeExpanding) {
  EXPECT_NE(errorOf("0-2000000000").find("more than"), std::string::npos);
}

TEST(FramePattern, HashRunsPadToTheirLength) {
  EXPECT_EQ(substituteFrame("smoke.####.vdb", 7), "smoke.0007.vdb");
  EXPECT_EQ(substituteFrame("smoke.#.vdb", 7), "smoke.7.vdb");
  EXPECT_EQ(substituteFrame("smoke.##.vdb", 123), "smoke.123.vdb");  // wider numbers are written in full
}

TEST(FramePattern, HoudiniAndPrintfForms) {
  EXPECT_EQ(substituteFrame("smoke.$F4.vdb", 12), "smoke.0012.vdb");
  EXPECT_EQ(substituteFrame("smoke.$F.vdb", 12), "smoke.12.vdb");
  EXPECT_EQ(substituteFrame("smoke.%04d.vdb", 3), "smoke.0003.vdb");
  EXPECT_EQ(substituteFrame("smoke.%d.vdb", 3), "smoke.3.vdb");
}

TEST(FramePattern, EveryTokenInAPathIsReplaced) {
  EXPECT_EQ(substituteFrame("/shots/f####/look.$F3.exr", 42), "/shots/f0042/look.042.exr");
}

TEST(FramePattern, Detection) {
  EXPECT_TRUE(hasFramePattern("a.####.vdb"));
  EXPECT_TRUE(hasFramePattern("a.$F4.vdb"));
  EXPECT_TRUE(hasFramePattern("a.%03d.vdb"));
  EXPECT_FALSE(hasFramePattern("/show/seq010/cloud.vdb"));
  EXPECT_FALSE(hasFramePattern("100%.vdb"));
  EXPECT_FALSE(hasFramePattern("a$b.vdb"));
  EXPECT_EQ(substituteFrame("100%.vdb", 3), "100%.vdb");
}

TEST(FrameList, CompactRuns) {
  EXPECT_EQ(compactFrameList({7, 9, 10, 11, 12, 20}), "7, 9-12, 20");
  EXPECT_EQ(compactFrameList({3}), "3");
  EXPECT_EQ(compactFrameList({1, 3, 5, 7}, 2), "1, 3, ...");
  EXPECT_EQ(paddedFrame(7), "0007");
}

}  // namespace
}  // namespace volstyle::jobs
