// The engine-backed executor: runs one resolved job (render or stylize) on the
// Vulkan engine and writes its outputs (jobs/run/job_outputs.hpp lists them). With
// jobs/run/engine_bridge.hpp (spec types -> engine types) it is the only part of
// jobs/ that links the engine (target volstyle_runner), so the spool and spec
// code stay testable without a device.
#pragma once

#include "jobs/run/engine_bridge.hpp"
#include "jobs/service/executor.hpp"

namespace volstyle::jobs {

JobExecutor makeEngineExecutor();

}  // namespace volstyle::jobs
