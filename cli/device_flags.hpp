#pragma once
// --device, --allow-cpu and --no-cpu-fallback for `run` and `serve`: they
// override the job's "device" and "allow_cpu_fallback" (jobs/service/device_overrides.hpp).
// The selection policy itself is vk/device_selection.hpp.

#include <string>

#include <CLI/CLI.hpp>

#include "jobs/service/device_overrides.hpp"

namespace volstyle::cli {

struct DeviceFlags {
  std::string device;
  bool allowCpu = false, noCpuFallback = false;

  jobs::DeviceOverrides overrides() const {
    jobs::DeviceOverrides o;
    if (!device.empty()) o.device = device;
    if (allowCpu) o.allowCpu = true;
    if (noCpuFallback) o.allowCpu = false;
    return o;
  }
};

inline void addDeviceFlags(CLI::App* cmd, DeviceFlags& f) {
  cmd->add_option("--device", f.device,
                  "Vulkan device, overriding the job's \"device\": auto, an index (as `volstyle devices` lists them), "
                  "a UUID (GPU-<uuid> as nvidia-smi prints it, or a unique prefix) or a name substring. With auto "
                  "the farm's assignment (CUDA_VISIBLE_DEVICES, SLURM_STEP_GPUS/SLURM_JOB_GPUS, "
                  "_CONDOR_AssignedGPUs) is honoured");
  auto* allow = cmd->add_flag("--allow-cpu", f.allowCpu,
                              "Allow falling back to a CPU Vulkan device (lavapipe) when no GPU is usable, overriding "
                              "allow_cpu_fallback");
  auto* deny = cmd->add_flag("--no-cpu-fallback", f.noCpuFallback,
                             "Never fall back to a CPU device: no usable GPU fails with exit 4 (retry elsewhere), "
                             "overriding allow_cpu_fallback");
  allow->excludes(deny);
}

}  // namespace volstyle::cli
