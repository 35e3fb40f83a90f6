/// @file scene.h
/// @brief Every parameter of a render (`mvis render`), as one value that
/// is read from and written to a TOML scene file: image, camera, colouring
/// (the paper's defect colour formula or a scalar colour map), surface
/// material and light, XRAY mapping. The renderer saves the effective
/// scene beside each image, so an image can always be made again.
#pragma once

#include <array>
#include <optional>
#include <string>
#include <vector>

#include "io/box.h"

namespace mvis {

using Rgb = std::array<float, 3>;
/// Colour and opacity per Angstrom (the opacity a 1 A thick slab of that
/// material has; the renderer converts it to an extinction coefficient).
using Rgba = std::array<float, 4>;

/// Keeps the half-space n . (x - point) <= 0: the side the normal points
/// away from. The material cut open shows its cut face as surface.
struct CutPlane {
  Vec3 point{0, 0, 0}, normal{0, 0, 1};
};

/// What `mvis render` draws; in the order the errors list them.
enum class RenderMode { VolumeSurface, Xray, Surface, Atoms, Volume };
/// XRAY opacity of a path length L: linear L / max, or 1 - exp(-mu L).
enum class XrayMap { Linear, BeerLambert };

/// "volume-surface", "xray", ... as the scene file and --mode spell them.
const char* to_string(RenderMode m);
const char* to_string(XrayMap m);
/// The names read once, where a scene is read; `source` starts the message.
/// @throws InputError naming `source` and the key (image.mode, xray.map).
RenderMode parse_render_mode(const std::string& text, const std::string& source);
XrayMap parse_xray_map(const std::string& text, const std::string& source);
/// The modes render_gl draws (OSMesa); the others are render_cpu's.
bool is_gl_mode(RenderMode m);

struct Scene {
  // [image]
  RenderMode mode = RenderMode::VolumeSurface;  ///< volume-surface | xray (CPU); surface | atoms | volume (GL)
  int width = 1280, height = 960;
  int tile = 256;                      ///< rows written to the PNG at a time (and tile width)
  Rgb background{1, 1, 1};
  bool legend = true;

  // [camera]
  std::string view = "iso";            ///< preset: iso, +x, -x, +y, -y, +z, -z
  double azimuth = 0, elevation = 0;   ///< degrees, applied after the preset and the fit
  double fov = 30;                     ///< vertical field of view, degrees (perspective)
  bool orthographic = false;
  double zoom = 1;                     ///< > 1 moves closer than the auto-fit
  std::optional<Vec3> eye, target, up; ///< explicit look-at (all three, or none)

  // [volume]
  /// "defects": the paper's colour formula over the normalised defect
  /// channels; otherwise a channel mapped through the colour map: a store
  /// scalar (e.g. "type", "c_pe") or a defect channel ("defect_scalar",
  /// "defect_positional", ...), or "species". "auto" (the default) is
  /// "defects" when the store has defect values, else "species".
  std::string color_by = "auto";
  std::string colormap = "viridis";    ///< preset: viridis, inferno, coolwarm, grey
  /// User colour map (replaces the preset): rows value, r, g, b, opacity per A.
  std::vector<std::array<double, 5>> colormap_entries;
  std::optional<double> range_lo, range_hi;  ///< colour map range (default: the channel's)
  double density = 1;                  ///< scales every volume opacity
  /// "simplified": the simplify stage's tets when they are lossless for
  /// this colouring (else the full mesh, said in the report); "full": the
  /// full mesh always.
  std::string mesh = "simplified";

  // [defects]: colour = base + positional * P * m_P + extra * E * m_E + vacancy * V * m_V
  Rgba base_color{0.25f, 0.3f, 0.4f, 0.003f};
  Rgba positional_color{0.75f, 0.55f, 0.0f, 0.05f};
  Rgba extra_color{0.75f, 0.0f, 0.0f, 0.25f};
  Rgba vacancy_color{0.0f, 0.25f, 0.6f, 0.25f};
  std::array<double, 3> multipliers{1, 1, 1};  ///< positional, extra, vacancy

  // [surface]
  bool surface = true;
  Rgb surface_color{0.85f, 0.85f, 0.88f};
  double surface_opacity = 0.25;
  double ambient = 0.3, diffuse = 0.6, specular = 0.3, shininess = 32;
  bool smooth = true;                  ///< interpolated vertex normals, else face normals

  // [atoms] (atom-ball mode)
  double radius_scale = 0.5;            ///< x the species radius (covalent): 1 touching, 0.3 spacious
  std::string atom_color_by = "species";  ///< species, or a channel through the colour map
  double clean_opacity = 1;             ///< opacity of atoms whose defect scalar <= defect_threshold
  double defect_threshold = 0.05;
  /// Periodic cell: also the images of atoms whose balls reach into the
  /// cell, every ball cut at the cell faces (a box with flat faces);
  /// otherwise each atom once, wrapped into the cell. A cut plane turns it
  /// on too (the cut face is then filled up to the cell's faces).
  bool atoms_wrap = false;

  // [[cut]]: point, normal (any number)
  std::vector<CutPlane> cuts;

  // [light]
  /// Directional lights (1 to 4), each towards the light in the camera
  /// frame (x right, y up, z back); their diffuse and specular terms add.
  std::vector<Vec3> lights{{-0.4, 0.6, 1.0}};

  // [xray]
  XrayMap xray_map = XrayMap::Linear;  ///< linear: L / max; beer-lambert: 1 - exp(-mu L)
  double xray_mu = 0.02;               ///< 1/A
  double xray_max = 0;                 ///< A; 0: the sample's bounding-box diagonal
  Rgb xray_color{0.05f, 0.05f, 0.12f};

  /// Not a scene key (a run option, `render --no-clear-skip`): leave the
  /// tets the transfer function makes fully transparent out of the CPU
  /// volume render's set-up. They add nothing to the image, so it is the
  /// same either way; off only to compare the two.
  bool skip_clear = true;

  /// @throws InputError naming `source` and the key for unknown keys, wrong
  /// types and out-of-range values. Keys not given keep these defaults.
  static Scene from_toml(const std::string& text, const std::string& source);
  static Scene from_file(const std::string& path);
  /// The scenes of a views file: TOML with one [[view]] table per image,
  /// each holding [camera] keys (view, azimuth, elevation, fov,
  /// orthographic, zoom, eye, target, up) that override this scene's.
  /// @throws InputError naming the file, the view and the key.
  std::vector<Scene> views_from_file(const std::string& path) const;
  std::string to_toml() const;
  /// Range checks (sizes, opacities in [0, 1), known presets); the mode
  /// and the XRAY map are enums, checked when parsed.
  /// @throws InputError naming `source` and the key.
  void validate(const std::string& source) const;
};

/// Colour map presets, for help and errors.
std::vector<std::string> colormap_presets();

}  // namespace mvis
