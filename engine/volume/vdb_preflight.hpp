// Checks of a .vdb file's structure against its size, made before OpenVDB
// reads it: where a corrupt file would make OpenVDB 10 allocate far more than
// the file holds, loop billions of times, or load a byte that is not 0 or 1
// into a bool (undefined behaviour), volstyle refuses it first with an
// InputError that names the file, the grid and what is wrong (found by
// tests/fuzz/fuzz_vdb.cpp; see tests/fuzz/known_issues/README.md). The image
// files' counterpart is io/image_preflight.hpp.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

namespace volstyle {

// Walks what OpenVDB's io::File reads before the trees' node data: the header,
// the file's metadata, every grid descriptor, and per grid its metadata, its
// transform and the root node's tiles, each length and count against the bytes
// left in the file (or in the grid's own block), each bool byte for 0 or 1,
// each type name against the types OpenVDB registers. Refused too (with what to
// do): files older than format 222 (OpenVDB 3, 2014) or newer than this
// OpenVDB reads, and files written without grid offsets (to a pipe), whose
// grids can only be found by decoding every tree. Not checked: the internal
// and leaf nodes' masks and compressed values (OpenVDB's own reader bounds
// those by the node sizes; a corrupt block is an exception it reports).
// A file that does not start with the VDB magic number: nothing (OpenVDB says
// "not a VDB file").
//
// Returns where each grid lies (in the file's order; empty for a file without
// the magic number), for preflightVdbTree.
struct VdbGridLayout {
  std::string uniqueName;    // as io::File::readGrid takes it ("density[1]" where several share a name)
  std::string type;          // tree type without "_HalfFloat" ("Tree_float_5_4_3")
  bool halfFloat = false;    // values stored as half
  std::string instanceOf;    // the unique name of the grid whose tree this one shares, or empty
  uint32_t compression = 0;  // io::COMPRESS_* flags of the grid's blocks
  uint64_t topologyAt = 0;   // where the tree starts (after the metadata and transform)
  uint64_t endAt = 0;        // the grid's end offset
};
std::vector<VdbGridLayout> preflightVdbFile(const std::filesystem::path& file);

// Whether preflightVdbTree walks trees of this type: the value trees readVdb
// loads (float, double, vec3s, vec3d; any of them stored as half).
bool preflightWalksTree(const VdbGridLayout& grid);
// Walks one grid's tree as Tree::readTopology and Tree::readBuffers read it:
// the root's children (aligned, distinct origins: OpenVDB leaks a child whose
// origin repeats), every internal node's masks and compressed values (each
// block decompressed here once, with OpenVDB's own decoder, so that OpenVDB's
// topology read cannot throw after allocating a node), every leaf's mask, then
// each leaf's value block in the order OpenVDB reads them (raw sizes exact,
// compressed sizes within the grid). For a grid that preflightWalksTree
// refuses: an InputError (it is not read).
void preflightVdbTree(const std::filesystem::path& file, const VdbGridLayout& grid);

}  // namespace volstyle
