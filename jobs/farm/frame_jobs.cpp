#include "jobs/farm/frame_jobs.hpp"

#include <unistd.h>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "jobs/service/exit_codes.hpp"
#include "jobs/farm/frames.hpp"

namespace volstyle::jobs {

namespace fs = std::filesystem;

namespace {

void substitute(fs::path& p, int frame) {
  if (!p.empty()) p = fs::path(substituteFrame(p.string(), frame));
}

void substitute(CameraSpec& c, int frame) {
  if (c.form == CameraSpec::Form::FromExr) substitute(c.exrFile, frame);
}

}  // namespace

std::vector<int> framesOf(const JobSpec& spec) {
  if (!spec.frames) return {};
  return parseFrameRange(*spec.frames).frames;
}

JobSpec specForFrame(const JobSpec& spec, int frame) {
  JobSpec s = spec;
  s.frames.reset();
  s.frame = frame;
  substitute(s.volume.file, frame);
  if (s.lighting.environment) substitute(s.lighting.environment->file, frame);
  for (auto& v : s.views) {
    substitute(v.camera, frame);
    if (v.target) substitute(v.target->file, frame);
    if (v.weight.kind == WeightSpec::Kind::Image) substitute(v.weight.file, frame);
  }
  if (s.solve)
    for (auto& m : s.solve->masks) {
      substitute(m.camera, frame);
      substitute(m.file, frame);
    }
  substitute(s.outputs.directory, frame);
  return s;
}

fs::path frameOutputPattern(const fs::path& dir) {
  if (hasFramePattern(dir.string())) return dir;
  return dir / "####";
}

std::vector<int> missingFrameFiles(const fs::path& pattern, const std::vector<int>& frames) {
  std::vector<int> missing;
  for (int f : frames) {
    const fs::path p(substituteFrame(pattern.string(), f));
    std::error_code ec;
    if (!fs::is_regular_file(p, ec) || ::access(p.c_str(), R_OK) != 0) missing.push_back(f);
  }
  return missing;
}

std::string missingFramesMessage(const std::string& written, const fs::path& resolvedPattern,
                                 const std::vector<int>& missing) {
  constexpr std::size_t kNamesShown = 3;
  std::string names;
  for (std::size_t i = 0; i < missing.size() && i < kNamesShown; ++i)
    names += (i ? ", " : "") + fs::path(substituteFrame(written, missing[i])).filename().string();
  if (missing.size() > kNamesShown) names += ", ...";
  const std::string where =
      fs::path(written) == resolvedPattern ? std::string{} : " (looked for " + resolvedPattern.string() + ")";
  return fmt::format("{} {} missing: {}{}", missing.size() == 1 ? "frame" : "frames", compactFrameList(missing), names,
                     where);
}

int runFrameJob(const JobSpec& spec, std::optional<int> onlyFrame, const std::function<int(const JobSpec&)>& runOne,
                const std::atomic<bool>& stop) {
  if (!spec.frames) {
    if (onlyFrame) {
      spdlog::error("job {}: --frame {} given, but the job has no \"frames\" range (exit 2)", spec.jobId, *onlyFrame);
      return toInt(ExitCode::InvalidSpec);
    }
    return runOne(spec);
  }
  const std::vector<int> frames = framesOf(spec);
  if (onlyFrame) {
    if (!std::binary_search(frames.begin(), frames.end(), *onlyFrame)) {
      spdlog::error("job {}: frame {} is not in its frames \"{}\" ({} frame(s): {}) (exit 2)", spec.jobId, *onlyFrame,
                    *spec.frames, frames.size(), compactFrameList(frames));
      return toInt(ExitCode::InvalidSpec);
    }
    spdlog::info("job {}: frame {} of \"{}\"", spec.jobId, *onlyFrame, *spec.frames);
    return runOne(specForFrame(spec, *onlyFrame));
  }
  spdlog::info("job {}: {} frame(s) \"{}\", run one after another, each published on its own", spec.jobId,
               frames.size(), *spec.frames);
  int first = 0;
  std::vector<int> failed;
  for (std::size_t i = 0; i < frames.size(); ++i) {
    if (stop.load()) {
      spdlog::error("job {}: stopped before frame {} ({} of {} not run)", spec.jobId, frames[i], frames.size() - i, frames.size());
      return toInt(ExitCode::Failure);
    }
    spdlog::info("job {}: frame {} ({} of {})", spec.jobId, frames[i], i + 1, frames.size());
    const int rc = runOne(specForFrame(spec, frames[i]));
    if (rc != 0) {
      failed.push_back(frames[i]);
      if (first == 0) first = rc;
    }
  }
  if (!failed.empty())
    spdlog::error("job {}: {} of {} frame(s) failed: {} (exit {} of the first)", spec.jobId, failed.size(), frames.size(),
                  compactFrameList(failed), first);
  return first;
}

}  // namespace volstyle::jobs
