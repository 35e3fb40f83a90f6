/// @file density_surface.h
/// @brief Where `mvis prep --surface density` keeps its surface: the
/// isosurface of the Gaussian density (prep/density_surface.h) has its own
/// vertices, so it lives in a stage file of its own, `STORE.d/
/// density_surface.h5`, group `/density_surface`, published by rename
/// through a StageTransaction (io/stage.h):
///   vertices  float32 (n, 3)  positions, sorted (z, y, x)
///   normals   float32 (n, 3)  unit vertex normals, pointing out of the sample
///   triangles uint32 (m, 3)   vertex indices, counter-clockwise seen from
///                             outside, lowest index first, sorted
///   brick_triangles uint32 (m), brick_offset, brick_count uint64 (bricks):
///                             the triangles of each brick (the brick whose
///                             region holds the centroid), for the renderers
/// and attributes params, iso, voxel, sigma, nearest, volume, area. vertices,
/// normals and triangles depend only on the atoms and the settings (not on
/// the brick layout or the thread count); the brick lists follow the layout.
/// While the stage runs, each brick's splat (its voxel blocks of fixed-point
/// sums) is kept in STORE.prep/density-NNNNNNN.bin (io/brick_file.h), so a
/// killed run resumes after the bricks it finished.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "io/box.h"
#include "io/vdb.h"

namespace mvis {

class Store;

/// A stored vertex as a point.
inline Vec3 vertex_point(const std::array<float, 3>& p) { return {double(p[0]), double(p[1]), double(p[2])}; }

struct DensitySurfaceInfo {
  std::string params;  ///< the settings it was made with (prep's words)
  double iso = 0;      ///< atoms per volume
  std::array<double, 3> voxel{};
  double sigma = 0;
  double nearest = 0;  ///< the median nearest-neighbour distance sigma came from (0: an older file)
  uint64_t vertices = 0, triangles = 0;
};

struct DensitySurface {
  std::vector<std::array<float, 3>> vertices, normals;
  std::vector<std::array<uint32_t, 3>> triangles;
  std::vector<uint32_t> brick_triangles;
  std::vector<uint64_t> brick_offset, brick_count;
  DensitySurfaceInfo info;
};

/// Writes the stage file and publishes it. @throws IoError.
void commit_density_surface(const Store& store, const DensitySurface& s);
/// False when the store has no density surface (or one of an older import).
bool read_density_surface_info(const Store& store, DensitySurfaceInfo& info);
/// @throws InputError when there is none (naming the prep to run).
DensitySurface read_density_surface(const Store& store);
/// One brick's splat, the density stage's per-brick scratch file. A file
/// made with other `params`, cut short or of another kind reads as absent.
/// @throws IoError.
void write_brick_density(const std::string& path, const std::string& params, const std::vector<VoxelBlock>& blocks);
bool read_brick_density(const std::string& path, const std::string& params, std::vector<VoxelBlock>& blocks);

/// Removes the stage file (prep --surface alpha after a density one).
void remove_density_surface(const Store& store);

}  // namespace mvis
