/// @file render_cmd.h
/// @brief `mvis render`: the scene from defaults, a scene file and command
/// line options (in that order of precedence, lowest first), rendered to a
/// PNG written band by band, with the effective scene saved beside it.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace mvis {

struct RenderCommand {
  std::string store, output, scene_file, exr;
  std::string mode, size, view, color_by, colormap, range, eye, target, up, xray_map, mesh;
  std::optional<double> azimuth, elevation, fov, zoom, density, mu, xray_max;
  std::optional<int> tile;
  std::vector<std::string> cuts;  ///< "px,py,pz,nx,ny,nz" each, added to the scene's
  bool ortho = false, no_surface = false, flat = false, no_legend = false, force = false;
  bool no_clear_skip = false;  ///< --no-clear-skip
  bool wrap = false;  ///< atoms: draw the periodic images cut at the cell faces
  int orbit = 0;  ///< > 0: this many frames around the up axis
  std::string views;  ///< a views file: one image per [[view]]
  uint64_t mem = 2ull << 30;
  bool quiet = false;
};

/// @throws UsageError, InputError, IoError (one line each).
void run_render(const RenderCommand& c);

}  // namespace mvis
