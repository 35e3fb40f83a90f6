/// @file prep.h
/// @brief `mvis prep`: the stages tetra and surface over every brick of a
/// store. Bricks run in parallel (TBB), each loading its atoms and a halo
/// through stream/, triangulating, certifying and writing its result to
/// STORE.prep/; a rerun reuses finished bricks, and the merged mesh is
/// written into the store at the end (see io/mesh.h).
#pragma once

#include <cstdint>
#include <string>

#include "io/mesh.h"
#include "prep/delaunay.h"

namespace mvis {

struct PrepOptions {
  std::string store;
  std::string alpha = "auto";  ///< auto, none, or a radius in Å
  bool merge_duplicates = false;
  /// Atoms closer than this (in the coordinates' unit) are coincident: a
  /// symmetry-expanded CIF puts copies 1e-14 apart.
  double duplicate_tolerance = 1e-6;
  uint64_t mem_bytes = 2ull << 30;
  bool keep_work = false;       ///< keep STORE.prep/ after the merge
  double halo = 0;              ///< starting halo in Å; 0 = chosen from the sample
  /// --tetra: auto (the pattern where a crystal spec is known and the
  /// sample's middle matches it), delaunay, or pattern (prep/pattern.h)
  std::string tetra = "auto";
  std::string crystal;          ///< --crystal spec file; empty: the store's
};

/// Where the time of `run_prep` went. Wall seconds per phase, and the
/// seconds the brick tasks spent in each step summed over threads (so with
/// N threads busy they add up to about N times the bricks phase).
struct PrepTimes {
  double sample = 0;  ///< the sample triangulations (alpha auto, halo)
  double bricks = 0;  ///< the per-brick pipeline
  double merge = 0;   ///< writing the merged mesh into the store
  double total = 0;
  double load_cpu = 0, delaunay_cpu = 0, cells_cpu = 0, write_cpu = 0;
};

struct PrepReport {
  MeshInfo mesh;
  PrepTimes times;
  size_t bricks = 0, reused = 0, widened = 0;
  /// --tetra pattern: the points (brick atoms and halo, summed over the
  /// bricks) whose star came from the cache of stars instead of CGAL
  size_t star_points = 0;
  bool already_done = false;
  double nearest = 0;  ///< median nearest-neighbour distance (auto)
};

/// @throws UsageError (bad --alpha), InputError (degenerate input: too few
/// atoms, coplanar, coincident atoms; a brick that cannot be certified),
/// IoError.
PrepReport run_prep(const PrepOptions& opt);

/// Delaunay statistics (median nearest-neighbour distance, circumradii) of
/// up to 8 cubes of about 20000 atoms each at fixed places in the atoms'
/// bounds, atoms ordered by id: independent of the brick layout. Also the
/// default voxel of the .vdb export.
SampleStats sample_store(const Store& store);

/// The alpha rule of `--alpha auto`: this many median nearest-neighbour
/// distances.
constexpr double kAutoAlphaFactor = 2.0;

}  // namespace mvis
