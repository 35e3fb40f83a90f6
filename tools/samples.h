/// @file samples.h
/// @brief The samples `mvis gen` makes: the paper's ten datasets (Table 1
/// of the MaterialVis paper) and plain lattices. A sample is one or more
/// orthogonal lattices filling a box, a rule for which sites are occupied,
/// by what species, and a displacement field. Every rule is a pure function
/// of the site (hashes of seed and site, no state), so the generator can
/// make any slab without the others and the output does not depend on the
/// thread count.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "io/box.h"
#include "io/crystal.h"

namespace mvis::gen {

/// What occupies a lattice site.
enum class Site : uint8_t { Present, Vacancy, Outside };

/// Ground-truth defect kinds, a bit each.
enum Defect : uint8_t {
  kDisplaced = 1,         ///< a bond to a lattice neighbour is off by more than the tolerance
  kInterstitial = 2,      ///< an atom at an off-lattice site
  kSubstitutional = 4,    ///< the wrong species on a lattice site
  kVacancyNeighbour = 8,  ///< a lattice neighbour site was left empty
  kSurface = 16,          ///< a lattice neighbour site lies outside the material
};
/// "displaced,surface" for a mask.
std::string defect_names(uint8_t mask);

/// A lattice site: cell (i, j, k) of lattice `l`, basis site `s`.
struct SiteRef {
  int l;
  int64_t i, j, k;
  int s;
};

/// A lattice neighbour of a basis site: cell offset and basis site.
struct Neighbour {
  int di, dj, dk, s;
};

struct Lattice {
  CrystalSpec spec;           ///< orthogonal cell (primitive rows along x, y, z)
  bool interstitial = false;  ///< every atom of this lattice is an interstitial
};

class Sample {
 public:
  virtual ~Sample() = default;

  std::string name;
  std::vector<Lattice> lattices;     ///< lattice 0 sets the cell grid of the box
  std::vector<std::string> species;  ///< type order (type = index + 1)
  bool crystalline = true;           ///< write lattice 0 as the crystal spec
  bool exact_count = false;          ///< perfect lattices: exactly the requested atoms
  bool random_points = false;        ///< no lattice: uniform random points
  /// Its atoms repeat across the faces of a box of whole cells (one
  /// lattice, no field, occupation a function of the site): --periodic
  /// may be used.
  bool tiles = false;
  double spacing = 2.5;              ///< random points: mean spacing, Å
  bool writes_truth = true;
  Vec3 aspect{1, 1, 1};              ///< box proportions
  bool square_xy = false;            ///< as many cells along x as along y (a cylinder's cross-section)
  double truth_cutoff = 3;           ///< Å, lattice neighbours checked for the ground truth
  double displaced_tol = 0.1;        ///< Å, bond mismatch that counts as displaced
  uint64_t seed = 1;

  // Filled by the generator before setup().
  Vec3 size{};                                       ///< box edge lengths, Å
  std::vector<std::vector<std::vector<Neighbour>>> neighbours;  ///< [lattice][basis site]
  int64_t cells[3] = {0, 0, 0};                      ///< cells of lattice 0 per axis
  uint64_t requested = 0;                            ///< atoms asked for

  /// Geometry that depends on the box size (radii, field, ...).
  virtual void setup() {}
  /// Occupation of a site whose perfect position `p` lies inside the box.
  virtual Site state(const SiteRef& r, const Vec3& p) const { (void)r; (void)p; return Site::Present; }
  /// Species index of an occupied site (default: the basis site's species).
  virtual int species_of(const SiteRef& r, const Vec3& p) const;
  virtual Vec3 displacement(const Vec3& p) const { (void)p; return {0, 0, 0}; }
  /// Whether a bond from `p` may be off by more than the tolerance; false
  /// skips the bond check there (it is only a speed-up: it must not hide a
  /// displaced atom).
  virtual bool maybe_displaced(const Vec3& p) const { (void)p; return false; }
  /// The atom bonded to p in the direction of lattice neighbour q may be
  /// another site's: across a dislocation's cut it is the site `shift`
  /// cells over along x (q's cell i minus shift).
  virtual int bond_shift(const Vec3& p, const Vec3& q) const { (void)p; (void)q; return 0; }
  /// Mismatch of the bond p -> q against the perfect bond, for the site q
  /// that bond_shift() chose.
  virtual double bond_mismatch(const Vec3& p, const Vec3& q, int shift) const;
  /// True when no site within `r` of `p` can be a Vacancy or Outside (apart
  /// from the box faces, which the generator checks itself); false makes
  /// the generator look.
  virtual bool interior(const SiteRef& site, const Vec3& p, double r) const {
    (void)site;
    (void)p;
    (void)r;
    return false;
  }

  /// A hash in [0, 1) of this site and a stream number.
  double site_hash(const SiteRef& r, uint64_t stream) const;
  int species_index(const std::string& name) const;
};

struct SampleInfo {
  std::string name;
  uint64_t default_atoms;
  std::string summary;  ///< one line for the listing
  std::string details;  ///< parameters and sources, for help and README
};

/// The catalogue, in listing order.
const std::vector<SampleInfo>& sample_catalogue();
/// @throws UsageError for an unknown name.
const SampleInfo& sample_info(const std::string& name);

struct SampleParams {
  double lattice = 0;                ///< Å; 0 = default (plain lattices only)
  std::vector<std::string> species;  ///< override (plain lattices only)
};
/// @throws UsageError for an unknown name or parameters it does not take.
std::unique_ptr<Sample> make_sample(const std::string& name, const SampleParams& params);

}  // namespace mvis::gen
