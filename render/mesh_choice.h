/// @file mesh_choice.h
/// @brief Which tets a render draws: the simplify stage's (prep/simplify.h)
/// stand in for the full mesh only where they change no pixel - the render
/// reads only the geometry (XRAY: path lengths; the simplified tets cover the
/// same region), or it colours by the channel they were simplified for,
/// with the values they were made from, and, when they were simplified
/// with a flat interval (--simplify-flat), the scene's transfer function is
/// provably constant (or clear) over it. Anything else draws the full mesh,
/// and so does the GL volume mode, whose back-to-front order (the power
/// distance to each tet's circumsphere) holds for Delaunay tets only.
#pragma once

#include <string>

#include "io/mesh.h"
#include "render/scene.h"

namespace mvis {

class Store;

/// MeshKind::Simplified when scene.mesh is "simplified" (the default) and
/// the store's simplified mesh serves this scene (io/simplified.h,
/// simplified_serves, and the flat interval's check), else MeshKind::Full;
/// `why` (when given) then says why, in one line (empty for Simplified).
/// @throws InputError (an unknown colour channel).
MeshKind scene_mesh_kind(const Store& store, const Scene& scene, std::string* why = nullptr);

}  // namespace mvis
