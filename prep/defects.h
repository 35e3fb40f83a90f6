/// @file defects.h
/// @brief Stage `defects` of `mvis prep` (the paper's Algorithm 1): per
/// atom, its local neighbourhood vector (the atoms within the local
/// neighbourhood radius, LNR) is matched against the feature vector of the
/// basis site it occupies (the perfect crystal's sites within LNR), giving a
/// positional, a vacancy and an extra-atom value. Bricks run in parallel,
/// each with a halo of LNR + tolerance, so an atom gets the values it would
/// get unbricked.
#pragma once

#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "io/box.h"
#include "io/crystal.h"
#include "io/defects.h"
#include "io/lattice.h"
#include "io/species.h"

namespace mvis {

struct SharedBricks;  // stream/brick_cache.h

/// One perfect-crystal neighbour of a basis site.
struct FeatureSite {
  Vec3 offset;      ///< from the basis site, Å, in the sample frame
  int32_t species;  ///< store species index (-1: a species the sample lacks)
  double distance;  ///< |offset|
};

/// The feature vectors: for each basis site, every site of the perfect
/// crystal within `lnr` (sorted by distance, then offset).
std::vector<std::vector<FeatureSite>> feature_vectors(const CrystalSpec& spec, const SpeciesTable& species,
                                                      double lnr);

/// Everything the per-atom matching needs about the crystal.
struct FeatureSet {
  std::vector<std::vector<FeatureSite>> fv;  ///< per basis site
  std::vector<int32_t> site_species;         ///< store species of each basis site (-1: absent)
  /// per basis site: the first site with the same species and the same
  /// feature vector (itself when none), so equivalent sites (all four of
  /// fcc) are matched once
  std::vector<size_t> representative;
};
FeatureSet feature_set(const CrystalSpec& spec, const SpeciesTable& species, double radius);

// nearest_site_distance and the default tolerance: io/lattice.h (shared
// with pattern tetrahedralization).

struct DefectParams {
  double lnr = 0;        ///< Å
  double tolerance = 0;  ///< Å: a neighbour within this of a site occupies it
  bool fit_orientation = false;  ///< per atom: remove the local lattice rotation before measuring offsets
};

/// The rotation R minimising sum |b - R a|^2 over the pairs (a, b) (Horn's
/// quaternion method, as Kabsch).
Mat3 best_rotation(const std::vector<std::pair<Vec3, Vec3>>& pairs);

/// The raw channels of one atom (see BrickDefects).
struct AtomDefects {
  int32_t site;
  float positional, vacancy, extra;
  int32_t neighbours;
};
/// The channels of one atom of species `species` whose neighbours (within
/// lnr + tolerance; offsets from the atom, with their species and ids) are
/// given. Site choice and matching as documented in README ("Defects").
AtomDefects quantify_atom(const FeatureSet& fs, const DefectParams& p, int32_t species,
                          const std::vector<Vec3>& offsets, const std::vector<int32_t>& nb_species,
                          const std::vector<int64_t>& nb_id);

/// For each representative basis site, a grid of cubic cells over the
/// neighbour offsets (|d| <= lnr + tolerance) whose cell lists the sites of
/// that site's feature vector with their tolerance ball meeting the cell:
/// matching a neighbour to its site reads one cell instead of scanning every
/// site at about its distance. The lists are conservative (a margin covers
/// the rounding of the cell index); the matching still applies every test
/// of the scan, so both give the same values.
class SiteLookup {
 public:
  SiteLookup(const FeatureSet& fs, const DefectParams& p);
  /// Indices into fs.fv[s] (s a representative) of the sites that can lie
  /// within tolerance of offset d, ascending; all of them when d lies
  /// outside the grid.
  std::span<const uint32_t> near(size_t s, const Vec3& d) const {
    const Grid& g = grid_[s];
    const double n = static_cast<double>(dim_), u = (d[0] + half_) * inv_cell_, v = (d[1] + half_) * inv_cell_,
                 w = (d[2] + half_) * inv_cell_;
    if (!(u >= 0 && u < n && v >= 0 && v < n && w >= 0 && w < n)) return g.all;
    const size_t f = static_cast<size_t>(
        (static_cast<int64_t>(u) * dim_ + static_cast<int64_t>(v)) * dim_ + static_cast<int64_t>(w));
    return {g.site.data() + g.start[f], g.site.data() + g.start[f + 1]};
  }

 private:
  struct Grid {
    std::vector<uint32_t> start, site;  ///< cell c: site[start[c] .. start[c + 1])
    std::vector<uint32_t> all;          ///< 0 .. n - 1
  };
  double half_ = 0, inv_cell_ = 0;  ///< the grid spans [-half, half)^3
  int64_t dim_ = 0;                 ///< cells per axis
  std::vector<Grid> grid_;          ///< per basis site (empty for non-representatives)
};

/// One atom's neighbours as parallel arrays: offsets from the atom, their
/// lengths (|offset|, as norm computes it), species and ids.
struct NeighbourView {
  const Vec3* offset;
  const double* len;
  const int32_t* species;
  const int64_t* id;
  size_t size;
};
/// quantify_atom with the neighbour-to-site matching read from `lookup`
/// (made from the same fs and p): the same values, bit for bit.
AtomDefects quantify_atom(const FeatureSet& fs, const SiteLookup& lookup, const DefectParams& p, int32_t species,
                          const NeighbourView& nb);

/// The rotation R that turns the crystal (with its stated orientation)
/// into the sample's frame: fitted on atoms near the middle of the sample
/// (see README, "Defects"). `score` is the fraction of the sampled atoms'
/// perfect-crystal neighbour sites that the fitted rotation puts within
/// tolerance of an atom.
struct OrientationFit {
  Mat3 rotation{{{1, 0, 0}, {0, 1, 0}, {0, 0, 1}}};
  double score = 0;
  size_t atoms = 0;  ///< atoms sampled
};
/// @param centre_atoms positions and species of atoms near the sample's
/// middle; @param neighbours for each of them, its neighbours' offsets and
/// species within lnr + tolerance.
OrientationFit fit_orientation(const FeatureSet& fs, const DefectParams& p, const std::vector<int32_t>& species,
                               const std::vector<std::vector<Vec3>>& offsets,
                               const std::vector<std::vector<int32_t>>& nb_species);

/// The normalised channels of atom i (README, "Defects"):
/// positional_norm = min(1, positional / tolerance), vacancy_norm =
/// min(1, vacancy / neighbours), extra_norm = min(1, extra / neighbours)
/// (with --defect-from: (v - min) / (max - min) over the sample, from
/// info.lo/hi), and scalar = the multiplier-weighted sum over the sum of the
/// multipliers of the channels present.
NormalisedDefects normalise_defects(const BrickDefects& d, size_t i, const DefectInfo& info);

struct DefectOptions {
  std::string store;
  std::string crystal;        ///< spec file; empty = the store's own (--crystal at import)
  double lnr = 0;             ///< 0 = the longest primitive vector (the paper's default)
  double tolerance = 0;       ///< 0 = 0.3 x the nearest site distance
  double mult_positional = 1, mult_extra = 1, mult_vacancy = 1;
  /// "given" (the spec's), "auto" (fit it), or "" (the store's choice at import)
  std::string orientation;
  /// --defect-from: up to three store scalars that are the positional,
  /// extra-atom and vacancy channels (no crystal spec needed)
  std::vector<std::string> from_columns;
  bool fit_orientation = false;  ///< --fit-orientation
  uint64_t mem_bytes = 2ull << 30;
  bool keep_work = false;
  /// The brick cache to read through (shared with the structure stage of
  /// the same run); null: a cache of its own, mem_bytes / 2.
  std::shared_ptr<SharedBricks> bricks;
};

struct DefectReport {
  size_t bricks = 0, reused = 0;
  bool already_done = false;
  DefectInfo info;
  uint64_t flagged = 0;  ///< atoms with a non-zero scalar
  bool fitted = false;   ///< the orientation was fitted
  OrientationFit fit;
  /// Wall seconds: setting up (spec, LNR, orientation fit), the bricks,
  /// writing the channels into the store, and the whole stage.
  double setup_s = 0, bricks_s = 0, merge_s = 0, total_s = 0;
};

/// @throws InputError (no crystal spec, a spec species the store lacks
/// entirely, bad values), UsageError, IoError.
DefectReport run_defects(const DefectOptions& opt);

}  // namespace mvis
