#include "stream/cell_grid.h"

#include <algorithm>

namespace mvis {

CellGrid::CellGrid(const std::vector<Vec3>& points, double cell) : cell_(cell) {
  const size_t n = points.size();
  Vec3 hi{};
  if (n) lo_ = hi = points[0];
  for (const Vec3& x : points)
    for (int k = 0; k < 3; ++k) {
      lo_[k] = std::min(lo_[k], x[k]);
      hi[k] = std::max(hi[k], x[k]);
    }
  for (int k = 0; k < 3; ++k) dim_[static_cast<size_t>(k)] = static_cast<int64_t>((hi[k] - lo_[k]) / cell_) + 1;
  start_.assign(static_cast<size_t>(dim_[0] * dim_[1] * dim_[2]) + 1, 0);
  std::vector<size_t> cell_index(n);
  for (size_t i = 0; i < n; ++i) {
    const auto c = cell_of(points[i]);
    cell_index[i] = flat(c[0], c[1], c[2]);
    ++start_[cell_index[i] + 1];
  }
  for (size_t k = 1; k < start_.size(); ++k) start_[k] += start_[k - 1];
  std::vector<uint32_t> fill(start_.begin(), start_.end() - 1);
  order_.resize(n);
  for (size_t i = 0; i < n; ++i) order_[fill[cell_index[i]]++] = static_cast<uint32_t>(i);
  sorted_.resize(n);
  for (size_t k = 0; k < n; ++k) sorted_[k] = points[order_[k]];
}

std::array<int64_t, 3> CellGrid::cell_of(const Vec3& x) const {
  std::array<int64_t, 3> c;
  for (int k = 0; k < 3; ++k)
    c[static_cast<size_t>(k)] =
        std::clamp<int64_t>(static_cast<int64_t>((x[k] - lo_[k]) / cell_), 0, dim_[static_cast<size_t>(k)] - 1);
  return c;
}

}  // namespace mvis
