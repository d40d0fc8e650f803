#include "jobs/service/progress.hpp"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>

#include <fmt/format.h>
#include <spdlog/sinks/base_sink.h>
#include <spdlog/spdlog.h>

namespace volstyle::jobs {

namespace {

// The bar currently drawn on stdout (empty: none). Guarded by gTerminal;
// the log sink clears and redraws it around every log line.
std::mutex gTerminal;
std::string gBarLine;

bool stdoutIsTty() { return ::isatty(STDOUT_FILENO) == 1; }
bool stderrIsTty() { return ::isatty(STDERR_FILENO) == 1; }

class BarAwareStderrSink final : public spdlog::sinks::base_sink<std::mutex> {
 protected:
  void sink_it_(const spdlog::details::log_msg& msg) override {
    spdlog::memory_buf_t formatted;
    formatter_->format(msg, formatted);
    std::lock_guard<std::mutex> lock(gTerminal);
    const bool clear = !gBarLine.empty() && stderrIsTty();
    if (clear) {
      std::fputs("\r\033[K", stdout);
      std::fflush(stdout);
    }
    std::fwrite(formatted.data(), 1, formatted.size(), stderr);
    std::fflush(stderr);
    if (clear) {
      std::fputs(gBarLine.c_str(), stdout);
      std::fflush(stdout);
    }
  }
  void flush_() override { std::fflush(stderr); }
};

std::string clock(std::chrono::steady_clock::duration d) {
  const auto s = std::chrono::duration_cast<std::chrono::seconds>(d).count();
  return fmt::format("{:02}:{:02}", s / 60, s % 60);
}

}  // namespace

void SubProgress::update(double fraction, std::string_view stage) {
  const double f = std::clamp(fraction, 0.0, 1.0);
  std::string label = prefix_;
  if (!stage.empty()) label += (label.empty() ? "" : " ") + std::string(stage);
  parent_.update(from_ + (to_ - from_) * f, label);
}

std::optional<ProgressStyle> parseProgressStyle(std::string_view s) {
  if (s == "auto") return ProgressStyle::Auto;
  if (s == "alf") return ProgressStyle::Alf;
  if (s == "bar") return ProgressStyle::Bar;
  if (s == "log") return ProgressStyle::Log;
  if (s == "none") return ProgressStyle::None;
  return std::nullopt;
}

ConsoleProgress::ConsoleProgress(ProgressStyle style) : style_(style), start_(std::chrono::steady_clock::now()) {
  if (style_ == ProgressStyle::Auto) style_ = stdoutIsTty() ? ProgressStyle::Bar : ProgressStyle::Alf;
}

ConsoleProgress::~ConsoleProgress() { finish(); }

void ConsoleProgress::reset(std::string_view jobLabel) {
  finish();
  std::lock_guard<std::mutex> lock(mutex_);
  lastPercent_ = -1;
  lastLoggedDecile_ = -1;
  fraction_ = 0.0;
  stage_.clear();
  lastLoggedStage_.clear();
  job_ = std::string(jobLabel);
  start_ = std::chrono::steady_clock::now();
}

void ConsoleProgress::update(double fraction, std::string_view stage) {
  if (style_ == ProgressStyle::None) return;
  std::lock_guard<std::mutex> lock(mutex_);
  const double f = std::max(fraction_, std::clamp(std::isfinite(fraction) ? fraction : 0.0, 0.0, 1.0));
  fraction_ = f;
  const bool newStage = !stage.empty() && stage != stage_;
  if (!stage.empty()) stage_ = std::string(stage);
  const int percent = static_cast<int>(std::floor(f * 100.0 + 1e-9));
  const bool newPercent = percent != lastPercent_;
  lastPercent_ = percent;

  if (style_ == ProgressStyle::Bar) {
    if (newPercent || newStage) drawBar();
    return;
  }
  if (style_ == ProgressStyle::Alf && newPercent) {
    std::lock_guard<std::mutex> term(gTerminal);
    std::fprintf(stdout, "ALF_PROGRESS %d%%\n", percent);
    std::fflush(stdout);
  }
  // Human-readable progress in the log: every 10 %.
  const int decile = percent / 10;
  if (decile != lastLoggedDecile_) {
    lastLoggedDecile_ = decile;
    lastLoggedStage_ = stage_;
    spdlog::info("progress {:3d}%{}{}{}", percent, job_.empty() ? "" : "  ", job_,
                 stage_.empty() ? std::string{} : "  " + stage_);
  }
}

void ConsoleProgress::drawBar() {
  constexpr int width = 30;
  const int filled = static_cast<int>(std::round(fraction_ * width));
  std::string line = "\r[" + std::string(static_cast<std::size_t>(filled), '#') +
                     std::string(static_cast<std::size_t>(width - filled), '-') + "]";
  line += fmt::format(" {:3d}%  {}", lastPercent_, clock(std::chrono::steady_clock::now() - start_));
  if (!job_.empty()) line += "  " + job_;
  if (!stage_.empty()) line += "  " + stage_;
  line += "\033[K";
  std::lock_guard<std::mutex> term(gTerminal);
  gBarLine = line;
  barShown_ = true;
  std::fputs(line.c_str(), stdout);
  std::fflush(stdout);
}

void ConsoleProgress::finish() {
  std::lock_guard<std::mutex> lock(mutex_);
  if (!barShown_) return;
  std::lock_guard<std::mutex> term(gTerminal);
  std::fputs("\n", stdout);
  std::fflush(stdout);
  gBarLine.clear();
  barShown_ = false;
}

void setupLogging(spdlog::level::level_enum level) {
  static std::mutex m;
  std::lock_guard<std::mutex> lock(m);
  static std::shared_ptr<spdlog::logger> logger = [] {
    auto sink = std::make_shared<BarAwareStderrSink>();
    auto l = std::make_shared<spdlog::logger>("volstyle", sink);
    l->set_pattern("%Y-%m-%d %H:%M:%S.%e [%l] %v");
    l->flush_on(spdlog::level::trace);
    return l;
  }();
  logger->set_level(level);
  spdlog::set_default_logger(logger);
}

std::optional<spdlog::level::level_enum> parseLogLevel(std::string_view s) {
  if (s == "trace") return spdlog::level::trace;
  if (s == "debug") return spdlog::level::debug;
  if (s == "info") return spdlog::level::info;
  if (s == "warn" || s == "warning") return spdlog::level::warn;
  if (s == "error") return spdlog::level::err;
  if (s == "off") return spdlog::level::off;
  return std::nullopt;
}

}  // namespace volstyle::jobs
