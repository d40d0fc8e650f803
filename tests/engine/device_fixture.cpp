#include "device_fixture.hpp"

#include <cmath>
#include <cstdlib>
#include <iostream>
#include <memory>

namespace volstyle::test {

vk::Context& context() {
  static std::unique_ptr<vk::Context> ctx = [] {
    auto c = std::make_unique<vk::Context>(vk::ContextOptions{.validation = vk::validationRequestedByEnvironment()});
    std::cerr << "[device] " << c->selected().name << " (" << c->selectionReason() << "), validation "
              << (c->validationEnabled() ? "on" : "off") << "\n";
    return c;
  }();
  return *ctx;
}

void DeviceTest::SetUp() { messagesBefore_ = context().validationMessages().size(); }

void DeviceTest::TearDown() {
  auto msgs = context().validationMessages();
  for (size_t i = messagesBefore_; i < msgs.size(); ++i) ADD_FAILURE() << "Vulkan validation message: " << msgs[i];
}

std::filesystem::path testData(const std::string& file) {
  std::filesystem::path p = std::filesystem::path(VOLSTYLE_TEST_DATA) / file;
  std::error_code ec;
  return std::filesystem::exists(p, ec) ? p : std::filesystem::path();
}

uint64_t testSeed() {
  static uint64_t seed = [] {
    if (const char* s = std::getenv("VOLSTYLE_SEED")) return uint64_t(std::strtoull(s, nullptr, 10));
    return uint64_t(std::random_device{}()) << 32 | std::random_device{}();
  }();
  return seed;
}

double relativeRms(const std::vector<double>& ref, const std::vector<double>& x) {
  double num = 0, den = 0;
  for (size_t i = 0; i < ref.size(); ++i) {
    num += (x[i] - ref[i]) * (x[i] - ref[i]);
    den += ref[i] * ref[i];
  }
  return std::sqrt(num / std::max(den, 1e-300));
}

}  // namespace volstyle::test
