/// @file transfer.h
/// @brief Transfer functions: the paper's defect colour formula (per
/// vertex, over the normalised defect channels) and scalar colour maps
/// (value -> RGB + opacity per A, linear between entries, clamped at the ends).
#pragma once

#include <array>
#include <string>
#include <vector>

#include "render/scene.h"

namespace mvis {

class ColorMap {
 public:
  /// The scene's user entries, or its preset spread over [lo, hi].
  /// @throws UsageError for an unknown preset.
  static ColorMap from_scene(const Scene& s, double lo, double hi);
  /// RGB and opacity per A at value v (clamped to the first/last entry).
  Rgba at(double v) const;
  /// Entry values strictly between a and b (either order), in the order
  /// met going from a to b: where the map's slope changes.
  void breakpoints(double a, double b, std::vector<double>& out) const;
  /// True when the opacity is zero everywhere on [a, b] (a <= b; beyond
  /// the ends the end entries hold): at a, at b and at every entry between
  /// (the map is linear between entries).
  bool clear(double a, double b) const;
  /// True when the colour and opacity are the same at every value of
  /// [a, b] (a <= b): at() gives equal RGBA at a, at b and at every entry
  /// between (each piece is linear, and at() is monotone along it).
  bool constant(double a, double b) const;
  /// How far beyond the vertices' values [lo, hi] the renderer's
  /// interpolated value can stray (float barycentrics summing to 1 within
  /// ~1e-7), with room to spare: it checks a tet clear over [lo, hi]
  /// widened by this, and a flat interval the same way.
  double rounding_margin(double lo, double hi) const;
  /// Some value has zero opacity.
  bool has_clear() const;
  double lo() const { return e_.front()[0]; }
  double hi() const { return e_.back()[0]; }
  const std::vector<std::array<double, 5>>& entries() const { return e_; }

 private:
  std::vector<std::array<double, 5>> e_;  ///< value, r, g, b, opacity per A; values increasing
};

/// The paper's formula: base + positional * P * m_P + extra * E * m_E +
/// vacancy * V * m_V, each component clamped to [0, 1] (opacity below 1).
/// Computed in double from the three values (floats convert exactly), so
/// it is monotone in each of them: over a box of values it takes its
/// extremes at the corners (render/mesh_choice.cpp relies on that).
Rgba defect_color(const Scene& s, double positional, double extra, double vacancy);

/// Extinction coefficient (1/A) of an opacity per A, scaled by density.
double extinction(double opacity_per_a, double density);

}  // namespace mvis
