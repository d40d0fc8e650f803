#include "shared_data.hpp"
#include "vdb_read_error.hpp"

#include "core/errors.hpp"

#include <unistd.h>

#include <algorithm>

namespace volstyle::test {
namespace fs = std::filesystem;

fs::path testData(const std::string& name) {
  fs::path p = fs::path(VOLSTYLE_TEST_DATA) / name;
  std::error_code ec;
  return fs::exists(p, ec) ? p : fs::path();
}

fs::path tempDir() {
  fs::path d = fs::temp_directory_path() / ("volstyle_volume_" + std::to_string(::getpid()));
  fs::create_directories(d);
  return d;
}

std::string readError(const fs::path& file, const VdbReadOptions& opt) { return readVdbError(file, opt); }

size_t voxelsWithExtinction(const Medium& m) {
  return size_t(std::count_if(m.sigmaT.values.begin(), m.sigmaT.values.end(), [](float s) { return s > 0.0f; }));
}

float maxExtinction(const Medium& m) { return *std::max_element(m.sigmaT.values.begin(), m.sigmaT.values.end()); }

}  // namespace volstyle::test
