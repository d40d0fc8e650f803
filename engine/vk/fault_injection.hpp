// Test seam for device faults that lavapipe never produces on its own.
//
// VOLSTYLE_INJECT_FAULT, read once per process, is a comma-separated list of
//   device_lost@N            the N-th queue submission of this process (1-based)
//                            fails with VK_ERROR_DEVICE_LOST
//   out_of_device_memory@N   the N-th device-memory allocation of this process
//                            fails with VK_ERROR_OUT_OF_DEVICE_MEMORY
//   crash@N                  the N-th queue submission raises SIGSEGV: the
//                            process dies as of a driver or parser crash
//                            (for the worker's crash notes, jobs/service/crash_note.hpp)
//   no_float_atomics         every device reports shaderBufferFloat32AtomicAdd
//                            as unsupported (so none is usable)
// Each @N fault fires once: a long-lived worker hits it in one job and the jobs
// after it run normally, which is what a transient device fault looks like.
// The hooks throw Vulkan-Hpp's own error types so that the production code that
// translates real errors (context.cpp, buffer.cpp) is what the tests exercise.
// Unset (the normal case) every hook is one relaxed atomic load.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

namespace volstyle::vk::faults {

inline constexpr const char* kEnvironmentVariable = "VOLSTYLE_INJECT_FAULT";

enum class Kind { DeviceLost, OutOfDeviceMemory, Crash, NoFloatAtomics };

struct Fault {
  Kind kind;
  uint64_t at = 0;  // 1-based event count for DeviceLost / OutOfDeviceMemory; 0 otherwise
};

// Parse a VOLSTYLE_INJECT_FAULT value; throws SettingError naming the variable
// and the bad item. Empty text: no faults.
std::vector<Fault> parse(std::string_view text);

// Called before every queue submission; throws ::vk::DeviceLostError when a
// device_lost fault is due, raises SIGSEGV when a crash fault is.
void beforeSubmit();
// Called before every device-memory allocation; throws
// ::vk::OutOfDeviceMemoryError when an out_of_device_memory fault is due.
void beforeAllocate();
// Whether device descriptions should report the float atomics as missing.
bool hideFloatAtomics();

// Replace the plan read from the environment and reset the counters (for
// in-process tests).
void setForTesting(std::vector<Fault> faults);

}  // namespace volstyle::vk::faults
