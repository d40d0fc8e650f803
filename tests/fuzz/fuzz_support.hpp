#pragma once
// Shared by the fuzz targets: a contract violation is a crash (libFuzzer keeps
// the input), and loaders that only open files get the input as a temp file.

#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

namespace volstyle::fuzz {

// Abort with a message: libFuzzer (and the replay driver) report it as a crash.
[[noreturn]] inline void violated(const std::string& what) {
  std::fprintf(stderr, "fuzz contract violated: %s\n", what.c_str());
  std::fflush(stderr);
  std::abort();
}

// One file per process and extension, rewritten for every input (the loaders
// under test take paths, and OIIO picks its reader by the extension).
inline std::filesystem::path writeInput(const uint8_t* data, size_t size, const std::string& extension) {
  static const std::filesystem::path dir = [] {
    std::filesystem::path d = std::filesystem::temp_directory_path() / ("volstyle_fuzz_" + std::to_string(::getpid()));
    std::filesystem::create_directories(d);
    return d;
  }();
  const std::filesystem::path file = dir / ("input" + extension);
  std::ofstream out(file, std::ios::binary | std::ios::trunc);
  out.write(reinterpret_cast<const char*>(data), std::streamsize(size));
  out.close();
  if (!out) violated("cannot write the fuzz input to " + file.string());
  return file;
}

}  // namespace volstyle::fuzz
