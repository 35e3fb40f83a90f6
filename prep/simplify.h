/// @file simplify.h
/// @brief Stage `simplify` of `mvis prep --simplify`: lossless edge
/// collapses (the paper's Algorithm 2, §4.3) on each brick's tets, shortest
/// edge first. A half-edge collapse u -> v moves atom vertex u onto its
/// neighbour v: the tets holding both vanish, the others holding u are
/// stretched to v. It is made only when
///  - u lies on no boundary face of the brick's tets (the brick's faces to
///    its neighbours and the sample's surface are frozen, vertex for vertex,
///    so the region each brick's tets cover is unchanged: the surface, the
///    stitching and each brick's render footprint stay as they were);
///  - every stretched tet keeps its orientation sign, strictly (CGAL's exact
///    orientation predicate): none inverts or flattens;
///  - the link condition holds (lk(u) ∩ lk(v) = lk(uv): the common
///    neighbours of u and v are those of edge uv, the common link edges
///    those of uv's tets, no common link triangle), so the mesh stays a
///    manifold tetrahedralization;
///  - the lossless rule: every atom of every tet around u (those removed and
///    those stretched) has the same value of the channel the simplified mesh
///    is made for (bitwise-equal floats, NaN never equal), and for the
///    defect channels that value is 0 (the paper's rule: no tet holding an
///    atom with a non-zero defect value is touched). The renderers
///    interpolate that value linearly over each tet, so over the region of
///    u's star it is the same constant before and after: no image changes.
///    With a flat interval (--simplify-flat LO:HI) every value in [LO, HI]
///    (for the defect formula: atoms whose three normalised channels all
///    lie in it) counts as one value: a transfer function constant or
///    clear over [LO, HI] gives every point of u's star, interpolated from
///    values in it, the same colour before and after (the renderer checks
///    that before it draws this mesh, render/mesh_choice.h);
///  - each stretched tet's lowest vertex (row, then image shift) is still an
///    atom of the brick at shift 0, so the brick still owns every tet it
///    stores (the rule of io/mesh.h);
///  - no stretched tet is worse (volume over the cube of its RMS edge
///    length, 1 for a regular tet) than 1e-3 or the worst tet of u's star
///    before, when that is lower (exact orientation alone admits slivers
///    that double-precision consumers would see flat); with the quality
///    floor (--simplify-quality), none is worse than the worst of u's star.
/// @note Per brick, serial inside a brick, and every choice depends only on
/// the atoms' rows, positions and values: the result is the same whatever
/// the thread count. Brick faces are frozen, so a different brick layout
/// gives a different (equally lossless) mesh; the image is the same.
#pragma once

#include <array>
#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "io/box.h"
#include "io/mesh.h"
#include "io/simplified.h"

namespace mvis {

/// One brick's tets and what the collapses read of their atoms.
struct SimplifyInput {
  const std::vector<std::array<int64_t, 4>>* tets = nullptr;
  const std::vector<TetImages>* images = nullptr;  ///< null or empty: no image shifts
  uint64_t first = 0, last = 0;  ///< the brick's rows [first, last)
  /// The position of atom `row` shifted by image `n`.
  std::function<Vec3(int64_t row, const ImageShift& n)> position;
  /// The channel value of atom `row` (NaN: never collapsed around).
  std::function<float(int64_t row)> value;
  bool quality_floor = false;
  /// The rule of io/mesh.h: every tet's lowest row (at shift 0) is in
  /// [first, last), kept by every stretch. Off for a pattern mesh, whose
  /// implied tets are filed under their anchor's brick: its tets stay
  /// filed under the brick they came from.
  bool owned_by_lowest_row = true;
};

/// The tets left, in the brick's order of the tets they came from.
BrickSimplified simplify_brick(const SimplifyInput& in);

struct SimplifyOptions {
  std::string store;
  /// The colouring the mesh is lossless for: "auto" (defects when the store
  /// has defect values, else species), "defects", a defect channel
  /// (defect_scalar, ...), "species", a structure channel or a store scalar.
  std::string channel = "auto";
  bool quality_floor = false;
  /// --simplify-flat: [LO, HI] counted as one value (SimplifiedInfo::flat).
  std::optional<std::pair<double, double>> flat;
  /// A pattern mesh: the edge of the lattice blocks (in cells) whose
  /// pattern tets become one cone each (simplify_pattern_blocks); 0: none,
  /// every pattern tet is expanded and goes through the collapses.
  int block_cells = 4;
  /// A Delaunay mesh: consecutive bricks of at most this many atoms in all
  /// are simplified as one (only the faces between such groups frozen); 0:
  /// each brick alone. The groups depend on the brick table only.
  uint64_t group_atoms = 0;
  uint64_t mem_bytes = 2ull << 30;
  bool keep_work = false;
};

struct SimplifyReport {
  size_t bricks = 0, reused = 0;
  /// A pattern mesh: lattice blocks made cones / tried (whole in a brick).
  uint64_t blocks = 0, blocks_tried = 0;
  bool already_done = false;
  SimplifiedInfo info;
  double bricks_s = 0, merge_s = 0, total_s = 0;  ///< wall seconds
};

/// "LO:HI" of --simplify-flat: two finite numbers, LO <= HI.
/// @throws UsageError naming the option.
std::pair<double, double> parse_simplify_flat(const std::string& text);

/// @throws InputError (no mesh; unknown channel or its stage not run), IoError.
SimplifyReport run_simplify(const SimplifyOptions& opt);

}  // namespace mvis
