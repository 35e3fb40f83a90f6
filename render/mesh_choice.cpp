#include "render/mesh_choice.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>

#include "io/defects.h"
#include "io/simplified.h"
#include "io/store.h"
#include "render/transfer.h"
#include "render/vertex_source.h"

namespace mvis {

namespace {

/// Whether the scene's transfer function for `ch` gives every point whose
/// atoms' values lie in the flat interval the same colour, so the
/// collapses --simplify-flat allowed there change no pixel.
///  - The defect formula is computed per atom, then its RGBA interpolated:
///    it is computed in double and monotone in each channel
///    (transfer.h), so over the box [lo, hi]^3 of the three normalised
///    channels its extremes are at the corners. Equal RGBA at all eight
///    corners: every atom in the box has that RGBA; zero opacity at all
///    eight: every one is clear (nothing is emitted or absorbed, whatever
///    its colour).
///  - A colour map is applied to the interpolated value, which strays
///    beyond its vertices' values by rounding: the map must be constant
///    (or clear) over [lo, hi] widened by the margin the clear-tet skip
///    uses for any tet with values in it.
bool flat_for(const Store& store, const Scene& scene, const Channel& ch, const std::pair<double, double>& f,
              std::string* why) {
  if (scene.density == 0) return true;  // nothing in the volume is seen
  const auto [lo, hi] = f;
  if (ch.kind == Channel::DefectFormula) {
    const Rgba c0 = defect_color(scene, lo, lo, lo);
    bool same = true, clear = true;
    for (int corner = 0; corner < 8; ++corner) {
      const Rgba c = defect_color(scene, corner & 1 ? hi : lo, corner & 2 ? hi : lo, corner & 4 ? hi : lo);
      same = same && c == c0;
      clear = clear && c[3] == 0;
    }
    if (same || clear) return true;
    if (why)
      *why = fmt::format("the defect formula is neither constant nor clear with positional, extra and vacancy "
                         "values in {} (the flat interval the mesh was simplified with)",
                         flat_text(f));
    return false;
  }
  VertexSource verts(store, nullptr, scene, ch, 0);
  if (colormap_scans_values(scene, verts, ch)) {
    // a preset over the values' range: its opacity rises over all of it
    if (why)
      *why = fmt::format("a preset colour map over the values' range is not constant over {} (the flat interval "
                         "the mesh was simplified with); give colormap_entries flat there",
                         flat_text(f));
    return false;
  }
  const ColorMap map = channel_colormap(scene, verts, store.bricks().size(), ch);
  const double top = std::max(std::abs(lo), std::abs(hi)), m = map.rounding_margin(top, top);
  if (map.constant(lo - m, hi + m) || map.clear(lo - m, hi + m)) return true;
  if (why)
    *why = fmt::format("the colour map is neither constant nor clear over {} widened by {:.3g} for rounding (the "
                       "flat interval the mesh was simplified with)",
                       flat_text(f), m);
  return false;
}

}  // namespace

MeshKind scene_mesh_kind(const Store& store, const Scene& scene, std::string* why) {
  auto full = [&](std::string w) {
    if (why) *why = std::move(w);
    return MeshKind::Full;
  };
  if (scene.mesh != "simplified") return full("--mesh full");
  // the GL volume draws its tets in the power order of their circumspheres,
  // a visibility order only for a Delaunay mesh: the simplified tets are not
  // one, and a wrong order blends differing colours in the wrong sequence
  if (scene.mode == RenderMode::Volume)
    return full("the GL volume mode draws the full mesh (its back-to-front order holds for Delaunay tets only)");
  SimplifiedInfo si;
  if (!read_simplified_info(store, si)) return full("no simplified mesh");
  std::string channel;  // empty: the render reads the geometry only
  Channel ch;
  if (scene.mode != RenderMode::Xray) {
    DefectInfo di;
    ch = resolve_channel(store, scene.color_by, read_defect_info(store, di));
    channel = ch.name;
  }
  std::string w;
  if (!simplified_serves(store, channel, &w)) return full(w);
  if (!channel.empty() && si.flat && !flat_for(store, scene, ch, *si.flat, why)) return MeshKind::Full;
  if (why) why->clear();
  return MeshKind::Simplified;
}

}  // namespace mvis
