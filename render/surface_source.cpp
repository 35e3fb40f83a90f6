#include "render/surface_source.h"

#include "io/store.h"

namespace mvis {

namespace {

/// splitmix64's finaliser, over the triangle's (canonical, layout-free) vertex indices.
uint64_t triangle_key(const std::array<uint32_t, 3>& t) {
  uint64_t z = 0x5851f42d4c957f2dULL;
  for (const uint32_t v : t) {
    z ^= v;
    z += 0x9e3779b97f4a7c15ULL;
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
    z ^= z >> 31;
  }
  return z;
}

}  // namespace

std::unique_ptr<DensitySurfaceSource> DensitySurfaceSource::open(const Store& store) {
  DensitySurfaceInfo info;
  if (!read_density_surface_info(store, info)) return nullptr;
  return std::make_unique<DensitySurfaceSource>(read_density_surface(store));
}

DensitySurfaceSource::DensitySurfaceSource(DensitySurface s) : s_(std::move(s)) {
  for (const auto& v : s_.vertices) bounds_.extend(vertex_point(v));
}

void DensitySurfaceSource::place(size_t brick, size_t i, PlacedTri& t) const {
  const auto& tri = s_.triangles[s_.brick_triangles[s_.brick_offset[brick] + i]];
  for (size_t k = 0; k < 3; ++k) {
    t.p[k] = vertex_point(s_.vertices[tri[k]]);
    t.n[k] = s_.normals[tri[k]];
  }
  t.key = triangle_key(tri);
}

}  // namespace mvis
