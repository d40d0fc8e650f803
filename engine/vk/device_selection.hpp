#pragma once
// Which Vulkan device a task runs on, and why: a pure function over the
// device list (DeviceReport, from vk::Context::listDevices) and the farm's
// environment, so the policy is testable with fake NVIDIA devices.
//
// Precedence:
//   1. An explicit selector (job "device", or --device): a Vulkan device index
//      as `volstyle devices` lists it, a UUID (8-4-4-4-12 hex, optionally with
//      nvidia-smi's "GPU-" prefix; a unique prefix of at least 8 hex digits is
//      enough, as in CUDA), or a case-insensitive substring of the name. A farm
//      assignment that is also present is ignored with a note.
//   2. The farm's GPU assignment, first of:
//        CUDA_VISIBLE_DEVICES   indices, GPU-<uuid> (prefixes allowed), MIG-...;
//                               "" (set but empty) = this task has no GPU
//        SLURM_STEP_GPUS, SLURM_JOB_GPUS   indices (Slurm also sets CUDA_VISIBLE_DEVICES)
//        _CONDOR_AssignedGPUs   HTCondor: CUDA<n> or GPU-<uuid>
//      As in CUDA, parsing stops at the first entry that is not an index or a
//      UUID. The first listed GPU that maps to a usable Vulkan device is used.
//      * UUIDs: NVIDIA's Vulkan deviceUUID is the CUDA / nvidia-smi UUID
//        (the 16 bytes after "GPU-").
//      * Indices count NVIDIA Vulkan devices (vendor 0x10de) in PCI bus order
//        (VK_EXT_pci_bus_info), which is nvidia-smi's order and CUDA's with
//        CUDA_DEVICE_ORDER=PCI_BUS_ID. CUDA's default order (FASTEST_FIRST)
//        agrees on nodes with identical GPUs; on mixed nodes without
//        PCI_BUS_ID a note says the mapping may differ. Without PCI addresses
//        Vulkan's enumeration order is used, with a note.
//      * MIG instances cannot be used: NVIDIA's graphics/Vulkan drivers do not
//        expose MIG instances, only CUDA does. They count as unmatched.
//   3. auto: the most capable usable device: discrete, integrated, virtual, CPU.
//
// CPU fallback: when 1 or 2 finds no usable device, or 3 finds no GPU, a CPU
// device (lavapipe) is used only when allowCpu is set (job
// allow_cpu_fallback, --allow-cpu / --no-cpu-fallback); the choice says so
// (cpuFallback, reason). Otherwise there is no choice and `failure` lists
// every device and why it was not taken (Context raises NoUsableDevice: exit 4).

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "vk/context.hpp"

namespace volstyle::vk {

inline constexpr uint32_t kVendorNvidia = 0x10de;

/// The environment variables that carry a farm's GPU assignment; unset ones are nullopt.
struct FarmEnvironment {
  std::optional<std::string> cudaVisibleDevices;  ///< CUDA_VISIBLE_DEVICES
  std::optional<std::string> cudaDeviceOrder;     ///< CUDA_DEVICE_ORDER
  std::optional<std::string> slurmStepGpus;       ///< SLURM_STEP_GPUS
  std::optional<std::string> slurmJobGpus;        ///< SLURM_JOB_GPUS
  std::optional<std::string> condorAssignedGpus;  ///< _CONDOR_AssignedGPUs

  static FarmEnvironment fromProcess();
  /// "NAME=value" for every variable that is set ("NAME=" when empty).
  std::vector<std::string> describe() const;
};

/// One entry of a farm assignment.
struct AssignedGpu {
  enum class Kind { Index, Uuid, Mig };
  Kind kind = Kind::Index;
  int index = 0;         ///< Kind::Index
  std::string uuidHex;   ///< Kind::Uuid: lower-case hex digits, no dashes (maybe a prefix)
  std::string text;      ///< as written
};

struct FarmAssignment {
  std::string variable;           ///< e.g. "CUDA_VISIBLE_DEVICES"
  std::string value;              ///< its value as set
  std::vector<AssignedGpu> gpus;  ///< empty: the task was given no GPU
  std::vector<std::string> notes; ///< entries ignored and why
};

/// The assignment the environment makes, by the precedence above; nullopt
/// when no variable is set.
std::optional<FarmAssignment> farmAssignment(const FarmEnvironment& env);

struct SelectionRequest {
  std::string selector;          ///< "" or "auto", else index / UUID / name substring
  std::string selectorOrigin = "device";  ///< for messages: "job device", "--device"
  bool allowCpu = true;
  bool useFarmAssignment = true;
  FarmEnvironment farm;
};

struct DeviceChoice {
  std::optional<uint32_t> index;   ///< DeviceReport::index of the chosen device
  std::string reason;              ///< one line: which rule chose it
  bool cpuFallback = false;        ///< a CPU device because nothing better was allowed or found
  std::vector<std::string> notes;  ///< things to warn about (ignored assignment, order caveats, skipped GPUs)
  std::string failure;             ///< when !index: why, with every device and why not
  bool ok() const { return index.has_value(); }
};

/// The policy. `devices` in Vulkan enumeration order (index = position).
DeviceChoice chooseDevice(const std::vector<DeviceReport>& devices, const SelectionRequest& request);

/// "dddd:bb:dd.f" from VK_EXT_pci_bus_info's fields.
std::string formatPciBusId(uint32_t domain, uint32_t bus, uint32_t device, uint32_t function);

}  // namespace volstyle::vk
