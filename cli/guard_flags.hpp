#pragma once
// Confinement and resource-limit options of `run` and `serve`
// (jobs/guards/confinement.hpp, jobs/guards/resource_limits.hpp; policy in jobs/SECURITY.md).
//
//   --input-root DIR (repeatable)   env VOLSTYLE_INPUT_ROOTS  (':'-separated)
//   --output-root DIR (repeatable)  env VOLSTYLE_OUTPUT_ROOTS (':'-separated)
//   --no-confinement                any path (serve: explicit opt-out)
//   --max-host-memory SIZE          env VOLSTYLE_MAX_HOST_MEMORY   default 80% of RAM; 0 = unlimited
//   --max-device-memory SIZE        env VOLSTYLE_MAX_DEVICE_MEMORY default unlimited
//   --max-seconds S                 env VOLSTYLE_MAX_SECONDS       default serve 86400, run unlimited
//
// Secure by default for serve: without roots, a worker confines every job to
// the directory that holds the spool (inputs and outputs), and never lets a
// job write inside the spool itself. `run` confines only when roots are given
// (it runs one job its caller chose, with the caller's rights).

#include <cstdlib>
#include <filesystem>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "jobs/guards/confinement.hpp"
#include "jobs/guards/resource_limits.hpp"

namespace volstyle::cli {

struct GuardFlags {
  std::vector<std::string> inputRoots, outputRoots;
  bool noConfinement = false;
  std::string maxHostMemory, maxDeviceMemory;
  std::optional<double> maxSeconds;
};

inline void addGuardFlags(CLI::App* cmd, GuardFlags& f, bool serve) {
  cmd->add_option("--input-root", f.inputRoots,
                  std::string("Directory jobs may read inputs from (repeatable; checked after resolving symlinks and "
                              "'..'). Env VOLSTYLE_INPUT_ROOTS (':'-separated). Default: ") +
                      (serve ? "the directory holding the spool" : "no confinement"));
  cmd->add_option("--output-root", f.outputRoots,
                  std::string("Directory below which jobs may write their output directory (repeatable). Env "
                              "VOLSTYLE_OUTPUT_ROOTS. Default: ") +
                      (serve ? "the directory holding the spool (never inside the spool)" : "no confinement"));
  cmd->add_flag("--no-confinement", f.noConfinement, "Let jobs read and write any path this process can");
  cmd->add_option("--max-host-memory", f.maxHostMemory,
                  "Refuse (exit 2) a job whose estimated host memory (device buffers included, they are host "
                  "memory on lavapipe) exceeds this: 8G, 512M, bytes; 0 = unlimited. Env "
                  "VOLSTYLE_MAX_HOST_MEMORY. Default: 80% of physical memory");
  cmd->add_option("--max-device-memory", f.maxDeviceMemory,
                  "Refuse (exit 2) a job whose estimated device memory exceeds this; 0 = unlimited. Env "
                  "VOLSTYLE_MAX_DEVICE_MEMORY. Default: unlimited");
  cmd->add_option("--max-seconds", f.maxSeconds,
                  std::string("Wall-clock limit per job: stopped at the next iteration and failed (exit 1); 0 = "
                              "unlimited. Env VOLSTYLE_MAX_SECONDS. Default: ") +
                      (serve ? "86400" : "unlimited"))
      ->check(CLI::NonNegativeNumber);
}

namespace detail {

inline std::vector<std::filesystem::path> rootsFrom(const std::vector<std::string>& flags, const char* env) {
  std::vector<std::filesystem::path> out;
  for (const auto& f : flags) out.emplace_back(f);
  if (out.empty())
    if (const char* e = std::getenv(env)) {
      std::stringstream ss(e);
      std::string item;
      while (std::getline(ss, item, ':'))
        if (!item.empty()) out.emplace_back(item);
    }
  return out;
}

inline std::string setting(const std::string& flag, const char* env) {
  if (!flag.empty()) return flag;
  const char* e = std::getenv(env);
  return e ? e : "";
}

}  // namespace detail

/// The path policy; `spool` is set for serve. Throws std::invalid_argument
/// naming the option (or env var) for a root that does not exist.
inline jobs::PathPolicy pathPolicyFrom(const GuardFlags& f, const std::optional<std::filesystem::path>& spool) {
  if (f.noConfinement) return {};
  auto in = detail::rootsFrom(f.inputRoots, "VOLSTYLE_INPUT_ROOTS");
  auto out = detail::rootsFrom(f.outputRoots, "VOLSTYLE_OUTPUT_ROOTS");
  if (!spool && in.empty() && out.empty()) return {};
  std::vector<std::filesystem::path> forbidden;
  if (spool) {
    const auto holder = jobs::resolvePath(std::filesystem::absolute(*spool)).parent_path();
    if (in.empty()) in.push_back(holder);
    if (out.empty()) out.push_back(holder);
    forbidden.push_back(*spool);
  }
  return jobs::PathPolicy::fromRoots(in, out, forbidden, f.inputRoots.empty() ? "VOLSTYLE_INPUT_ROOTS/--input-root" : "--input-root",
                                     f.outputRoots.empty() ? "VOLSTYLE_OUTPUT_ROOTS/--output-root" : "--output-root");
}

/// The limits. Throws std::invalid_argument naming the option for a bad size.
inline jobs::ResourceLimits limitsFrom(const GuardFlags& f, bool serve) {
  jobs::ResourceLimits l;
  const std::string host = detail::setting(f.maxHostMemory, "VOLSTYLE_MAX_HOST_MEMORY");
  l.maxHostBytes = host.empty() ? jobs::defaultHostLimit() : jobs::parseByteSize(host, "--max-host-memory");
  const std::string device = detail::setting(f.maxDeviceMemory, "VOLSTYLE_MAX_DEVICE_MEMORY");
  l.maxDeviceBytes = device.empty() ? 0 : jobs::parseByteSize(device, "--max-device-memory");
  if (f.maxSeconds) l.maxSeconds = *f.maxSeconds;
  else if (const char* e = std::getenv("VOLSTYLE_MAX_SECONDS")) l.maxSeconds = std::atof(e);
  else l.maxSeconds = serve ? 86400 : 0;
  return l;
}

}  // namespace volstyle::cli
