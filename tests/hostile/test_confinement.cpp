// Path confinement and the size parser, in-process (fast).
#include "jobs/guards/confinement.hpp"
#include "jobs/guards/resource_limits.hpp"

#include <gtest/gtest.h>
#include <sys/stat.h>
#include <unistd.h>

#include <fstream>

namespace {

namespace fs = std::filesystem;
using namespace volstyle::jobs;

struct Tree {
  fs::path root = fs::temp_directory_path() / ("volstyle_confine_" + std::to_string(::getpid()));
  Tree() {
    fs::remove_all(root);
    fs::create_directories(root / "in/sub");
    fs::create_directories(root / "out");
    fs::create_directories(root / "secret");
    std::ofstream(root / "in/a.vdb") << "x";
    std::ofstream(root / "secret/s.vdb") << "x";
    fs::create_symlink(root / "secret/s.vdb", root / "in/link.vdb");
    fs::create_directory_symlink(root / "secret", root / "in/sub/up");
    fs::create_directory_symlink(root / "secret", root / "out/esc");
    ::mkfifo((root / "in/fifo").c_str(), 0644);
  }
  ~Tree() { fs::remove_all(root); }
  PathPolicy policy() const { return PathPolicy::fromRoots({root / "in"}, {root / "out"}, {root / "out/spool"}); }
};

TEST(Confinement, ChecksThePathAfterResolvingSymlinksAndDotDot) {
  Tree t;
  const PathPolicy p = t.policy();
  std::string why;
  EXPECT_TRUE(inputAllowed(t.root / "in/a.vdb", p));
  EXPECT_TRUE(inputAllowed(t.root / "in/not_yet_there.vdb", p));  // may be produced later; still inside
  EXPECT_FALSE(inputAllowed(t.root / "in/../secret/s.vdb", p, &why));
  EXPECT_NE(why.find("outside the allowed input roots"), std::string::npos) << why;
  EXPECT_FALSE(inputAllowed(t.root / "in/link.vdb", p, &why));
  EXPECT_NE(why.find("resolves to " + (t.root / "secret/s.vdb").string()), std::string::npos) << why;
  EXPECT_FALSE(inputAllowed(t.root / "in/sub/up/s.vdb", p, &why));
  // ".." after a symlinked directory is applied to the real directory (realpath), not lexically.
  EXPECT_FALSE(inputAllowed(t.root / "in/sub/up/../secret/s.vdb", p));
  EXPECT_FALSE(inputAllowed("/etc/passwd", p));
  // A prefix of a root's name is not inside the root.
  fs::create_directories(t.root / "in2");
  EXPECT_FALSE(inputAllowed(t.root / "in2/x.vdb", p));
  // Not a regular file: opening a FIFO would block the worker for good.
  EXPECT_FALSE(inputAllowed(t.root / "in/fifo", p, &why));
  EXPECT_NE(why.find("not a regular file"), std::string::npos) << why;
}

TEST(Confinement, OutputsStayStrictlyBelowAnOutputRootAndOutOfTheSpool) {
  Tree t;
  const PathPolicy p = t.policy();
  std::string why;
  EXPECT_TRUE(outputAllowed(t.root / "out/job1", p));
  EXPECT_FALSE(outputAllowed(t.root / "out", p, &why));
  EXPECT_NE(why.find("not the root itself"), std::string::npos) << why;
  EXPECT_FALSE(outputAllowed(t.root / "out/esc/x", p, &why));
  EXPECT_FALSE(outputAllowed(t.root / "out/spool/new/x", p, &why));
  EXPECT_NE(why.find("may not write"), std::string::npos) << why;
  EXPECT_FALSE(outputAllowed(t.root / "in/x", p));
  EXPECT_TRUE(outputAllowed("/anything", PathPolicy{}));  // off: everything allowed
}

TEST(Confinement, ConfinedSpecRunsOnResolvedPathsAndErrorsNameTheField) {
  Tree t;
  JobSpec s;
  s.jobId = "j";
  s.task = Task::Render;
  s.volume.file = t.root / "in/sub/../a.vdb";
  s.outputs.directory = t.root / "out/j";
  ConfinedJob ok = confineJobPaths(s, t.policy(), "j.json");
  ASSERT_TRUE(ok.spec) << (ok.errors.empty() ? "" : ok.errors.front().format());
  EXPECT_EQ(ok.spec->volume.file, t.root / "in/a.vdb");

  s.volume.file = t.root / "in/link.vdb";
  s.views.push_back(ViewSpec{"v", CameraSpec{}, TargetSpec{t.root / "secret/s.vdb", ""}, WeightSpec{}});
  s.outputs.directory = t.root / "secret/out";
  ConfinedJob bad = confineJobPaths(s, t.policy(), "j.json");
  ASSERT_FALSE(bad.spec);
  ASSERT_EQ(bad.errors.size(), 3u);
  EXPECT_EQ(bad.errors[0].pointer, "/volume/file");
  EXPECT_EQ(bad.errors[1].pointer, "/views/0/target/file");
  EXPECT_EQ(bad.errors[2].pointer, "/outputs/directory");
  EXPECT_NE(bad.errors[0].format().find("j.json: /volume/file: input outside"), std::string::npos) << bad.errors[0].format();
}

TEST(Confinement, RootsMustExist) {
  EXPECT_THROW(PathPolicy::fromRoots({"/no/such/root"}, {}), std::invalid_argument);
}

TEST(ResourceLimits, ByteSizes) {
  EXPECT_EQ(parseByteSize("8G", "x"), 8ull << 30);
  EXPECT_EQ(parseByteSize("512MiB", "x"), 512ull << 20);
  EXPECT_EQ(parseByteSize("1.5k", "x"), 1536u);
  EXPECT_EQ(parseByteSize("1000", "x"), 1000u);
  EXPECT_EQ(parseByteSize("0", "x"), 0u);
  EXPECT_THROW(parseByteSize("lots", "--max-host-memory"), std::invalid_argument);
  EXPECT_THROW(parseByteSize("5 parsecs", "--max-host-memory"), std::invalid_argument);
  EXPECT_THROW(parseByteSize("-1G", "--max-host-memory"), std::invalid_argument);
  EXPECT_EQ(formatBytes(3ull << 30), "3.0 GiB");
}

// A stylize job with one 256² view and the solve's defaults, for the estimates.
JobSpec stylizeJobWithOneView() {
  JobSpec s;
  s.task = Task::Stylize;
  s.solve = SolveSpec{};
  ViewSpec v;
  v.camera.width = v.camera.height = 256;
  s.views = {v};
  return s;
}

TEST(ResourceLimits, EstimateGrowsWithTheJobAndSaturates) {
  JobSpec s = stylizeJobWithOneView();
  VolumeFootprint small{.bricks = 64, .boxBricks = 64, .activeVoxels = 64 * 512, .vdbTreeBytes = 64 * 2148};
  VolumeFootprint big = small;
  big.bricks *= 8;
  big.boxBricks *= 8;
  const MemoryEstimate a = estimateMemory(s, small), b = estimateMemory(s, big);
  EXPECT_GT(b.deviceBytes, a.deviceBytes);
  EXPECT_GT(b.hostBytes, a.hostBytes);
  VolumeFootprint absurd{.bricks = 1ull << 60, .boxBricks = 1ull << 62};
  const MemoryEstimate c = estimateMemory(s, absurd);
  EXPECT_GT(c.deviceBytes, 1ull << 62);  // saturates, never wraps to something small
  ResourceLimits l;
  l.maxDeviceBytes = 1ull << 30;
  const auto why = exceededLimit(c, l);
  ASSERT_TRUE(why);
  EXPECT_NE(why->find("--max-device-memory"), std::string::npos) << *why;
  EXPECT_FALSE(exceededLimit(a, ResourceLimits{}));
}

// render.solve_refinement f solves on up to f^3 the stored voxels: the
// estimate counts that grid (at least the f^3 volume's device fields) and the
// input beside it, so a refined job is refused before it can exhaust a node.
TEST(ResourceLimits, EstimateCountsTheRefinedSolveGrid) {
  JobSpec s = stylizeJobWithOneView();
  const VolumeFootprint input{.bricks = 64, .boxBricks = 64, .activeVoxels = 64 * 512, .vdbTreeBytes = 64 * 2148};
  VolumeFootprint eightTimes = input;
  eightTimes.bricks *= 8, eightTimes.boxBricks *= 8, eightTimes.activeVoxels *= 8;
  const MemoryEstimate plain = estimateMemory(s, input), asIfEight = estimateMemory(s, eightTimes);
  s.render.solveRefinement = 2;
  const MemoryEstimate refined = estimateMemory(s, input);
  EXPECT_GE(refined.deviceBytes, asIfEight.deviceBytes);
  EXPECT_GT(refined.hostBytes, asIfEight.hostBytes) << "the input's fields are held beside the refined grid's";
  EXPECT_GT(refined.deviceBytes, plain.deviceBytes);
}

}  // namespace
