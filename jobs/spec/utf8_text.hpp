#pragma once
// Text from outside (a JSON parser's error message quoting the bytes it choked
// on) made safe for nlohmann::json::dump, which throws type_error 316 on
// invalid UTF-8. Found by tests/fuzz (fuzz_spec): `validate --json` and the
// spool's result.json died on a spec with a stray 0xA5 in a key.

#include <string>
#include <string_view>

#include <fmt/format.h>

namespace volstyle::jobs {

/// `text` with every byte that is not part of a well-formed UTF-8 sequence
/// replaced by the four characters \xNN; valid text is returned unchanged.
inline std::string validUtf8(std::string_view text) {
  std::string out;
  out.reserve(text.size());
  size_t i = 0;
  while (i < text.size()) {
    const auto c = static_cast<unsigned char>(text[i]);
    size_t len = c < 0x80 ? 1 : (c >> 5) == 0x6 ? 2 : (c >> 4) == 0xE ? 3 : (c >> 3) == 0x1E ? 4 : 0;
    bool ok = len > 0 && i + len <= text.size();
    for (size_t k = 1; ok && k < len; ++k) ok = (static_cast<unsigned char>(text[i + k]) & 0xC0) == 0x80;
    if (ok && len > 1) {  // reject overlong forms, surrogates and code points past U+10FFFF
      const auto c1 = static_cast<unsigned char>(text[i + 1]);
      if (len == 2) ok = c >= 0xC2;
      if (len == 3) ok = !(c == 0xE0 && c1 < 0xA0) && !(c == 0xED && c1 >= 0xA0);
      if (len == 4) ok = !(c == 0xF0 && c1 < 0x90) && !(c == 0xF4 && c1 >= 0x90) && c <= 0xF4;
    }
    if (ok) {
      out.append(text.substr(i, len));
      i += len;
    } else {
      out += fmt::format("\\x{:02X}", c);
      ++i;
    }
  }
  return out;
}

/// `text` on one line: control characters (a JSON key may hold "\n") written
/// as \n, \r, \t or \xNN, so that a diagnostic naming a field stays one log
/// line (found by fuzz_spec: a key "\nviro[ment" split the "unknown field" line).
inline std::string oneLine(std::string_view text) {
  std::string out;
  out.reserve(text.size());
  for (const char ch : text) {
    const auto c = static_cast<unsigned char>(ch);
    if (c == '\n') out += "\\n";
    else if (c == '\r') out += "\\r";
    else if (c == '\t') out += "\\t";
    else if (c < 0x20 || c == 0x7F) out += fmt::format("\\x{:02X}", c);
    else out += ch;
  }
  return out;
}

}  // namespace volstyle::jobs
