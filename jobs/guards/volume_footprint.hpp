// The VolumeFootprint of a job (jobs/guards/resource_limits.hpp) read from its VDB
// without loading voxel values: OpenVDB's delayed loading reads the tree
// topology (value masks, tiles) and leaves leaf buffers on disk. From it:
// the engine's brick count (the 8^3 bricks, aligned as volume/vdb_io.cpp
// aligns them, touched by each leaf's active box grown by one voxel, plus
// active tiles), the brick table's box, the active voxel count, and the bytes
// the loader's trees will take (tiles included: the loader voxelizes them).
// Part of volstyle_runner (links OpenVDB and OpenImageIO).
// The file is read in a sandboxed child process (readVolumeFootprint).
#pragma once

#include <optional>
#include <string_view>

#include "jobs/guards/resource_limits.hpp"

namespace volstyle::jobs {

/// Reads the footprint in this process; std::nullopt when the file cannot be
/// read or has no such grid (the job's loader then reports the error itself).
/// Reads the grids fully (not delay-loaded) when `fullRead`, which validates
/// the voxel data too.
std::optional<VolumeFootprint> readVolumeFootprintInProcess(const JobSpec& spec, bool fullRead = false);

/// The FootprintReader volstyle uses: reads the VDB FULLY in a child process
/// whose address space is capped at `memoryBudget` above what it inherits
/// (0: 80% of RAM) and which is killed after 120 s. OpenVDB trusts the sizes
/// in a file: a corrupt one can make it allocate tens of GB (measured: 22 GB
/// for a 5 KB file with garbage in its middle) or crash. In the child that
/// costs only the child; the job then fails with exit code 3 naming the file,
/// and the worker never loads it.
/// The child is this executable (/proc/self/exe) run as
/// `volstyle __volume-footprint ...`: main() must hand that to footprintProbeMain.
FootprintResult readVolumeFootprint(const JobSpec& spec, std::uint64_t memoryBudget);

inline constexpr std::string_view kFootprintProbeCommand = "__volume-footprint";
/// main() of the probe child; prints "footprint B BB A T E" or "none"; exit 3
/// when reading threw (bad_alloc past the cap included).
int footprintProbeMain(int argc, char** argv);

}  // namespace volstyle::jobs
