#include "commands_frames.hpp"

#include <algorithm>
#include <iostream>
#include <memory>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "cli/base_option.hpp"
#include "jobs/service/exit_codes.hpp"
#include "jobs/farm/frame_jobs.hpp"
#include "jobs/farm/frames.hpp"
#include "jobs/spec/spec.hpp"

namespace volstyle::cli {

void addFramesCommand(CLI::App& app) {
  struct Args {
    std::string job, base;
    bool slurm = false;
  };
  auto a = std::make_shared<Args>();
  CLI::App* cmd = app.add_subcommand(
      "frames",
      "Print the frames of a frame job (its \"frames\" range), one number per line, ascending: each is one task "
      "(`volstyle run JOB.json --frame F`). A job without frames prints nothing. Input files are not checked "
      "(use `volstyle validate`), so this is fast enough for a farm submitter.");
  cmd->add_option("JOB.json", a->job, "The job spec")->required();
  addBaseOption(cmd, a->base);
  cmd->add_flag("--slurm-array", a->slurm,
                "Print one line in sbatch --array syntax instead (\"1-3,7\": runs of consecutive frames as A-B)");
  cmd->footer(
      "\nExamples:\n"
      "  volstyle frames jobs/examples/stylize_smoke_sequence.json\n"
      "  sbatch --array=$(volstyle frames job.json --slurm-array) --wrap 'volstyle run job.json --frame $SLURM_ARRAY_TASK_ID'\n"
      "Exit codes:\n  0  listed\n  2  invalid spec\n  3  the job file is missing\n");
  cmd->callback([a] {
    jobs::ParseOptions po;
    po.base = a->base;
    po.checkFiles = false;
    jobs::ParseResult r = jobs::parseJobFile(a->job, po);
    if (!r.spec) {
      for (const auto& d : r.report.diagnostics)
        if (d.severity == jobs::Diagnostic::Severity::Error) std::cerr << d.format() << "\n";
      throw CLI::RuntimeError(r.report.exitCode());
    }
    const std::vector<int> frames = jobs::framesOf(*r.spec);
    if (frames.empty()) {
      std::cerr << a->job << ": not a frame job (no \"frames\")\n";
      return;
    }
    if (a->slurm) {
      // compactFrameList's runs, without its truncation, are sbatch --array syntax.
      std::string list = jobs::compactFrameList(frames, frames.size());
      list.erase(std::remove(list.begin(), list.end(), ' '), list.end());
      std::cout << list << "\n";
    } else {
      for (int f : frames) std::cout << f << "\n";
    }
    std::cout.flush();
  });
}

}  // namespace volstyle::cli
