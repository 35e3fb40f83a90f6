/// @file density.h
/// @brief Gaussian density grids of a store (`mvis export --to vdb`): every
/// atom is a Gaussian of width sigma, sampled at the voxel centres and
/// normalised so its voxels sum to one atom; `density` is atoms per volume,
/// `density_SPECIES` the same per species, and every other grid (a defect
/// channel, a store scalar) the density-weighted mean of the atoms' values.
/// Bricks splat their own atoms (and, on periodic axes, the images that
/// reach across a face) into dense blocks, in parallel; the blocks are
/// added as fixed-point integers (io/vdb.h), so the grids do not depend on
/// the brick layout, the thread count or the order of the additions.
/// @note The whole sparse grid is held in memory (OpenVDB writes whole
/// grids); a voxel size whose grid would not fit --mem is refused before
/// any work, naming a size that fits.
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "io/vdb.h"

namespace mvis {

struct VdbExportOptions {
  std::string store, output;
  bool force = false;
  double voxel = 0;          ///< voxel edge; 0: half the median nearest-neighbour distance
  double radius_scale = 1;   ///< sigma = radius_scale x half the median nearest-neighbour distance
  double nearest = 0;        ///< that distance when known (sample_store); 0: measured here
  bool voxel_is_sigma = false;  ///< voxel 0 means sigma (the density surface) instead of half that distance
  std::string grids;         ///< comma list; empty: density, per-species densities, every defect channel
  uint64_t mem_bytes = 2ull << 30;
  /// The options' names in messages (prep's density surface has its own).
  struct Flags {
    const char* voxel = "--voxel";
    const char* radius_scale = "--radius-scale";
  } flags;
};

struct VdbExportReport {
  std::vector<std::string> grids;
  double voxel = 0, sigma = 0, nearest = 0;  ///< voxel: the edge asked for (or the default)
  std::array<double, 3> voxel_edges{};        ///< per axis: a periodic edge holds whole voxels
  uint64_t atoms = 0, active_voxels = 0, bytes = 0;
  double seconds = 0;        ///< all of it
  double bricks_seconds = 0; ///< the brick pipeline (wall)
  double splat_cpu = 0;      ///< task seconds splatting (summed over threads)
  double merge_cpu = 0;      ///< adding the blocks into the sparse sums (serial)
  double write_seconds = 0;  ///< float grids and the file
};

/// The density grid alone, for the density surface (prep/density_surface.h).
struct DensityGrid {
  std::unique_ptr<VdbAccumulator> sums;  ///< quantity 0: the weights
  std::array<double, 3> voxel{};         ///< voxel (i, j, k) is centred at (i v0, j v1, k v2)
  double sigma = 0, nearest = 0;
  double scale = 0;                      ///< density (atoms per volume) = sum * scale
  std::array<int64_t, 3> lo{}, hi{};     ///< the voxel index box, inclusive
  std::array<bool, 3> periodic{};
  double splat_seconds = 0;
  size_t reused = 0;                     ///< bricks whose splat an earlier run left in `work`
};

/// The `density` grid of opt.store (opt.grids and opt.output unused),
/// checked against opt.mem_bytes before any work as the export is. With
/// `work` (one path per brick, prep/work_files.h) each brick's splat is
/// kept there and a file an earlier run left with the same settings is
/// taken instead of splatting the brick again (the caller removes them).
/// @throws as export_vdb.
DensityGrid splat_density(const VdbExportOptions& opt, const std::vector<std::string>* work = nullptr);

/// splat_density's checks alone (before any work); returns the median
/// nearest-neighbour distance they measured. @throws as export_vdb.
double check_density_grid(const VdbExportOptions& opt);

/// The grid names `--grids` accepts for this store, defaults first.
std::vector<std::string> vdb_grid_names(const std::string& store);

/// @throws UsageError (unknown grid, a voxel that needs more than --mem,
/// existing output), InputError (no atoms, a triclinic periodic cell, a
/// periodic cell thinner than the kernel), IoError.
VdbExportReport export_vdb(const VdbExportOptions& opt);

}  // namespace mvis
