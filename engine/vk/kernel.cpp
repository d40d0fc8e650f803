#include "vk/kernel.hpp"

#include <fmt/format.h>

#include <span>
#include <stdexcept>

namespace volstyle::shaders {
std::span<const uint32_t> spirv(const std::string& name);  // shaders/CMakeLists.txt generates it
}

namespace volstyle::vk {

Kernel::Kernel(const Context& ctx, const std::string& shaderName, std::vector<int32_t> specConstants, uint32_t pushBytes,
               uint32_t texelBindings)
    : name_(shaderName), pushBytes_(pushBytes), texelBindings_(texelBindings) {
  auto code = shaders::spirv(shaderName);
  module_ = ::vk::raii::ShaderModule(ctx.device(), ::vk::ShaderModuleCreateInfo({}, code.size() * 4, code.data()));
  ::vk::PushConstantRange range(::vk::ShaderStageFlagBits::eCompute, 0, pushBytes);
  std::vector<::vk::DescriptorSetLayout> sets;
  if (texelBindings > 0) {
    if (!ctx.texelFieldLoads())
      throw std::logic_error("kernel " + shaderName + ": texel bindings need push descriptors and texel-buffer formats");
    std::vector<::vk::DescriptorSetLayoutBinding> bindings;
    for (uint32_t b = 0; b < texelBindings; ++b)
      bindings.emplace_back(b, ::vk::DescriptorType::eUniformTexelBuffer, 1, ::vk::ShaderStageFlagBits::eCompute);
    setLayout_ = ::vk::raii::DescriptorSetLayout(
        ctx.device(),
        ::vk::DescriptorSetLayoutCreateInfo(::vk::DescriptorSetLayoutCreateFlagBits::ePushDescriptorKHR, bindings));
    sets.push_back(*setLayout_);
  }
  layout_ = ::vk::raii::PipelineLayout(ctx.device(), ::vk::PipelineLayoutCreateInfo({}, sets, range));
  std::vector<::vk::SpecializationMapEntry> entries;
  for (uint32_t i = 0; i < specConstants.size(); ++i) entries.emplace_back(i, i * 4, 4);
  ::vk::SpecializationInfo spec(entries, ::vk::ArrayProxyNoTemporaries<const int32_t>(specConstants));
  ::vk::PipelineShaderStageCreateInfo stage({}, ::vk::ShaderStageFlagBits::eCompute, *module_, "main",
                                            specConstants.empty() ? nullptr : &spec);
  pipeline_ = ::vk::raii::Pipeline(ctx.device(), nullptr, ::vk::ComputePipelineCreateInfo({}, stage, *layout_));
}

void Recorder::dispatchRaw(const Kernel& k, const void* push, uint32_t bytes, std::span<const ::vk::BufferView> views,
                           uint32_t gx, uint32_t gy, uint32_t gz) {
  if (views.size() != k.texelBindings())
    throw std::logic_error(fmt::format("kernel {}: {} texel views for {} bindings", k.name(), views.size(),
                                       k.texelBindings()));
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
  if (!views.empty()) {
    std::vector<::vk::WriteDescriptorSet> writes;
    for (uint32_t b = 0; b < views.size(); ++b)
      writes.emplace_back(nullptr, b, 0, 1, ::vk::DescriptorType::eUniformTexelBuffer, nullptr, nullptr, &views[b]);
    cmd_.pushDescriptorSetKHR(::vk::PipelineBindPoint::eCompute, k.layout(), 0, writes);
  }
  cmd_.dispatch(gx, gy, gz);
}

void Recorder::finish() {
  ::vk::MemoryBarrier barrier(::vk::AccessFlagBits::eShaderWrite, ::vk::AccessFlagBits::eHostRead);
  cmd_.pipelineBarrier(::vk::PipelineStageFlagBits::eComputeShader, ::vk::PipelineStageFlagBits::eHost, {}, barrier, {}, {});
}

}  // namespace volstyle::vk
