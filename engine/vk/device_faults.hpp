// Device faults a job can hit after its device was chosen: the device was lost
// (driver reset, GPU fell off the bus, watchdog) or it ran out of memory. Both
// are about this device, not the job spec: the job runner maps them to exit
// code 4 (retry, preferably on another node) and the worker keeps serving —
// every job builds its own vk::Context, so the next job gets a fresh device.
// Vulkan-Hpp's own ::vk::DeviceLostError / ::vk::OutOfDeviceMemoryError are
// translated into these where the engine submits work and allocates memory
// (context.cpp, buffer.cpp), so the message names what was being done.
#pragma once

#include <stdexcept>
#include <string>

namespace volstyle::vk {

class DeviceFault : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// VK_ERROR_DEVICE_LOST from a submission or a wait.
class DeviceLost : public DeviceFault {
 public:
  using DeviceFault::DeviceFault;
};

// VK_ERROR_OUT_OF_DEVICE_MEMORY (or OUT_OF_HOST_MEMORY) from an allocation.
class OutOfDeviceMemory : public DeviceFault {
 public:
  using DeviceFault::DeviceFault;
};

}  // namespace volstyle::vk
