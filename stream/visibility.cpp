#include "stream/visibility.h"

#include <algorithm>
#include <cmath>
#include <numeric>

#include "io/store.h"
#include "stream/brick_cache.h"

namespace mvis {

namespace {

/// Appends `set` (indices) to `out` nearest first.
void order(const std::vector<BrickInfo>& bricks, std::vector<size_t> set, const ViewPoint& v,
           std::vector<size_t>& out) {
  if (set.size() <= 1) {
    out.insert(out.end(), set.begin(), set.end());
    return;
  }
  for (int k = 0; k < 3; ++k) {
    // a cut at c along k: every box ends at or before c or starts at or
    // after it; scanning boxes by lo, a cut lies where the running max hi
    // reaches the next lo. The cut nearest the middle keeps recursion short.
    std::sort(set.begin(), set.end(), [&](size_t a, size_t b) {
      return bricks[a].region.lo[k] != bricks[b].region.lo[k] ? bricks[a].region.lo[k] < bricks[b].region.lo[k] : a < b;
    });
    double reach = -INFINITY;
    size_t best = 0;
    double best_score = INFINITY;
    for (size_t i = 0; i + 1 < set.size(); ++i) {
      reach = std::max(reach, bricks[set[i]].region.hi[k]);
      if (reach <= bricks[set[i + 1]].region.lo[k]) {
        const double score = std::abs(double(i + 1) - 0.5 * double(set.size()));
        if (score < best_score) {
          best_score = score;
          best = i + 1;
        }
      }
    }
    if (best == 0) continue;
    const double cut = bricks[set[best]].region.lo[k];
    std::vector<size_t> low(set.begin(), set.begin() + long(best)), high(set.begin() + long(best), set.end());
    // the eye's side first; orthographic: the side the view comes from
    const bool low_first = v.orthographic ? v.forward[k] >= 0 : v.eye[k] <= cut;
    order(bricks, low_first ? low : high, v, out);
    order(bricks, low_first ? high : low, v, out);
    return;
  }
  // no cut (not a k-d split): by distance from the eye (orthographic: along
  // the view), ties by index
  auto key = [&](size_t b) {
    if (!v.orthographic) return bricks[b].region.distance2(v.eye);
    double m = INFINITY;  // the box's nearest corner along the view
    for (int c = 0; c < 8; ++c) {
      const Vec3 p{c & 1 ? bricks[b].region.hi[0] : bricks[b].region.lo[0], c & 2 ? bricks[b].region.hi[1] : bricks[b].region.lo[1],
                   c & 4 ? bricks[b].region.hi[2] : bricks[b].region.lo[2]};
      m = std::min(m, dot(p, v.forward));
    }
    return m;
  };
  std::stable_sort(set.begin(), set.end(), [&](size_t a, size_t b) {
    const double ka = key(a), kb = key(b);
    return ka != kb ? ka < kb : a < b;
  });
  out.insert(out.end(), set.begin(), set.end());
}

}  // namespace

std::vector<size_t> visibility_order(const std::vector<BrickInfo>& bricks, const ViewPoint& view) {
  std::vector<size_t> all(bricks.size()), out;
  std::iota(all.begin(), all.end(), size_t(0));
  out.reserve(bricks.size());
  order(bricks, std::move(all), view, out);
  return out;
}

}  // namespace mvis
