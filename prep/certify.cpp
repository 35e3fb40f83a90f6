#include "prep/certify.h"

#include <algorithm>
#include <cmath>


namespace mvis {

bool certified(const Sphere& s, const Bounds3& region, double h, const Bounds3& all) {
  // The atoms no brick-plus-halo query loaded lie in the atoms' box minus
  // the grown brick: at most six slabs. The sphere must miss each of them
  // (closed slabs, so a sphere that only touches one still fails).
  const double r2 = s.radius * s.radius;
  for (int k = 0; k < 3; ++k)
    for (int side = 0; side < 2; ++side) {
      Bounds3 slab = all;
      if (side == 0) {
        const double g = region.lo[k] - h;
        if (all.lo[k] >= g) continue;
        slab.hi[k] = g;
      } else {
        const double g = region.hi[k] + h;
        if (all.hi[k] <= g) continue;
        slab.lo[k] = g;
      }
      if (slab.distance2(s.center) <= r2) return false;
    }
  return true;
}

int owner_vertex(const std::array<int64_t, 4>& ids) {
  return static_cast<int>(std::min_element(ids.begin(), ids.end()) - ids.begin());
}

}  // namespace mvis
