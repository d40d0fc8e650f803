#pragma once
// Progress and logging conventions of a farm process.
//
// * stdout carries progress for the farm manager: "ALF_PROGRESS n%" lines
//   (the format Tractor, Deadline and OpenCue progress parsers read), one per
//   whole percent. When stdout is a terminal a redrawn bar is shown instead.
// * stderr carries the log, one line per message with a level prefix:
//   "2024-12-12 19:01:03.123 [info] ...". Log lines never tear the bar.

#include <chrono>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>

#include <spdlog/common.h>

namespace volstyle::jobs {

/// Where the executor reports how far a job is.
class ProgressSink {
 public:
  virtual ~ProgressSink() = default;
  /// `fraction` of the whole job in [0, 1] (values are clamped and never go
  /// backwards within a job); `stage` is a short label ("lighting", "solve 3/20").
  virtual void update(double fraction, std::string_view stage = {}) = 0;
};

/// Discards everything.
class NullProgress final : public ProgressSink {
 public:
  void update(double, std::string_view = {}) override {}
};

/// Maps [0, 1] of a sub-task onto [from, to] of a parent sink:
///   SubProgress solve(progress, 0.2, 0.9); solve.update(0.5) -> parent 0.55
class SubProgress final : public ProgressSink {
 public:
  SubProgress(ProgressSink& parent, double from, double to, std::string prefix = {})
      : parent_(parent), from_(from), to_(to), prefix_(std::move(prefix)) {}
  void update(double fraction, std::string_view stage = {}) override;

 private:
  ProgressSink& parent_;
  double from_, to_;
  std::string prefix_;
};

enum class ProgressStyle {
  Auto,   ///< Bar if stdout is a terminal, else Alf
  Alf,    ///< "ALF_PROGRESS n%" lines on stdout, plus a log line every 10 %
  Bar,    ///< redrawn bar on stdout
  Log,    ///< log lines only (info, every 10 % and at each new stage); for `serve`
  None,
};

/// Parses "auto", "alf", "bar", "log", "none"; std::nullopt otherwise.
std::optional<ProgressStyle> parseProgressStyle(std::string_view s);

/// Console progress with the conventions above. Thread-safe.
class ConsoleProgress final : public ProgressSink {
 public:
  explicit ConsoleProgress(ProgressStyle style = ProgressStyle::Auto);
  ~ConsoleProgress() override;
  void update(double fraction, std::string_view stage = {}) override;
  /// Start a new job: percent goes back to 0 (used by `serve` between jobs).
  void reset(std::string_view jobLabel = {});
  /// Finish the bar line (newline) if one is drawn.
  void finish();
  ProgressStyle style() const { return style_; }

 private:
  void drawBar();
  ProgressStyle style_;
  std::mutex mutex_;
  int lastPercent_ = -1;
  int lastLoggedDecile_ = -1;
  double fraction_ = 0.0;
  std::string stage_, lastLoggedStage_, job_;
  bool barShown_ = false;
  std::chrono::steady_clock::time_point start_;
};

/// Configure the default spdlog logger: stderr, level prefix, given level.
/// Safe to call more than once. Returns the parsed level.
void setupLogging(spdlog::level::level_enum level = spdlog::level::info);
/// "trace", "debug", "info", "warn", "error", "off".
std::optional<spdlog::level::level_enum> parseLogLevel(std::string_view s);

}  // namespace volstyle::jobs
