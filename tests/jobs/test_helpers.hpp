#pragma once
// Shared helpers of the jobs tests: temporary directories and the input-file
// fixture the corpus specs refer to (paths relative to the fixture base).

#include <stdlib.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <string>

#include <nlohmann/json.hpp>

namespace volstyle::jobs::test {

class TempDir {
 public:
  explicit TempDir(const std::string& tag = "volstyle_jobs") {
    std::string tmpl = (std::filesystem::temp_directory_path() / (tag + "_XXXXXX")).string();
    if (!::mkdtemp(tmpl.data())) throw std::runtime_error("mkdtemp failed");
    path_ = tmpl;
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  const std::filesystem::path& path() const { return path_; }
  std::filesystem::path operator/(const std::string& p) const { return path_ / p; }

 private:
  std::filesystem::path path_;
};

inline void writeText(const std::filesystem::path& p, const std::string& text) {
  std::filesystem::create_directories(p.parent_path());
  std::ofstream out(p, std::ios::binary);
  out << text;
}

inline std::string readText(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

inline nlohmann::json readJsonFile(const std::filesystem::path& p) { return nlohmann::json::parse(readText(p)); }

/// Input files the corpus refers to, relative to `base`. Their content does
/// not matter (the spec layer only checks existence).
inline void makeInputFixture(const std::filesystem::path& base) {
  for (const char* f : {"cloud.vdb", "env.exr", "shots/v0.exr", "shots/v0.png", "shots/v1.png", "shots/w0.exr",
                        "shots/v2.bmp", "masks/m0.png"})
    writeText(base / f, "fixture\n");
  std::filesystem::create_directories(base / "a_directory.exr");
}

/// A small valid render job (novel views only) for spool tests.
inline nlohmann::json renderJob(const std::string& jobId, const std::filesystem::path& base,
                                const std::filesystem::path& outDir) {
  return nlohmann::json{{"schema_version", "1.0"},
                        {"job_id", jobId},
                        {"task", "render"},
                        {"volume", {{"file", (base / "cloud.vdb").string()}}},
                        {"views", nlohmann::json::array()},
                        {"outputs",
                         {{"directory", outDir.string()},
                          {"renders", {"novel"}},
                          {"novel_views", {{"count", 2}}}}}};
}

}  // namespace volstyle::jobs::test
