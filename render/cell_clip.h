/// @file cell_clip.h
/// @brief The periodic cell as the renderers see it. A periodic mesh holds
/// each tet once, at the image position its owner gives it, so the stored
/// tets stick out of the cell at some faces and leave the matching gap at
/// the opposite ones. Every renderer draws each tet (and surface triangle)
/// at every whole-cell translate that meets the cell, clipped to the cell
/// (the parallelepiped origin + [0, 1) a + [0, 1) b + [0, 1) c along the
/// periodic axes only): the copies tile the cell exactly, so a periodic
/// perfect crystal is a full box with flat faces.
#pragma once

#include <array>
#include <vector>

#include "io/box.h"

namespace mvis {

struct StoreMeta;

class CellClip {
 public:
  /// Clips along the periodic axes of `box`; none when it has none.
  explicit CellClip(const Box& box);
  bool active() const { return axes_ > 0; }

  /// Intersects [lo, hi] with the ray parameters t of o + t d inside the
  /// cell (empty: lo > hi).
  void clip(const Vec3& o, const Vec3& d, double& lo, double& hi) const;
  /// Whether x lies in the closed cell (periodic axes only).
  bool inside(const Vec3& x) const;
  /// The image shifts n (all zero on non-periodic axes) whose translate
  /// p + n[0] a + n[1] b + n[2] c of the n points may reach into the cell:
  /// their fractional range overlaps (0, 1) along every periodic axis.
  void shifts(const Vec3* p, int n, std::vector<ImageShift>& out) const;
  /// The cell's faces as half-spaces h . x + w <= 0 (inside), two per
  /// periodic axis, in world coordinates (GL clips with them).
  std::vector<std::array<double, 4>> halfspaces() const;
  /// Fractional coordinate of x along axis k.
  double fractional(const Vec3& x, int k) const { return dot(g_[k], x) + g0_[k]; }

 private:
  Box box_;
  int axes_ = 0;
  Vec3 g_[3]{};     ///< fractional coordinate k = g_[k] . x + g0_[k]
  double g0_[3]{};
};

/// What the camera fits and the renderers may draw: the atoms' bounds,
/// grown by the cell's corners when the cell is periodic (the copies of a
/// crossing tet fill the cell up to its faces).
Bounds3 render_bounds(const StoreMeta& m);

}  // namespace mvis
