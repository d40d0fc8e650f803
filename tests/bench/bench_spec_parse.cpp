// volstyle_bench_spec_parse: parsing a large spec with duplicate-key
// detection, the way jobs/spec/json_limits.cpp does it (a plain parse plus a SAX
// pass over the keys) against nlohmann's DOM parser with a callback, which
// the project used before and which scans the parent container at every
// object's end (quadratic in the views of a spec). Both in the same run,
// interleaved, medians of --repeats. Not a test: it prints figures.
//
//   build/tests/bench/volstyle_bench_spec_parse                  # ~1 min on 2 cores
//   build/tests/bench/volstyle_bench_spec_parse --views 20000,100000
#include "jobs/spec/json_limits.hpp"

#include <CLI/CLI.hpp>
#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <chrono>
#include <iostream>
#include <set>
#include <string>
#include <vector>

using nlohmann::json;

namespace {

std::string specWithViews(int views) {
  json cam{{"position", {0, 0, 3}}, {"look_at", {0, 0, 0}}, {"fov_y_deg", 40}, {"resolution", {32, 32}}};
  json doc{{"schema_version", "1.1"}, {"job_id", "many"}, {"task", "render"}, {"volume", {{"file", "cloud.vdb"}}}};
  json list = json::array();
  for (int i = 0; i < views; ++i) list.push_back({{"name", "v" + std::to_string(i)}, {"camera", cam}});
  doc["views"] = std::move(list);
  return doc.dump();
}

// The former method: one DOM parse with a callback that tracks the keys.
size_t callbackParse(const std::string& text) {
  std::vector<std::set<std::string>> keys;
  size_t duplicates = 0;
  json::parser_callback_t cb = [&](int, json::parse_event_t ev, json& parsed) {
    if (ev == json::parse_event_t::object_start) keys.emplace_back();
    if (ev == json::parse_event_t::object_end) keys.pop_back();
    if (ev == json::parse_event_t::key && !keys.back().insert(parsed.get<std::string>()).second) ++duplicates;
    return true;
  };
  const json doc = json::parse(text, cb);
  return duplicates + doc.size();
}

double seconds(const std::function<void()>& f) {
  const auto t0 = std::chrono::steady_clock::now();
  f();
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"volstyle spec parsing with duplicate-key detection: SAX pass vs callback DOM parser"};
  std::vector<int> sizes{1000, 10000, 30000, 100000};
  int repeats = 3;
  app.add_option("--views", sizes, "spec sizes, in views")->delimiter(',')->capture_default_str();
  app.add_option("--repeats", repeats, "runs per method and size (median)")->capture_default_str();
  CLI11_PARSE(app, argc, argv);
  std::cout << "views    spec_MB  sax_s     callback_s  callback/sax\n";
  for (int n : sizes) {
    const std::string text = specWithViews(n);
    std::vector<double> sax, callback;
    for (int r = 0; r < repeats; ++r) {
      callback.push_back(seconds([&] { (void)callbackParse(text); }));
      sax.push_back(seconds([&] {
        std::vector<std::string> dups;
        (void)volstyle::jobs::parseJsonNotingDuplicates(text, dups);
      }));
    }
    const double s = median(sax), c = median(callback);
    std::cout << fmt::format("{:<8} {:<8.1f} {:<9.3f} {:<11.3f} {:.1f}x\n", n, text.size() / 1e6, s, c, c / s);
  }
  return 0;
}
