#include "volume/vdb_preflight.hpp"

#include "core/errors.hpp"

#include <fmt/format.h>
#include <openvdb/io/Compression.h>
#include <openvdb/io/GridDescriptor.h>
#include <openvdb/openvdb.h>
#include <openvdb/points/PointDataGrid.h>
#include <openvdb/tools/PointIndexGrid.h>

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <map>
#include <tuple>
#include <sstream>
#include <string>
#include <type_traits>
#include <vector>

namespace volstyle {
namespace fs = std::filesystem;

namespace {

// What the walk needs to know of each type OpenVDB registers, taken from
// OpenVDB's own type lists (openvdb.h) so that a type added there is known here.
struct TreeLayout {
  uint64_t valueBytes = 0;  // a root tile's value (and the background), as RootNode::readTopology reads it
  bool boolValues = false;  // read straight into a bool: each byte must be 0 or 1
  uint64_t childMinBytes = 0;  // the least a root child's topology takes: its child and value masks
};

struct KnownTypes {
  std::map<std::string, TreeLayout> grids;      // grid type name ("Tree_float_5_4_3") -> layout
  std::map<std::string, uint64_t> fixedMeta;    // metadata type name -> the bytes OpenVDB reads for it
  std::map<std::string, uint64_t> fixedMaps;    // map type name -> the bytes its read() takes
  std::string gridNames;                        // for messages
};

const KnownTypes& knownTypes() {
  static const KnownTypes known = [] {
    openvdb::initialize();
    KnownTypes k;
    openvdb::GridTypes::foreach([&](auto grid) {
      using GridT = decltype(grid);
      using RootT = typename GridT::TreeType::RootNodeType;
      using ValueT = typename RootT::ValueType;
      using ChildT = typename RootT::ChildNodeType;
      TreeLayout t;
      t.valueBytes = sizeof(ValueT);
      t.boolValues = std::is_same_v<ValueT, bool>;
      t.childMinBytes = 2 * ChildT::NodeMaskType::memUsage();
      k.grids[GridT::gridType()] = t;
      k.gridNames += (k.gridNames.empty() ? "" : ", ") + GridT::gridType();
    });
    // Every metadata type but string and the delayed-load record reads a fixed
    // number of bytes, whatever the size field before it says.
    openvdb::MetaTypes::foreach([&](auto meta) {
      using MetaT = decltype(meta);
      if constexpr (!std::is_same_v<MetaT, openvdb::StringMetadata> &&
                    !std::is_same_v<MetaT, openvdb::io::DelayedLoadMetadata>)
        k.fixedMeta[MetaT::staticTypeName()] = MetaT().size();
    });
    // A map's read() takes what its write() writes; the frustum map holds a
    // second map (a type name and its bytes), walked on its own.
    openvdb::MapTypes::foreach([&](auto map) {
      using MapT = decltype(map);
      if constexpr (!std::is_same_v<MapT, openvdb::math::NonlinearFrustumMap>) {
        std::ostringstream bytes;
        MapT().write(bytes);
        k.fixedMaps[MapT::mapType()] = bytes.str().size();
      }
    });
    return k;
  }();
  return known;
}

// A bounded reader over the file: every read says what it reads, and a read
// past `end` (the file's size or the enclosing block's end) is an InputError
// saying where, not a short read that OpenVDB would take as data.
class Walk {
 public:
  explicit Walk(const fs::path& file) : file_(file), in_(file, std::ios::binary) {
    std::error_code ec;
    size_ = fs::file_size(file, ec);
    if (ec || !in_) size_ = 0;
  }
  bool opened() const { return size_ > 0; }
  uint64_t size() const { return size_; }
  uint64_t at() const { return at_; }

  InputError corrupt(const std::string& what) const { return InputError(file_, "corrupt VDB file: " + what); }

  void seek(uint64_t pos, const std::string& what) {
    if (pos > size_) throw corrupt(fmt::format("{} is at byte {}, past the end of the file ({} bytes)", what, pos, size_));
    at_ = pos;
  }
  void bytes(void* out, uint64_t n, uint64_t end, const std::string& what) {
    if (end > size_ || at_ > end || n > end - at_)
      throw corrupt(fmt::format("{} at byte {} needs {} bytes, {} are left{}", what, at_, n, end > at_ ? end - at_ : 0,
                                end < size_ ? " in its block" : " in the file"));
    in_.clear();
    in_.seekg(std::streamoff(at_));
    if (!in_.read(static_cast<char*>(out), std::streamsize(n)))
      throw InputError(file_, fmt::format("cannot read byte {} of the VDB file", at_));
    at_ += n;
  }
  template <class T>
  T value(uint64_t end, const std::string& what) {
    T v;
    bytes(&v, sizeof(T), end, what);
    return v;
  }
  void skip(uint64_t n, uint64_t end, const std::string& what) {
    if (end > size_ || at_ > end || n > end - at_)
      throw corrupt(fmt::format("{} at byte {} claims {} bytes, {} are left{}", what, at_, n, end > at_ ? end - at_ : 0,
                                end < size_ ? " in its block" : " in the file"));
    at_ += n;
  }
  // OpenVDB's readString: a uint32 length, then the characters. It allocates
  // the length before reading, so the length is checked first.
  std::string string(uint64_t end, const std::string& what) {
    const uint32_t n = value<uint32_t>(end, "the length of " + what);
    if (n > end - at_)
      throw corrupt(fmt::format("{} at byte {} claims {} bytes, {} are left{}", what, at_ - 4, n, end - at_,
                                end < size_ ? " in its block" : " in the file"));
    std::string s(n, '\0');
    bytes(s.data(), n, end, what);
    return s;
  }
  // The file positioned at the walk's place, for a decoder that reads it.
  std::istream& streamHere() {
    in_.clear();
    in_.seekg(std::streamoff(at_));
    return in_;
  }
  // A byte OpenVDB reads into a bool.
  void boolByte(uint64_t end, const std::string& what) {
    const uint8_t b = value<uint8_t>(end, what);
    if (b > 1) throw corrupt(fmt::format("{} at byte {} is {}, not a bool (0 or 1)", what, at_ - 1, b));
  }

 private:
  fs::path file_;
  std::ifstream in_;
  uint64_t size_ = 0;
  uint64_t at_ = 0;
};

// A name for messages: printable characters kept, others as \xNN, at most 64.
std::string printable(const std::string& s) {
  std::string out;
  for (unsigned char c : s.substr(0, 64)) out += (c >= 0x20 && c < 0x7f) ? std::string(1, char(c)) : fmt::format("\\x{:02x}", c);
  return s.size() > 64 ? out + "..." : out;
}

// io::DelayedLoadMetadata::readValue: a count, then a mask of `count` bytes and
// (unless its size is 0xffffffff) `count` int64 sizes, each raw or as a blosc
// buffer whose header gives the size it unpacks to. OpenVDB sizes its vectors
// by `count` and by that header before reading, and reads them whatever the
// metadata's own size says.
void checkDelayedLoad(Walk& w, uint64_t end, const std::string& what) {
  const uint32_t count = w.value<uint32_t>(end, "the leaf count of " + what);
  if (count > w.size())  // one entry per leaf, and every leaf takes bytes of the file
    throw w.corrupt(fmt::format("{} claims {} leaves in a file of {} bytes", what, count, w.size()));
  auto block = [&](uint64_t elementBytes, const std::string& part) {
    const uint32_t packed = w.value<uint32_t>(end, "the size of " + part);
    if (packed == 0) return w.skip(uint64_t(count) * elementBytes, end, part);
    // A blosc header (16 bytes): the unpacked size is the uint32 at byte 4.
    if (packed < 16) throw w.corrupt(fmt::format("{} is {} bytes, shorter than a blosc header", part, packed));
    unsigned char header[16];
    w.bytes(header, 16, end, part);
    uint32_t unpacked;
    std::memcpy(&unpacked, header + 4, 4);
    // OpenVDB's bloscCompress pads an input of at most 128 bytes to 128.
    const uint64_t exact = uint64_t(count) * elementBytes;
    if (unpacked < exact || unpacked > std::max<uint64_t>(exact, 128))
      throw w.corrupt(fmt::format("{} unpacks to {} bytes, not {} x {} (or 128, padded)", part, unpacked, count,
                                  elementBytes));
    w.skip(packed - 16, end, part);
  };
  block(sizeof(openvdb::io::DelayedLoadMetadata::MaskType), "the leaf mask of " + what);
  const uint64_t sizesAt = w.at();
  if (w.value<uint32_t>(end, "the size of the leaf sizes of " + what) == 0xffffffffu) return;
  w.seek(sizesAt, what);
  block(sizeof(openvdb::io::DelayedLoadMetadata::CompressedSizeType), "the leaf sizes of " + what);
}

// MetaMap::readMeta: a count, then per item a name, a type name, a uint32 size
// and the value. OpenVDB reads a registered fixed-size type at its own size
// whatever the size field says, so a size field that disagrees (which OpenVDB
// never writes) is refused: past it the two walks would part.
void checkMetadata(Walk& w, uint64_t end, const std::string& owner) {
  const KnownTypes& known = knownTypes();
  const uint32_t count = w.value<uint32_t>(end, "the metadata count of " + owner);
  if (count > (end - w.at()) / 12)  // each item takes at least two lengths and a size
    throw w.corrupt(fmt::format("{} claims {} metadata items, but only {} bytes are left", owner, count, end - w.at()));
  for (uint32_t i = 0; i < count; ++i) {
    const std::string name = w.string(end, fmt::format("the name of metadata item {} of {}", i, owner));
    const std::string what = fmt::format("metadata '{}' of {}", printable(name), owner);
    const std::string type = w.string(end, "the type name of " + what);
    const uint32_t size = w.value<uint32_t>(end, "the size of " + what);
    const uint64_t valueAt = w.at();
    if (size > end - valueAt)
      throw w.corrupt(fmt::format("{} ({}) claims {} bytes, {} are left", what, printable(type), size, end - valueAt));
    const uint64_t valueEnd = valueAt + size;
    if (auto f = known.fixedMeta.find(type); f != known.fixedMeta.end()) {
      if (size != f->second)
        throw w.corrupt(fmt::format("{} ({}) claims {} bytes, but a {} is {}", what, type, size, type, f->second));
      if (type == openvdb::BoolMetadata::staticTypeName()) w.boolByte(valueEnd, what);
    } else if (type == openvdb::io::DelayedLoadMetadata::staticTypeName() && size > 0) {
      checkDelayedLoad(w, valueEnd, what);
    }
    // A string, or a type OpenVDB does not know (kept as raw bytes): `size` bytes.
    w.seek(valueEnd, what);
  }
}

// math::Transform::read: a map type name, then the map's fields.
void checkTransform(Walk& w, uint64_t end, const std::string& owner, bool nested = false) {
  const KnownTypes& known = knownTypes();
  const std::string type = w.string(end, "the transform's map type of " + owner);
  if (auto f = known.fixedMaps.find(type); f != known.fixedMaps.end())
    return w.skip(f->second, end, fmt::format("the {} of {}", type, owner));
  if (type == openvdb::math::NonlinearFrustumMap::mapType() && !nested) {
    w.skip(6 * 8 + 8 + 8, end, "the frustum (box, taper, depth) of " + owner);
    return checkTransform(w, end, "the frustum's second map of " + owner, true);
  }
  std::string names;
  for (const auto& [n, size] : known.fixedMaps) names += n + ", ";
  throw w.corrupt(fmt::format("{} has a transform of map type '{}', which OpenVDB does not read (it reads {}{})", owner,
                              printable(type), names,
                              nested ? "within a frustum" : openvdb::math::NonlinearFrustumMap::mapType()));
}

// Tree::readTopology up to the root's children: a buffer count, then
// RootNode::readTopology (format >= 213): the background, the tile and child
// counts, each tile (origin, value, an active flag read into a bool), then
// each child (origin, then its own topology: at least its two masks).
void checkRootTopology(Walk& w, uint64_t end, const TreeLayout& tree, const std::string& owner) {
  w.skip(4, end, "the buffer count of " + owner);
  if (tree.boolValues) w.boolByte(end, "the background of " + owner);
  else w.skip(tree.valueBytes, end, "the background of " + owner);
  const uint32_t tiles = w.value<uint32_t>(end, "the root tile count of " + owner);
  const uint32_t children = w.value<uint32_t>(end, "the root child count of " + owner);
  const uint64_t tileBytes = 12 + tree.valueBytes + 1;
  const uint64_t left = end - w.at();
  if (tiles > left / tileBytes || children > (left - tiles * tileBytes) / (12 + tree.childMinBytes))
    throw w.corrupt(fmt::format("{}'s root claims {} tiles ({} bytes each) and {} children (at least {} bytes each), "
                                "but its block has {} bytes left",
                                owner, tiles, tileBytes, children, 12 + tree.childMinBytes, left));
  for (uint32_t t = 0; t < tiles; ++t) {
    w.skip(12, end, "a root tile's origin");
    if (tree.boolValues) w.boolByte(end, fmt::format("the value of root tile {} of {}", t, owner));
    else w.skip(tree.valueBytes, end, "a root tile's value");
    w.boolByte(end, fmt::format("the active flag of root tile {} of {}", t, owner));
  }
}

}  // namespace

std::vector<VdbGridLayout> preflightVdbFile(const fs::path& file) {
  Walk w(file);
  std::vector<VdbGridLayout> layouts;
  if (!w.opened()) return layouts;  // missing, empty or unreadable: OpenVDB says which
  const uint64_t size = w.size();
  uint64_t magic = 0;
  if (size < 8) return layouts;
  w.bytes(&magic, 8, size, "the magic number");
  if (magic != uint64_t(openvdb::OPENVDB_MAGIC)) return layouts;  // not a VDB: OpenVDB says so

  // Archive::readHeader (format >= 222): version, library version, the
  // grid-offsets flag, a 36-character UUID.
  const uint32_t version = w.value<uint32_t>(size, "the file format version");
  if (version < openvdb::OPENVDB_FILE_VERSION_NODE_MASK_COMPRESSION)
    throw InputError(file, fmt::format("is a VDB file of format {}, older than the formats volstyle reads ({} to {}, "
                                       "OpenVDB 3 and later); re-save it with a current OpenVDB (Houdini, vdb_tool)",
                                       version, unsigned(openvdb::OPENVDB_FILE_VERSION_NODE_MASK_COMPRESSION),
                                       openvdb::OPENVDB_FILE_VERSION));
  if (version > openvdb::OPENVDB_FILE_VERSION)
    throw InputError(file, fmt::format("is a VDB file of format {}, newer than this build's OpenVDB {} reads (up to "
                                       "{}); re-save it in an older format or run a volstyle built with a newer OpenVDB",
                                       version, OPENVDB_LIBRARY_VERSION_STRING, openvdb::OPENVDB_FILE_VERSION));
  w.skip(8, size, "the library version");
  if (w.value<uint8_t>(size, "the grid-offsets flag") == 0)
    throw InputError(file, "is a VDB file written without grid offsets (to a pipe or a non-seekable stream); volstyle "
                           "reads seekable .vdb files, as Houdini, Blender and openvdb::io::File write them: re-save it "
                           "to a file");
  w.skip(36, size, "the file's UUID");

  checkMetadata(w, size, "the file");

  // Archive::readGridDescriptors: a count, then per grid its descriptor (unique
  // name, type name, instance parent, three int64 offsets) followed by the
  // grid; the next descriptor starts at the grid's end offset.
  const int32_t gridCount = w.value<int32_t>(size, "the grid count");
  if (gridCount < 0 || uint64_t(gridCount) > (size - w.at()) / 36)  // three lengths and three offsets each
    throw w.corrupt(fmt::format("the file claims {} grids, but only {} bytes are left", gridCount, size - w.at()));
  for (int32_t g = 0; g < gridCount; ++g) {
    VdbGridLayout layout;
    layout.uniqueName = openvdb::io::GridDescriptor::nameAsString(w.string(size, fmt::format("the name of grid {}", g)));
    const std::string grid = fmt::format("grid '{}'", printable(layout.uniqueName));
    std::string type = w.string(size, "the type name of " + grid);
    const std::string halfSuffix = "_HalfFloat";  // GridDescriptor.cc's HALF_FLOAT_TYPENAME_SUFFIX (not in a header)
    if (type.size() > halfSuffix.size() && type.compare(type.size() - halfSuffix.size(), halfSuffix.size(), halfSuffix) == 0) {
      type.resize(type.size() - halfSuffix.size());
      layout.halfFloat = true;
    }
    layout.type = type;
    const std::string parent = w.string(size, "the instance parent of " + grid);
    if (!parent.empty()) layout.instanceOf = openvdb::io::GridDescriptor::nameAsString(parent);
    const bool instance = !parent.empty();
    const auto gridPos = w.value<int64_t>(size, "the offsets of " + grid);
    const auto blockPos = w.value<int64_t>(size, "the offsets of " + grid);
    const auto endPos = w.value<int64_t>(size, "the offsets of " + grid);
    // An instance (a grid sharing an earlier grid's tree) has no data block:
    // OpenVDB leaves its block offset 0.
    const int64_t dataPos = instance ? gridPos : blockPos;
    if (gridPos < int64_t(w.at()) || dataPos < gridPos || endPos < dataPos || uint64_t(endPos) > size)
      throw w.corrupt(fmt::format("{} claims to lie at bytes {}, {} (data), {} (end), not in order between its "
                                  "descriptor's end ({}) and the end of the file ({})",
                                  grid, gridPos, blockPos, endPos, w.at(), size));
    auto known = knownTypes().grids.find(type);
    if (known == knownTypes().grids.end())
      throw InputError(file, fmt::format("{} has type '{}', which OpenVDB {} does not read (it reads {})", grid,
                                         printable(type), OPENVDB_LIBRARY_VERSION_STRING, knownTypes().gridNames));
    // Archive::readGrid: compression flags, metadata, transform, and (unless
    // an instance, which shares its parent's tree) the topology, all before
    // the data block.
    const uint64_t headerEnd = instance ? uint64_t(endPos) : uint64_t(blockPos);
    w.seek(uint64_t(gridPos), grid);
    layout.compression = w.value<uint32_t>(headerEnd, "the compression flags of " + grid);
    checkMetadata(w, headerEnd, grid);
    checkTransform(w, headerEnd, grid);
    layout.topologyAt = w.at();
    layout.endAt = uint64_t(endPos);
    if (!instance) checkRootTopology(w, headerEnd, known->second, grid);
    w.seek(uint64_t(endPos), "the end of " + grid);
    layouts.push_back(std::move(layout));
  }
  return layouts;
}

// ---------------------------------------------------------------------------
// One grid's tree.

namespace {

// A node mask as stored: NUM_VALUES bits in 64-bit words.
struct Bits {
  std::vector<uint64_t> words;
  uint64_t count() const {
    uint64_t n = 0;
    for (uint64_t w : words) n += uint64_t(__builtin_popcountll(w));
    return n;
  }
  bool on(uint64_t i) const { return (words[i / 64] >> (i % 64)) & 1u; }
};

Bits readMask(Walk& w, uint64_t bits, uint64_t end, const std::string& what) {
  Bits m;
  m.words.resize(bits / 64);
  w.bytes(m.words.data(), bits / 8, end, what);
  return m;
}

struct TreeWalk {
  Walk& w;
  uint64_t end;            // the grid's end
  uint32_t compression;    // io::COMPRESS_*
  uint64_t valueBytes;     // sizeof(ValueType): inactive values are stored at full size
  uint64_t storedBytes;    // a value block's element: the value, or its half type
  bool halfReal;           // half storage of a real type (HalfReader reads nothing for no values)
  std::string grid;        // for messages

  // io::readCompressedValues (format >= 222): a metadata byte, up to two
  // inactive values, a selection mask, then the values (only the active ones
  // under mask compression): raw, or one zip/blosc chunk (int64 size; <= 0:
  // -size raw bytes). `decode`: the chunk is decompressed here with OpenVDB's
  // own decoder, so that a corrupt one is refused now, not thrown from inside
  // OpenVDB's topology read (where the node it allocated leaks).
  void values(uint64_t count, uint64_t activeCount, bool decode, const std::string& what) {
    const int8_t metadata = w.value<int8_t>(end, "the compression metadata of " + what);
    if (metadata < openvdb::io::NO_MASK_OR_INACTIVE_VALS || metadata > openvdb::io::NO_MASK_AND_ALL_VALS)
      throw w.corrupt(fmt::format("the compression metadata of {} is {}, not 0 to 6", what, int(metadata)));
    using namespace openvdb::io;
    if (metadata == NO_MASK_AND_ONE_INACTIVE_VAL || metadata == MASK_AND_ONE_INACTIVE_VAL)
      w.skip(valueBytes, end, "the inactive value of " + what);
    if (metadata == MASK_AND_TWO_INACTIVE_VALS) w.skip(2 * valueBytes, end, "the inactive values of " + what);
    if (metadata == MASK_AND_NO_INACTIVE_VALS || metadata == MASK_AND_ONE_INACTIVE_VAL ||
        metadata == MASK_AND_TWO_INACTIVE_VALS)
      w.skip(count / 8, end, "the selection mask of " + what);
    uint64_t n = count;
    if ((compression & COMPRESS_ACTIVE_MASK) && metadata != NO_MASK_AND_ALL_VALS) n = activeCount;
    if (halfReal && n == 0) return;
    const uint64_t bytes = n * storedBytes;
    if (!(compression & (COMPRESS_BLOSC | COMPRESS_ZIP))) return w.skip(bytes, end, "the values of " + what);
    const uint64_t chunkAt = w.at();
    const int64_t size = w.value<int64_t>(end, "the chunk size of the values of " + what);
    if (size <= 0) {
      if (size == INT64_MIN || uint64_t(-size) != bytes)
        throw w.corrupt(fmt::format("the values of {} are {} raw bytes, not {} ({} values of {} bytes)", what,
                                    size == INT64_MIN ? 0 : -size, bytes, n, storedBytes));
      return w.skip(bytes, end, "the values of " + what);
    }
    if (uint64_t(size) > end - w.at())
      throw w.corrupt(fmt::format("the compressed values of {} claim {} bytes, {} are left in the grid", what, size,
                                  end - w.at()));
    if (compression & COMPRESS_BLOSC) {
      // blosc_decompress_ctx trusts its header: the sizes it unpacks to
      // (nbytes, at byte 4) and reads (cbytes, at byte 12) must be the values'
      // and the chunk's.
      unsigned char header[16];
      if (size < 16) throw w.corrupt(fmt::format("the blosc chunk of {} is {} bytes, shorter than its header", what, size));
      w.bytes(header, 16, end, "the blosc header of " + what);
      uint32_t nbytes, cbytes;
      std::memcpy(&nbytes, header + 4, 4);
      std::memcpy(&cbytes, header + 12, 4);
      if (nbytes != bytes || cbytes != uint64_t(size))
        throw w.corrupt(fmt::format("the blosc chunk of {} ({} bytes) says it holds {} bytes unpacking to {}, not {}",
                                    what, size, cbytes, nbytes, bytes));
      w.seek(chunkAt + 8, what);
    }
    if (decode) {
      std::vector<char> out(bytes);
      w.seek(chunkAt, what);
      try {
        if (compression & COMPRESS_BLOSC) bloscFromStream(w.streamHere(), out.data(), bytes);
        else unzipFromStream(w.streamHere(), out.data(), bytes);
      } catch (const std::exception& e) {
        throw w.corrupt(fmt::format("the compressed values of {} do not decode to {} bytes ({})", what, bytes, e.what()));
      }
      w.seek(chunkAt + 8, what);
    }
    w.skip(uint64_t(size), end, "the compressed values of " + what);
  }

  // InternalNode::readTopology: child mask, value mask, its values, then each
  // child in mask order; a leaf's topology is its value mask (popcounts kept
  // for its values in the buffer pass).
  template <class NodeT>
  void topology(std::vector<uint64_t>& leafActive, const std::string& where) {
    using ChildT = typename NodeT::ChildNodeType;
    const Bits children = readMask(w, NodeT::NUM_VALUES, end, "the child mask of " + where);
    const Bits active = readMask(w, NodeT::NUM_VALUES, end, "the value mask of " + where);
    values(NodeT::NUM_VALUES, active.count(), /*decode=*/true, where);
    for (uint64_t i = 0; i < NodeT::NUM_VALUES; ++i) {
      if (!children.on(i)) continue;
      if constexpr (NodeT::LEVEL == 1) {
        leafActive.push_back(readMask(w, ChildT::NUM_VALUES, end, "a leaf's value mask in " + grid).count());
      } else {
        topology<ChildT>(leafActive, fmt::format("an internal node of level {} in {}", int(ChildT::LEVEL), grid));
      }
    }
  }
};

template <class GridT>
void walkTree(Walk& w, const VdbGridLayout& layout) {
  using RootT = typename GridT::TreeType::RootNodeType;
  using ValueT = typename RootT::ValueType;
  using ChildT = typename RootT::ChildNodeType;
  using LeafT = typename GridT::TreeType::LeafNodeType;
  using HalfT = typename openvdb::io::RealToHalf<ValueT>::HalfT;
  const bool halfReal = layout.halfFloat && openvdb::io::RealToHalf<ValueT>::isReal;
  const std::string grid = fmt::format("grid '{}'", printable(layout.uniqueName));
  TreeWalk t{w, layout.endAt, layout.compression, sizeof(ValueT), halfReal ? sizeof(HalfT) : sizeof(ValueT), halfReal,
             grid};
  // The root (checked by preflightVdbFile): buffer count, background, counts, tiles.
  w.seek(layout.topologyAt, grid);
  w.skip(4 + sizeof(ValueT), t.end, "the root of " + grid);
  const uint32_t tiles = w.value<uint32_t>(t.end, "the root tile count of " + grid);
  const uint32_t children = w.value<uint32_t>(t.end, "the root child count of " + grid);
  w.skip(uint64_t(tiles) * (12 + sizeof(ValueT) + 1), t.end, "the root tiles of " + grid);
  // Children: origin, then topology. OpenVDB keys them by origin in a map and
  // reads their buffers in the map's (sorted) order.
  std::map<std::tuple<int32_t, int32_t, int32_t>, std::vector<uint64_t>> leafActiveByChild;
  for (uint32_t c = 0; c < children; ++c) {
    int32_t origin[3];
    w.bytes(origin, sizeof origin, t.end, "a root child's origin in " + grid);
    const auto key = std::make_tuple(origin[0], origin[1], origin[2]);
    for (int32_t o : origin)
      if (o % int32_t(ChildT::DIM) != 0)
        throw w.corrupt(fmt::format("root child {} of {} has origin ({}, {}, {}), not a multiple of {}", c, grid,
                                    origin[0], origin[1], origin[2], uint64_t(ChildT::DIM)));
    if (leafActiveByChild.count(key))
      throw w.corrupt(fmt::format("root child {} of {} repeats the origin ({}, {}, {})", c, grid, origin[0], origin[1],
                                  origin[2]));
    t.template topology<ChildT>(leafActiveByChild[key], fmt::format("root child {} of {}", c, grid));
  }
  // Buffers: per leaf its value mask (skipped: OpenVDB uses the topology's)
  // and its values.
  for (const auto& [origin, leaves] : leafActiveByChild) {
    for (uint64_t active : leaves) {
      w.skip(LeafT::NUM_VALUES / 8, t.end, "a leaf's value mask in " + grid);
      t.values(LeafT::NUM_VALUES, active, /*decode=*/false, "a leaf of " + grid);
    }
  }
}

template <class F>
bool dispatchValueTree(const std::string& type, F&& f) {
  if (type == openvdb::FloatGrid::gridType()) return f(std::type_identity<openvdb::FloatGrid>{}), true;
  if (type == openvdb::DoubleGrid::gridType()) return f(std::type_identity<openvdb::DoubleGrid>{}), true;
  if (type == openvdb::Vec3SGrid::gridType()) return f(std::type_identity<openvdb::Vec3SGrid>{}), true;
  if (type == openvdb::Vec3DGrid::gridType()) return f(std::type_identity<openvdb::Vec3DGrid>{}), true;
  return false;
}

}  // namespace

bool preflightWalksTree(const VdbGridLayout& grid) {
  return dispatchValueTree(grid.type, [](auto) {});
}

void preflightVdbTree(const fs::path& file, const VdbGridLayout& grid) {
  Walk w(file);
  if (!dispatchValueTree(grid.type, [&](auto g) { walkTree<typename decltype(g)::type>(w, grid); }))
    throw InputError(file, fmt::format("grid '{}' holds a {} tree, which volstyle does not read", printable(grid.uniqueName),
                                       printable(grid.type)));
}

}  // namespace volstyle
