#pragma once
// The tiny render job of the fault and soak tests: a 12^3 procedural cloud
// (written once per test directory) seen by one 12x12 camera, 4 light
// directions, no novel views. Runs in well under a second on lavapipe.

#include "volume/generate.hpp"
#include "volume/vdb_io.hpp"

#include <nlohmann/json.hpp>

#include <filesystem>
#include <fstream>
#include <string>

namespace volstyle::faults_test {

inline std::filesystem::path writeTinyVolume(const std::filesystem::path& base) {
  const auto file = base / "cloud.vdb";
  if (!std::filesystem::exists(file)) writeVdb(file, proceduralCloud(12, 4.0));
  return file;
}

inline nlohmann::json tinyRenderJob(const std::string& jobId, const std::filesystem::path& base) {
  return {{"schema_version", "1.0"},
          {"job_id", jobId},
          {"task", "render"},
          {"volume", {{"file", writeTinyVolume(base).string()}}},
          {"lighting", {{"constant_radiance", {0.4, 0.5, 0.6}}, {"light_directions", 4}}},
          {"views", {{{"name", "front"},
                      {"camera", {{"position", {0.0, 0.2, 3.0}}, {"look_at", {0.0, 0.0, 0.0}}, {"fov_y_deg", 45},
                                  {"resolution", {12, 12}}}}}}},
          {"outputs", {{"directory", (base / "out" / jobId).string()}, {"renders", {"targets"}}}}};
}

inline std::filesystem::path writeJobFile(const std::filesystem::path& file, const nlohmann::json& job) {
  std::ofstream(file) << job.dump(2);
  return file;
}

}  // namespace volstyle::faults_test
