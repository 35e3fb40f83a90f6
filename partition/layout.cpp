#include "partition/layout.h"

#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>

#include "io/error.h"

namespace mvis {

Bounds3 half_open_domain(const Bounds3& b) {
  Vec3 hi;
  for (size_t a = 0; a < 3; ++a) hi[a] = std::nextafter(b.hi[a], std::numeric_limits<double>::infinity());
  return {b.lo, hi};
}

Histogram::Histogram(const Bounds3& range, uint64_t max_cells) : range_(range) {
  const Vec3& lo = range.lo;
  const Vec3& hi = range.hi;
  max_cells = std::max<uint64_t>(1, max_cells);
  Vec3 ext;
  int live = 0;
  double vol = 1;
  for (int a = 0; a < 3; ++a) {
    ext[a] = hi[a] - lo[a];
    if (ext[a] > 0) {
      ++live;
      vol *= ext[a];
    }
  }
  if (live > 0) {
    const double edge = std::pow(vol / static_cast<double>(max_cells), 1.0 / live);
    for (int a = 0; a < 3; ++a)
      if (ext[a] > 0) dims_[a] = static_cast<int>(std::clamp(std::floor(ext[a] / edge), 1.0, 4096.0));
    while (static_cast<uint64_t>(dims_[0]) * dims_[1] * dims_[2] > max_cells) {
      int a = static_cast<int>(std::max_element(dims_.begin(), dims_.end()) - dims_.begin());
      dims_[a] = std::max(1, dims_[a] - 1);
    }
  }
  counts_.assign(static_cast<size_t>(dims_[0]) * dims_[1] * dims_[2], 0);
}

size_t Histogram::cell(const Vec3& p) const {
  const Vec3& lo = range_.lo;
  const Vec3& hi = range_.hi;
  int c[3];
  for (int a = 0; a < 3; ++a) {
    const double ext = hi[a] - lo[a];
    const double f = ext > 0 ? (p[a] - lo[a]) / ext * dims_[a] : 0.0;
    int v = f <= 0 ? 0 : (f >= dims_[a] ? dims_[a] - 1 : static_cast<int>(f));
    // Rounding in f can put a point next to a plane in the wrong cell:
    // settle it with the same comparisons the brick regions use.
    while (v > 0 && p[a] < plane(a, v)) --v;
    while (v < dims_[a] - 1 && p[a] >= plane(a, v + 1)) ++v;
    c[a] = v;
  }
  return (static_cast<size_t>(c[2]) * dims_[1] + c[1]) * dims_[0] + c[0];
}

double Histogram::plane(int a, int j) const {
  const Vec3& lo = range_.lo;
  const Vec3& hi = range_.hi;
  if (j <= 0) return lo[a];
  if (j >= dims_[a]) return hi[a];
  return lo[a] + (hi[a] - lo[a]) * j / dims_[a];
}

uint64_t Histogram::total() const {
  uint64_t t = 0;
  for (auto c : counts_) t += c;
  return t;
}

BrickLayout BrickLayout::build(const Histogram& h, uint64_t brick_atoms, const Bounds3& root_box) {
  brick_atoms = std::max<uint64_t>(1, brick_atoms);
  BrickLayout L;
  struct Range {
    int c0[3], c1[3];
  };
  std::function<void(const Range&, uint64_t, Vec3, Vec3)> rec = [&](const Range& r, uint64_t count, Vec3 lo,
                                                                     Vec3 hi) {
    const uint64_t k = (count + brick_atoms - 1) / brick_atoms;
    int axis = -1;
    double best = -1;
    for (int a = 0; a < 3; ++a)
      if (r.c1[a] - r.c0[a] >= 2 && hi[a] - lo[a] > best) {
        best = hi[a] - lo[a];
        axis = a;
      }
    if (k <= 1 || axis < 0) {
      const uint32_t brick = static_cast<uint32_t>(L.regions_.size());
      L.regions_.push_back(Bounds3(lo, hi));
      L.counts_.push_back(count);
      for (int kk = r.c0[2]; kk < r.c1[2]; ++kk)
        for (int j = r.c0[1]; j < r.c1[1]; ++j)
          for (int i = r.c0[0]; i < r.c1[0]; ++i)
            L.cell_brick_[(static_cast<size_t>(kk) * h.dims()[1] + j) * h.dims()[0] + i] = brick;
      return;
    }
    // Marginal counts along the axis.
    const int n = r.c1[axis] - r.c0[axis];
    std::vector<uint64_t> m(n, 0);
    for (int kk = r.c0[2]; kk < r.c1[2]; ++kk)
      for (int j = r.c0[1]; j < r.c1[1]; ++j)
        for (int i = r.c0[0]; i < r.c1[0]; ++i) {
          const int idx[3] = {i, j, kk};
          m[idx[axis] - r.c0[axis]] += h.at(i, j, kk);
        }
    const uint64_t kl = k / 2;
    const double target = static_cast<double>(count) * static_cast<double>(kl) / static_cast<double>(k);
    uint64_t cum = 0, left_count = 0;
    int cut = 1;
    double err = std::numeric_limits<double>::infinity();
    for (int j = 1; j < n; ++j) {
      cum += m[j - 1];
      const double e = std::abs(static_cast<double>(cum) - target);
      if (e < err) {
        err = e;
        cut = j;
        left_count = cum;
      }
    }
    const double split = h.plane(axis, r.c0[axis] + cut);
    Range rl = r, rr = r;
    rl.c1[axis] = r.c0[axis] + cut;
    rr.c0[axis] = r.c0[axis] + cut;
    Vec3 lhi = hi, rlo = lo;
    lhi[axis] = split;
    rlo[axis] = split;
    rec(rl, left_count, lo, lhi);
    rec(rr, count - left_count, rlo, hi);
  };
  Range root;
  for (int a = 0; a < 3; ++a) {
    root.c0[a] = 0;
    root.c1[a] = h.dims()[a];
    MVIS_CHECK(root_box.lo[a] <= h.range().lo[a] && root_box.hi[a] >= h.range().hi[a]);
  }
  L.cell_brick_.assign(static_cast<size_t>(h.dims()[0]) * h.dims()[1] * h.dims()[2], 0);
  rec(root, h.total(), root_box.lo, root_box.hi);
  return L;
}

}  // namespace mvis
