#include "render/cell_clip.h"

#include <cmath>

#include "io/store.h"

namespace mvis {

CellClip::CellClip(const Box& box) : box_(box) {
  for (int k = 0; k < 3; ++k) axes_ += box.periodic[size_t(k)] ? 1 : 0;
  if (!axes_) return;
  // the rows of the inverse cell matrix (to_fractional's Cramer's rule)
  const Mat3& e = box.edges;
  const double v = det(e);
  g_[0] = (1 / v) * cross(e[1], e[2]);
  g_[1] = (1 / v) * cross(e[2], e[0]);
  g_[2] = (1 / v) * cross(e[0], e[1]);
  for (int k = 0; k < 3; ++k) g0_[k] = -dot(g_[k], box.origin);
}

void CellClip::clip(const Vec3& o, const Vec3& d, double& lo, double& hi) const {
  for (int k = 0; k < 3; ++k) {
    if (!box_.periodic[size_t(k)]) continue;
    const double a = fractional(o, k), b = dot(g_[k], d);
    if (b == 0) {
      if (a < 0 || a > 1) {
        lo = 1;
        hi = 0;
      }
      continue;
    }
    double t0 = -a / b, t1 = (1 - a) / b;
    if (t0 > t1) std::swap(t0, t1);
    lo = std::max(lo, t0);
    hi = std::min(hi, t1);
  }
}

bool CellClip::inside(const Vec3& x) const {
  for (int k = 0; k < 3; ++k) {
    if (!box_.periodic[size_t(k)]) continue;
    const double f = fractional(x, k);
    if (f < 0 || f > 1) return false;
  }
  return true;
}

void CellClip::shifts(const Vec3* p, int n, std::vector<ImageShift>& out) const {
  out.assign(1, ImageShift{0, 0, 0});
  for (int k = 0; k < 3; ++k) {
    if (!box_.periodic[size_t(k)]) continue;
    double lo = 1e300, hi = -1e300;
    for (int i = 0; i < n; ++i) {
      const double f = fractional(p[i], k);
      lo = std::min(lo, f);
      hi = std::max(hi, f);
    }
    // s with (lo + s, hi + s) meeting (0, 1): -hi < s < 1 - lo
    const int s0 = int(std::floor(-hi)) + 1, s1 = int(std::ceil(1 - lo)) - 1;
    const size_t have = out.size();
    std::vector<ImageShift> grown;
    for (int s = s0; s <= s1; ++s)
      for (size_t i = 0; i < have; ++i) {
        ImageShift q = out[i];
        q[size_t(k)] = s;
        grown.push_back(q);
      }
    out.swap(grown);
  }
}

std::vector<std::array<double, 4>> CellClip::halfspaces() const {
  std::vector<std::array<double, 4>> h;
  for (int k = 0; k < 3; ++k) {
    if (!box_.periodic[size_t(k)]) continue;
    const Vec3& g = g_[k];
    h.push_back({-g[0], -g[1], -g[2], -g0_[k]});     // f >= 0
    h.push_back({g[0], g[1], g[2], g0_[k] - 1.0});  // f <= 1
  }
  return h;
}

Bounds3 render_bounds(const StoreMeta& m) {
  Bounds3 b = m.bounds;
  const Box& box = m.box;
  if (!(box.periodic[0] || box.periodic[1] || box.periodic[2])) return b;
  for (int c = 0; c < 8; ++c)
    b.extend(box.to_cartesian({double(c & 1), double((c >> 1) & 1), double((c >> 2) & 1)}));
  return b;
}

}  // namespace mvis
