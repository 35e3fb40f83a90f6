/// @file visibility.h
/// @brief The one front-to-back order of bricks for a camera, used by every
/// renderer. Bricks are the disjoint boxes of a k-d split, so there is
/// always an axis plane that no brick straddles (a guillotine cut); the side
/// of the cut the eye is on comes first, recursively. The order is exact: no
/// ray from the eye meets a later brick before an earlier one.
#pragma once

#include <cstddef>
#include <vector>

#include "io/box.h"

namespace mvis {

struct BrickInfo;

/// What the order needs of a camera: the eye (perspective) or, for an
/// orthographic view, the direction it looks along.
struct ViewPoint {
  Vec3 eye{0, 0, 0};
  bool orthographic = false;
  Vec3 forward{0, 0, -1};  ///< unit, eye to target (orthographic)
};

/// The bricks (indices into `bricks`) nearest first, by the owned regions
/// [lo, hi). When the boxes admit no guillotine cut (never for a store's
/// k-d split) the rest is ordered by distance, which is exact for
/// separated boxes. Deterministic: ties go to the lower coordinate side.
std::vector<size_t> visibility_order(const std::vector<BrickInfo>& bricks, const ViewPoint& view);

}  // namespace mvis
