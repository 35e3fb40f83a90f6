#include "prep/certify.h"

#include <algorithm>
#include <cmath>

#include "stream/brick_cache.h"

namespace mvis {

bool certified(const Sphere& s, const Vec3& lo, const Vec3& hi, double h, const Vec3& all_lo,
               const Vec3& all_hi) {
  // The atoms no brick-plus-halo query loaded lie in the atoms' box minus
  // the grown brick: at most six slabs. The sphere must miss each of them
  // (closed slabs, so a sphere that only touches one still fails).
  const double r2 = s.radius * s.radius;
  for (int k = 0; k < 3; ++k)
    for (int side = 0; side < 2; ++side) {
      Vec3 slo = all_lo, shi = all_hi;
      if (side == 0) {
        const double g = lo[k] - h;
        if (all_lo[k] >= g) continue;
        shi[k] = g;
      } else {
        const double g = hi[k] + h;
        if (all_hi[k] <= g) continue;
        slo[k] = g;
      }
      if (box_distance2(s.center, slo, shi) <= r2) return false;
    }
  return true;
}

int owner_vertex(const std::array<int64_t, 4>& ids) {
  return static_cast<int>(std::min_element(ids.begin(), ids.end()) - ids.begin());
}

}  // namespace mvis
