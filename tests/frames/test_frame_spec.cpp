// Frame jobs in the spec layer: "frames", patterned paths checked per frame,
// per-frame output directories, specForFrame, and `run`'s frame rule
// (jobs/farm/frame_jobs.hpp). No engine: input files are placeholders.
#include <gtest/gtest.h>

#include <atomic>
#include <fstream>

#include <fmt/format.h>

#include "../jobs/test_helpers.hpp"
#include "jobs/farm/frame_jobs.hpp"
#include "jobs/farm/frames.hpp"
#include "jobs/spec/spec.hpp"

namespace volstyle::jobs {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using test::TempDir;
using test::writeText;

json frameJob(const std::string& volume, const std::string& target, json frames = "1-5") {
  json j = {{"schema_version", "1.0"},
            {"job_id", "seq"},
            {"task", "stylize"},
            {"volume", {{"file", volume}}},
            {"views",
             json::array({{{"name", "front"},
                           {"camera", {{"position", {0, 0, 3}}, {"look_at", {0, 0, 0}}, {"fov_y_deg", 40}, {"resolution", {8, 8}}}},
                           {"target", {{"file", target}}}}})}};
  if (!frames.is_null()) j["frames"] = frames;
  return j;
}

void touchFrames(const fs::path& base, const std::string& pattern, const std::vector<int>& frames) {
  for (int f : frames) writeText(base / substituteFrame(pattern, f), "placeholder\n");
}

ParseResult parse(const json& j, const fs::path& base) {
  ParseOptions po;
  po.base = base;
  return parseJobJson(j, "seq.json", po);
}

const Diagnostic* errorAt(const ParseResult& r, const std::string& pointer) {
  for (const auto& d : r.report.diagnostics)
    if (d.severity == Diagnostic::Severity::Error && d.pointer == pointer) return &d;
  return nullptr;
}

TEST(FrameSpec, FrameJobResolvesWithPatternsAndPerFrameOutputs) {
  TempDir dir("volstyle_frames");
  touchFrames(dir.path(), "smoke.####.vdb", {1, 2, 3, 4, 5});
  writeText(dir / "look.exr", "placeholder\n");
  ParseResult r = parse(frameJob("smoke.####.vdb", "look.exr"), dir.path());
  ASSERT_TRUE(r.spec) << r.report.format();
  EXPECT_EQ(r.spec->frames, "1-5");
  EXPECT_EQ(framesOf(*r.spec), (std::vector<int>{1, 2, 3, 4, 5}));
  EXPECT_EQ(r.spec->volume.file, dir.path() / "smoke.####.vdb");
  EXPECT_EQ(r.spec->outputs.directory, dir.path() / "out" / "seq" / "####");

  const JobSpec three = specForFrame(*r.spec, 3);
  EXPECT_FALSE(three.frames);
  EXPECT_EQ(three.frame, 3);
  EXPECT_EQ(three.volume.file, dir.path() / "smoke.0003.vdb");
  EXPECT_EQ(three.views[0].target->file, dir.path() / "look.exr");  // a shared painted look
  EXPECT_EQ(three.outputs.directory, dir.path() / "out" / "seq" / "0003");
}

TEST(FrameSpec, ResolvedFrameJobRoundTrips) {
  TempDir dir("volstyle_frames");
  touchFrames(dir.path(), "smoke.$F4.vdb", {1, 2, 3, 4, 5});
  touchFrames(dir.path(), "paint/front.%04d.exr", {1, 2, 3, 4, 5});
  ParseResult r = parse(frameJob("smoke.$F4.vdb", "paint/front.%04d.exr"), dir.path());
  ASSERT_TRUE(r.spec) << r.report.format();
  ParseResult again = parse(toJson(*r.spec), dir.path());
  ASSERT_TRUE(again.spec) << again.report.format();
  EXPECT_EQ(*again.spec, *r.spec);
  // The output pattern is explicit in the resolved spec: no second "/####".
  EXPECT_EQ(again.spec->outputs.directory, dir.path() / "out" / "seq" / "####");
}

TEST(FrameSpec, PerFrameTargetsAndMasksAreSubstituted) {
  TempDir dir("volstyle_frames");
  touchFrames(dir.path(), "smoke.####.vdb", {10, 12});
  touchFrames(dir.path(), "paint/front.$F4.exr", {10, 12});
  touchFrames(dir.path(), "paint/weight.####.png", {10, 12});
  json j = frameJob("smoke.####.vdb", "paint/front.$F4.exr", "10-12x2");
  j["views"][0]["weight"] = {{"file", "paint/weight.####.png"}};
  ParseResult r = parse(j, dir.path());
  ASSERT_TRUE(r.spec) << r.report.format();
  const JobSpec twelve = specForFrame(*r.spec, 12);
  EXPECT_EQ(twelve.views[0].target->file, dir.path() / "paint" / "front.0012.exr");
  EXPECT_EQ(twelve.views[0].weight.file, dir.path() / "paint" / "weight.0012.png");
}

TEST(FrameSpec, MissingFramesAreListedCompactlyAsMissingInput) {
  TempDir dir("volstyle_frames");
  touchFrames(dir.path(), "smoke.####.vdb", {1, 2, 3, 4, 5, 6, 8, 13, 14});
  writeText(dir / "look.exr", "placeholder\n");
  ParseResult r = parse(frameJob("smoke.####.vdb", "look.exr", "1-14"), dir.path());
  ASSERT_FALSE(r.spec);
  const Diagnostic* d = errorAt(r, "/volume/file");
  ASSERT_NE(d, nullptr) << r.report.format();
  EXPECT_EQ(d->kind, Diagnostic::Kind::MissingInput);
  EXPECT_EQ(d->message.rfind("frames 7, 9-12 missing: smoke.0007.vdb, smoke.0009.vdb, smoke.0010.vdb, ... (looked for " +
                                 (dir.path() / "smoke.####.vdb").string() + ")",
                             0),
            0u)
      << d->message;
  EXPECT_EQ(r.report.exitCode(), 3);
  EXPECT_EQ(r.report.errorCount(), 1u) << r.report.format();
}

TEST(FrameSpec, OneMissingFrameIsSingular) {
  TempDir dir("volstyle_frames");
  touchFrames(dir.path(), "smoke.####.vdb", {1, 2});
  touchFrames(dir.path(), "front.####.exr", {1});
  ParseResult r = parse(frameJob("smoke.####.vdb", "front.####.exr", "1-2"), dir.path());
  const Diagnostic* d = errorAt(r, "/views/0/target/file");
  ASSERT_NE(d, nullptr) << r.report.format();
  EXPECT_EQ(d->message.rfind("frame 2 missing: front.0002.exr", 0), 0u) << d->message;
}

TEST(FrameSpec, PatternWithoutFramesIsInvalid) {
  TempDir dir("volstyle_frames");
  writeText(dir / "look.exr", "placeholder\n");
  ParseResult r = parse(frameJob("smoke.####.vdb", "look.exr", json()), dir.path());
  const Diagnostic* d = errorAt(r, "/volume/file");
  ASSERT_NE(d, nullptr) << r.report.format();
  EXPECT_NE(d->message.find("no \"frames\""), std::string::npos) << d->message;
  EXPECT_EQ(r.report.exitCode(), 2);
}

TEST(FrameSpec, BadRangeIsReportedOnceAtFrames) {
  TempDir dir("volstyle_frames");
  writeText(dir / "look.exr", "placeholder\n");
  ParseResult r = parse(frameJob("smoke.####.vdb", "look.exr", "10-1"), dir.path());
  const Diagnostic* d = errorAt(r, "/frames");
  ASSERT_NE(d, nullptr) << r.report.format();
  EXPECT_NE(d->message.find("before it starts"), std::string::npos);
  EXPECT_EQ(errorAt(r, "/volume/file"), nullptr) << r.report.format();
  EXPECT_EQ(r.report.exitCode(), 2);
}

TEST(FrameSpec, IntegerFramesIsOneFrameAndNegativeIsRejectedBySchema) {
  TempDir dir("volstyle_frames");
  touchFrames(dir.path(), "smoke.####.vdb", {42});
  writeText(dir / "look.exr", "placeholder\n");
  ParseResult r = parse(frameJob("smoke.####.vdb", "look.exr", 42), dir.path());
  ASSERT_TRUE(r.spec) << r.report.format();
  EXPECT_EQ(framesOf(*r.spec), std::vector<int>{42});
  ParseResult neg = parse(frameJob("smoke.####.vdb", "look.exr", -1), dir.path());
  EXPECT_NE(errorAt(neg, "/frames"), nullptr) << neg.report.format();
}

TEST(FrameSpec, FrameAndFramesAreExclusive) {
  TempDir dir("volstyle_frames");
  touchFrames(dir.path(), "smoke.####.vdb", {1, 2, 3, 4, 5});
  writeText(dir / "look.exr", "placeholder\n");
  json j = frameJob("smoke.####.vdb", "look.exr");
  j["frame"] = 3;
  ParseResult r = parse(j, dir.path());
  EXPECT_NE(errorAt(r, "/frame"), nullptr) << r.report.format();
}

TEST(FrameSpec, OutputPatternIsUsedAsGivenAndEachFrameDirectoryIsChecked) {
  TempDir dir("volstyle_frames");
  touchFrames(dir.path(), "smoke.####.vdb", {1, 2, 3, 4, 5});
  writeText(dir / "look.exr", "placeholder\n");
  json j = frameJob("smoke.####.vdb", "look.exr");
  j["outputs"] = {{"directory", "renders/f%03d"}};
  ParseResult r = parse(j, dir.path());
  ASSERT_TRUE(r.spec) << r.report.format();
  EXPECT_EQ(specForFrame(*r.spec, 4).outputs.directory, dir.path() / "renders" / "f004");
  // Frame 4's directory holds someone else's files: refused, naming that directory.
  writeText(dir / "renders/f004/notes.txt", "not volstyle's\n");
  ParseResult bad = parse(j, dir.path());
  const Diagnostic* d = errorAt(bad, "/outputs/directory");
  ASSERT_NE(d, nullptr) << bad.report.format();
  EXPECT_NE(d->message.find((dir.path() / "renders" / "f004").string()), std::string::npos) << d->message;
}

// ----- volstyle run's frame rule ---------------------------------------------------

JobSpec resolvedFrameJob(const TempDir& dir, const std::string& frames) {
  touchFrames(dir.path(), "smoke.####.vdb", parseFrameRange(frames).frames);
  writeText(dir / "look.exr", "placeholder\n");
  ParseResult r = parse(frameJob("smoke.####.vdb", "look.exr", frames), dir.path());
  if (!r.spec) throw std::runtime_error(r.report.format());
  return *r.spec;
}

TEST(RunFrames, OnlyTheSelectedFrameRuns) {
  TempDir dir("volstyle_frames");
  const JobSpec spec = resolvedFrameJob(dir, "1-9x2");
  std::atomic<bool> stop{false};
  std::vector<int> ran;
  auto one = [&](const JobSpec& s) {
    ran.push_back(*s.frame);
    EXPECT_EQ(s.volume.file.filename(), fmt::format("smoke.{:04d}.vdb", *s.frame));
    return 0;
  };
  EXPECT_EQ(runFrameJob(spec, 5, one, stop), 0);
  EXPECT_EQ(ran, std::vector<int>{5});
  ran.clear();
  EXPECT_EQ(runFrameJob(spec, 4, one, stop), 2);  // not in 1, 3, 5, 7, 9
  EXPECT_TRUE(ran.empty());
}

TEST(RunFrames, EveryFrameRunsInOrderAndTheFirstFailureIsReturned) {
  TempDir dir("volstyle_frames");
  const JobSpec spec = resolvedFrameJob(dir, "1-5");
  std::atomic<bool> stop{false};
  std::vector<int> ran;
  auto one = [&](const JobSpec& s) {
    ran.push_back(*s.frame);
    return *s.frame == 2 ? 3 : *s.frame == 4 ? 1 : 0;
  };
  EXPECT_EQ(runFrameJob(spec, std::nullopt, one, stop), 3);
  EXPECT_EQ(ran, (std::vector<int>{1, 2, 3, 4, 5}));  // a failed frame does not stop the others
}

TEST(RunFrames, StopSignalEndsBetweenFrames) {
  TempDir dir("volstyle_frames");
  const JobSpec spec = resolvedFrameJob(dir, "1-5");
  std::atomic<bool> stop{false};
  std::vector<int> ran;
  auto one = [&](const JobSpec& s) {
    ran.push_back(*s.frame);
    if (*s.frame == 2) stop = true;
    return 0;
  };
  EXPECT_EQ(runFrameJob(spec, std::nullopt, one, stop), 1);
  EXPECT_EQ(ran, (std::vector<int>{1, 2}));
}

TEST(RunFrames, FrameFlagOnAJobWithoutFramesIsInvalid) {
  TempDir dir("volstyle_frames");
  writeText(dir / "cloud.vdb", "placeholder\n");
  writeText(dir / "look.exr", "placeholder\n");
  ParseResult r = parse(frameJob("cloud.vdb", "look.exr", json()), dir.path());
  ASSERT_TRUE(r.spec) << r.report.format();
  std::atomic<bool> stop{false};
  int runs = 0;
  auto one = [&](const JobSpec&) { return ++runs, 0; };
  EXPECT_EQ(runFrameJob(*r.spec, 1, one, stop), 2);
  EXPECT_EQ(runs, 0);
  EXPECT_EQ(runFrameJob(*r.spec, std::nullopt, one, stop), 0);
  EXPECT_EQ(runs, 1);
}

}  // namespace
}  // namespace volstyle::jobs
