/// @file surface_measures.h
/// @brief The area and the enclosed volume of the stored surface (the
/// density surface where `prep --surface density` made one, else the alpha
/// surface), by the divergence theorem over its triangles: V = sum over the
/// triangles of the flux of a field F with div F = 1.
/// - No periodic axis: F = (x - o) / 3, o the cell's origin; V is the
///   volume the closed surface encloses.
/// - One or two periodic axes (a rod, a slab): F = ((x - o) . u) u, u a unit
///   vector normal to the periodic cell vectors. F does not change along a
///   periodic vector, so a triangle's flux is the same at every image
///   shift, and the open cell faces (which F runs along) add nothing: V is
///   the volume enclosed per cell.
/// - Periodic along all three: V is the cell's volume when there is no
///   surface (a dense crystal) and not defined otherwise (a surface in a
///   3-torus need not bound anything); `volume_defined` says so.
#pragma once

#include <string>

namespace mvis {

class Store;

struct SurfaceMeasures {
  std::string surface;  ///< "alpha" or "density"; empty: no surface stage
  double area = 0;
  double volume = 0;
  bool volume_defined = true;
  unsigned long long triangles = 0;
};

/// False-y `surface` (empty) when the store has no mesh. Streams the alpha
/// surface brick by brick (atoms through a cache of `mem_bytes`).
/// @throws IoError, InputError (a damaged stage file).
SurfaceMeasures measure_surface(const Store& store, unsigned long long mem_bytes = 256ull << 20);

}  // namespace mvis
