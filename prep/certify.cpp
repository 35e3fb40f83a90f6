#include "prep/certify.h"

#include <algorithm>
#include <cmath>

namespace mvis {

std::optional<Sphere> circumsphere(const Vec3& a, const Vec3& b, const Vec3& c, const Vec3& d) {
  // Solve 2 [b-a; c-a; d-a] x = [|b-a|^2; |c-a|^2; |d-a|^2] relative to a.
  const Vec3 u = b - a, v = c - a, w = d - a;
  const double det = dot(u, cross(v, w));
  const double scale = std::max({dot(u, u), dot(v, v), dot(w, w)});
  if (!(std::abs(det) > 1e-12 * scale * std::sqrt(scale))) return std::nullopt;
  const Vec3 num = dot(u, u) * cross(v, w) + dot(v, v) * cross(w, u) + dot(w, w) * cross(u, v);
  const Vec3 x = (0.5 / det) * num;
  return Sphere{a + x, norm(x)};
}

bool certified(const Sphere& s, const Vec3& lo, const Vec3& hi, double h, const Vec3& all_lo,
               const Vec3& all_hi) {
  // The part of the sphere's bounding box that can hold atoms at all ...
  Vec3 smin, smax;
  for (int k = 0; k < 3; ++k) {
    smin[k] = std::max(s.center[k] - s.radius, all_lo[k]);
    smax[k] = std::min(s.center[k] + s.radius, all_hi[k]);
    if (smin[k] > smax[k]) return true;  // the sphere misses the atoms' box entirely
  }
  // ... must lie in the grown brick.
  for (int k = 0; k < 3; ++k)
    if (smin[k] < lo[k] - h || smax[k] > hi[k] + h) return false;
  return true;
}

int owner_vertex(const std::array<int64_t, 4>& ids) {
  return static_cast<int>(std::min_element(ids.begin(), ids.end()) - ids.begin());
}

}  // namespace mvis
