// Test support: one validated Vulkan context per test binary, a check that no
// validation message appeared during a test, and access to tests/data.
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

// tests/data/<file>; a test failure when absent (the files ship in the tree).
std::filesystem::path testData(const std::string& file);
#define VOLSTYLE_REQUIRE_TEST_DATA(var, file)                                                        \
  std::filesystem::path var = ::volstyle::test::testData(file);                                \
  if (var.empty()) GTEST_FAIL() << "tests/data/" << file << " is missing: the checkout is incomplete"

// Fresh seed per run, printed so a failure can be replayed (VOLSTYLE_SEED=N).
uint64_t testSeed();

double relativeRms(const std::vector<double>& ref, const std::vector<double>& x);

}  // namespace volstyle::test
