#include "jobs/farm/frames.hpp"

#include <algorithm>
#include <cctype>
#include <charconv>
#include <limits>

#include <fmt/format.h>

namespace volstyle::jobs {

namespace {

std::string_view trim(std::string_view s) {
  while (!s.empty() && std::isspace(static_cast<unsigned char>(s.front()))) s.remove_prefix(1);
  while (!s.empty() && std::isspace(static_cast<unsigned char>(s.back()))) s.remove_suffix(1);
  return s;
}

// A non-negative decimal integer that fits an int, the whole of `s`.
std::optional<int> number(std::string_view s) {
  if (s.empty() || !std::all_of(s.begin(), s.end(), [](char c) { return c >= '0' && c <= '9'; })) return std::nullopt;
  int v = 0;
  auto [end, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
  if (ec != std::errc() || end != s.data() + s.size()) return std::nullopt;
  return v;
}

// One token at s[i], if any: its length and zero-padding width.
struct Token {
  std::size_t length = 0;
  int width = 0;
};

std::optional<Token> tokenAt(std::string_view s, std::size_t i) {
  const char c = s[i];
  if (c == '#') {
    std::size_t n = 0;
    while (i + n < s.size() && s[i + n] == '#') ++n;
    return Token{n, static_cast<int>(n)};
  }
  if (c == '$' && i + 1 < s.size() && s[i + 1] == 'F') {
    if (i + 2 < s.size() && s[i + 2] >= '1' && s[i + 2] <= '9') return Token{3, s[i + 2] - '0'};
    return Token{2, 1};
  }
  if (c == '%') {
    // %d or %0Nd (N one or two digits)
    std::size_t j = i + 1;
    int width = 1;
    if (j < s.size() && s[j] == '0') {
      ++j;
      std::size_t k = j;
      while (k < s.size() && k < j + 2 && std::isdigit(static_cast<unsigned char>(s[k]))) ++k;
      if (k == j) return std::nullopt;
      width = std::stoi(std::string(s.substr(j, k - j)));
      j = k;
    }
    if (j < s.size() && s[j] == 'd') return Token{j + 1 - i, std::max(1, width)};
  }
  return std::nullopt;
}

}  // namespace

FrameRangeResult parseFrameRange(std::string_view text) {
  FrameRangeResult r;
  auto fail = [&](std::string why) {
    r.frames.clear();
    r.error = std::move(why);
    return r;
  };
  if (trim(text).empty()) return fail("empty frame range (expected e.g. \"1-100\", \"1-100x2\", \"5\" or \"1-3,7\")");
  std::vector<int> all;
  std::size_t start = 0;
  while (start <= text.size()) {
    const std::size_t comma = text.find(',', start);
    const std::string_view item = trim(text.substr(start, comma == std::string_view::npos ? std::string_view::npos : comma - start));
    start = comma == std::string_view::npos ? text.size() + 1 : comma + 1;
    if (item.empty()) return fail(fmt::format("empty item in frame range \"{}\"", text));
    const auto bad = [&](std::string_view why) {
      return fail(fmt::format("frame range item \"{}\": {} (expected N, A-B or A-BxS with integers >= 0)", item, why));
    };
    const std::size_t dash = item.find('-');
    if (dash == std::string_view::npos) {
      auto v = number(item);
      if (!v) return bad(item.front() == '-' ? "negative frames are not supported" : "not a frame number");
      all.push_back(*v);
    } else {
      if (dash == 0) return bad("negative frames are not supported");
      const std::string_view a = trim(item.substr(0, dash));
      std::string_view rest = trim(item.substr(dash + 1));
      std::string_view b = rest, step = "1";
      if (const std::size_t x = rest.find('x'); x != std::string_view::npos) {
        b = trim(rest.substr(0, x));
        step = trim(rest.substr(x + 1));
      }
      auto first = number(a), last = number(b), by = number(step);
      if (!first || !last) return bad(!b.empty() && b.front() == '-' ? "negative frames are not supported" : "not a range");
      if (!by || *by < 1) return bad("the step after 'x' must be an integer >= 1");
      if (*last < *first) return bad(fmt::format("the range ends ({}) before it starts ({})", *last, *first));
      const std::size_t count = static_cast<std::size_t>((static_cast<long long>(*last) - *first) / *by) + 1;
      if (all.size() + count > kMaxFrames) return fail(fmt::format("frame range \"{}\" has more than {} frames", text, kMaxFrames));
      for (long long f = *first; f <= *last; f += *by) all.push_back(static_cast<int>(f));
    }
    if (all.size() > kMaxFrames) return fail(fmt::format("frame range \"{}\" has more than {} frames", text, kMaxFrames));
  }
  std::sort(all.begin(), all.end());
  if (auto dup = std::adjacent_find(all.begin(), all.end()); dup != all.end())
    return fail(fmt::format("frame {} is named twice in \"{}\" (each frame is one task with its own outputs)", *dup, text));
  r.frames = std::move(all);
  return r;
}

bool hasFramePattern(std::string_view s) {
  for (std::size_t i = 0; i < s.size(); ++i)
    if (tokenAt(s, i)) return true;
  return false;
}

std::string substituteFrame(std::string_view s, int frame) {
  std::string out;
  out.reserve(s.size() + 8);
  for (std::size_t i = 0; i < s.size();) {
    if (auto t = tokenAt(s, i)) {
      out += paddedFrame(frame, t->width);
      i += t->length;
    } else {
      out += s[i++];
    }
  }
  return out;
}

std::string paddedFrame(int frame, int width) { return fmt::format("{:0{}d}", frame, std::max(1, width)); }

std::string compactFrameList(const std::vector<int>& frames, std::size_t maxItems) {
  std::vector<int> f = frames;
  std::sort(f.begin(), f.end());
  f.erase(std::unique(f.begin(), f.end()), f.end());
  std::string out;
  std::size_t items = 0;
  for (std::size_t i = 0; i < f.size();) {
    std::size_t j = i;
    while (j + 1 < f.size() && f[j + 1] == f[j] + 1) ++j;
    if (items == maxItems) {
      out += ", ...";
      break;
    }
    if (!out.empty()) out += ", ";
    out += j > i ? fmt::format("{}-{}", f[i], f[j]) : std::to_string(f[i]);
    ++items;
    i = j + 1;
  }
  return out;
}

}  // namespace volstyle::jobs
