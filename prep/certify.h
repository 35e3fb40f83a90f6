/// @file certify.h
/// @brief The stitching rules of DESIGN.md as geometry: circumspheres, the
/// certificate that a tetrahedron found with a halo is globally Delaunay,
/// the halo width an alpha filter needs, and ownership of a global tet.
/// @note Pure geometry on mvis types; the CGAL triangulation that feeds it
/// stays inside prep/ (tetrahedralization issue).
#pragma once

#include <array>
#include <cstdint>
#include <optional>

#include "io/box.h"

namespace mvis {

// Sphere and circumsphere() live in io/box.h (the GL volume mode orders
// tets by power distance with them too).

/// True when the sphere lies in the region whose atoms the brick has seen
/// (a HaloShape::Box halo of width h): the brick region grown by h along
/// every axis, plus everything outside the bounding box `all` of all atoms
/// (no atoms live there). Then no atom outside the local
/// set can lie inside the sphere, so the local tet is a tet of the global
/// Delaunay triangulation. Exact for the sphere against the unseen slabs;
/// conservative only in that an unseen slab may hold no atom where the
/// sphere touches it (the caller widens the halo).
bool certified(const Sphere& s, const Bounds3& region, double h, const Bounds3& all);

/// Halo width that certifies every tet an alpha filter keeps: a kept tet has
/// circumradius <= alpha and a vertex inside the brick, so its sphere lies
/// within 2*alpha of the brick.
inline double halo_for_alpha(double alpha) { return 2.0 * alpha; }

/// Index (0..3) of the vertex with the lowest global id: the brick that
/// owns this vertex emits the tet, so each global tet is written once. An
/// integer rule: no computed point can make two bricks disagree.
int owner_vertex(const std::array<int64_t, 4>& ids);

}  // namespace mvis
