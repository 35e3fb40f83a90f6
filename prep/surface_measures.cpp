#include "prep/surface_measures.h"

#include <algorithm>
#include <cmath>

#include "io/box.h"
#include "io/density_surface.h"
#include "io/mesh.h"
#include "io/store.h"
#include "stream/brick_cache.h"

namespace mvis {

namespace {

/// Sums the area and the flux of the field (see the header) triangle by triangle.
class Measurer {
 public:
  explicit Measurer(const Box& cell) : o_(cell.origin) {
    std::vector<Vec3> per;
    for (size_t v = 0; v < 3; ++v)
      if (cell.periodic[v]) per.push_back(cell.edges[v]);
    periodic_ = per.size();
    if (per.size() == 1) {
      // normal to a: a x (the Cartesian axis least along a)
      const Vec3& a = per[0];
      size_t k = 0;
      for (size_t j = 1; j < 3; ++j)
        if (std::abs(a[j]) < std::abs(a[k])) k = j;
      Vec3 e{0, 0, 0};
      e[k] = 1;
      u_ = normalized(cross(a, e));
    } else if (per.size() == 2) {
      u_ = normalized(cross(per[0], per[1]));
    }
  }
  void add(const Vec3& a, const Vec3& b, const Vec3& c) {
    const Vec3 n = cross(b - a, c - a);  // twice the area vector
    area_ += 0.5 * norm(n);
    if (periodic_ == 0) {
      flux_ += dot(a - o_, cross(b - o_, c - o_)) / 6;
    } else if (periodic_ < 3) {
      const Vec3 centroid = (1.0 / 3) * (a + b + c);
      flux_ += dot(centroid - o_, u_) * dot(u_, n) / 2;
    }
    ++triangles_;
  }
  SurfaceMeasures result(const Box& cell) const {
    SurfaceMeasures r;
    r.area = area_;
    r.triangles = triangles_;
    if (periodic_ < 3) {
      r.volume = flux_;
    } else {
      r.volume_defined = triangles_ == 0;
      r.volume = triangles_ == 0 ? cell.volume() : 0;
    }
    return r;
  }

 private:
  Vec3 o_, u_{0, 0, 0};
  size_t periodic_ = 0;
  double area_ = 0, flux_ = 0;
  unsigned long long triangles_ = 0;
};

}  // namespace

SurfaceMeasures measure_surface(const Store& store, unsigned long long mem_bytes) {
  const StoreMeta& m = store.meta();
  Measurer ms(m.box);
  SurfaceMeasures out;
  DensitySurfaceInfo di;
  if (read_density_surface_info(store, di)) {
    const DensitySurface s = read_density_surface(store);
    for (const auto& t : s.triangles) ms.add(vertex_point(s.vertices[t[0]]), vertex_point(s.vertices[t[1]]), vertex_point(s.vertices[t[2]]));
    out = ms.result(m.box);
    out.surface = "density";
    return out;
  }
  MeshInfo info;
  if (!read_mesh_info(store, info)) return out;
  // the alpha surface: atom rows at their image shifts, brick by brick
  MeshReader mesh(store);
  BrickCache cache(store, mem_bytes);
  const auto& bricks = store.bricks();
  auto brick_of = [&](uint64_t row) {
    return size_t(std::upper_bound(bricks.begin(), bricks.end(), row,
                                   [](uint64_t r, const BrickInfo& b) { return r < b.offset; }) -
                  bricks.begin() - 1);
  };
  std::vector<std::array<int64_t, 3>> rows;
  std::vector<TriImages> images;
  for (size_t b = 0; b < bricks.size(); ++b) {
    const uint64_t n = mesh.triangle_brick_count()[b];
    if (n == 0) continue;
    mesh.triangles(mesh.triangle_brick_offset()[b], n, rows);
    mesh.triangle_images(mesh.triangle_brick_offset()[b], n, images);
    for (size_t i = 0; i < rows.size(); ++i) {
      Vec3 p[3];
      for (size_t k = 0; k < 3; ++k) {
        const uint64_t row = uint64_t(rows[i][k]);
        const size_t at = brick_of(row);
        const auto atoms = cache.get(at);
        p[k] = atoms->pos(size_t(row - bricks[at].offset)) + image_offset(m.box, image_of(images[i], k));
      }
      ms.add(p[0], p[1], p[2]);
    }
  }
  out = ms.result(m.box);
  out.surface = "alpha";
  return out;
}

}  // namespace mvis
