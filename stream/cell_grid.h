/// @file cell_grid.h
/// @brief Points sorted into a dense grid of cubic cells (a counting sort),
/// for fixed-radius neighbour searches within one brick and its halo. Each
/// cell's points lie together in memory, so scanning the 27 cells around a
/// point reads a few contiguous runs, and no two cells ever share a bucket.
#pragma once

#include <array>
#include <cstdint>
#include <vector>

#include "io/box.h"
#include "stream/huge_pages.h"

namespace mvis {

class CellGrid {
 public:
  CellGrid() = default;
  /// @param cell edge of a cell (the search radius): every point within
  /// `cell` of a point lies in one of the 27 cells around it.
  CellGrid(const std::vector<Vec3>& points, double cell);
  /// (Re)builds the grid over the na points of `a` (x y z each, as
  /// AtomBatch::position holds them), then the nb points of `b`: point i < na
  /// is a's, point na + j is b's j. Keeps its memory for the next build, so
  /// a caller building one grid per brick does not fault in fresh pages.
  void build(const double* a, size_t na, const double* b, size_t nb, double cell);

  size_t size() const { return order_.size(); }
  /// Points in cell order ("slots"): slot k holds point original(k).
  uint32_t original(size_t slot) const { return order_[slot]; }
  Vec3 position(size_t slot) const { return {x_[slot], y_[slot], z_[slot]}; }
  /// The coordinates in slot order, one array per axis, each followed by
  /// kPad far points (1e300), so a scan may read up to four slots at a time
  /// past a run's end.
  static constexpr size_t kPad = 4;
  const double* x() const { return x_.data(); }
  const double* y() const { return y_.data(); }
  const double* z() const { return z_.data(); }

  /// Calls f(slot) for every slot in the 27 cells around x (x itself
  /// included when it is one of the points); stops early when f returns
  /// false.
  template <class F>
  void for_each_near(const Vec3& x, F&& f) const {
    const auto c = cell_of(x);
    for (int64_t cx = std::max<int64_t>(0, c[0] - 1); cx <= std::min(dim_[0] - 1, c[0] + 1); ++cx)
      for (int64_t cy = std::max<int64_t>(0, c[1] - 1); cy <= std::min(dim_[1] - 1, c[1] + 1); ++cy) {
        // the cells along z are adjacent in memory: one run
        const size_t f0 = flat(cx, cy, std::max<int64_t>(0, c[2] - 1));
        const size_t f1 = flat(cx, cy, std::min(dim_[2] - 1, c[2] + 1));
        for (uint32_t k = start_[f0]; k < start_[f1 + 1]; ++k)
          if (!f(static_cast<size_t>(k))) return;
      }
  }

  /// Cells in flat order; the slots of cell c are [cell_begin(c),
  /// cell_begin(c + 1)).
  size_t cells() const { return start_.size() - 1; }
  uint32_t cell_begin(size_t c) const { return start_[c]; }
  /// Calls f(begin, end) for each run of slots that for_each_near visits
  /// for a point of cell c, in the same order: a cell's points share their
  /// candidates, so a caller can gather them once per cell.
  template <class F>
  void for_each_run_near_cell(size_t c, F&& f) const {
    const int64_t z = static_cast<int64_t>(c) % dim_[2], y = static_cast<int64_t>(c) / dim_[2] % dim_[1],
                  x = static_cast<int64_t>(c) / dim_[2] / dim_[1];
    for (int64_t cx = std::max<int64_t>(0, x - 1); cx <= std::min(dim_[0] - 1, x + 1); ++cx)
      for (int64_t cy = std::max<int64_t>(0, y - 1); cy <= std::min(dim_[1] - 1, y + 1); ++cy) {
        const size_t f0 = flat(cx, cy, std::max<int64_t>(0, z - 1));
        const size_t f1 = flat(cx, cy, std::min(dim_[2] - 1, z + 1));
        if (start_[f0] < start_[f1 + 1]) f(start_[f0], start_[f1 + 1]);
      }
  }

 private:
  std::array<int64_t, 3> cell_of(const Vec3& x) const;
  size_t flat(int64_t x, int64_t y, int64_t z) const {
    return static_cast<size_t>((x * dim_[1] + y) * dim_[2] + z);
  }

  double cell_ = 1;
  Vec3 lo_{};
  std::array<int64_t, 3> dim_{1, 1, 1};
  /// (huge pages: a grid is rebuilt per brick into the same memory)
  template <class T>
  using Array = std::vector<T, HugePageAllocator<T>>;
  Array<uint32_t> start_, order_;
  Array<double> x_, y_, z_;
  Array<size_t> cell_index_;  ///< build's scratch: the cell of each point
  Array<uint32_t> fill_;
};

}  // namespace mvis
