#include "stream/cell_grid.h"

#include <algorithm>

namespace mvis {

static_assert(sizeof(Vec3) == 3 * sizeof(double), "a Vec3 array is x y z x y z ...");

CellGrid::CellGrid(const std::vector<Vec3>& points, double cell) {
  build(points.empty() ? nullptr : points[0].data(), points.size(), nullptr, 0, cell);
}

void CellGrid::build(const double* a, size_t na, const double* b, size_t nb, double cell) {
  cell_ = cell;
  const size_t n = na + nb;
  auto point = [&](size_t i) {
    const double* x = i < na ? a + 3 * i : b + 3 * (i - na);
    return Vec3{x[0], x[1], x[2]};
  };
  Vec3 hi{};
  lo_ = Vec3{};
  if (n) lo_ = hi = point(0);
  for (size_t i = 0; i < n; ++i) {
    const Vec3 x = point(i);
    for (int k = 0; k < 3; ++k) {
      lo_[k] = std::min(lo_[k], x[k]);
      hi[k] = std::max(hi[k], x[k]);
    }
  }
  for (int k = 0; k < 3; ++k) dim_[static_cast<size_t>(k)] = static_cast<int64_t>((hi[k] - lo_[k]) / cell_) + 1;
  start_.assign(static_cast<size_t>(dim_[0] * dim_[1] * dim_[2]) + 1, 0);
  // (each rewritten whole below: a larger build takes fresh huge pages)
  reserve_fresh(cell_index_, n);
  reserve_fresh(order_, n);
  reserve_fresh(x_, n + kPad);
  reserve_fresh(y_, n + kPad);
  reserve_fresh(z_, n + kPad);
  cell_index_.resize(n);
  for (size_t i = 0; i < n; ++i) {
    const auto c = cell_of(point(i));
    cell_index_[i] = flat(c[0], c[1], c[2]);
    ++start_[cell_index_[i] + 1];
  }
  for (size_t k = 1; k < start_.size(); ++k) start_[k] += start_[k - 1];
  fill_.assign(start_.begin(), start_.end() - 1);
  order_.resize(n);
  for (size_t i = 0; i < n; ++i) order_[fill_[cell_index_[i]]++] = static_cast<uint32_t>(i);
  x_.resize(n + kPad);
  y_.resize(n + kPad);
  z_.resize(n + kPad);
  for (size_t k = 0; k < n; ++k) {
    const Vec3 v = point(order_[k]);
    x_[k] = v[0];
    y_[k] = v[1];
    z_[k] = v[2];
  }
  for (size_t k = n; k < n + kPad; ++k) x_[k] = y_[k] = z_[k] = 1e300;
}

std::array<int64_t, 3> CellGrid::cell_of(const Vec3& x) const {
  std::array<int64_t, 3> c;
  for (int k = 0; k < 3; ++k)
    c[static_cast<size_t>(k)] =
        std::clamp<int64_t>(static_cast<int64_t>((x[k] - lo_[k]) / cell_), 0, dim_[static_cast<size_t>(k)] - 1);
  return c;
}

}  // namespace mvis
