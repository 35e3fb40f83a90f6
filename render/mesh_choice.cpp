#include "render/mesh_choice.h"

#include "io/defects.h"
#include "io/simplified.h"
#include "io/store.h"
#include "render/vertex_source.h"

namespace mvis {

MeshKind scene_mesh_kind(const Store& store, const Scene& scene) {
  if (scene.mesh != "simplified") return MeshKind::Full;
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
