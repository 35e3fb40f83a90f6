/// @file surface_source.h
/// @brief The density surface (`prep --surface density`, io/density_surface.h)
/// as the renderers draw it: brick by brick, each triangle placed with its
/// vertex normals and a key that depends only on the triangle, the same
/// three things the renderers make of an alpha triangle (atom rows at their
/// image shifts), so the triangle set-up after that is one code for both.
/// The volume-surface (CPU) and surface (GL) modes draw the density surface
/// when the store has one; XRAY keeps counting the alpha surface.
#pragma once

#include <array>
#include <cstdint>
#include <memory>

#include "io/box.h"
#include "io/density_surface.h"

namespace mvis {

class Store;

/// One surface triangle ready to set up: outward (counter-clockwise).
struct PlacedTri {
  Vec3 p[3];
  std::array<float, 3> n[3];  ///< vertex normals
  uint64_t key = 0;           ///< a function of the triangle alone
};

class DensitySurfaceSource {
 public:
  /// The store's density surface, read whole; nullptr when it has none.
  static std::unique_ptr<DensitySurfaceSource> open(const Store& store);
  explicit DensitySurfaceSource(DensitySurface s);
  /// Triangles filed under brick b (io/density_surface.h: by centroid).
  uint64_t count(size_t brick) const { return brick < s_.brick_count.size() ? s_.brick_count[brick] : 0; }
  /// Triangle i of brick b.
  void place(size_t brick, size_t i, PlacedTri& t) const;
  /// How far the surface reaches past the atoms' bounds (it lies about a
  /// Gaussian width outside the outer atoms), per axis.
  const Bounds3& bounds() const { return bounds_; }

 private:
  DensitySurface s_;
  Bounds3 bounds_;
};

}  // namespace mvis
