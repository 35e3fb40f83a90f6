/// @file composite.h
/// @brief Sort-last compositing: each brick renders the space it owns into
/// a partial image, and partial images are joined with "over" in the
/// bricks' visibility order (stream/visibility.h). This is the seam where
/// ranks of a distributed render would exchange their bricks' images.
///
/// A brick owns the ray segments of tets (and the surface hits) that
/// *begin* inside its half-open k-d box. Tets do not overlap, so along a
/// ray every segment owned by an earlier brick ends before any segment of
/// a later one begins: the bricks' partial images are depth-separated and
/// "over" is exact. Segments are not split at brick faces, so the closed
/// form of each segment's integral - and the image bytes - do not depend
/// on the brick layout.
#pragma once

#include <cstddef>
#include <cstdint>
#include <limits>
#include <vector>

#include "io/box.h"

namespace mvis {

struct BrickInfo;

/// One pixel of a partial image: premultiplied colour, transmittance
/// (1 - alpha) and the ray parameter where the first material is met
/// (+inf: none).
struct PartialPixel {
  double rgb[3] = {0, 0, 0};
  double trans = 1;
  double depth = std::numeric_limits<double>::infinity();
};

/// front = front over back, where back lies behind front along the ray.
inline void over(PartialPixel& front, const PartialPixel& back) {
  for (int k = 0; k < 3; ++k) front.rgb[k] += front.trans * back.rgb[k];
  front.trans *= back.trans;
  if (!(front.depth < std::numeric_limits<double>::infinity())) front.depth = back.depth;
}

/// A rectangle of partial pixels, row-major.
struct PartialImage {
  int width = 0, height = 0;
  std::vector<PartialPixel> px;
  void reset(int w, int h) {
    width = w;
    height = h;
    px.assign(size_t(w) * size_t(h), PartialPixel{});
  }
};

/// front = front over back, pixel by pixel (same size).
void over(PartialImage& front, const PartialImage& back);

/// The parameter interval [enter, exit) of the ray o + t d inside box
/// (slab method; infinite faces allowed). Empty when enter >= exit.
struct RaySpan {
  double enter, exit;
};
RaySpan ray_span(const Vec3& o, const Vec3& d, const Bounds3& box);

/// The space each brick owns for rendering: its k-d region with the faces
/// on the outside of the whole split pushed to infinity, so the regions
/// cover all of space (tets at periodic image positions, or the eye, may
/// lie outside the atoms' box). The guillotine cuts - and so the
/// visibility order - are those of the regions.
std::vector<Bounds3> owned_space(const std::vector<BrickInfo>& bricks);

/// Which of `candidates` (indices into `space`, ascending = visibility
/// order) owns the point at parameter t of the ray o + t d: the last whose
/// span holds t; when rounding leaves t in none, the one whose span is
/// nearest. Deterministic: depends on the ray, t and the boxes only.
uint32_t span_owner(const Vec3& o, const Vec3& d, const std::vector<Bounds3>& space, const uint32_t* candidates,
                    size_t n, double t);

}  // namespace mvis
