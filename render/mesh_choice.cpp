#include "render/mesh_choice.h"

#include "io/defects.h"
#include "io/simplified.h"
#include "io/store.h"
#include "render/vertex_source.h"

namespace mvis {

MeshKind scene_mesh_kind(const Store& store, const Scene& scene) {
  if (scene.mesh != "simplified") return MeshKind::Full;
  // the GL volume draws its tets in the power order of their circumspheres,
  // a visibility order only for a Delaunay mesh: the simplified tets are not
  // one, and a wrong order blends differing colours in the wrong sequence
  if (scene.mode == RenderMode::Volume) return MeshKind::Full;
  SimplifiedInfo si;
  if (!read_simplified_info(store, si)) return MeshKind::Full;
  std::string channel;  // empty: the render reads the geometry only
  if (scene.mode != RenderMode::Xray) {
    DefectInfo di;
    channel = resolve_channel(store, scene.color_by, read_defect_info(store, di)).name;
  }
  return simplified_serves(store, channel) ? MeshKind::Simplified : MeshKind::Full;
}

}  // namespace mvis
