#include "io/image_preflight.hpp"

#include "core/errors.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cctype>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <map>
#include <string>

namespace volstyle {
namespace fs = std::filesystem;

namespace {

// A PNG (by its signature, as OIIO finds its reader) must hold whole chunks up
// to its IEND chunk. libpng reads chunk by chunk, and when the file ends early
// OIIO 2.4's read callback (PNGInput::PngReadCallback) leaks: it passes
// geterror()'s std::string to png_chunk_error, whose longjmp skips the string's
// destructor (found by fuzz_image; tests/fuzz/known_issues/README.md). So a
// truncated PNG is rejected here, saying where it ends, before OIIO reads it.
void checkPngChunks(const fs::path& file) {
  // OIIO's PNG reader takes a file whose first 7 bytes are PNG's signature.
  static const unsigned char kSignature[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  std::ifstream in(file, std::ios::binary);
  unsigned char head[8];
  if (!in.read(reinterpret_cast<char*>(head), 8) || std::memcmp(head, kSignature, 7) != 0) return;
  std::error_code ec;
  const uint64_t size = fs::file_size(file, ec);
  if (ec) return;  // OIIO reports what it cannot read
  auto be32 = [](const unsigned char* b) {
    return uint32_t(b[0]) << 24 | uint32_t(b[1]) << 16 | uint32_t(b[2]) << 8 | uint32_t(b[3]);
  };
  uint64_t at = 8;  // each chunk: length (4 bytes, big-endian), type (4), data (length), CRC (4)
  for (;;) {
    if (size - at < 12)
      throw InputError(file, fmt::format("truncated PNG: it ends at byte {}, before its IEND chunk", size));
    in.seekg(std::streamoff(at));
    if (!in.read(reinterpret_cast<char*>(head), 8)) throw InputError(file, fmt::format("cannot read byte {}", at));
    const uint32_t length = be32(head);
    std::string type;
    for (int i = 4; i < 8; ++i)
      type += std::isalpha(head[i]) ? std::string(1, char(head[i])) : fmt::format("\\x{:02x}", head[i]);
    if (length > size - at - 12)
      throw InputError(file, fmt::format("truncated PNG: chunk '{}' at byte {} holds {} bytes, but the file ends "
                                         "{} bytes after its header",
                                         type, at, length, size - at - 8));
    if (type == "IEND") return;
    at += 12 + uint64_t(length);
  }
}

// An OpenEXR file's headers must fit in the file. OpenEXR 3.1 allocates an
// attribute's value at a size read from the header before reading it (a string,
// a string-vector entry, an unknown type's bytes: up to 2 GiB, strings
// zero-filled; a preview: width * height * 4 bytes), so a few corrupt bytes made
// one read take 2 GiB (found by fuzz_image with a lower malloc limit; slow and
// near the RSS limit at 2 GiB). This walks the headers as OpenEXR reads them
// (Header::readFrom: name, type, int32 size, value; an empty name ends a header,
// an empty header a multi-part file's list) and rejects what would make it
// allocate more than the file holds. OpenEXR reads a known type's value by the
// type, not by the size field, so a fixed-size type whose size field disagrees
// (which OpenEXR never writes) is rejected too: past it the two walks would part.
void checkExrHeaders(const fs::path& file) {
  std::ifstream in(file, std::ios::binary);
  unsigned char head[8];
  static const unsigned char kMagic[4] = {0x76, 0x2f, 0x31, 0x01};
  if (!in.read(reinterpret_cast<char*>(head), 8) || std::memcmp(head, kMagic, 4) != 0) return;
  const bool multiPart = head[5] & 0x10;  // version field bit 12
  std::error_code ec;
  const uint64_t size = fs::file_size(file, ec);
  if (ec) return;  // OIIO reports what it cannot read
  uint64_t at = 8;
  auto corrupt = [&](const std::string& what) { return InputError(file, "corrupt EXR header: " + what); };
  auto bytesAt = [&](uint64_t pos, void* out, uint64_t n) {
    in.clear();
    in.seekg(std::streamoff(pos));
    return pos <= size && n <= size - pos && in.read(static_cast<char*>(out), std::streamsize(n));
  };
  auto int32At = [&](uint64_t pos, const std::string& what) {
    unsigned char b[4];
    if (!bytesAt(pos, b, 4)) throw corrupt(fmt::format("the file ends in {} at byte {}", what, pos));
    return int32_t(uint32_t(b[0]) | uint32_t(b[1]) << 8 | uint32_t(b[2]) << 16 | uint32_t(b[3]) << 24);
  };
  // A NUL-terminated name of at most 255 characters (OpenEXR's Name::MAX_LENGTH) at `pos`.
  auto nameAt = [&](uint64_t pos, const std::string& what) {
    char buf[256];
    const uint64_t n = pos < size ? std::min<uint64_t>(sizeof buf, size - pos) : 0;
    const void* nul = n && bytesAt(pos, buf, n) ? std::memchr(buf, 0, size_t(n)) : nullptr;
    if (!nul) throw corrupt(fmt::format("the {} at byte {} is not a name of at most 255 characters", what, pos));
    return std::string(buf, size_t(static_cast<const char*>(nul) - buf));
  };
  // OpenEXR 3.1's types read at a fixed size whatever the size field says.
  static const std::map<std::string, int> kFixed = {
      {"box2i", 16}, {"box2f", 16},  {"chromaticities", 32}, {"compression", 1}, {"deepImageState", 1},
      {"double", 8}, {"envmap", 1},  {"float", 4},           {"int", 4},         {"keycode", 28},
      {"lineOrder", 1}, {"m33f", 36}, {"m33d", 72},         {"m44f", 64},       {"m44d", 128},
      {"rational", 8}, {"tiledesc", 9}, {"timecode", 8},    {"v2i", 8},         {"v2f", 8},
      {"v2d", 16},   {"v3i", 12},    {"v3f", 12},           {"v3d", 24}};
  for (;;) {  // one header
    for (;;) {  // one attribute
      const std::string name = nameAt(at, "attribute name");
      at += name.size() + 1;
      if (name.empty()) break;
      const std::string type = nameAt(at, "type of attribute '" + name + "'");
      at += type.size() + 1;
      const int32_t length = int32At(at, "the size of attribute '" + name + "'");
      at += 4;
      if (length < 0 || uint64_t(length) > size - at)
        throw corrupt(fmt::format("attribute '{}' ({}) claims {} bytes, but the file ends {} bytes later", name, type,
                                  length, size - at));
      const uint64_t end = at + uint64_t(length);
      if (auto f = kFixed.find(type); f != kFixed.end() && length != f->second)
        throw corrupt(fmt::format("attribute '{}' ({}) claims {} bytes, but a {} is {}", name, type, length, type,
                                  f->second));
      if (type == "chlist") {  // channels (name, 16 bytes) up to an empty name, all within the size
        uint64_t p = at;
        for (std::string c; !(c = nameAt(p, "channel name in '" + name + "'")).empty();) p += c.size() + 1 + 16;
        if (p + 1 != end)
          throw corrupt(fmt::format("attribute '{}' (chlist) claims {} bytes, but its channels take {}", name, length,
                                    p + 1 - at));
      } else if (type == "stringvector") {  // (int32 length, characters) until the size is used
        uint64_t p = at;
        while (p < end) {
          const int32_t n = int32At(p, "a string length in '" + name + "'");
          if (n < 0 || uint64_t(n) > end - p - 4)
            throw corrupt(fmt::format("a string in attribute '{}' claims {} bytes, {} are left", name, n, end - p - 4));
          p += 4 + uint64_t(n);
        }
      } else if (type == "preview") {  // width, height, width * height RGBA bytes
        const uint64_t w = uint32_t(int32At(at, "the preview size")), h = uint32_t(int32At(at + 4, "the preview size"));
        if (length < 8 || (length - 8) % 4 || w * h != uint64_t(length - 8) / 4)  // w * h < 2^64
          throw corrupt(fmt::format("the {} x {} preview '{}' claims {} bytes", w, h, name, length));
      }
      at = end;
    }
    if (!multiPart) return;
    char next = 0;
    if (!bytesAt(at, &next, 1)) throw corrupt("the file ends in its list of headers");
    if (next == 0) return;  // the empty header that ends the list
  }
}

}  // namespace

void preflightImageFile(const fs::path& file) {
  checkPngChunks(file);
  checkExrHeaders(file);
}

}  // namespace volstyle
