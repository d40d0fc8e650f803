#include "vk/fault_injection.hpp"

#include "core/errors.hpp"

#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <vulkan/vulkan.hpp>

#include <algorithm>
#include <atomic>
#include <charconv>
#include <csignal>
#include <initializer_list>
#include <optional>
#include <cstdlib>
#include <mutex>

namespace volstyle::vk::faults {
namespace {

struct State {
  std::once_flag loaded;
  std::atomic<bool> active{false};  // any fault planned: the only thing the hooks read when none is
  std::mutex mutex;
  std::vector<Fault> plan;
  std::vector<bool> fired;
  uint64_t submissions = 0;
  uint64_t allocations = 0;
};

State& state() {
  static State s;
  return s;
}

void install(State& s, std::vector<Fault> plan) {
  std::lock_guard lock(s.mutex);
  s.plan = std::move(plan);
  s.fired.assign(s.plan.size(), false);
  s.submissions = 0;
  s.allocations = 0;
  s.active.store(!s.plan.empty());
}

State& loadedState() {
  State& s = state();
  std::call_once(s.loaded, [&] {
    const char* env = std::getenv(kEnvironmentVariable);
    if (!env || !*env) return;
    install(s, parse(env));  // a malformed value throws (SettingError) from the first hook that runs
    spdlog::warn("{}={}: injecting device faults (test seam)", kEnvironmentVariable, env);
  });
  return s;
}

// Counts one event and returns the kind of the fault (one of `kinds`) planned for it, if one is due now.
std::optional<Kind> due(std::initializer_list<Kind> kinds, uint64_t State::*counter) {
  State& s = loadedState();
  if (!s.active.load(std::memory_order_relaxed)) return std::nullopt;
  std::lock_guard lock(s.mutex);
  const uint64_t n = ++(s.*counter);
  for (size_t i = 0; i < s.plan.size(); ++i)
    if (std::find(kinds.begin(), kinds.end(), s.plan[i].kind) != kinds.end() && !s.fired[i] && s.plan[i].at == n) {
      s.fired[i] = true;
      return s.plan[i].kind;
    }
  return std::nullopt;
}

}  // namespace

std::vector<Fault> parse(std::string_view text) {
  std::vector<Fault> out;
  auto bad = [&](std::string_view item, std::string_view why) {
    return SettingError(fmt::format("{}: {} in '{}' (expected a comma-separated list of device_lost@N, "
                                    "out_of_device_memory@N, crash@N, no_float_atomics; N >= 1)",
                                    kEnvironmentVariable, why, item));
  };
  while (!text.empty()) {
    const size_t comma = text.find(',');
    const std::string_view item = text.substr(0, comma);
    text = comma == std::string_view::npos ? std::string_view{} : text.substr(comma + 1);
    if (item.empty()) continue;
    const size_t at = item.find('@');
    const std::string_view name = item.substr(0, at);
    Fault f{};
    if (name == "device_lost") f.kind = Kind::DeviceLost;
    else if (name == "out_of_device_memory") f.kind = Kind::OutOfDeviceMemory;
    else if (name == "no_float_atomics") f.kind = Kind::NoFloatAtomics;
    else if (name == "crash") f.kind = Kind::Crash;
    else throw bad(item, fmt::format("unknown fault '{}'", name));
    if (f.kind == Kind::NoFloatAtomics) {
      if (at != std::string_view::npos) throw bad(item, "no_float_atomics takes no @N");
    } else {
      if (at == std::string_view::npos) throw bad(item, "missing @N");
      const std::string_view num = item.substr(at + 1);
      const auto [end, ec] = std::from_chars(num.data(), num.data() + num.size(), f.at);
      if (ec != std::errc() || end != num.data() + num.size() || f.at == 0) throw bad(item, "N is not a positive integer");
    }
    out.push_back(f);
  }
  return out;
}

void beforeSubmit() {
  const auto kind = due({Kind::DeviceLost, Kind::Crash}, &State::submissions);
  if (kind == Kind::Crash) std::raise(SIGSEGV);  // what a driver or parser crash does to the process
  if (kind == Kind::DeviceLost)
    throw ::vk::DeviceLostError(fmt::format("{}: injected device loss", kEnvironmentVariable));
}

void beforeAllocate() {
  if (due({Kind::OutOfDeviceMemory}, &State::allocations))
    throw ::vk::OutOfDeviceMemoryError(fmt::format("{}: injected out-of-device-memory", kEnvironmentVariable));
}

bool hideFloatAtomics() {
  State& s = loadedState();
  if (!s.active.load(std::memory_order_relaxed)) return false;
  std::lock_guard lock(s.mutex);
  for (const Fault& f : s.plan)
    if (f.kind == Kind::NoFloatAtomics) return true;
  return false;
}

void setForTesting(std::vector<Fault> faults) {
  State& s = loadedState();
  install(s, std::move(faults));
}

}  // namespace volstyle::vk::faults
