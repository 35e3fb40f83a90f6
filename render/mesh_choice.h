/// @file mesh_choice.h
/// @brief Which tets a render draws: the simplify stage's (prep/simplify.h)
/// stand in for the full mesh only where they change no pixel - the render
/// reads only the geometry (XRAY: path lengths; the simplified tets cover the
/// same region), or it colours by the channel they were simplified for,
/// with the values they were made from. Anything else draws the full mesh,
/// and so does the GL volume mode, whose back-to-front order (the power
/// distance to each tet's circumsphere) holds for Delaunay tets only.
#pragma once

#include "io/mesh.h"
#include "render/scene.h"

namespace mvis {

class Store;

/// MeshKind::Simplified when scene.mesh is "simplified" (the default) and
/// the store's simplified mesh serves this scene (io/simplified.h,
/// simplified_serves), else MeshKind::Full.
/// @throws InputError (an unknown colour channel).
MeshKind scene_mesh_kind(const Store& store, const Scene& scene);

}  // namespace mvis
