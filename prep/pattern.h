/// @file pattern.h
/// @brief Pattern-based tetrahedralization (`mvis prep --tetra pattern`).
/// The global mesh is the Delaunay triangulation of a modified point set:
/// atoms that occupy a lattice site alone (io/lattice.h) sit at the site's
/// ideal grid position, the others where they are. CGAL's symbolic
/// perturbation orders points lexicographically, which an exact lattice
/// translation keeps, so wherever the sample is perfect that triangulation
/// is the unit cell's pattern repeated; those tets are stored as anchor
/// rows (io/pattern_mesh.h), the rest (defect regions) explicitly.
/// @note Free cells only; the brick stitching, certificate and alpha rule
/// are prep's (prep/delaunay.h), run on the modified points.
#pragma once

#include <memory>
#include <optional>
#include <unordered_map>
#include <vector>

#include "io/error.h"
#include "io/lattice.h"
#include "io/mesh.h"
#include "io/pattern_mesh.h"
#include "prep/delaunay.h"
#include "prep/prep.h"

namespace mvis {

class Store;
struct StarCache;

/// The circumball of a pattern tet and the sites it holds (closed, with a
/// margin), relative to the anchor.
struct PatternBall {
  Vec3 center;   ///< from the anchor's ideal position
  double radius;
  std::vector<SiteKey> sites;  ///< relative to the anchor's cell
};

/// Everything a run needs about the pattern, made once per crystal spec.
struct PatternPrep {
  LatticeSites lattice;
  CellPattern pattern;
  std::vector<PatternBall> balls;  ///< per pattern tet
  /// per basis site: the (pattern tet, vertex) pairs at that site
  std::vector<std::vector<std::pair<uint32_t, uint32_t>>> incident;
  /// per basis site: the sites within one pattern edge (relative to its
  /// cell), which must all hold an atom alone for the atom to move
  std::vector<std::vector<SiteKey>> near_sites;
  /// per basis site: the sites in the balls of the tets anchored there
  /// (their union, sorted), which must all hold an atom alone
  std::vector<std::vector<SiteKey>> ball_sites;
  double max_radius = 0, max_edge = 0;
  /// How much narrower the certified halo is than the loaded one: an atom's
  /// match, and an anchor's decision, depend on atoms this far away.
  double margin = 0;
  /// Cached stars (pattern_region): per basis site, the sites within
  /// star_radius (2 alpha: every kept cell at the site and its neighbours
  /// at the site lie in that ball), relative to its cell; the site itself
  /// is entry star_self[s].
  double star_radius = 0;
  std::vector<std::vector<SiteKey>> star_sites;
  std::vector<uint32_t> star_self;
  /// The stars computed so far, by basis site and which of star_sites are
  /// held (shared by the bricks and threads of a run); null: none are
  /// cached (MVIS_PATTERN_STARS=0, for tests and benchmarks, or a basis
  /// with too many sites in the ball).
  std::shared_ptr<StarCache> stars;
};

/// The pattern of `spec`: the tets of CGAL's Delaunay triangulation of a
/// block of ideal sites whose lowest vertex lies in cell 0.
/// @throws InputError when its tets do not fill the cell or are wider than
/// alpha (the alpha filter would drop them).
PatternPrep make_pattern_prep(const CrystalSpec& spec, double tolerance, double extent, double alpha);

/// The point at each site of a brick's atoms: a dense table over the
/// cells they span (a hash table when that box is far larger than the
/// points, e.g. a few stray atoms).
class SiteIndex {
 public:
  static constexpr uint32_t kNone = UINT32_MAX;
  /// sites[i]: point i's site, if any. With `alone`, the points that share
  /// a site lose it (match_sites' rule); else there is one per site.
  void build(std::vector<std::optional<SiteKey>>& sites, size_t basis, bool alone = false);
  uint32_t find(const SiteKey& k) const {
    if (!dense_) {
      auto it = sparse_.find(k);
      return it == sparse_.end() ? kNone : it->second;
    }
    const int64_t x = int64_t(k.cell[0]) - lo_[0], y = int64_t(k.cell[1]) - lo_[1], z = int64_t(k.cell[2]) - lo_[2];
    if (x < 0 || y < 0 || z < 0 || x >= n_[0] || y >= n_[1] || z >= n_[2]) return kNone;
    return slot_[static_cast<size_t>(((x * n_[1] + y) * n_[2] + z) * basis_ + k.site)];
  }
  bool has(const SiteKey& k) const { return find(k) != kNone; }

 private:
  bool dense_ = true;
  std::array<int64_t, 3> lo_{}, n_{};
  int64_t basis_ = 1;
  std::vector<uint32_t> slot_;
  std::unordered_map<SiteKey, uint32_t, SiteKeyHash> sparse_;
};

/// A brick's atoms as matched: their actual positions and sites.
struct PatternLocal {
  std::vector<Vec3> actual;
  std::vector<std::optional<SiteKey>> site;  ///< final: alone at the site, no incident pattern tet inverted
  SiteIndex at;                ///< the point at each final site
  std::vector<int8_t> anchor;  ///< per point: 1 anchor (all its pattern tets are), 0 not, -1 not decided yet
  /// per point, `per` flags: which of the pattern tets anchored at its site
  /// are tets of the triangulation (valid once anchor >= 0)
  std::vector<uint8_t> tet_ok;
  uint32_t per = 0;  ///< the most pattern tets anchored at one basis site
  size_t starred = 0;  ///< points whose star came from the cache (pattern_region)
  PatternRegion region;        ///< what the triangulation leaves to the pattern
};

/// Matches in.pos to sites, moves the matched atoms onto them (in.actual
/// keeps where they were) and narrows in.halo by pp.margin.
void snap_to_sites(const PatternPrep& pp, LocalInput& in, PatternLocal& pl);

/// After snap_to_sites: which pattern tets are tets of the moved points'
/// Delaunay triangulation (every site in the tet's closed circumball holds
/// an atom alone and no other atom lies in it), decided per tet at its
/// anchor; the anchors (atoms all of whose pattern tets are), the points
/// inside the pattern region (every tet of their ideal star is: left out
/// of the triangulation, pl.region.out), the pattern tets with a face on
/// the rest, and the other anchors' pattern tets this brick stores
/// explicitly (pl.region.emit); sets in.pattern.
void pattern_region(const PatternPrep& pp, LocalInput& in, PatternLocal& pl);

/// Thrown when a tet of the modified triangulation is flat or inverted at
/// the atoms' actual positions (a region too deformed for the pattern).
struct PatternInverted : InputError {
  using InputError::InputError;
};

/// A certified brick's mesh from the triangulation of S: adds the owned
/// anchors as runs, their pattern tets' count and volume (at the actual
/// positions). @throws PatternInverted when r.inverted.
void finish_pattern(const PatternPrep& pp, const LocalInput& in, const PatternLocal& pl, LocalResult& r);

/// The pattern a prep run uses, or none (Delaunay): --tetra delaunay;
/// auto without a crystal spec, on a periodic cell, with --alpha none, with pattern tets wider
/// than alpha, or when under half the atoms of a cube in the sample's middle
/// (about 20000 atoms, placed in space, so the choice does not depend on the
/// brick layout) occupy a site alone. The spec: opt.crystal, else the store's.
/// @throws UsageError (bad --tetra; pattern on a periodic cell or with
/// --alpha none), InputError
/// (pattern without a spec, or pattern tets wider than alpha).
std::optional<PatternPrep> choose_pattern(const Store& store, const PrepOptions& opt, double alpha);

}  // namespace mvis
