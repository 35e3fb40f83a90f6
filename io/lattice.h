/// @file lattice.h
/// @brief The sites of a crystal spec as exact points, and atoms matched to
/// them. Shared by the defects stage (how far apart sites are, its default
/// tolerance), pattern tetrahedralization (which site an atom occupies) and
/// the mesh view that expands pattern cells (io/mesh.h).
/// @note Site positions lie on a dyadic grid (multiples of 2^-k), so site
/// (i, j, k, s) is an exact translate of site (0, 0, 0, s): exact
/// predicates decide every copy of a lattice configuration alike.
#pragma once

#include <array>
#include <compare>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "io/box.h"
#include "io/crystal.h"

namespace mvis {

/// A lattice site: cell (i, j, k) and basis site s.
struct SiteKey {
  std::array<int32_t, 3> cell{};
  int32_t site = 0;
  auto operator<=>(const SiteKey&) const = default;
  SiteKey shifted(const std::array<int32_t, 3>& by) const {
    return {{cell[0] + by[0], cell[1] + by[1], cell[2] + by[2]}, site};
  }
};
struct SiteKeyHash {
  size_t operator()(const SiteKey& k) const {
    uint64_t h = static_cast<uint32_t>(k.cell[0]);
    h = h * 0x9E3779B97F4A7C15ull ^ static_cast<uint32_t>(k.cell[1]);
    h = h * 0x9E3779B97F4A7C15ull ^ static_cast<uint32_t>(k.cell[2]);
    h = h * 0x9E3779B97F4A7C15ull ^ static_cast<uint32_t>(k.site);
    return static_cast<size_t>(h ^ (h >> 29));
  }
};

/// Cells of the lattice (rows of `a`) that can hold a site within r of the
/// origin cell: r over the distance between opposite cell faces, plus one.
std::array<int, 3> cell_reach(const Mat3& a, double r);

/// The shortest distance between two sites of the crystal.
double nearest_site_distance(const CrystalSpec& spec);

/// The defects stage's default tolerance, 0.3 x the nearest site distance:
/// an atom within it of a site occupies the site.
double default_site_tolerance(const CrystalSpec& spec);

class LatticeSites {
 public:
  /// `extent`: the largest |coordinate| the sample reaches (sets the grid).
  /// @throws InputError when the spec has no basis or flat cell vectors.
  LatticeSites(const CrystalSpec& spec, double tolerance, double extent);
  /// A lattice from its stored form (the grid values of vectors(),
  /// origin(), offsets()). @throws InputError on flat cell vectors.
  LatticeSites(const Mat3& vectors, const Vec3& origin, const std::vector<Vec3>& offsets, double tolerance,
               double scale);

  size_t basis() const { return basis_.size(); }
  double tolerance() const { return tol_; }
  double scale() const { return scale_; }  ///< grid step 1 / scale
  const Mat3& vectors() const { return a_; }  ///< the cell vectors (rows), on the grid
  const Vec3& origin() const { return origin_; }
  const std::vector<Vec3>& offsets() const { return basis_; }  ///< of the basis sites from a cell's corner
  /// The ideal (grid) position of a site.
  Vec3 position(const SiteKey& k) const {
    return origin_ + (double(k.cell[0]) * a_[0] + double(k.cell[1]) * a_[1]) +
           (double(k.cell[2]) * a_[2] + basis_[static_cast<size_t>(k.site)]);
  }
  /// The site within tolerance of p (at most one: the tolerance is below
  /// half the nearest site distance).
  std::optional<SiteKey> match(const Vec3& p) const;

 private:
  void finish(const std::string& name);
  double snap(double x) const;
  double tol_ = 0, scale_ = 1;
  Mat3 a_{}, recip_{};
  Vec3 origin_{};
  std::vector<Vec3> basis_;
  bool orthogonal_ = false;
};

/// Which atoms occupy a site alone: for atoms at `pos`, their site, or
/// nothing (no site within tolerance, or another atom within tolerance of
/// the same site: both are unmatched).
std::vector<std::optional<SiteKey>> match_sites(const LatticeSites& lat, const std::vector<Vec3>& pos);

}  // namespace mvis
