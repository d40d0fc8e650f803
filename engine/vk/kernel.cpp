#include "vk/kernel.hpp"

#include <span>

namespace volstyle::shaders {
std::span<const uint32_t> spirv(const std::string& name);  // shaders/CMakeLists.txt generates it
}

namespace volstyle::vk {

Kernel::Kernel(const Context& ctx, const std::string& shaderName, std::vector<int32_t> specConstants, uint32_t pushBytes)
    : name_(shaderName), pushBytes_(pushBytes) {
  auto code = shaders::spirv(shaderName);
  module_ = ::vk::raii::ShaderModule(ctx.device(), ::vk::ShaderModuleCreateInfo({}, code.size() * 4, code.data()));
  ::vk::PushConstantRange range(::vk::ShaderStageFlagBits::eCompute, 0, pushBytes);
  layout_ = ::vk::raii::PipelineLayout(ctx.device(), ::vk::PipelineLayoutCreateInfo({}, {}, range));
  std::vector<::vk::SpecializationMapEntry> entries;
  for (uint32_t i = 0; i < specConstants.size(); ++i) entries.emplace_back(i, i * 4, 4);
  ::vk::SpecializationInfo spec(entries, ::vk::ArrayProxyNoTemporaries<const int32_t>(specConstants));
  ::vk::PipelineShaderStageCreateInfo stage({}, ::vk::ShaderStageFlagBits::eCompute, *module_, "main",
                                            specConstants.empty() ? nullptr : &spec);
  pipeline_ = ::vk::raii::Pipeline(ctx.device(), nullptr, ::vk::ComputePipelineCreateInfo({}, stage, *layout_));
}

void Recorder::dispatchRaw(const Kernel& k, const void* push, uint32_t bytes, uint32_t gx, uint32_t gy, uint32_t gz) {
  if (!first_) {
    ::vk::MemoryBarrier barrier(::vk::AccessFlagBits::eShaderWrite,
                                ::vk::AccessFlagBits::eShaderRead | ::vk::AccessFlagBits::eShaderWrite);
    cmd_.pipelineBarrier(::vk::PipelineStageFlagBits::eComputeShader, ::vk::PipelineStageFlagBits::eComputeShader, {},
                         barrier, {}, {});
  }
  first_ = false;
  cmd_.bindPipeline(::vk::PipelineBindPoint::eCompute, k.pipeline());
  cmd_.pushConstants<uint8_t>(k.layout(), ::vk::ShaderStageFlagBits::eCompute, 0,
                              ::vk::ArrayProxy<const uint8_t>(bytes, static_cast<const uint8_t*>(push)));
  cmd_.dispatch(gx, gy, gz);
}

void Recorder::finish() {
  ::vk::MemoryBarrier barrier(::vk::AccessFlagBits::eShaderWrite, ::vk::AccessFlagBits::eHostRead);
  cmd_.pipelineBarrier(::vk::PipelineStageFlagBits::eComputeShader, ::vk::PipelineStageFlagBits::eHost, {}, barrier, {}, {});
}

}  // namespace volstyle::vk
