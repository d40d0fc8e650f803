// The engine-backed executor: runs one resolved job (render or stylize) on the
// Vulkan engine and writes its outputs (jobs/job_outputs.hpp lists them). With
// jobs/engine_bridge.hpp (spec types -> engine types) it is the only part of
// jobs/ that links the engine (target volstyle_runner), so the spool and spec
// code stay testable without a device.
#pragma once

#include "jobs/engine_bridge.hpp"
#include "jobs/executor.hpp"

namespace volstyle::jobs {

JobExecutor makeEngineExecutor();

}  // namespace volstyle::jobs
