#include "vk/context.hpp"
#include "core/errors.hpp"
#include "vk/device_selection.hpp"

#include "vk/device_faults.hpp"
#include "vk/fault_injection.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <cctype>
#include <cstdlib>
#include <fmt/format.h>

namespace volstyle::vk {
namespace {

constexpr const char* kValidationLayer = "VK_LAYER_KHRONOS_validation";

std::string formatUuid(const uint8_t* u) {
  std::string s;
  for (int i = 0; i < 16; ++i) {
    if (i == 4 || i == 6 || i == 8 || i == 10) s += '-';
    s += fmt::format("{:02x}", u[i]);
  }
  return s;
}

std::string typeName(::vk::PhysicalDeviceType t) {
  switch (t) {
    case ::vk::PhysicalDeviceType::eDiscreteGpu: return "discrete";
    case ::vk::PhysicalDeviceType::eIntegratedGpu: return "integrated";
    case ::vk::PhysicalDeviceType::eVirtualGpu: return "virtual";
    case ::vk::PhysicalDeviceType::eCpu: return "cpu";
    default: return "other";
  }
}

bool hasExtension(const ::vk::raii::PhysicalDevice& pd, const char* name) {
  for (const auto& e : pd.enumerateDeviceExtensionProperties())
    if (std::string(e.extensionName.data()) == name) return true;
  return false;
}

std::optional<uint32_t> computeQueueFamily(const ::vk::raii::PhysicalDevice& pd) {
  auto families = pd.getQueueFamilyProperties();
  for (uint32_t i = 0; i < families.size(); ++i)
    if (families[i].queueFlags & ::vk::QueueFlagBits::eCompute) return i;
  return std::nullopt;
}

DeviceReport describe(const ::vk::raii::PhysicalDevice& pd, uint32_t index) {
  DeviceReport r;
  r.index = index;
  auto chain = pd.getProperties2<::vk::PhysicalDeviceProperties2, ::vk::PhysicalDeviceIDProperties,
                                 ::vk::PhysicalDeviceSubgroupProperties, ::vk::PhysicalDeviceDriverProperties,
                                 ::vk::PhysicalDeviceMaintenance3Properties>();
  const auto& props = chain.get<::vk::PhysicalDeviceProperties2>().properties;
  r.name = props.deviceName.data();
  r.type = typeName(props.deviceType);
  r.uuid = formatUuid(chain.get<::vk::PhysicalDeviceIDProperties>().deviceUUID.data());
  const auto& drv = chain.get<::vk::PhysicalDeviceDriverProperties>();
  r.driver = std::string(drv.driverName.data()) + " " + drv.driverInfo.data();
  r.apiVersion = fmt::format("{}.{}.{}", VK_API_VERSION_MAJOR(props.apiVersion), VK_API_VERSION_MINOR(props.apiVersion),
                             VK_API_VERSION_PATCH(props.apiVersion));
  r.maxStorageBufferRange = props.limits.maxStorageBufferRange;
  r.maxMemoryAllocationSize = chain.get<::vk::PhysicalDeviceMaintenance3Properties>().maxMemoryAllocationSize;
  r.subgroupSize = chain.get<::vk::PhysicalDeviceSubgroupProperties>().subgroupSize;
  r.vendorId = props.vendorID;
  if (hasExtension(pd, VK_EXT_PCI_BUS_INFO_EXTENSION_NAME)) {  // CUDA-index order (vk/device_selection.hpp)
    auto pci = pd.getProperties2<::vk::PhysicalDeviceProperties2, ::vk::PhysicalDevicePCIBusInfoPropertiesEXT>()
                   .get<::vk::PhysicalDevicePCIBusInfoPropertiesEXT>();
    r.pciBusId = formatPciBusId(pci.pciDomain, pci.pciBus, pci.pciDevice, pci.pciFunction);
  }

  if (props.apiVersion < VK_API_VERSION_1_2) r.rejectReasons.push_back("Vulkan 1.2 required, device offers " + r.apiVersion);
  if (!computeQueueFamily(pd)) r.rejectReasons.push_back("no compute queue");
  auto feats = pd.getFeatures2<::vk::PhysicalDeviceFeatures2, ::vk::PhysicalDeviceVulkan12Features>();
  if (!feats.get<::vk::PhysicalDeviceFeatures2>().features.shaderInt64) r.rejectReasons.push_back("shaderInt64 not supported");
  if (!feats.get<::vk::PhysicalDeviceVulkan12Features>().bufferDeviceAddress)
    r.rejectReasons.push_back("bufferDeviceAddress not supported");
  if (faults::hideFloatAtomics()) {
    r.rejectReasons.push_back("shaderBufferFloat32AtomicAdd not supported (needed for the adjoint Wᵀ; hidden by VOLSTYLE_INJECT_FAULT)");
  } else if (!hasExtension(pd, VK_EXT_SHADER_ATOMIC_FLOAT_EXTENSION_NAME)) {
    r.rejectReasons.push_back("VK_EXT_shader_atomic_float missing (needed for the adjoint's float atomics)");
  } else {
    auto af = pd.getFeatures2<::vk::PhysicalDeviceFeatures2, ::vk::PhysicalDeviceShaderAtomicFloatFeaturesEXT>();
    if (!af.get<::vk::PhysicalDeviceShaderAtomicFloatFeaturesEXT>().shaderBufferFloat32AtomicAdd)
      r.rejectReasons.push_back("shaderBufferFloat32AtomicAdd not supported (needed for the adjoint Wᵀ)");
  }
  r.usable = r.rejectReasons.empty();
  return r;
}

::vk::raii::Instance makeInstance(const ::vk::raii::Context& loader, bool validation) {
  ::vk::ApplicationInfo app("volstyle", 1, "volstyle", 1, VK_API_VERSION_1_2);
  std::vector<const char*> layers, extensions;
  if (validation) {
    bool found = false;
    for (const auto& l : loader.enumerateInstanceLayerProperties())
      if (std::string(l.layerName.data()) == kValidationLayer) found = true;
    if (!found)
      throw std::runtime_error(std::string("validation requested but ") + kValidationLayer +
                               " is not installed (Debian package vulkan-validationlayers)");
    layers.push_back(kValidationLayer);
    extensions.push_back(VK_EXT_DEBUG_UTILS_EXTENSION_NAME);
  }
  ::vk::InstanceCreateInfo info({}, &app, layers, extensions);
  return ::vk::raii::Instance(loader, info);
}

}  // namespace

bool validationRequestedByEnvironment() {
  const char* v = std::getenv("VOLSTYLE_VALIDATION");
  return v && std::string(v) == "1";
}

std::vector<DeviceReport> Context::listDevices() {
  ::vk::raii::Context loader;
  auto instance = makeInstance(loader, false);
  std::vector<DeviceReport> out;
  ::vk::raii::PhysicalDevices devices(instance);
  for (uint32_t i = 0; i < devices.size(); ++i) out.push_back(describe(devices[i], i));
  return out;
}

Context::Context(const ContextOptions& options) : validation_(options.validation) {
  instance_ = makeInstance(loader_, validation_);
  if (validation_) {
    using S = ::vk::DebugUtilsMessageSeverityFlagBitsEXT;
    using T = ::vk::DebugUtilsMessageTypeFlagBitsEXT;
    ::vk::DebugUtilsMessengerCreateInfoEXT info({}, S::eWarning | S::eError,
                                                T::eGeneral | T::eValidation | T::ePerformance,
                                                &Context::onMessage, this);
    messenger_ = ::vk::raii::DebugUtilsMessengerEXT(instance_, info);
  }

  ::vk::raii::PhysicalDevices devices(instance_);
  std::vector<DeviceReport> reports;
  for (uint32_t i = 0; i < devices.size(); ++i) reports.push_back(describe(devices[i], i));

  // The policy (explicit selector > farm assignment > auto, CPU fallback only
  // when allowed) is a pure function: vk/device_selection.hpp.
  const DeviceChoice choice = chooseDevice(reports, {.selector = options.deviceSelector,
                                                     .allowCpu = options.allowCpu,
                                                     .useFarmAssignment = options.useFarmAssignment,
                                                     .farm = FarmEnvironment::fromProcess()});
  for (const auto& note : choice.notes) spdlog::warn("device selection: {}", note);
  if (!choice.ok()) throw NoUsableDevice(choice.failure);
  const std::optional<uint32_t> chosen = choice.index;
  selectionReason_ = choice.reason;
  if (choice.cpuFallback) spdlog::info("device selection: {}", choice.reason);

  physical_ = std::move(devices[*chosen]);
  selected_ = reports[*chosen];
  queueFamily_ = *computeQueueFamily(physical_);
  memoryProperties_ = physical_.getMemoryProperties();

  float priority = 1.0f;
  ::vk::DeviceQueueCreateInfo queueInfo({}, queueFamily_, 1, &priority);
  ::vk::PhysicalDeviceFeatures2 features;
  features.features.shaderInt64 = VK_TRUE;
  ::vk::PhysicalDeviceVulkan12Features v12;
  v12.bufferDeviceAddress = VK_TRUE;
  ::vk::PhysicalDeviceShaderAtomicFloatFeaturesEXT atomics;
  atomics.shaderBufferFloat32AtomicAdd = VK_TRUE;
  features.pNext = &v12;
  v12.pNext = &atomics;
  std::vector<const char*> extensions = {VK_EXT_SHADER_ATOMIC_FLOAT_EXTENSION_NAME};
  // Texel-buffer field loads (optional): on lavapipe a texelFetch is one SIMD
  // gather where a buffer load is a loop over the lanes per 64-bit word.
  {
    using F = ::vk::FormatFeatureFlagBits;
    bool formats = true;
    for (::vk::Format f : {::vk::Format::eR32Uint, ::vk::Format::eR32Sfloat, ::vk::Format::eR32G32B32Sfloat,
                           ::vk::Format::eR32G32B32A32Sfloat})
      formats = formats && bool(physical_.getFormatProperties(f).bufferFeatures & F::eUniformTexelBuffer);
    texelFieldLoads_ = formats && hasExtension(physical_, VK_KHR_PUSH_DESCRIPTOR_EXTENSION_NAME);
    const ::vk::PhysicalDeviceLimits limits = physical_.getProperties().limits;
    maxTexelBufferElements_ = limits.maxTexelBufferElements;
    minTexelBufferOffsetAlignment_ = std::max<uint64_t>(1, limits.minTexelBufferOffsetAlignment);
    if (texelFieldLoads_) extensions.push_back(VK_KHR_PUSH_DESCRIPTOR_EXTENSION_NAME);
  }
  ::vk::DeviceCreateInfo deviceInfo({}, queueInfo, {}, extensions, nullptr, &features);
  device_ = ::vk::raii::Device(physical_, deviceInfo);
  queue_ = device_.getQueue(queueFamily_, 0);
  commandPool_ = ::vk::raii::CommandPool(device_, {::vk::CommandPoolCreateFlagBits::eResetCommandBuffer, queueFamily_});
  spdlog::debug("vulkan device [{}] {} ({}): {}", selected_.index, selected_.name, selected_.type, selectionReason_);
}

Context::~Context() = default;

void Context::submitAndWait(const std::function<void(const ::vk::raii::CommandBuffer&)>& record) const {
  if (stop_ && stop_->load()) throw Interrupted("stop requested: device work cut at a submission boundary");
  ::vk::raii::CommandBuffers buffers(device_, {*commandPool_, ::vk::CommandBufferLevel::ePrimary, 1});
  const auto& cmd = buffers[0];
  cmd.begin({::vk::CommandBufferUsageFlagBits::eOneTimeSubmit});
  record(cmd);
  cmd.end();
  ::vk::raii::Fence fence(device_, ::vk::FenceCreateInfo{});
  ::vk::CommandBuffer raw = *cmd;
  try {
    faults::beforeSubmit();  // test seam: throws ::vk::DeviceLostError when injected
    queue_.submit(::vk::SubmitInfo({}, {}, raw), *fence);
    while (device_.waitForFences({*fence}, VK_TRUE, UINT64_MAX) == ::vk::Result::eTimeout) {
    }
  } catch (const ::vk::DeviceLostError& e) {
    // Nothing on this device can be trusted any more; the job's runner retries it.
    throw DeviceLost(fmt::format("Vulkan device lost on [{}] {} ({}) while running submitted work: {}", selected_.index,
                                 selected_.name, selected_.uuid, e.what()));
  }
}

std::vector<std::string> Context::validationMessages() const {
  std::lock_guard lock(messagesMutex_);
  return messages_;
}

uint32_t Context::findMemoryType(uint32_t typeBits, ::vk::MemoryPropertyFlags wanted) const {
  for (uint32_t i = 0; i < memoryProperties_.memoryTypeCount; ++i)
    if ((typeBits & (1u << i)) && (memoryProperties_.memoryTypes[i].propertyFlags & wanted) == wanted) return i;
  return UINT32_MAX;
}

VKAPI_ATTR VkBool32 VKAPI_CALL Context::onMessage(VkDebugUtilsMessageSeverityFlagBitsEXT severity,
                                                 VkDebugUtilsMessageTypeFlagsEXT, const VkDebugUtilsMessengerCallbackDataEXT* data,
                                                 void* self) {
  auto* ctx = static_cast<Context*>(self);
  std::string msg = data && data->pMessage ? data->pMessage : "(no message)";
  {
    std::lock_guard lock(ctx->messagesMutex_);
    ctx->messages_.push_back(msg);
  }
  if (severity & VK_DEBUG_UTILS_MESSAGE_SEVERITY_ERROR_BIT_EXT)
    spdlog::error("vulkan validation: {}", msg);
  else
    spdlog::warn("vulkan validation: {}", msg);
  return VK_FALSE;
}

}  // namespace volstyle::vk
