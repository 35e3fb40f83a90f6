/// @file cpu_render.h
/// @brief The CPU modes of `mvis render`: volume+surface cell projection
/// (the paper's Algorithm 3) and XRAY, streamed over the bricks of a store.
///
/// The image is made band by band (scene.tile rows) and handed to a row
/// sink as each band completes, so a 16384x16384 image never exists in
/// memory. Inside a band, each brick's tets and surface triangles are set
/// up once (ray-space planes, canonical vertex order by atom id) and binned
/// to 32x32-pixel work tiles; TBB runs the work tiles. A work tile gathers
/// the fragments of every tet and triangle over it, from every brick,
/// sorts each pixel's fragments by depth (ties: surface first, then a key
/// of the atom ids) and composites them front to back with early ray
/// termination. Every step depends only on atom ids, positions and
/// values, so a bricked store gives the same image bytes as the same mesh
/// in one brick, whatever the thread count and band height.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <string>

#include "render/scene.h"
#include "render/camera.h"

namespace mvis {

class Store;

struct RenderReport {
  uint64_t tets = 0, triangles = 0;  ///< set up (a tet over two bands counts twice)
  uint64_t fragments = 0;            ///< ray-tet segments and ray-triangle hits
  /// fully transparent tets left out of the set-up (not in `tets`), summed
  /// over the bands their brick's footprint reaches (a tet's own footprint
  /// is not computed, so with several bands this counts more than `tets`
  /// would); this process's count under mpirun
  uint64_t clear_tets = 0;
  uint64_t atoms = 0;                ///< atom-ball mode: atoms drawn
  int bands = 0;                     ///< passes over the bricks
  std::string channel;               ///< what the colours show
  std::string mesh;                  ///< the tets drawn: "full", or "simplified" (render/mesh_choice.h)
  double range_lo = 0, range_hi = 0; ///< colour map range (colormap modes)
  uint64_t peak_cache_bytes = 0;     ///< vertex data held at once
  double seconds = 0;
};

/// Called with consecutive bands of image rows (RGBA8, top first).
using RowSink = std::function<void(const uint8_t* rgba, int rows)>;

/// Called with the same bands as floats: premultiplied RGBA without the
/// background and the distance from the eye to the first material (+inf
/// where there is none) - the EXR output.
using FloatRowSink = std::function<void(const float* rgba, const float* depth, int rows)>;

/// The scene's camera for a sample with atom bounds [lo, hi]: the preset
/// (or explicit look-at), auto-fit, zoom, then azimuth/elevation.
/// @throws InputError when the eye is inside the sample's bounds.
Camera scene_camera(const Scene& s, const Vec3& lo, const Vec3& hi);

/// Renders scene.mode ("volume-surface" or "xray"). `mem` bounds the
/// vertex cache and the per-band setup. @throws InputError (a stage the
/// mode needs is missing: says which `mvis prep` to run; unknown channel;
/// the sample is outside the view), UsageError.
RenderReport render_cpu(const Store& store, const Scene& scene, const RowSink& sink, uint64_t mem,
                        const FloatRowSink* floats = nullptr);

/// Many frames of one store (an orbit, a list of views): the colouring -
/// channel, colour map and its range, legend - is set up by the first
/// frame, and each brick's tets (read, their vertices looked up and put in
/// canonical order) are kept across bands and frames while they fit a
/// eighth of `mem`. A frame's image is byte-identical to render_cpu of
/// the same scene.
class CpuRenderSession {
 public:
  /// `scene` gives the mode and the colouring. @throws as render_cpu.
  CpuRenderSession(const Store& store, const Scene& scene, uint64_t mem);
  ~CpuRenderSession();
  CpuRenderSession(const CpuRenderSession&) = delete;
  CpuRenderSession& operator=(const CpuRenderSession&) = delete;
  /// One frame with `view`'s camera and image size (its other settings
  /// are the session scene's). @throws as render_cpu.
  RenderReport render(const Scene& view, const RowSink& sink, const FloatRowSink* floats = nullptr);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace mvis
