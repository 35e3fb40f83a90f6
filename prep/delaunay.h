/// @file delaunay.h
/// @brief Per-brick Delaunay tetrahedralization with the stitching rules of
/// DESIGN.md: a brick's atoms plus a halo go into CGAL's
/// Delaunay_triangulation_3 (exact predicates, symbolic perturbation, so
/// cospherical lattices are split the same way in every brick); the tets
/// whose lowest-id vertex the brick owns are kept when certified globally
/// Delaunay, filtered by circumradius, and their faces not shared with
/// another kept tet form the surface. The only translation unit with CGAL.
#pragma once

#include <array>
#include <cstdint>
#include <limits>
#include <memory>
#include <vector>

#include "io/box.h"
#include "io/mesh.h"

namespace mvis {

/// prep --tetra pattern (prep/pattern.h): what a brick's triangulation
/// leaves to the pattern. The points inside the pattern region (all their
/// tets are pattern tets) are not triangulated: the rest, S, is, and a tet
/// of S's triangulation is a tet of the whole point set's when, besides
/// the halo certificate, none of the left-out points lies in its sphere
/// (CGAL's perturbed test), as every tet that is not a pattern tet has its
/// vertices in S. The pattern tets with a face on S (three vertices in S)
/// settle which faces are surface.
struct PatternRegion {
  /// per point: 0 in S; 1 left out, inside the pattern region (it blocks
  /// the tets whose spheres hold it); 2 left out, beyond the certified halo
  std::vector<uint8_t> out;
  /// pattern tets with three or four vertices in S: local indices in the
  /// pattern's (positive) order
  std::vector<std::array<uint32_t, 4>> tets;
  /// per tet: this brick stores it (an anchor's tet: the anchor is owned;
  /// else its lowest-row vertex is)
  std::vector<uint8_t> stored;
  /// Pattern tets of atoms that anchor only some of theirs, whose lowest-row
  /// vertex is owned: stored as explicit tets (local indices, positive order).
  std::vector<std::array<uint32_t, 4>> emit;
  /// Such tets with a vertex beyond the certified halo (a wider one is asked for).
  size_t unseen = 0;
  /// Surface faces at the points whose star came from the pattern's cache
  /// of stars (left out, out = 1): three vertices, the fourth of the kept
  /// cell on the face, and whether this brick stores the face (it owns
  /// that cell's lowest-row vertex).
  std::vector<std::pair<std::array<uint32_t, 4>, bool>> star_faces;
  /// The duplicate tolerance is below the site tolerance: then no point
  /// inside the region has another within it (each holds its site alone).
  bool alone = false;
};

struct LocalInput {
  std::vector<Vec3> pos;     ///< the brick's atoms first, then its halo
  /// Where volume, areas and normals are measured (the atoms' own positions
  /// when `pos` is prep --tetra pattern's modified set); empty: at pos.
  std::vector<Vec3> actual;
  std::vector<int64_t> row;  ///< global row of each atom (the vertex id)
  std::vector<int64_t> id;   ///< input atom id (which duplicate is dropped)
  /// Image shift of each point (periodic cells; empty: all zero). A vertex
  /// is (row, image): the owned atoms have shift 0, a halo point may be an
  /// image of any atom, the brick's own included.
  std::vector<ImageShift> image;
  std::array<bool, 3> periodic{false, false, false};  ///< the cell's periodic axes
  /// The cell vectors as the images were made (pos of an image = its atom's
  /// + n a + m b + l c exactly, on prep's periodic grid).
  Mat3 cell_edges{};
  size_t owned = 0;          ///< pos[0, owned) are the brick's own atoms
  Bounds3 region;            ///< the brick's region
  double halo = 0;           ///< width of the halo that was loaded
  Bounds3 all;               ///< bounds of every atom of the sample
  double alpha = std::numeric_limits<double>::infinity();  ///< inf = keep all (convex hull)
  bool merge_duplicates = false;
  double duplicate_tolerance = 0;  ///< points closer than this are coincident (0: equal coordinates only)
  /// With alpha = inf: the extreme points of all atoms (see
  /// extreme_points). A hull face of the brick is a face of the global
  /// convex hull when none of them lies beyond its plane.
  const std::vector<Vec3>* hull = nullptr;
  /// prep --tetra pattern: triangulate only the points outside the pattern
  /// region; the mesh then holds the other tets (explicit) and the surface
  /// faces of all, pattern tets included.
  const PatternRegion* pattern = nullptr;
};

using Tet = std::array<int64_t, 4>;   ///< rows, ascending
using Tri = std::array<int64_t, 3>;   ///< rows, smallest first, counter-clockwise seen from outside

struct LocalResult {
  /// Kept tets this brick owns and their surface faces (both sorted),
  /// volume, area, normals, duplicates dropped: what the brick stores.
  BrickMesh mesh;
  /// Needed tets or faces the halo cannot certify: 0 when there are none,
  /// else at least 1 (once a tet fails, the faces of later ones are not
  /// looked at: the brick is done again wider).
  size_t uncertified = 0;
  int dimension = 3;           ///< of the local point set
  /// Coincident atoms: (kept id, duplicate id) pairs among the owned atoms.
  std::vector<std::pair<int64_t, int64_t>> duplicates;
  /// The narrowest halo that would hold the sphere of every uncertified tet
  /// (the grown brick must contain it); inf when some failure has no sphere
  /// to measure (a hull or surface face, a flat cell, a point set of fewer
  /// than 3 dimensions); 0 when everything is certified.
  double needed_halo = 0;
  /// Seconds spent building the triangulation, and in the pass over its
  /// cells (circumspheres, certification, alpha filter, surface faces).
  double delaunay_s = 0, cells_s = 0;
  /// With `pattern` (its moved points): the brick's explicit tets that are
  /// flat or inverted at the atoms' actual positions, and one's lowest row.
  size_t inverted = 0;
  int64_t inverted_row = -1;
};

/// A brick's triangulation kept between halo widenings. When a halo does
/// not certify every needed tet, the wider halo's extra points are inserted
/// into the triangulation that exists instead of triangulating the brick
/// again, and the cells the insertion left alone keep their circumspheres.
/// Delaunay with symbolic perturbation does not depend on the insertion
/// order, so the result is, bit for bit, that of a fresh triangulation of
/// the wider input.
class LocalTriangulation {
 public:
  LocalTriangulation();
  ~LocalTriangulation();
  LocalTriangulation(const LocalTriangulation&) = delete;
  LocalTriangulation& operator=(const LocalTriangulation&) = delete;
  /// Triangulates `in` and certifies its tets. `unchanged`: the number of
  /// leading points of `in` that are the whole input of the previous call,
  /// in order and with the same rows, ids, images and positions (the rest
  /// are new halo points): those are inserted into the kept triangulation.
  /// 0, or a new point that changes which coincident points are dropped:
  /// a fresh triangulation.
  LocalResult triangulate(const LocalInput& in, size_t unchanged = 0);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// The star of points[center] in the Delaunay triangulation of `points`
/// (CGAL's, perturbed as in a brick), for prep --tetra pattern's cached
/// stars (prep/pattern.h): the cells at the point of circumradius at most
/// alpha, and the faces at the point with such a cell on one side only.
struct LocalStar {
  /// false: some cell at the point has a radius within rounding of alpha,
  /// or no point was given there (the star is left to the brick's CGAL run)
  bool valid = false;
  std::vector<std::array<uint32_t, 4>> kept;  ///< point indices
  /// surface faces at the point: three vertices, the kept cell's fourth,
  /// and that cell's index in `kept`
  std::vector<std::array<uint32_t, 5>> faces;
};
LocalStar local_star(const std::vector<Vec3>& points, uint32_t center, double alpha);

/// LocalTriangulation().triangulate(in): one brick, one halo.
LocalResult triangulate_local(const LocalInput& in);

/// One Delaunay triangulation of all points, the finite cells as sorted
/// index quadruples (sorted list): the oracle the stitched mesh must equal.
std::vector<Tet> global_delaunay(const std::vector<Vec3>& points);

/// A tet of a periodic point set: point indices (rows) and the image shift
/// of each vertex, sorted by (index, shift) and relative to the first
/// vertex (shift 0): the canonical copy of its translation class.
using PeriodicTet = std::pair<Tet, std::array<ImageShift, 4>>;

/// CGAL's periodic Delaunay triangulation (Periodic_3_Delaunay_triangulation_3)
/// of `points` in the cube [0, L)^3: every tet of the periodic point set
/// once, canonical, sorted. The oracle of a periodic store's mesh. Empty
/// when CGAL cannot triangulate in one sheet (too few points).
std::vector<PeriodicTet> periodic_global_delaunay(const std::vector<Vec3>& points, double L);

/// The extreme points (vertices of the convex hull) of `points`, sorted.
/// Any point lies beyond a plane only if one of these does, so they decide
/// exactly whether a face is on the global hull; the extreme points of a
/// union are those of the union of the parts' extreme points.
std::vector<Vec3> extreme_points(const std::vector<Vec3>& points);

/// What one Delaunay triangulation of a sample of atoms says about them.
struct SampleStats {
  double nearest = 0;          ///< median distance to the nearest other point (0: fewer than two)
  std::vector<double> radii;   ///< circumradii of the cells well inside the sample, ascending
};
SampleStats sample_delaunay(const std::vector<Vec3>& points);

}  // namespace mvis
