#pragma once
// Command-line overrides of a job's device choice (`run` and `serve`:
// --device, --allow-cpu, --no-cpu-fallback). They replace the spec's
// "device" / "allow_cpu_fallback" before the job runs, so the result
// manifest's resolved spec records what was used.

#include <optional>
#include <string>

#include "jobs/spec/spec.hpp"

namespace volstyle::jobs {

struct DeviceOverrides {
  std::optional<std::string> device;  ///< "auto", an index, a UUID or a name substring
  std::optional<bool> allowCpu;       ///< --allow-cpu (true) / --no-cpu-fallback (false)
};

inline void applyDeviceOverrides(JobSpec& spec, const DeviceOverrides& o) {
  if (o.device) spec.device = *o.device;
  if (o.allowCpu) spec.allowCpuFallback = *o.allowCpu;
}

}  // namespace volstyle::jobs
