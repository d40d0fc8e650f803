#include "vk/device_selection.hpp"

#include <algorithm>
#include <cctype>
#include <cstdlib>

#include <fmt/format.h>

namespace volstyle::vk {

namespace {

std::string lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return std::tolower(c); });
  return s;
}

std::string trim(const std::string& s) {
  std::size_t a = 0, b = s.size();
  while (a < b && std::isspace(static_cast<unsigned char>(s[a]))) ++a;
  while (b > a && std::isspace(static_cast<unsigned char>(s[b - 1]))) --b;
  return s.substr(a, b - a);
}

std::vector<std::string> splitCommas(const std::string& s) {
  std::vector<std::string> out;
  std::size_t start = 0;
  while (true) {
    const std::size_t c = s.find(',', start);
    out.push_back(trim(s.substr(start, c == std::string::npos ? std::string::npos : c - start)));
    if (c == std::string::npos) break;
    start = c + 1;
  }
  return out;
}

bool allDigits(const std::string& s) {
  return !s.empty() && s.size() <= 9 && std::all_of(s.begin(), s.end(), [](unsigned char c) { return std::isdigit(c); });
}

// Hex digits of a UUID written as 8-4-4-4-12 (dashes optional), lower case;
// nullopt if anything else is in it.
std::optional<std::string> uuidHex(const std::string& s) {
  std::string hex;
  for (char c : s) {
    if (c == '-') continue;
    if (!std::isxdigit(static_cast<unsigned char>(c))) return std::nullopt;
    hex += static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  }
  if (hex.empty() || hex.size() > 32) return std::nullopt;
  return hex;
}

std::string stripPrefix(const std::string& s, const std::string& prefix) {
  return lower(s.substr(0, prefix.size())) == lower(prefix) ? s.substr(prefix.size()) : s;
}

bool hasPrefix(const std::string& s, const std::string& prefix) { return lower(s.substr(0, prefix.size())) == lower(prefix); }

std::string describeDevice(const DeviceReport& d) { return fmt::format("[{}] {} ({}, {})", d.index, d.name, d.type, d.uuid); }

std::string everyDevice(const std::vector<DeviceReport>& devices, bool allowCpu) {
  if (devices.empty()) return "\n  (no Vulkan devices found; is mesa-vulkan-drivers or a GPU driver installed?)";
  std::string s;
  for (const auto& d : devices) {
    s += "\n  " + describeDevice(d) + ": ";
    if (d.usable) s += d.type == "cpu" && !allowCpu ? "usable, but CPU devices are not allowed (allow_cpu_fallback false / --no-cpu-fallback)" : "usable";
    for (std::size_t k = 0; k < d.rejectReasons.size(); ++k) s += (k ? "; " : "") + d.rejectReasons[k];
  }
  return s;
}

int typeRank(const std::string& type) {  // lower is preferred by "auto"
  if (type == "discrete") return 0;
  if (type == "integrated") return 1;
  if (type == "virtual") return 2;
  if (type == "cpu") return 3;
  return 4;
}

// The best usable device of `devices` that is not a CPU, or any usable CPU one.
std::optional<uint32_t> best(const std::vector<DeviceReport>& devices, bool cpu) {
  std::optional<uint32_t> chosen;
  for (const auto& d : devices) {
    if (!d.usable || (d.type == "cpu") != cpu) continue;
    if (!chosen || typeRank(d.type) < typeRank(devices[*chosen].type)) chosen = d.index;
  }
  return chosen;
}

// Parse one list in CUDA_VISIBLE_DEVICES' grammar ("CUDA<n>" too for HTCondor).
FarmAssignment parseList(const std::string& variable, const std::string& value, bool condor) {
  FarmAssignment a{variable, value, {}, {}};
  const std::string v = trim(value);
  if (v.empty() || v == "NoDevFiles") return a;  // no GPU for this task (Slurm writes NoDevFiles without device files)
  const auto items = splitCommas(v);
  for (std::size_t i = 0; i < items.size(); ++i) {
    const std::string& t = items[i];
    AssignedGpu g;
    g.text = t;
    std::string digits = condor && hasPrefix(t, "CUDA") ? t.substr(4) : t;
    if (allDigits(digits)) {
      g.kind = AssignedGpu::Kind::Index;
      g.index = std::stoi(digits);
    } else if (hasPrefix(t, "MIG-")) {
      g.kind = AssignedGpu::Kind::Mig;
    } else if (auto hex = uuidHex(stripPrefix(t, "GPU-")); hex && hasPrefix(t, "GPU-")) {
      g.kind = AssignedGpu::Kind::Uuid;
      g.uuidHex = *hex;
    } else {
      // CUDA's rule: an invalid entry hides itself and everything after it.
      std::string rest;
      for (std::size_t k = i; k < items.size(); ++k) rest += (k > i ? "," : "") + items[k];
      a.notes.push_back(fmt::format("{}: \"{}\" is not an index or a GPU-/MIG- UUID; like CUDA, volstyle ignores it "
                                    "and every entry after it (\"{}\")",
                                    variable, t, rest));
      break;
    }
    a.gpus.push_back(g);
  }
  return a;
}

// NVIDIA Vulkan devices in CUDA index order (see the header).
std::vector<uint32_t> nvidiaOrder(const std::vector<DeviceReport>& devices, std::vector<std::string>& notes,
                                  const FarmEnvironment& env) {
  std::vector<uint32_t> nv;
  for (const auto& d : devices)
    if (d.vendorId == kVendorNvidia) nv.push_back(d.index);
  const bool allPci = std::all_of(nv.begin(), nv.end(), [&](uint32_t i) { return !devices[i].pciBusId.empty(); });
  if (nv.size() > 1 && !allPci)
    notes.push_back("the NVIDIA driver gives no PCI addresses (VK_EXT_pci_bus_info): GPU indices follow Vulkan's "
                    "enumeration order, which may differ from CUDA's; assign GPUs by UUID");
  if (allPci)
    std::stable_sort(nv.begin(), nv.end(), [&](uint32_t a, uint32_t b) { return devices[a].pciBusId < devices[b].pciBusId; });
  const bool mixed = std::any_of(nv.begin(), nv.end(), [&](uint32_t i) { return devices[i].name != devices[nv[0]].name; });
  if (mixed && env.cudaDeviceOrder.value_or("") != "PCI_BUS_ID")
    notes.push_back("the NVIDIA GPUs differ and CUDA_DEVICE_ORDER is not PCI_BUS_ID: CUDA's default order (fastest "
                    "first) may number them differently from the PCI order volstyle uses for indices; set "
                    "CUDA_DEVICE_ORDER=PCI_BUS_ID or assign GPUs by UUID");
  return nv;
}

// The devices whose UUID starts with `hex` (a prefix as CUDA allows, or whole).
std::vector<uint32_t> byUuid(const std::vector<DeviceReport>& devices, const std::string& hex) {
  std::vector<uint32_t> out;
  for (const auto& d : devices) {
    const auto dh = uuidHex(d.uuid);
    if (dh && dh->compare(0, hex.size(), hex) == 0) out.push_back(d.index);
  }
  return out;
}

// Falls back to a CPU device when allowed; otherwise a failure naming `why`.
DeviceChoice fallback(const std::vector<DeviceReport>& devices, const SelectionRequest& req, DeviceChoice c,
                      const std::string& why) {
  if (req.allowCpu) {
    if (auto cpu = best(devices, true)) {
      c.index = cpu;
      c.cpuFallback = true;
      c.reason = fmt::format("{}; falling back to the CPU device {} because CPU fallback is allowed "
                             "(allow_cpu_fallback / --allow-cpu)",
                             why, describeDevice(devices[*cpu]));
      return c;
    }
  }
  c.failure = fmt::format("{}{}:{}", why,
                          req.allowCpu ? "; no usable CPU device to fall back to either"
                                       : "; CPU fallback is not allowed (allow_cpu_fallback false / --no-cpu-fallback)",
                          everyDevice(devices, req.allowCpu));
  return c;
}

DeviceChoice explicitChoice(const std::vector<DeviceReport>& devices, const SelectionRequest& req, DeviceChoice c) {
  const std::string& sel = req.selector;
  std::vector<uint32_t> matches;
  std::string kind;
  if (allDigits(sel)) {
    kind = "Vulkan device index";
    const int i = std::stoi(sel);
    if (i >= 0 && static_cast<std::size_t>(i) < devices.size()) matches.push_back(static_cast<uint32_t>(i));
  } else if (auto hex = uuidHex(stripPrefix(sel, "GPU-")); hex && (hasPrefix(sel, "GPU-") || hex->size() >= 8)) {
    kind = "UUID";
    if (hex->size() >= 8) matches = byUuid(devices, *hex);
  }
  if (kind.empty()) {
    kind = "name";
    for (const auto& d : devices)
      if (lower(d.name).find(lower(sel)) != std::string::npos) matches.push_back(d.index);
  }
  const std::string what = fmt::format("{} '{}'", req.selectorOrigin, sel);
  if (kind == "UUID" && matches.size() > 1)
    return fallback(devices, req, c, fmt::format("{} is an ambiguous UUID prefix ({} devices match)", what, matches.size()));
  // A name may match several devices (two identical GPUs): the first usable one.
  for (uint32_t m : matches) {
    if (!devices[m].usable) continue;
    c.index = m;
    c.reason = fmt::format("selected by {} ({} match)", what, kind);
    return c;
  }
  if (matches.empty()) return fallback(devices, req, c, fmt::format("no device matches {} (by {})", what, kind));
  return fallback(devices, req, c,
                  fmt::format("{} matches {} but it is not usable", what, describeDevice(devices[matches.front()])));
}

DeviceChoice farmChoice(const std::vector<DeviceReport>& devices, const SelectionRequest& req, DeviceChoice c,
                        const FarmAssignment& a) {
  const std::string what = fmt::format("farm assignment {}=\"{}\"", a.variable, a.value);
  c.notes.insert(c.notes.end(), a.notes.begin(), a.notes.end());
  if (a.gpus.empty()) return fallback(devices, req, c, what + " gives this task no GPU");
  std::vector<uint32_t> nvidia;
  bool ordered = false;
  std::vector<std::string> skipped;
  for (const auto& g : a.gpus) {
    std::optional<uint32_t> m;
    if (g.kind == AssignedGpu::Kind::Mig) {
      skipped.push_back(g.text + ": a MIG instance, which Vulkan cannot use (NVIDIA exposes MIG to CUDA only)");
      continue;
    }
    if (g.kind == AssignedGpu::Kind::Index) {
      if (!ordered) {
        nvidia = nvidiaOrder(devices, c.notes, req.farm);
        ordered = true;
      }
      if (static_cast<std::size_t>(g.index) < nvidia.size()) m = nvidia[g.index];
      else
        skipped.push_back(fmt::format("{}: no NVIDIA Vulkan device with that index ({} NVIDIA device(s) found)", g.text,
                                      nvidia.size()));
    } else {
      const auto ms = byUuid(devices, g.uuidHex);
      if (ms.size() == 1) m = ms.front();
      else skipped.push_back(ms.empty() ? g.text + ": no Vulkan device has that UUID"
                                        : fmt::format("{}: ambiguous UUID prefix ({} devices)", g.text, ms.size()));
    }
    if (!m) continue;
    if (!devices[*m].usable) {
      skipped.push_back(g.text + ": " + describeDevice(devices[*m]) + " is not usable");
      continue;
    }
    for (const auto& s : skipped) c.notes.push_back(what + ": skipped " + s);
    c.index = m;
    c.reason = fmt::format("{}: entry \"{}\" is {}", what, g.text, describeDevice(devices[*m]));
    return c;
  }
  std::string why = what + " matches no usable Vulkan GPU";
  for (const auto& s : skipped) why += "; " + s;
  return fallback(devices, req, c, why);
}

}  // namespace

FarmEnvironment FarmEnvironment::fromProcess() {
  auto get = [](const char* name) -> std::optional<std::string> {
    const char* v = std::getenv(name);
    return v ? std::optional<std::string>(v) : std::nullopt;
  };
  FarmEnvironment e;
  e.cudaVisibleDevices = get("CUDA_VISIBLE_DEVICES");
  e.cudaDeviceOrder = get("CUDA_DEVICE_ORDER");
  e.slurmStepGpus = get("SLURM_STEP_GPUS");
  e.slurmJobGpus = get("SLURM_JOB_GPUS");
  e.condorAssignedGpus = get("_CONDOR_AssignedGPUs");
  return e;
}

std::vector<std::string> FarmEnvironment::describe() const {
  std::vector<std::string> out;
  auto add = [&](const char* name, const std::optional<std::string>& v) {
    if (v) out.push_back(fmt::format("{}={}", name, *v));
  };
  add("CUDA_VISIBLE_DEVICES", cudaVisibleDevices);
  add("CUDA_DEVICE_ORDER", cudaDeviceOrder);
  add("SLURM_STEP_GPUS", slurmStepGpus);
  add("SLURM_JOB_GPUS", slurmJobGpus);
  add("_CONDOR_AssignedGPUs", condorAssignedGpus);
  return out;
}

std::optional<FarmAssignment> farmAssignment(const FarmEnvironment& env) {
  if (env.cudaVisibleDevices) return parseList("CUDA_VISIBLE_DEVICES", *env.cudaVisibleDevices, false);
  if (env.slurmStepGpus) return parseList("SLURM_STEP_GPUS", *env.slurmStepGpus, false);
  if (env.slurmJobGpus) return parseList("SLURM_JOB_GPUS", *env.slurmJobGpus, false);
  if (env.condorAssignedGpus) return parseList("_CONDOR_AssignedGPUs", *env.condorAssignedGpus, true);
  return std::nullopt;
}

DeviceChoice chooseDevice(const std::vector<DeviceReport>& devices, const SelectionRequest& req) {
  DeviceChoice c;
  const std::string sel = trim(req.selector);
  const std::optional<FarmAssignment> farm = req.useFarmAssignment ? farmAssignment(req.farm) : std::nullopt;
  if (!sel.empty() && lower(sel) != "auto") {
    if (farm)
      c.notes.push_back(fmt::format("ignoring the farm assignment {}=\"{}\": {} '{}' was given explicitly",
                                    farm->variable, farm->value, req.selectorOrigin, sel));
    SelectionRequest r = req;
    r.selector = sel;
    return explicitChoice(devices, r, c);
  }
  if (farm) return farmChoice(devices, req, c, *farm);
  if (auto gpu = best(devices, false)) {
    c.index = gpu;
    c.reason = fmt::format("auto: most capable usable device type ({})", devices[*gpu].type);
    return c;
  }
  return fallback(devices, req, c, "auto: no usable GPU");
}

std::string formatPciBusId(uint32_t domain, uint32_t bus, uint32_t device, uint32_t function) {
  return fmt::format("{:04x}:{:02x}:{:02x}.{:x}", domain, bus, device, function);
}

}  // namespace volstyle::vk
