// The InputError message readVdb gives for a bad file, checked to be one line
// naming the file; a test failure when readVdb does not throw. Shared by the
// engine's input tests and the volume tests.
#pragma once

#include "core/errors.hpp"
#include "volume/vdb_io.hpp"

#include <gtest/gtest.h>

#include <filesystem>
#include <string>

namespace volstyle::test {

inline std::string readVdbError(const std::filesystem::path& file, const VdbReadOptions& opt = {}) {
  try {
    readVdb(file, opt);
  } catch (const InputError& e) {
    std::string msg = e.what();
    EXPECT_EQ(msg.find('\n'), std::string::npos) << "one line: " << msg;
    EXPECT_NE(msg.find(file.string()), std::string::npos) << "names the file: " << msg;
    return msg;
  }
  ADD_FAILURE() << "no InputError for " << file;
  return {};
}

}  // namespace volstyle::test
