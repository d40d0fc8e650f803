// Helpers for the VDB tests: the shared real data, temporary files, errors.
#pragma once

#include "volume/medium.hpp"
#include "volume/vdb_io.hpp"

#include <gtest/gtest.h>

#include <filesystem>
#include <string>

namespace volstyle::test {

// tests/data/<name>, or empty when the file is absent.
std::filesystem::path testData(const std::string& name);
// A fresh directory for this process's files.
std::filesystem::path tempDir();
// The InputError message readVdb gives (checked to be one line naming the
// file), or a test failure when it does not throw.
std::string readError(const std::filesystem::path& file, const VdbReadOptions& opt = {});
// Slots with sigma_t > 0 and the largest sigma_t.
size_t voxelsWithExtinction(const Medium& m);
float maxExtinction(const Medium& m);

}  // namespace volstyle::test

#define VOLSTYLE_REQUIRE_TEST_DATA(var, file)                                 \
  std::filesystem::path var = ::volstyle::test::testData(file);         \
  if (var.empty()) GTEST_FAIL() << "tests/data/" << file << " is missing (VOLSTYLE_TEST_DATA=" \
                                << VOLSTYLE_TEST_DATA << "): the checkout is incomplete"
