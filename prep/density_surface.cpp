#include "prep/density_surface.h"

#include <fmt/format.h>
#include <tbb/parallel_sort.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>

#include "io/density_surface.h"
#include "io/error.h"
#include "io/mesh.h"
#include "io/progress.h"
#include "io/store.h"
#include "prep/density.h"
#include "prep/work_files.h"

namespace mvis {

namespace {

double round_significant(double x, int digits) {
  if (!(x > 0)) return x;
  const double step = std::pow(10.0, std::floor(std::log10(x)) - (digits - 1));
  return std::round(x / step) * step;
}

/// The raw mesh in canonical form: degenerate triangles dropped, vertices
/// merged by position and sorted (z, y, x), each triangle rotated to start
/// at its lowest index (the winding kept) and the list sorted.
void canonical(const VdbMesh& raw, DensitySurface& s) {
  // vertices in (z, y, x) order; equal positions become one vertex
  std::vector<uint32_t> order(raw.points.size());
  std::iota(order.begin(), order.end(), 0u);
  auto key = [&](uint32_t i) {
    const auto& p = raw.points[i];
    return std::array<float, 3>{p[2], p[1], p[0]};
  };
  tbb::parallel_sort(order.begin(), order.end(), [&](uint32_t a, uint32_t b) {
    const auto ka = key(a), kb = key(b);
    return ka != kb ? ka < kb : a < b;
  });
  std::vector<uint32_t> to(raw.points.size(), UINT32_MAX);
  std::vector<uint8_t> used(raw.points.size(), 0);
  for (const auto& t : raw.triangles)
    for (const uint32_t i : t) used[i] = 1;
  s.vertices.clear();
  for (const uint32_t i : order) {
    if (!used[i]) continue;
    if (s.vertices.empty() || s.vertices.back() != raw.points[i]) s.vertices.push_back(raw.points[i]);
    to[i] = uint32_t(s.vertices.size() - 1);
  }
  s.triangles.clear();
  for (const auto& t : raw.triangles) {
    // volumeToMesh winds a density's faces inward (it meshes level sets,
    // inside below the isovalue): reversed, they face out of the sample
    std::array<uint32_t, 3> r{to[t[0]], to[t[2]], to[t[1]]};
    if (r[0] == r[1] || r[1] == r[2] || r[0] == r[2]) continue;
    const size_t first = size_t(std::min_element(r.begin(), r.end()) - r.begin());
    std::rotate(r.begin(), r.begin() + long(first), r.end());
    s.triangles.push_back(r);
  }
  tbb::parallel_sort(s.triangles.begin(), s.triangles.end());
  s.triangles.erase(std::unique(s.triangles.begin(), s.triangles.end()), s.triangles.end());
}

/// Area-weighted unit vertex normals, summed in triangle order.
void vertex_normals(DensitySurface& s) {
  std::vector<Vec3> sum(s.vertices.size(), Vec3{0, 0, 0});
  for (const auto& t : s.triangles) {
    const Vec3 a = vertex_point(s.vertices[t[0]]), b = vertex_point(s.vertices[t[1]]), c = vertex_point(s.vertices[t[2]]);
    const Vec3 n = cross(b - a, c - a);  // twice the area, outward
    for (const uint32_t i : t) sum[i] = sum[i] + n;
  }
  s.normals.resize(s.vertices.size());
  for (size_t i = 0; i < sum.size(); ++i) {
    const double l = norm(sum[i]);
    const Vec3 u = l > 0 ? (1 / l) * sum[i] : Vec3{0, 0, 0};
    s.normals[i] = {float(u[0]), float(u[1]), float(u[2])};
  }
}

/// On periodic axes: keeps the triangles whose centroid lies in the cell
/// (half-open), so each piece of the wrapped level set is stored once, and
/// the vertices they use. The normals were made before, over the copies
/// past the faces too, so a vertex at a cell face has all its triangles'
/// share. The index map is monotone: the canonical order stays.
void clip_to_cell(const StoreMeta& m, const std::array<bool, 3>& periodic, DensitySurface& s) {
  if (!(periodic[0] || periodic[1] || periodic[2])) return;
  std::vector<std::array<uint32_t, 3>> kept;
  std::vector<uint8_t> used(s.vertices.size(), 0);
  for (const auto& t : s.triangles) {
    bool in = true;
    for (size_t k = 0; k < 3 && in; ++k) {
      if (!periodic[k]) continue;
      const double c = (vertex_point(s.vertices[t[0]])[k] + vertex_point(s.vertices[t[1]])[k] +
                        vertex_point(s.vertices[t[2]])[k]) / 3;
      in = c >= m.box.origin[k] && c < m.box.origin[k] + m.box.edges[k][k];
    }
    if (!in) continue;
    kept.push_back(t);
    for (const uint32_t i : t) used[i] = 1;
  }
  std::vector<uint32_t> to(s.vertices.size(), UINT32_MAX);
  size_t n = 0;
  for (size_t i = 0; i < s.vertices.size(); ++i) {
    if (!used[i]) continue;
    s.vertices[n] = s.vertices[i];
    s.normals[n] = s.normals[i];
    to[i] = uint32_t(n++);
  }
  s.vertices.resize(n);
  s.normals.resize(n);
  for (auto& t : kept)
    for (uint32_t& i : t) i = to[i];
  s.triangles = std::move(kept);
}

/// Each triangle goes to the brick whose region holds its centroid (moved
/// into the bricks' union first; the surface reaches a little past the
/// atoms), or the nearest brick that has atoms (the renderers look only at
/// those), for the renderers' brick-by-brick set-up.
void brick_lists(const std::vector<BrickInfo>& bricks, DensitySurface& s) {
  Bounds3 all;
  std::vector<size_t> full;  // bricks with atoms
  for (size_t b = 0; b < bricks.size(); ++b) {
    all.extend(bricks[b].region.lo);
    all.extend(bricks[b].region.hi);
    if (bricks[b].count > 0) full.push_back(b);
  }
  std::vector<uint32_t> of(s.triangles.size(), 0);
  size_t last = full.empty() ? 0 : full[0];
  for (size_t i = 0; i < s.triangles.size() && !full.empty(); ++i) {
    const auto& t = s.triangles[i];
    Vec3 c = (1.0 / 3) * (vertex_point(s.vertices[t[0]]) + vertex_point(s.vertices[t[1]]) + vertex_point(s.vertices[t[2]]));
    for (size_t k = 0; k < 3; ++k) c[k] = std::clamp(c[k], all.lo[k], std::nextafter(all.hi[k], all.lo[k]));
    if (!bricks[last].owns(c)) {
      double best = std::numeric_limits<double>::infinity();
      for (const size_t b : full) {
        double d = 0;  // squared distance to the region (0 inside: then the owner)
        for (size_t k = 0; k < 3; ++k)
          d += std::pow(std::max({0.0, bricks[b].region.lo[k] - c[k], c[k] - bricks[b].region.hi[k]}), 2);
        if (bricks[b].owns(c)) d = -1;
        if (d < best) {
          best = d;
          last = b;
        }
        if (d < 0) break;
      }
    }
    of[i] = uint32_t(last);
  }
  s.brick_count.assign(bricks.size(), 0);
  for (const uint32_t b : of) ++s.brick_count[b];
  s.brick_offset.assign(bricks.size(), 0);
  for (size_t b = 1; b < bricks.size(); ++b) s.brick_offset[b] = s.brick_offset[b - 1] + s.brick_count[b - 1];
  s.brick_triangles.assign(s.triangles.size(), 0);
  std::vector<uint64_t> at = s.brick_offset;
  for (size_t i = 0; i < of.size(); ++i) s.brick_triangles[at[of[i]]++] = uint32_t(i);
}

VdbExportOptions grid_options(const DensitySurfaceOptions& opt) {
  if (!(opt.iso >= 0) || !std::isfinite(opt.iso))
    throw UsageError(fmt::format("--density-iso: {} is not a positive density (atoms per cubic length)", opt.iso));
  VdbExportOptions vo;
  vo.store = opt.store;
  vo.voxel = opt.voxel;
  vo.radius_scale = opt.radius_scale;
  vo.mem_bytes = opt.mem_bytes;
  vo.nearest = opt.nearest;
  vo.voxel_is_sigma = true;
  vo.grids = "density";
  vo.flags = {"--density-voxel", "--density-radius-scale"};
  return vo;
}

}  // namespace

double check_density_surface(const DensitySurfaceOptions& opt, bool* sampled) {
  VdbExportOptions vo = grid_options(opt);
  if (vo.nearest <= 0) {
    DensitySurfaceInfo have;
    if (read_density_surface_info(*Store::open(opt.store), have) && have.nearest > 0) vo.nearest = have.nearest;
  }
  if (sampled) *sampled = vo.nearest <= 0;
  return check_density_grid(vo);
}

DensitySurfaceReport run_density_surface(const DensitySurfaceOptions& opt, const MeshInfo& mesh) {
  Stopwatch clock;
  const VdbExportOptions vo = grid_options(opt);
  auto store = Store::open(opt.store);
  const StoreMeta& m = store->meta();
  DensitySurfaceReport rep;
  rep.bricks = store->bricks().size();
  if (opt.iso > 0) {
    rep.iso = opt.iso;
  } else {
    if (!(mesh.volume > 0))
      throw InputError(fmt::format("{}: the alpha mesh has no volume to take the bulk density from; give "
                                   "--density-iso",
                                   opt.store));
    rep.iso = round_significant(kDefaultIsoFraction * double(m.atoms) / mesh.volume, 6);
  }
  const std::string params = fmt::format("voxel={:.17g} radius_scale={:.17g} iso={:.17g} atoms={}", opt.voxel,
                                         opt.radius_scale, rep.iso, m.atoms);
  DensitySurfaceInfo have;
  if (read_density_surface_info(*store, have) && have.params == params) {
    rep.already_done = true;
    rep.vertices = have.vertices;
    rep.triangles = have.triangles;
    rep.sigma = have.sigma;
    rep.voxel = have.voxel[0];
    rep.seconds = clock.seconds();
    return rep;
  }
  const std::vector<std::string> work = stage_work_files(opt.store, "density", store->bricks().size());
  DensityGrid g = splat_density(vo, &work);
  rep.splat_seconds = g.splat_seconds;
  rep.reused = g.reused;
  Stopwatch mesh_clock;
  VdbMeshRequest req;
  req.scale = g.scale;
  req.iso = rep.iso;
  req.voxel = g.voxel;
  for (size_t k = 0; k < 3; ++k)
    if (g.periodic[k]) {
      req.period[k] = int32_t(g.hi[k] - g.lo[k] + 1);
      req.lo[k] = int32_t(g.lo[k]);
    }
  const VdbMesh raw = g.sums->mesh(req);
  g.sums.reset();
  if (raw.points.size() >= (uint64_t(1) << 32))
    throw InputError(fmt::format("{}: the density surface has over 2^32 vertices; use a larger --density-voxel",
                                 opt.store));
  DensitySurface s;
  canonical(raw, s);
  vertex_normals(s);
  clip_to_cell(m, g.periodic, s);
  brick_lists(store->bricks(), s);
  s.info.params = params;
  s.info.iso = rep.iso;
  s.info.voxel = g.voxel;
  s.info.sigma = g.sigma;
  s.info.nearest = g.nearest;
  commit_density_surface(*store, s);
  drop_stage_work(work, opt.keep_work);
  rep.mesh_seconds = mesh_clock.seconds();
  rep.vertices = s.vertices.size();
  rep.triangles = s.triangles.size();
  rep.sigma = g.sigma;
  rep.voxel = g.voxel[0];
  rep.seconds = clock.seconds();
  return rep;
}

}  // namespace mvis
