/// @file pattern_mesh.h
/// @brief Implicit storage of pattern tetrahedra: a unit-cell pattern (the
/// tets of the ideal lattice's Delaunay triangulation whose lexicographically
/// lowest vertex lies in cell 0, as lattice sites) and, per brick, the runs
/// of atom rows ("anchors") whose pattern tets are all in the mesh. The mesh
/// view (io/mesh.h, MeshReader) expands a brick's anchors into tets by
/// matching the atoms around the brick to their sites again.
#pragma once

#include <array>
#include <cstdint>
#include <cstddef>
#include <functional>
#include <memory>
#include <string>
#include <unordered_map>
#include <vector>

#include "io/lattice.h"

namespace mvis {

class Store;
struct AtomBatch;

struct CellPattern {
  /// Tets as sites relative to the anchor's cell; vertex 0 is the anchor
  /// (cell 0), the order is positive. Grouped by the anchor's basis site.
  std::vector<std::array<SiteKey, 4>> tets;
  /// The tets anchored at basis site s: [site_begin[s], site_begin[s + 1]).
  std::vector<uint32_t> site_begin;
  /// How far (ideal, Å) a vertex of a tet lies from its anchor, at most.
  double reach = 0;
  /// A hash of the table: equal patterns, equal ids.
  uint64_t id() const;
  size_t anchored(int32_t site) const {
    return site_begin[static_cast<size_t>(site) + 1] - site_begin[static_cast<size_t>(site)];
  }
};

/// Rows [first, first + count) are anchors.
using AnchorRun = std::array<int64_t, 2>;

/// Anchor rows (ascending) as runs.
std::vector<AnchorRun> anchor_runs(const std::vector<int64_t>& rows);

/// What a mesh with pattern cells keeps besides its explicit tets.
struct PatternStorage {
  LatticeSites lattice{Mat3{{{1, 0, 0}, {0, 1, 0}, {0, 0, 1}}}, Vec3{0, 0, 0}, {Vec3{0, 0, 0}}, 0, 1};
  CellPattern pattern;
  std::vector<AnchorRun> runs;                       ///< all bricks, in brick order
  std::vector<uint64_t> run_offset, run_count;       ///< per brick
  std::vector<uint64_t> tets;                        ///< pattern tets per brick
};

/// Brick o's atoms, from a cache the caller keeps (empty: read from the store).
using BrickAtoms = std::function<std::shared_ptr<const AtomBatch>(size_t)>;

/// The positions and rows of the atoms inside `box` (closed), read from the
/// bricks whose atoms' bounds meet it, in brick order; every atom of brick
/// `whole` is taken, inside the box or not.
void atoms_in_box(const Store& store, const Bounds3& box, std::vector<Vec3>& pos, std::vector<int64_t>& row,
                  size_t whole = SIZE_MAX, const BrickAtoms& atoms = {});

/// Brick b's anchors (row, site), run by run, and the row of every atom
/// matched to a lattice site within the pattern's reach of the brick (its
/// atoms within tolerance of their sites, a rival within another).
/// @throws IoError when an anchor row no longer sits alone at its site (the
/// store's atoms changed after prep).
struct PatternSites {
  std::vector<std::pair<int64_t, SiteKey>> anchors;
  std::unordered_map<SiteKey, int64_t, SiteKeyHash> row_of;
};
PatternSites pattern_sites(const Store& store, const PatternStorage& ps, size_t b, const BrickAtoms& atoms = {});

/// The pattern tets of brick b, rows ascending per tet, anchor by anchor
/// (each anchor's tets in pattern order). Reads the atoms of the brick and
/// of the bricks within the pattern's reach. @throws IoError when an
/// anchor's site or a vertex site has no atom of its own (the store's atoms
/// changed after prep).
void expand_pattern_brick(const Store& store, const PatternStorage& ps, size_t b,
                          std::vector<std::array<int64_t, 4>>& out);

}  // namespace mvis

namespace mvis {
/// Writes `ps` as the group `pattern` under `tetra` (an open HDF5 group;
/// caller holds h5::Lock): the lattice on its grid, the pattern table and
/// the anchor runs per brick.
void write_pattern_storage(int64_t tetra, const PatternStorage& ps);
/// False when `tetra` has no pattern group. @throws InputError when it is
/// malformed.
bool read_pattern_storage(int64_t tetra, PatternStorage& ps);
}  // namespace mvis
