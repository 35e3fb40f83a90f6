/// @file gl_render.h
/// @brief The GL modes of `mvis render`, offscreen through OSMesa (Mesa's
/// llvmpipe, OpenGL 3.3 core shaders), so they run on any cluster node
/// without a display:
///
/// - `surface`: the store's surface triangles with Phong shading (smooth or
///   flat), depth-tested; a translucent surface is composited with weighted
///   blended order-independent transparency (McGuire and Bavoil 2013). Cut
///   planes clip it (gl_ClipDistance) and cap it: where a back face shows
///   through a cut, the cut face is drawn there at the plane's depth.
/// - `atoms`: every atom as a ray-cast sphere impostor (exact silhouette
///   and depth), radius = species radius x radius scale, coloured by
///   species or by a channel through the colour map. Atoms whose defect
///   scalar is at most the threshold can be made translucent: the opaque
///   ones are drawn first, then the translucent ones sorted back to front.
///
/// The image is rendered tile by tile (each tile a sub-frustum of the
/// shared camera, at most 4096 pixels a side, within the GL limits) and
/// handed to the row sink band by band, like the CPU modes, so GL and CPU
/// images of a scene line up pixel for pixel and images of any size work.
#pragma once

#include <cstdint>

#include "render/scene.h"
#include "render/cpu_render.h"

namespace mvis {

class Store;

/// Renders scene.mode "surface" or "atoms". @throws IoError (no GL context
/// could be made), InputError (a missing stage: says which prep to run).
RenderReport render_gl(const Store& store, const Scene& scene, const RowSink& sink, uint64_t mem);

}  // namespace mvis
