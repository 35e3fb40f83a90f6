#include "render/composite.h"

#include <algorithm>
#include <cmath>

#include "io/error.h"
#include "io/store.h"

namespace mvis {

void over(PartialImage& front, const PartialImage& back) {
  MVIS_CHECK(front.width == back.width && front.height == back.height);
  for (size_t i = 0; i < front.px.size(); ++i) over(front.px[i], back.px[i]);
}

RaySpan ray_span(const Vec3& o, const Vec3& d, const Bounds3& box) {
  double enter = -std::numeric_limits<double>::infinity(), exit = std::numeric_limits<double>::infinity();
  for (size_t k = 0; k < 3; ++k) {
    if (d[k] == 0) {
      if (!(o[k] >= box.lo[k] && o[k] < box.hi[k])) return {1, 0};
      continue;
    }
    const double a = (box.lo[k] - o[k]) / d[k], b = (box.hi[k] - o[k]) / d[k];
    enter = std::max(enter, std::min(a, b));
    exit = std::min(exit, std::max(a, b));
  }
  return {enter, exit};
}

std::vector<Bounds3> owned_space(const std::vector<BrickInfo>& bricks) {
  Bounds3 all;
  for (const BrickInfo& b : bricks) all.extend(b.region);
  std::vector<Bounds3> out;
  out.reserve(bricks.size());
  for (const BrickInfo& b : bricks) {
    Bounds3 r = b.region;
    for (size_t k = 0; k < 3; ++k) {
      if (r.lo[k] <= all.lo[k]) r.lo[k] = -Bounds3::kInf;
      if (r.hi[k] >= all.hi[k]) r.hi[k] = Bounds3::kInf;
    }
    out.push_back(r);
  }
  return out;
}

uint32_t span_owner(const Vec3& o, const Vec3& d, const std::vector<Bounds3>& space, const uint32_t* candidates,
                    size_t n, double t) {
  uint32_t best = candidates[0];
  double gap = std::numeric_limits<double>::infinity();
  for (size_t i = n; i-- > 0;) {
    const RaySpan s = ray_span(o, d, space[candidates[i]]);
    if (!(s.enter < s.exit)) continue;
    if (s.enter <= t && t < s.exit) return candidates[i];
    const double g = t < s.enter ? s.enter - t : t - s.exit;
    if (g <= gap) {  // ties: the earlier brick
      gap = g;
      best = candidates[i];
    }
  }
  return best;
}

}  // namespace mvis
