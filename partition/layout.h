/// @file layout.h
/// @brief Spatial partition of a sample into bricks balanced by atom count:
/// a k-d split of a fine occupancy histogram. Atom probe samples are cones
/// and dense samples have voids, so a regular grid would not balance.
#pragma once

#include <array>
#include <cstdint>
#include <vector>

#include "io/box.h"
#include "io/store.h"

namespace mvis {

/// Atom counts on a regular grid over [lo, hi).
class Histogram {
 public:
  /// Chooses at most max_cells cells over range = [lo, hi), shaped like
  /// its extent.
  Histogram(const Bounds3& range, uint64_t max_cells);
  void add_cell(size_t c) { ++counts_[c]; }
  /// The cell holding p, consistent with plane(): p[a] >= plane(a, c) and
  /// p[a] < plane(a, c + 1) on interior planes; outside points clamp to the
  /// edge cells.
  size_t cell(const Vec3& p) const;
  const std::array<int, 3>& dims() const { return dims_; }
  uint64_t at(int i, int j, int k) const { return counts_[(static_cast<size_t>(k) * dims_[1] + j) * dims_[0] + i]; }
  const Bounds3& range() const { return range_; }
  /// Coordinate of grid plane j along axis a (j in [0, dims[a]]).
  double plane(int a, int j) const;
  uint64_t total() const;
  /// The counts, cell by cell (for summing the histograms of ranks that
  /// each counted their own atoms).
  uint64_t* counts() { return counts_.data(); }
  size_t cells() const { return counts_.size(); }

 private:
  Bounds3 range_;
  std::array<int, 3> dims_{1, 1, 1};
  std::vector<uint64_t> counts_;
};

class BrickLayout {
 public:
  /// Splits until every brick holds at most about `brick_atoms` atoms (a
  /// brick that is one histogram cell is not split further).
  /// The outer faces of the outer bricks are those of `root` (half-open),
  /// which must contain the histogram's range and every atom.
  static BrickLayout build(const Histogram& h, uint64_t brick_atoms, const Bounds3& root);
  /// Brick of a histogram cell (a brick is a box of whole cells).
  uint32_t brick_of_cell(size_t cell) const { return cell_brick_[cell]; }
  /// Atoms per brick according to the histogram (exact when every atom
  /// was counted with Histogram::cell).
  const std::vector<uint64_t>& counts() const { return counts_; }
  size_t size() const { return regions_.size(); }
  /// Regions in brick order (depth-first, left before right).
  const std::vector<Bounds3>& regions() const { return regions_; }

 private:
  std::vector<Bounds3> regions_;
  std::vector<uint32_t> cell_brick_;
  std::vector<uint64_t> counts_;
};

/// The smallest half-open box [lo, hi) that contains every point of the
/// closed box b.
Bounds3 half_open_domain(const Bounds3& b);

}  // namespace mvis
