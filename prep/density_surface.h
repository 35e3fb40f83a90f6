/// @file density_surface.h
/// @brief `mvis prep --surface density`: the isosurface of the Gaussian
/// density (prep/density.h, the grid `mvis export --to vdb` writes), meshed
/// with OpenVDB's volumeToMesh in the OpenVDB module, with area-weighted
/// vertex normals, stored in its own stage file (io/density_surface.h).
/// The density is splatted brick by brick in parallel (fixed-point sums, so
/// any brick layout and thread count give the same grid); the mesh is of
/// the merged grid and put into a canonical order (vertices by position,
/// triangles by their vertex indices), so the stored datasets depend only
/// on the atoms and the settings.
/// @note On periodic axes the grid wraps: the voxels near a cell face are
/// copied past the opposite one before meshing, and a triangle is kept
/// where its centroid lies in the cell (half-open), so the surface runs on
/// across the faces and each piece is stored once. Triclinic periodic cells
/// are refused, as by the export.
#pragma once

#include <cstdint>
#include <string>

namespace mvis {

struct MeshInfo;

struct DensitySurfaceOptions {
  std::string store;
  double voxel = 0;         ///< --density-voxel; 0: sigma
  double radius_scale = 2;  ///< --density-radius-scale: sigma = this x half the median nearest-neighbour distance
  double iso = 0;           ///< --density-iso, atoms per volume; 0: kDefaultIsoFraction x the bulk density
  double nearest = 0;       ///< the median nearest-neighbour distance when known; 0: measured
  uint64_t mem_bytes = 2ull << 30;
  bool keep_work = false;   ///< keep the per-brick splats in STORE.prep/ after the stage
};

/// The default isovalue: this fraction of the bulk density, taken as the
/// atoms over the alpha mesh's volume (rounded to 6 significant digits, so
/// the summation order of the tets' volumes cannot change it). With the
/// default sigma (the nearest-neighbour distance) and voxel (sigma) a dense
/// fcc block's surface then encloses the alpha mesh's volume within 0.3 %
/// (4000 atoms) and 4 % (32000 atoms) (bench/RESULTS.md).
inline constexpr double kDefaultIsoFraction = 0.5;

struct DensitySurfaceReport {
  bool already_done = false;  ///< made before with the same settings
  bool sampled = false;       ///< the checks measured the nearest-neighbour distance (set by the caller)
  size_t bricks = 0, reused = 0;  ///< reused: bricks whose splat a killed run had left
  uint64_t vertices = 0, triangles = 0;
  double iso = 0, sigma = 0, voxel = 0;
  double check_seconds = 0;  ///< the checks before the tetra stage (check_density_surface), set by the caller
  double splat_seconds = 0, mesh_seconds = 0, seconds = 0;
};

/// The checks run_density_surface makes before any work (the options, the
/// cell, a voxel whose grid would exceed --mem), for `prep` to make before
/// its tetra stage; returns the median nearest-neighbour distance, for
/// opt.nearest (the sample triangulations measuring it cost seconds on a
/// large store, so a density surface already stored lends its own; it
/// depends on the atoms only). `sampled`: whether it was measured.
/// @throws as run_density_surface.
double check_density_surface(const DensitySurfaceOptions& opt, bool* sampled = nullptr);

/// Makes and stores the density surface; `mesh` is the store's alpha mesh
/// (its volume sets the default isovalue). Nothing is done when the store
/// has it with these settings; a killed run's finished bricks are reused.
/// @throws UsageError (bad option, a voxel whose grid exceeds --mem),
/// InputError (a triclinic periodic cell, no surface at this isovalue), IoError.
DensitySurfaceReport run_density_surface(const DensitySurfaceOptions& opt, const MeshInfo& mesh);

}  // namespace mvis
