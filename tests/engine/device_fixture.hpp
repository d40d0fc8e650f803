// Test support: one validated Vulkan context per test binary, a check that no
// validation message appeared during a test, and access to ../shared/data.
#pragma once

#include "vk/context.hpp"

#include <gtest/gtest.h>

#include <filesystem>
#include <random>
#include <vector>

namespace volstyle::test {

// The process-wide context (validation on when VOLSTYLE_VALIDATION=1, as ctest sets).
vk::Context& context();

// Fails the current test if the validation layer reported anything since SetUp.
class DeviceTest : public ::testing::Test {
 protected:
  void SetUp() override;
  void TearDown() override;

 private:
  size_t messagesBefore_ = 0;
};

// ../shared/data, or GTEST_SKIP with a clear message when absent.
std::filesystem::path sharedData(const std::string& file);
#define VOLSTYLE_REQUIRE_SHARED(var, file)                                                        \
  std::filesystem::path var = ::volstyle::test::sharedData(file);                                \
  if (var.empty()) GTEST_SKIP() << "../shared/data/" << file << " not found: skipping real-data test"

// Fresh seed per run, printed so a failure can be replayed (VOLSTYLE_SEED=N).
uint64_t testSeed();

double relativeRms(const std::vector<double>& ref, const std::vector<double>& x);

}  // namespace volstyle::test
