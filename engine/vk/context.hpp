// Headless Vulkan context: instance, device selection with reasons, one compute
// queue, optional Khronos validation that records every message.
#pragma once

#include <vulkan/vulkan_raii.hpp>

#include <cstdint>
#include <atomic>
#include <functional>
#include <mutex>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

namespace volstyle::vk {

// Raised when no device can be used; what() lists every device and why it was
// rejected. Farm exit code 4 maps to this.
class NoUsableDevice : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct DeviceReport {
  uint32_t index = 0;
  std::string name;
  std::string type;        // discrete, integrated, virtual, cpu, other
  std::string uuid;        // deviceUUID as 8-4-4-4-12 hex
  std::string driver;      // driver name and info
  std::string apiVersion;
  uint64_t maxStorageBufferRange = 0;
  uint64_t maxMemoryAllocationSize = 0;
  uint32_t subgroupSize = 0;
  uint32_t vendorId = 0;   // PCI vendor: 0x10de NVIDIA, 0x1002 AMD, 0x8086 Intel; lavapipe 0x10005 (Mesa)
  // PCI address from VK_EXT_pci_bus_info as "dddd:bb:dd.f"; empty when the
  // driver does not offer it (lavapipe). Orders NVIDIA devices like CUDA's PCI_BUS_ID.
  std::string pciBusId;
  bool usable = false;
  std::vector<std::string> rejectReasons;  // empty when usable
};

struct ContextOptions {
  // Empty or "auto": discrete GPU, then integrated, then virtual, then CPU.
  // Otherwise a device index, a UUID, or a case-insensitive name substring.
  std::string deviceSelector;
  bool allowCpu = true;      // whether "auto" may fall back to a CPU device (lavapipe)
  bool validation = false;   // enable VK_LAYER_KHRONOS_validation and record messages
  // Honour the farm's GPU assignment (CUDA_VISIBLE_DEVICES, SLURM_*_GPUS, ...)
  // when deviceSelector is auto; see vk/device_selection.hpp for the policy.
  bool useFarmAssignment = true;
};

class Context {
 public:
  explicit Context(const ContextOptions& options = {});
  Context(const Context&) = delete;
  Context& operator=(const Context&) = delete;
  ~Context();

  // Every physical device with its properties and, if unusable, why.
  static std::vector<DeviceReport> listDevices();

  const ::vk::raii::Device& device() const { return device_; }
  const ::vk::raii::PhysicalDevice& physicalDevice() const { return physical_; }
  const ::vk::raii::Queue& queue() const { return queue_; }
  uint32_t queueFamily() const { return queueFamily_; }
  const DeviceReport& selected() const { return selected_; }
  const std::string& selectionReason() const { return selectionReason_; }

  // Record with `record`, submit, and wait. Commands recorded here run in order
  // of the barriers the recorder inserts (see Recorder in kernel.hpp).
  // Throws volstyle::Interrupted instead of submitting once the stop flag is set.
  void submitAndWait(const std::function<void(const ::vk::raii::CommandBuffer&)>& record) const;

  // A flag (SIGTERM, the wall-clock limit) checked before every submission, so
  // that work split into short submissions (DeviceScene::computeInscatter)
  // stops within one of them. Null: never interrupted. Not owned.
  void setStopFlag(const std::atomic<bool>* stop) { stop_ = stop; }

  // Validation messages (warnings and errors) seen so far; empty without validation.
  std::vector<std::string> validationMessages() const;
  bool validationEnabled() const { return validation_; }

  uint32_t findMemoryType(uint32_t typeBits, ::vk::MemoryPropertyFlags wanted) const;

  // Whether shaders can read fields through uniform texel buffers bound by push
  // descriptors (VK_KHR_push_descriptor, and R32_UINT, R32_SFLOAT,
  // R32G32B32_SFLOAT and R32G32B32A32_SFLOAT as uniform texel buffers), and how
  // many texels one such buffer may hold. See MarchSettings::texelLoads.
  bool texelFieldLoads() const { return texelFieldLoads_; }
  uint64_t maxTexelBufferElements() const { return maxTexelBufferElements_; }
  uint64_t minTexelBufferOffsetAlignment() const { return minTexelBufferOffsetAlignment_; }

 private:
  static VKAPI_ATTR VkBool32 VKAPI_CALL onMessage(VkDebugUtilsMessageSeverityFlagBitsEXT severity,
                                                  VkDebugUtilsMessageTypeFlagsEXT types,
                                                  const VkDebugUtilsMessengerCallbackDataEXT* data, void* self);

  bool validation_ = false;
  const std::atomic<bool>* stop_ = nullptr;
  ::vk::raii::Context loader_;
  ::vk::raii::Instance instance_{nullptr};
  ::vk::raii::DebugUtilsMessengerEXT messenger_{nullptr};
  ::vk::raii::PhysicalDevice physical_{nullptr};
  ::vk::raii::Device device_{nullptr};
  ::vk::raii::Queue queue_{nullptr};
  ::vk::raii::CommandPool commandPool_{nullptr};
  uint32_t queueFamily_ = 0;
  DeviceReport selected_;
  std::string selectionReason_;
  ::vk::PhysicalDeviceMemoryProperties memoryProperties_;
  bool texelFieldLoads_ = false;
  uint64_t maxTexelBufferElements_ = 0;
  uint64_t minTexelBufferOffsetAlignment_ = 1;
  mutable std::mutex messagesMutex_;
  std::vector<std::string> messages_;
};

// Whether VOLSTYLE_VALIDATION=1 is set (tests set it; see tests/CMakeLists.txt).
bool validationRequestedByEnvironment();

}  // namespace volstyle::vk
