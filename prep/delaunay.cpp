#include "prep/delaunay.h"

#include <CGAL/Delaunay_triangulation_3.h>
#include <CGAL/Delaunay_triangulation_cell_base_3.h>
#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <CGAL/Triangulation_cell_base_with_info_3.h>
#include <CGAL/Triangulation_vertex_base_with_info_3.h>

#include <algorithm>
#include <cmath>
#include <numeric>
#include <unordered_map>

#include "prep/certify.h"

namespace mvis {

namespace {

using K = CGAL::Exact_predicates_inexact_constructions_kernel;
using Vb = CGAL::Triangulation_vertex_base_with_info_3<uint32_t, K>;
using Cb = CGAL::Triangulation_cell_base_with_info_3<double, K, CGAL::Delaunay_triangulation_cell_base_3<K>>;
using Tds = CGAL::Triangulation_data_structure_3<Vb, Cb>;
using DT = CGAL::Delaunay_triangulation_3<K, Tds>;
using Point = K::Point_3;

constexpr double kInf = std::numeric_limits<double>::infinity();

Point to_point(const Vec3& v) { return {v[0], v[1], v[2]}; }

/// Builds the triangulation of points[keep[i]] with info = i into keep.
DT build(const std::vector<Vec3>& pos, const std::vector<uint32_t>& keep) {
  std::vector<std::pair<Point, uint32_t>> pts;
  pts.reserve(keep.size());
  for (uint32_t i = 0; i < keep.size(); ++i) pts.emplace_back(to_point(pos[keep[i]]), i);
  return DT(pts.begin(), pts.end());  // spatial sort + range insertion
}

/// True when no atom can lie beyond the face plane outside the region the
/// brick has seen: the half space beyond (a, b, c), normal n pointing out,
/// misses every part of the atoms' bounding box outside the grown brick.
bool hull_face_certified(const Vec3& a, const Vec3& n, const LocalInput& in) {
  for (int k = 0; k < 3; ++k)
    for (int side = 0; side < 2; ++side) {
      Vec3 blo = in.all_lo, bhi = in.all_hi;
      if (side == 0) {
        const double g = in.lo[k] - in.halo;
        if (in.all_lo[k] >= g) continue;
        bhi[k] = std::min(bhi[k], g);
      } else {
        const double g = in.hi[k] + in.halo;
        if (in.all_hi[k] <= g) continue;
        blo[k] = std::max(blo[k], g);
      }
      for (int c = 0; c < 8; ++c) {
        const Vec3 x{(c & 1) ? bhi[0] : blo[0], (c & 2) ? bhi[1] : blo[1], (c & 4) ? bhi[2] : blo[2]};
        if (dot(n, x - a) > 0) return false;
      }
    }
  return true;
}

}  // namespace

LocalResult triangulate_local(const LocalInput& in) {
  LocalResult res;
  const size_t n = in.pos.size();
  // Coincident atoms: keep the lowest id of each group.
  std::vector<uint32_t> order(n);
  std::iota(order.begin(), order.end(), 0u);
  std::sort(order.begin(), order.end(), [&](uint32_t a, uint32_t b) {
    if (in.pos[a] != in.pos[b]) return in.pos[a] < in.pos[b];
    return in.id[a] < in.id[b];
  });
  std::vector<bool> dropped(n, false);
  for (size_t i = 0; i < n;) {
    size_t j = i + 1;
    for (; j < n && in.pos[order[j]] == in.pos[order[i]]; ++j) {
      dropped[order[j]] = true;
      if (order[j] < in.owned) {
        res.duplicates.emplace_back(in.id[order[i]], in.id[order[j]]);
        ++res.dropped;
      }
    }
    i = j;
  }
  if (!res.duplicates.empty() && !in.merge_duplicates) return res;
  std::vector<uint32_t> keep;
  keep.reserve(n);
  for (uint32_t i = 0; i < n; ++i)
    if (!dropped[i]) keep.push_back(i);

  DT dt = build(in.pos, keep);
  res.dimension = dt.dimension();
  if (res.dimension < 3) return res;

  auto local = [&](DT::Vertex_handle v) { return keep[v->info()]; };
  // The circumsphere of a cell from its vertices in row order, so every
  // brick computes the same bits for the same tet.
  auto sphere_of = [&](DT::Cell_handle c) {
    std::array<uint32_t, 4> v;
    for (int i = 0; i < 4; ++i) v[static_cast<size_t>(i)] = local(c->vertex(i));
    std::sort(v.begin(), v.end(), [&](uint32_t a, uint32_t b) { return in.row[a] < in.row[b]; });
    return circumsphere(in.pos[v[0]], in.pos[v[1]], in.pos[v[2]], in.pos[v[3]]);
  };
  auto touches_owned = [&](DT::Cell_handle c) {
    for (int i = 0; i < 4; ++i)
      if (local(c->vertex(i)) < in.owned) return true;
    return false;
  };
  auto is_certified = [&](DT::Cell_handle c) {
    const auto s = sphere_of(c);
    return s && certified(*s, in.lo, in.hi, in.halo, in.all_lo, in.all_hi);
  };
  for (auto c = dt.finite_cells_begin(); c != dt.finite_cells_end(); ++c) {
    const auto s = sphere_of(c);
    c->info() = s ? s->radius : kInf;
  }
  const bool hull_mode = !std::isfinite(in.alpha);
  auto kept = [&](DT::Cell_handle c) { return !dt.is_infinite(c) && (hull_mode || c->info() <= in.alpha); };

  for (auto c = dt.finite_cells_begin(); c != dt.finite_cells_end(); ++c) {
    if (!kept(c)) continue;
    Tet t;
    uint32_t owner = 0;
    int64_t best = std::numeric_limits<int64_t>::max();
    for (int i = 0; i < 4; ++i) {
      const uint32_t l = local(c->vertex(i));
      t[static_cast<size_t>(i)] = in.row[l];
      if (in.row[l] < best) {
        best = in.row[l];
        owner = l;
      }
    }
    if (owner >= in.owned) continue;  // another brick emits it
    // Certificate (always true for kept tets when halo >= 2 alpha; checked
    // anyway, never assumed).
    if (!is_certified(c)) ++res.uncertified;
    std::sort(t.begin(), t.end());
    res.tets.push_back(t);
    // Surface: faces whose neighbour is not kept.
    for (int i = 0; i < 4; ++i) {
      const DT::Cell_handle nb = c->neighbor(i);
      if (kept(nb)) continue;
      uint32_t f[3];
      for (int j = 0, m = 0; j < 4; ++j)
        if (j != i) f[m++] = local(c->vertex(j));
      const uint32_t d = local(c->vertex(i));
      // outward: the opposite vertex on the negative side
      if (CGAL::orientation(to_point(in.pos[f[0]]), to_point(in.pos[f[1]]), to_point(in.pos[f[2]]),
                            to_point(in.pos[d])) == CGAL::POSITIVE)
        std::swap(f[1], f[2]);
      // (Hull faces are certified below. With alpha, a kept tet beyond a
      // face would have been seen: its sphere lies within 4 alpha.)
      Tri tri{in.row[f[0]], in.row[f[1]], in.row[f[2]]};
      const auto mn = std::min_element(tri.begin(), tri.end()) - tri.begin();
      std::rotate(tri.begin(), tri.begin() + mn, tri.end());
      res.faces.push_back(tri);
    }
  }
  // Volume of the owned tets and area, normals of the owned faces, from the
  // sorted lists (a fixed summation order).
  std::sort(res.tets.begin(), res.tets.end());
  std::sort(res.faces.begin(), res.faces.end());
  {
    std::unordered_map<int64_t, uint32_t> at;  // row -> local index
    for (uint32_t i = 0; i < n; ++i) at.emplace(in.row[i], i);
    auto P = [&](int64_t r) { return in.pos[at.at(r)]; };
    for (const Tet& t : res.tets) {
      const Vec3 a = P(t[0]);
      res.volume += std::abs(dot(P(t[1]) - a, cross(P(t[2]) - a, P(t[3]) - a))) / 6;
    }
    for (const Tri& t : res.faces) {
      const Vec3 a = P(t[0]);
      const Vec3 c = cross(P(t[1]) - a, P(t[2]) - a);
      const double l = norm(c);
      res.area += l / 2;
      res.face_normals.push_back({static_cast<float>(c[0] / l), static_cast<float>(c[1] / l),
                                  static_cast<float>(c[2] / l)});
    }
  }
  // Vertex normals of the owned atoms: every surface face around them,
  // whoever owns it (with halo >= 4 alpha the brick sees them all exactly).
  {
    std::vector<Vec3> acc(in.owned, Vec3{0, 0, 0});
    for (auto c = dt.finite_cells_begin(); c != dt.finite_cells_end(); ++c) {
      if (!kept(c)) continue;
      if (!touches_owned(c)) continue;
      for (int i = 0; i < 4; ++i) {
        if (kept(c->neighbor(i))) continue;
        uint32_t f[3];
        for (int j = 0, m = 0; j < 4; ++j)
          if (j != i) f[m++] = local(c->vertex(j));
        if (CGAL::orientation(to_point(in.pos[f[0]]), to_point(in.pos[f[1]]), to_point(in.pos[f[2]]),
                              to_point(in.pos[local(c->vertex(i))])) == CGAL::POSITIVE)
          std::swap(f[1], f[2]);
        std::sort(f, f + 3, [&](uint32_t a, uint32_t b) { return in.row[a] < in.row[b]; });
        // cross product in row order, signed to point outward
        Vec3 w = cross(in.pos[f[1]] - in.pos[f[0]], in.pos[f[2]] - in.pos[f[0]]);
        if (dot(w, in.pos[local(c->vertex(i))] - in.pos[f[0]]) > 0) w = -1.0 * w;
        for (uint32_t v : f)
          if (v < in.owned) acc[v] = acc[v] + w;
      }
    }
    for (const Vec3& a : acc) {
      const double l = norm(a);
      res.vertex_normals.push_back(l > 0 ? std::array<float, 3>{static_cast<float>(a[0] / l),
                                                                static_cast<float>(a[1] / l),
                                                                static_cast<float>(a[2] / l)}
                                         : std::array<float, 3>{0, 0, 0});
    }
  }
  // Hull mode: every tet around an owned vertex must be global, and every
  // hull face among them on the global hull, including those of tets
  // another brick owns (they shape this brick's stars and vertex normals).
  if (hull_mode) {
    for (auto c = dt.finite_cells_begin(); c != dt.finite_cells_end(); ++c) {
      if (!touches_owned(c)) continue;
      if (!is_certified(c)) ++res.uncertified;
      for (int i = 0; i < 4; ++i) {
        if (!dt.is_infinite(c->neighbor(i))) continue;
        uint32_t f[3];
        for (int j = 0, m = 0; j < 4; ++j)
          if (j != i) f[m++] = local(c->vertex(j));
        Vec3 nrm = cross(in.pos[f[1]] - in.pos[f[0]], in.pos[f[2]] - in.pos[f[0]]);
        if (dot(nrm, in.pos[local(c->vertex(i))] - in.pos[f[0]]) > 0) nrm = -1.0 * nrm;
        if (!hull_face_certified(in.pos[f[0]], nrm, in)) ++res.uncertified;
      }
    }
  }
  return res;
}

std::vector<Tet> global_delaunay(const std::vector<Vec3>& points) {
  std::vector<uint32_t> keep(points.size());
  std::iota(keep.begin(), keep.end(), 0u);
  DT dt = build(points, keep);
  std::vector<Tet> out;
  if (dt.dimension() < 3) return out;
  for (auto c = dt.finite_cells_begin(); c != dt.finite_cells_end(); ++c) {
    Tet t;
    for (int i = 0; i < 4; ++i) t[static_cast<size_t>(i)] = c->vertex(i)->info();
    std::sort(t.begin(), t.end());
    out.push_back(t);
  }
  std::sort(out.begin(), out.end());
  return out;
}

double median_nearest_distance(const std::vector<Vec3>& points) {
  if (points.size() < 2) return 0;
  std::vector<uint32_t> keep(points.size());
  std::iota(keep.begin(), keep.end(), 0u);
  DT dt = build(points, keep);
  std::vector<double> nn(points.size(), kInf);
  for (auto e = dt.finite_edges_begin(); e != dt.finite_edges_end(); ++e) {
    const uint32_t a = e->first->vertex(e->second)->info(), b = e->first->vertex(e->third)->info();
    const double d = norm(points[a] - points[b]);
    nn[a] = std::min(nn[a], d);
    nn[b] = std::min(nn[b], d);
  }
  std::vector<double> v;
  for (double d : nn)
    if (std::isfinite(d) && d > 0) v.push_back(d);
  if (v.empty()) return 0;
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2), v.end());
  return v[v.size() / 2];
}

}  // namespace mvis
