#include "prep/delaunay.h"

#include <CGAL/Delaunay_triangulation_3.h>
#include <CGAL/Delaunay_triangulation_cell_base_3.h>
#include <CGAL/Exact_predicates_exact_constructions_kernel.h>
#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <CGAL/Triangulation_cell_base_with_info_3.h>
#include <CGAL/Triangulation_vertex_base_with_info_3.h>
#include <CGAL/Periodic_3_Delaunay_triangulation_3.h>
#include <CGAL/Periodic_3_Delaunay_triangulation_traits_3.h>
#include <CGAL/convex_hull_3.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <numeric>
#include <optional>
#include <tuple>

#include <fmt/format.h>

#include "io/error.h"
#include "io/progress.h"
#include "prep/certify.h"
#include "stream/brick_cache.h"

namespace mvis {

namespace {

/// A cell's circumsphere, computed when first needed (radius < 0: not yet;
/// inf: flat). The cells a halo insertion leaves alone keep theirs.
struct CellSphere {
  Sphere s{{0, 0, 0}, -1};
  /// prep --tetra pattern: a left-out point lies in the sphere (-1: not
  /// yet looked at), so the cell is no tet of the whole point set
  int8_t blocked = -1;
};

using K = CGAL::Exact_predicates_inexact_constructions_kernel;
using Vb = CGAL::Triangulation_vertex_base_with_info_3<uint32_t, K>;
using Cb = CGAL::Triangulation_cell_base_with_info_3<CellSphere, K, CGAL::Delaunay_triangulation_cell_base_3<K>>;
using Tds = CGAL::Triangulation_data_structure_3<Vb, Cb>;
using DT = CGAL::Delaunay_triangulation_3<K, Tds>;
using Point = K::Point_3;

constexpr double kInf = std::numeric_limits<double>::infinity();

Point to_point(const Vec3& v) { return {v[0], v[1], v[2]}; }

/// The circumsphere from exact constructions, rounded: for a cell too flat
/// for circumsphere()'s doubles (a perfect lattice rounded to its printed
/// digits makes them) that is still a positive cell of the triangulation.
std::optional<Sphere> exact_circumsphere(const Vec3& a, const Vec3& b, const Vec3& c, const Vec3& d) {
  using EK = CGAL::Exact_predicates_exact_constructions_kernel;
  const EK::Point_3 pa(a[0], a[1], a[2]), pb(b[0], b[1], b[2]), pc(c[0], c[1], c[2]), pd(d[0], d[1], d[2]);
  if (CGAL::orientation(pa, pb, pc, pd) == CGAL::COPLANAR) return std::nullopt;
  const EK::Point_3 m = CGAL::circumcenter(pa, pb, pc, pd);
  return Sphere{{CGAL::to_double(m.x()), CGAL::to_double(m.y()), CGAL::to_double(m.z())},
                std::sqrt(CGAL::to_double(CGAL::squared_radius(pa, pb, pc, pd)))};
}

/// Inserts points[keep[i]] for i >= from, with info = i into keep.
void insert_points(DT& dt, const std::vector<Vec3>& pos, const std::vector<uint32_t>& keep, size_t from) {
  std::vector<std::pair<Point, uint32_t>> pts;
  pts.reserve(keep.size() - from);
  for (auto i = static_cast<uint32_t>(from); i < keep.size(); ++i) pts.emplace_back(to_point(pos[keep[i]]), i);
  dt.insert(pts.begin(), pts.end());  // spatial sort + range insertion
}

/// The triangulation of points[keep[i]] with info = i into keep.
DT build(const std::vector<Vec3>& pos, const std::vector<uint32_t>& keep) {
  DT dt;
  insert_points(dt, pos, keep, 0);
  return dt;
}

/// True when no atom of the sample lies beyond the plane of the outward
/// face (a, b, c): none of the sample's extreme points is on its positive
/// side (an exact predicate).
bool hull_face_certified(const Vec3& a, const Vec3& b, const Vec3& c, const LocalInput& in) {
  if (!in.hull) return false;  // required with alpha = inf
  // a periodic point set has no hull along its periodic axes: a local hull
  // face near the brick means the halo is too thin
  if (in.periodic[0] || in.periodic[1] || in.periodic[2]) return false;
  const Point pa = to_point(a), pb = to_point(b), pc = to_point(c);
  for (const Vec3& x : *in.hull)
    if (CGAL::orientation(pa, pb, pc, to_point(x)) == CGAL::POSITIVE) return false;
  return true;
}

/// Distance from p to the atoms the brick has not loaded: to the nearest
/// slab of the atoms' box outside the grown brick (inf when there is none).
double unseen_distance(const Vec3& p, const LocalInput& in) {
  double d2 = kInf;
  for (int k = 0; k < 3; ++k)
    for (int side = 0; side < 2; ++side) {
      Bounds3 slab = in.all;
      if (side == 0) {
        const double g = in.region.lo[k] - in.halo;
        if (in.all.lo[k] >= g) continue;
        slab.hi[k] = g;
      } else {
        const double g = in.region.hi[k] + in.halo;
        if (in.all.hi[k] <= g) continue;
        slab.lo[k] = g;
      }
      d2 = std::min(d2, slab.distance2(p));
    }
  return std::sqrt(d2);
}

/// The narrowest halo whose grown brick holds sphere s along every axis on
/// which atoms lie beyond the brick: the certificate's slabs taken one
/// axis at a time, so never less than it needs.
double halo_to_hold(const Sphere& s, const LocalInput& in) {
  if (!std::isfinite(s.radius)) return kInf;
  double h = 0;
  for (int k = 0; k < 3; ++k) {
    const double below = in.region.lo[k] - (s.center[k] - s.radius), above = s.center[k] + s.radius - in.region.hi[k];
    // a halo that reaches the atoms' bounds leaves no slab on that side
    h = std::max({h, std::min(below, in.region.lo[k] - in.all.lo[k]), std::min(above, in.all.hi[k] - in.region.hi[k])});
  }
  return h;
}

/// Coincident atoms: the lowest id of each group is kept, the others are
/// dropped (owned ones reported in res.duplicates). The kept local indices.
/// With the pattern (PatternRegion::alone), the points inside its region
/// are not looked at: each sits alone at its site, farther than the site
/// tolerance (more than the duplicate tolerance) from any other atom.
std::vector<uint32_t> drop_coincident(const LocalInput& in, LocalResult& res) {
  const size_t n = in.pos.size();
  auto key = [&](uint32_t a) {
    return std::make_tuple(in.id[a], in.row[a], in.image.empty() ? ImageShift{0, 0, 0} : in.image[a]);
  };
  const PatternRegion* pr = in.pattern;
  std::vector<uint32_t> order;
  order.reserve(n);
  for (uint32_t i = 0; i < n; ++i)
    if (!pr || !pr->alone || pr->out[i] != 1) order.push_back(i);
  std::sort(order.begin(), order.end(), [&](uint32_t a, uint32_t b) {
    if (in.pos[a] != in.pos[b]) return in.pos[a] < in.pos[b];
    return key(a) < key(b);
  });
  // A point is dropped when another lies within the tolerance (or on it)
  // with a lower (id, row, shift): a rule of the points alone, so every
  // brick drops the same ones. Equal points are neighbours in the sort;
  // points within tol share a grid cell of edge tol or sit in adjacent ones.
  const double tol = in.duplicate_tolerance, tol2 = tol * tol;
  std::vector<uint32_t> keeper(n, UINT32_MAX);  // the lowest point within tol, for the report
  auto pair = [&](uint32_t i, uint32_t j) {
    const uint32_t lo = key(i) < key(j) ? i : j, hi = lo == i ? j : i;
    if (keeper[hi] == UINT32_MAX || key(lo) < key(keeper[hi])) keeper[hi] = lo;
  };
  for (size_t k = 1; k < order.size(); ++k)
    if (in.pos[order[k]] == in.pos[order[k - 1]]) pair(order[k - 1], order[k]);
  if (tol > 0) {
    // along a direction no lattice plane is normal to, points within tol
    // are within tol of each other in a window of the sorted projections
    const Vec3 d = normalized(Vec3{1, 0.7548776662466927, 0.5698402909980532});
    std::vector<std::pair<double, uint32_t>> proj(order.size());
    for (size_t k = 0; k < order.size(); ++k) proj[k] = {dot(in.pos[order[k]], d), order[k]};
    std::sort(proj.begin(), proj.end());
    for (size_t jj = 0; jj < proj.size(); ++jj)
      for (size_t ii = jj; ii-- > 0 && proj[jj].first - proj[ii].first <= tol;) {
        const uint32_t i = proj[ii].second, j = proj[jj].second;
        const Vec3 e = in.pos[j] - in.pos[i];
        if (dot(e, e) <= tol2) pair(i, j);
      }
  }
  std::vector<uint32_t> keep;
  keep.reserve(n);
  for (uint32_t i = 0; i < n; ++i) {
    if (keeper[i] == UINT32_MAX) {
      keep.push_back(i);
      continue;
    }
    if (i < in.owned) {
      res.duplicates.emplace_back(in.id[keeper[i]], in.id[i]);
      ++res.mesh.dropped;
    }
  }
  std::sort(res.duplicates.begin(), res.duplicates.end());
  return keep;
}

using TetRows = std::vector<std::tuple<Tet, TetImages, std::array<uint32_t, 4>>>;
using FaceRows = std::vector<std::tuple<Tri, TriImages, std::array<uint32_t, 3>>>;
/// (owned atom, face as sorted ids, the face's cross product)
using NormalParts = std::vector<std::tuple<uint32_t, Tri, Vec3>>;

/// The shifts of local points v as int8 triples. @throws InputError when a
/// shift does not fit (a cell far thinner than the tets).
template <size_t N>
std::array<int8_t, 3 * N> pack_images(const LocalInput& in, const std::array<uint32_t, N>& v) {
  std::array<int8_t, 3 * N> out{};
  if (in.image.empty()) return out;
  for (size_t k = 0; k < N; ++k)
    for (size_t a = 0; a < 3; ++a) {
      const int32_t n = in.image[v[k]][a];
      if (n < -127 || n > 127)
        throw InputError(fmt::format("a tetrahedron spans {} periodic cells; the cell is too thin for its atoms", n));
      out[3 * k + a] = static_cast<int8_t>(n);
    }
  return out;
}

/// The brick's mesh from its tets, surface faces and normal contributions:
/// volume, area and normals summed over sorted lists (a fixed order, so the
/// bits depend neither on the cell order, which depends on the halo, nor
/// on the brick layout).
template <class FaceCross>
void assemble_mesh(const LocalInput& in, TetRows& tets, FaceRows& faces, NormalParts& normal_parts,
                   const FaceCross& face_cross, BrickMesh& m) {
  std::sort(tets.begin(), tets.end());
  std::sort(faces.begin(), faces.end());
  auto unit = [](const Vec3& a) {
    const double l = norm(a);
    return l > 0 ? std::array<float, 3>{static_cast<float>(a[0] / l), static_cast<float>(a[1] / l),
                                        static_cast<float>(a[2] / l)}
                 : std::array<float, 3>{0, 0, 0};
  };
  const bool periodic = !in.image.empty();
  const std::vector<Vec3>& at = in.actual.empty() ? in.pos : in.actual;
  m.tets.reserve(tets.size());
  if (periodic) m.tet_images.reserve(tets.size());
  for (const auto& [t, im, v] : tets) {
    const Vec3 a = at[v[0]];
    m.volume += std::abs(dot(at[v[1]] - a, cross(at[v[2]] - a, at[v[3]] - a))) / 6;
    m.tets.push_back(t);
    if (periodic) m.tet_images.push_back(im);
  }
  for (const auto& [t, im, f] : faces) {
    const Vec3 w = face_cross(f);
    m.area += norm(w) / 2;
    m.faces.push_back(t);
    if (periodic) m.face_images.push_back(im);
    m.face_normals.push_back(unit(w));
  }
  // (atom, face ids, cross product): the cross product settles faces with
  // the same ids, images of one another in a small periodic cell
  std::sort(normal_parts.begin(), normal_parts.end());
  std::vector<Vec3> acc(in.owned, Vec3{0, 0, 0});
  for (const auto& [x, key, w] : normal_parts) acc[x] = acc[x] + w;
  for (const Vec3& a : acc) m.vertex_normals.push_back(unit(a));
}

}  // namespace

struct LocalTriangulation::Impl {
  DT dt;
  std::vector<uint32_t> keep;  ///< the input point of each vertex (vertex info = index here)
  size_t points = 0;           ///< the size of the input it triangulates
};

LocalTriangulation::LocalTriangulation() : impl_(std::make_unique<Impl>()) {}
LocalTriangulation::~LocalTriangulation() = default;

LocalResult triangulate_local(const LocalInput& in) { return LocalTriangulation().triangulate(in); }

LocalResult LocalTriangulation::triangulate(const LocalInput& in, size_t unchanged) {
  LocalResult res;
  std::vector<uint32_t> now_kept = drop_coincident(in, res);
  if (!res.duplicates.empty() && !in.merge_duplicates) return res;
  const PatternRegion* pr = in.pattern;
  bool any_out = false;  // then the whole point set is three-dimensional (a left-out point has a star of tets)
  if (pr) {
    const size_t before = now_kept.size();
    std::erase_if(now_kept, [&](uint32_t i) { return pr->out[i] != 0; });
    any_out = now_kept.size() < before;
  }

  Stopwatch clock;
  Impl& state = *impl_;
  // The new points extend the triangulation when the unchanged ones keep
  // exactly the vertices it has (a new point may be coincident with one of
  // them and win by its lower id: then it is built afresh).
  const size_t old = state.keep.size();
  const bool extend = unchanged > 0 && unchanged == state.points && now_kept.size() >= old &&
                      std::equal(state.keep.begin(), state.keep.end(), now_kept.begin()) &&
                      (now_kept.size() == old || now_kept[old] >= unchanged);
  state.keep = std::move(now_kept);
  state.points = in.pos.size();
  if (extend)
    insert_points(state.dt, in.pos, state.keep, old);
  else
    state.dt = build(in.pos, state.keep);
  DT& dt = state.dt;
  const std::vector<uint32_t>& keep = state.keep;
  res.delaunay_s = clock.lap();
  res.dimension = dt.dimension();
  if (res.dimension < 3 && !any_out) {
    res.needed_halo = kInf;  // no tet to measure
    return res;
  }
  // pattern: S may be flat or tiny (a brick inside a perfect crystal);
  // then no tet but the pattern's has its vertices in S
  const bool cells = res.dimension == 3;
  if (any_out) res.dimension = 3;

  auto local = [&](DT::Vertex_handle v) { return keep[v->info()]; };
  // A vertex is (row, image shift); the order every brick agrees on.
  auto shift = [&](uint32_t x) { return in.image.empty() ? ImageShift{0, 0, 0} : in.image[x]; };
  auto vless = [&](uint32_t x, uint32_t y) {
    return in.row[x] != in.row[y] ? in.row[x] < in.row[y] : shift(x) < shift(y);
  };
  // The circumsphere of a cell from its vertices in row order, so every
  // brick computes the same bits for the same tet.
  auto sphere_of = [&](DT::Cell_handle c) -> std::optional<Sphere> {
    std::array<uint32_t, 4> v;
    for (int i = 0; i < 4; ++i) v[static_cast<size_t>(i)] = local(c->vertex(i));
    std::sort(v.begin(), v.end(), vless);
    if (in.image.empty()) return circumsphere(in.pos[v[0]], in.pos[v[1]], in.pos[v[2]], in.pos[v[3]]);
    // periodic: in the frame of the copy whose lowest vertex is the atom
    // itself (an exact translation on the grid), so every brick computes
    // the same bits for every copy of the tet
    const ImageShift n = shift(v[0]);
    Vec3 t{0, 0, 0};
    for (size_t a = 0; a < 3; ++a)
      if (n[a] != 0) t = t + double(n[a]) * in.cell_edges[a];
    std::array<Vec3, 4> q;
    for (size_t k = 0; k < 4; ++k) q[k] = in.pos[v[k]] - t;
    auto s = circumsphere(q[0], q[1], q[2], q[3]);
    if (!s) s = exact_circumsphere(q[0], q[1], q[2], q[3]);
    if (s) s->center = s->center + t;
    return s;
  };
  auto touches_owned = [&](DT::Cell_handle c) {
    for (int i = 0; i < 4; ++i)
      if (local(c->vertex(i)) < in.owned) return true;
    return false;
  };
  // A finite cell's circumsphere (radius inf when flat), computed once:
  // only the cells around owned atoms and their neighbours need one.
  auto sphere = [&](DT::Cell_handle c) -> const Sphere& {
    Sphere& s = c->info().s;
    if (s.radius < 0) {
      const auto x = sphere_of(c);
      s = x ? *x : Sphere{{0, 0, 0}, kInf};
    }
    return s;
  };
  // When the grown brick covers every atom, every local tet is global, even
  // a sliver too flat for a finite sphere (rounded lattice faces make them).
  const Bounds3 seen = in.region.grown(in.halo);
  bool sees_all = true;
  for (int k = 0; k < 3; ++k) sees_all &= in.all.lo[k] >= seen.lo[k] && in.all.hi[k] <= seen.hi[k];
  auto is_certified = [&](DT::Cell_handle c) {
    return sees_all || (std::isfinite(sphere(c).radius) && certified(sphere(c), in.region, in.halo, in.all));
  };
  const bool hull_mode = !std::isfinite(in.alpha);
  // pattern: the left-out points on a grid of cells about alpha wide over
  // the loaded points' box (a counting sort), for the empty-sphere test of
  // the cells of S's triangulation
  double grid = std::max(in.alpha, 1e-9);
  Vec3 glo{0, 0, 0};
  std::array<int64_t, 3> gn{1, 1, 1};
  std::vector<uint32_t> gstart, gpoints;
  auto bucket = [&](const Vec3& p) {
    std::array<int64_t, 3> b;
    for (size_t k = 0; k < 3; ++k)
      b[k] = std::clamp<int64_t>(static_cast<int64_t>(std::floor((p[k] - glo[k]) / grid)), 0, gn[k] - 1);
    return b;
  };
  auto gcell = [&](const std::array<int64_t, 3>& b) { return static_cast<size_t>((b[0] * gn[1] + b[1]) * gn[2] + b[2]); };
  if (pr && !in.pos.empty()) {
    Vec3 ghi = in.pos[0];
    glo = in.pos[0];
    for (const Vec3& p : in.pos)
      for (size_t k = 0; k < 3; ++k) {
        glo[k] = std::min(glo[k], p[k]);
        ghi[k] = std::max(ghi[k], p[k]);
      }
    for (;; grid *= 2) {  // (coarser where the box is far larger than the points)
      double total = 1;
      for (size_t k = 0; k < 3; ++k) total *= std::floor((ghi[k] - glo[k]) / grid) + 1;
      if (total <= 4.0 * double(in.pos.size()) + 64) break;
    }
    for (size_t k = 0; k < 3; ++k) gn[k] = static_cast<int64_t>(std::floor((ghi[k] - glo[k]) / grid)) + 1;
    gstart.assign(static_cast<size_t>(gn[0] * gn[1] * gn[2]) + 1, 0);
    for (uint32_t i = 0; i < in.pos.size(); ++i)
      if (pr->out[i] == 1) ++gstart[gcell(bucket(in.pos[i])) + 1];
    for (size_t c = 0; c + 1 < gstart.size(); ++c) gstart[c + 1] += gstart[c];
    gpoints.resize(gstart.back());
    std::vector<uint32_t> fill(gstart.begin(), gstart.end() - 1);
    for (uint32_t i = 0; i < in.pos.size(); ++i)
      if (pr->out[i] == 1) gpoints[fill[gcell(bucket(in.pos[i]))]++] = i;
  }
  // A left-out point strictly inside the cell's sphere (CGAL's perturbed
  // test, the one its triangulation of every point would make).
  auto blocked = [&](DT::Cell_handle c) {
    int8_t& b = c->info().blocked;
    if (b >= 0) return b == 1;
    b = 0;
    const Sphere& s = sphere(c);
    const double r = s.radius * (1 + 1e-7) + 1e-9;
    const auto lo = bucket(s.center - Vec3{r, r, r}), hi = bucket(s.center + Vec3{r, r, r});
    for (int64_t x = lo[0]; x <= hi[0] && b == 0; ++x)
      for (int64_t y = lo[1]; y <= hi[1] && b == 0; ++y)
        for (int64_t z = lo[2]; z <= hi[2] && b == 0; ++z) {
          const size_t gc = gcell({x, y, z});
          for (uint32_t k = gstart[gc]; k < gstart[gc + 1]; ++k) {
            const uint32_t q = gpoints[k];
            const Vec3 e = in.pos[q] - s.center;
            if (dot(e, e) <= r * r && dt.side_of_sphere(c, to_point(in.pos[q]), true) == CGAL::ON_BOUNDED_SIDE) {
              b = 1;
              break;
            }
          }
        }
    return b == 1;
  };
  auto kept = [&](DT::Cell_handle c) {
    return !dt.is_infinite(c) && (hull_mode || sphere(c).radius <= in.alpha) && !(pr && blocked(c));
  };
  // pattern: the faces of the pattern tets on S (how many tets hold each)
  // and those tets that S's triangulation has too
  auto sorted3 = [](std::array<uint32_t, 3> f) {
    std::sort(f.begin(), f.end());
    return f;
  };
  // (per lowest vertex, the other vertices: a few entries each)
  std::vector<uint32_t> face_start, cell_start;
  std::vector<std::array<uint32_t, 2>> face_rest;
  std::vector<std::array<uint32_t, 3>> cell_rest;
  if (pr) {
    face_start.assign(in.pos.size() + 1, 0);
    cell_start.assign(in.pos.size() + 1, 0);
    std::vector<std::array<uint32_t, 3>> fs;
    std::vector<std::array<uint32_t, 4>> cs;
    for (const auto& q : pr->tets) {
      size_t in_s = 0;
      for (uint32_t v : q) in_s += pr->out[v] == 0;
      if (in_s == 4) {
        auto t = q;
        std::sort(t.begin(), t.end());
        cs.push_back(t);
        ++cell_start[t[0] + 1];
      }
      for (size_t i = 0; i < 4; ++i) {
        std::array<uint32_t, 3> f;
        for (size_t j = 0, m = 0; j < 4; ++j)
          if (j != i) f[m++] = q[j];
        if (pr->out[f[0]] || pr->out[f[1]] || pr->out[f[2]]) continue;
        fs.push_back(sorted3(f));
        ++face_start[fs.back()[0] + 1];
      }
    }
    for (size_t i = 0; i < in.pos.size(); ++i) {
      face_start[i + 1] += face_start[i];
      cell_start[i + 1] += cell_start[i];
    }
    face_rest.resize(fs.size());
    cell_rest.resize(cs.size());
    std::vector<uint32_t> fill(face_start.begin(), face_start.end() - 1);
    for (const auto& f : fs) face_rest[fill[f[0]]++] = {f[1], f[2]};
    fill.assign(cell_start.begin(), cell_start.end() - 1);
    for (const auto& t : cs) cell_rest[fill[t[0]]++] = {t[1], t[2], t[3]};
  }
  auto pattern_faces = [&](const std::array<uint32_t, 3>& face) {
    const auto f = sorted3(face);
    int count = 0;
    for (uint32_t k = face_start[f[0]]; k < face_start[f[0] + 1]; ++k)
      count += face_rest[k] == std::array<uint32_t, 2>{f[1], f[2]};
    return count;
  };
  auto pattern_cell = [&](const std::array<uint32_t, 4>& t) {  // t sorted
    for (uint32_t k = cell_start[t[0]]; k < cell_start[t[0] + 1]; ++k)
      if (cell_rest[k] == std::array<uint32_t, 3>{t[1], t[2], t[3]}) return true;
    return false;
  };
  // An uncertified tet, and the halo its sphere asks for.
  auto uncertified_cell = [&](DT::Cell_handle c) {
    ++res.uncertified;
    res.needed_halo = std::max(res.needed_halo, halo_to_hold(sphere(c), in));
  };
  // An uncertified face: no sphere says how far to look.
  auto uncertified_face = [&] {
    ++res.uncertified;
    res.needed_halo = kInf;
  };

  // Face i of cell c (the one opposite vertex i) as local indices, outward
  // (the opposite vertex on its negative side, an exact predicate) and
  // starting at the lowest row, so every brick forms it with the same bits.
  auto outward_face = [&](DT::Cell_handle c, int i) {
    std::array<uint32_t, 3> f;
    for (int j = 0, m = 0; j < 4; ++j)
      if (j != i) f[static_cast<size_t>(m++)] = local(c->vertex(j));
    if (CGAL::orientation(to_point(in.pos[f[0]]), to_point(in.pos[f[1]]), to_point(in.pos[f[2]]),
                          to_point(in.pos[local(c->vertex(i))])) == CGAL::POSITIVE)
      std::swap(f[1], f[2]);
    std::rotate(f.begin(), std::min_element(f.begin(), f.end(), vless), f.end());
    return f;
  };
  // The face's cross product (twice its area along the outward normal),
  // from its lowest-id atom, so every brick layout computes the same bits.
  auto by_id = [&](uint32_t x, uint32_t y) {
    return in.id[x] != in.id[y] ? in.id[x] < in.id[y] : vless(x, y);
  };
  auto face_cross = [&](std::array<uint32_t, 3> f) {
    std::rotate(f.begin(), std::min_element(f.begin(), f.end(), by_id), f.end());
    const std::vector<Vec3>& at = in.actual.empty() ? in.pos : in.actual;
    return cross(at[f[1]] - at[f[0]], at[f[2]] - at[f[0]]);
  };

  // Whether face i of a kept tet c (around an owned atom) is surface: no
  // kept tet of the global triangulation lies beyond it. Exact when the
  // local neighbour N is certified (it is the global one). Otherwise the
  // global neighbour is N or has a vertex the brick did not load, so its
  // radius is at least half the distance from the face's vertices to the
  // unseen region; beyond 2 alpha it is not kept either. Anything else is
  // counted uncertified (the caller widens the halo; at 4 alpha and more
  // it cannot happen).
  FaceRows faces;
  NormalParts normal_parts;  // summed per atom in face order by assemble_mesh
  // With the pattern, a pattern tet beyond the face (it holds the face's
  // three points, in S, and a fourth, maybe left out) is looked up first:
  // any other tet beyond it is a tet of S's triangulation. `nb`: the cell
  // of S's triangulation beyond the face, if it has the face.
  auto surface_beyond = [&](std::optional<DT::Cell_handle> nb, const std::array<uint32_t, 3>& f) {
    if (hull_mode) return nb && dt.is_infinite(*nb);
    if (nb && !dt.is_infinite(*nb) && is_certified(*nb)) return !kept(*nb);
    if (nb && kept(*nb)) {
      uncertified_face();
      return false;
    }
    double d = 0;
    for (uint32_t x : f) d = std::max(d, unseen_distance(in.pos[x], in));
    if (!(d > 2 * in.alpha)) uncertified_face();
    return true;
  };
  auto face_of = [&](DT::Cell_handle c, int i) {
    std::array<uint32_t, 3> f;
    for (int j = 0, m = 0; j < 4; ++j)
      if (j != i) f[static_cast<size_t>(m++)] = local(c->vertex(j));
    return f;
  };
  auto surface_face = [&](DT::Cell_handle c, int i) {
    const auto f = face_of(c, i);
    if (pr && pattern_faces(f) > 0) return false;
    return surface_beyond(c->neighbor(i), f);
  };
  // A surface face's share of its owned atoms' normals.
  auto add_normal = [&](const std::array<uint32_t, 3>& f, const Vec3& w) {
    for (uint32_t x : f)
      if (x < in.owned) {
        Tri key{in.id[f[0]], in.id[f[1]], in.id[f[2]]};
        std::sort(key.begin(), key.end());
        normal_parts.emplace_back(x, key, w);
      }
  };

  // One pass over the cells. A kept tet whose lowest-row vertex is owned is
  // this brick's; its faces towards a cell that is not kept are surface.
  // Every kept tet around an owned atom adds its surface faces to that
  // atom's normal, whoever owns the tet (with halo >= 4 alpha the brick sees
  // them all exactly). Hull mode certifies every tet around an owned atom
  // and every hull face among them (with alpha, a kept tet beyond a face
  // would have been seen: its sphere lies within 4 alpha).
  TetRows tets;
  // each owned atom leads about its share of the cells (a growing vector
  // copies them all several times)
  if (cells)
    tets.reserve(static_cast<size_t>(double(dt.number_of_finite_cells()) * double(in.owned) /
                                     double(std::max<size_t>(1, keep.size())) * 1.05));
  for (auto c = dt.finite_cells_begin(); cells && c != dt.finite_cells_end(); ++c) {
    const bool touches = touches_owned(c);
    if (hull_mode && touches) {
      if (!is_certified(c)) uncertified_cell(c);
      for (int i = 0; i < 4; ++i) {
        if (!dt.is_infinite(c->neighbor(i))) continue;
        const auto f = outward_face(c, i);
        if (!hull_face_certified(in.pos[f[0]], in.pos[f[1]], in.pos[f[2]], in)) uncertified_face();
      }
    }
    if (!touches || !kept(c)) continue;
    std::array<uint32_t, 4> v;
    for (int i = 0; i < 4; ++i) v[static_cast<size_t>(i)] = local(c->vertex(i));
    if (pr) {
      // a pattern tet: its faces are the pattern pass's (below)
      auto t = v;
      std::sort(t.begin(), t.end());
      if (pattern_cell(t)) continue;
    }
    std::sort(v.begin(), v.end(), vless);
    // The brick that owns the lowest vertex emits the tet, in the copy
    // where that vertex is the atom itself (shift 0): one copy of each tet
    // of the periodic triangulation in the whole store.
    const bool owned = v[0] < in.owned;  // another brick (or image copy) emits it otherwise
    // certified: always, when halo >= 2 alpha; checked, never assumed (the
    // tets of other bricks count too: they add to owned atoms' normals)
    if (!hull_mode && !is_certified(c)) uncertified_cell(c);
    // a brick that fails is done again wider: nothing of it is kept
    if (res.uncertified > 0) continue;
    if (owned) {
      tets.push_back({{in.row[v[0]], in.row[v[1]], in.row[v[2]], in.row[v[3]]}, pack_images(in, v), v});
      if (pr && !in.actual.empty()) {
        // the moved points' tet must keep its orientation at the atoms' own positions
        auto o = [&](const std::vector<Vec3>& p) {
          return CGAL::orientation(to_point(p[v[0]]), to_point(p[v[1]]), to_point(p[v[2]]), to_point(p[v[3]]));
        };
        const auto act = o(in.actual);
        if (act == CGAL::COPLANAR || act != o(in.pos)) {
          // the lowest row of any, whatever the cell order
          if (res.inverted++ == 0 || in.row[v[0]] < res.inverted_row) res.inverted_row = in.row[v[0]];
        }
      }
    }
    for (int i = 0; i < 4; ++i) {
      if (!surface_face(c, i)) continue;
      const auto f = outward_face(c, i);
      if (owned) faces.push_back({{in.row[f[0]], in.row[f[1]], in.row[f[2]]}, pack_images(in, f), f});
      add_normal(f, face_cross(f));
    }
  }
  // The explicit pattern tets (prep/pattern.h): tets of the whole point
  // set that S's triangulation may lack (a vertex left out), kept like its
  // own (a pattern tet is within alpha), checked at the actual positions.
  if (pr && pr->unseen > 0) uncertified_face();
  for (size_t k = 0; pr && res.uncertified == 0 && k < pr->emit.size(); ++k) {
    auto v = pr->emit[k];
    std::sort(v.begin(), v.end(), vless);
    tets.push_back({{in.row[v[0]], in.row[v[1]], in.row[v[2]], in.row[v[3]]}, pack_images(in, v), v});
    if (!in.actual.empty()) {
      auto o = [&](const std::vector<Vec3>& p) {
        return CGAL::orientation(to_point(p[v[0]]), to_point(p[v[1]]), to_point(p[v[2]]), to_point(p[v[3]]));
      };
      const auto act = o(in.actual);
      if (act == CGAL::COPLANAR || act != o(in.pos))
        if (res.inverted++ == 0 || in.row[v[0]] < res.inverted_row) res.inverted_row = in.row[v[0]];
    }
  }
  // The surface faces at the points with a cached star: outward (the
  // kept cell's fourth vertex on the negative side), from the lowest row.
  for (size_t k = 0; pr && res.uncertified == 0 && k < pr->star_faces.size(); ++k) {
    const auto& [q, stored] = pr->star_faces[k];
    std::array<uint32_t, 3> f{q[0], q[1], q[2]};
    if (CGAL::orientation(to_point(in.pos[f[0]]), to_point(in.pos[f[1]]), to_point(in.pos[f[2]]),
                          to_point(in.pos[q[3]])) == CGAL::POSITIVE)
      std::swap(f[1], f[2]);
    std::rotate(f.begin(), std::min_element(f.begin(), f.end(), vless), f.end());
    if (stored) faces.push_back({{in.row[f[0]], in.row[f[1]], in.row[f[2]]}, pack_images(in, f), f});
    add_normal(f, face_cross(f));
  }
  // The pattern tets' faces on S: surface unless another pattern tet holds
  // the face or the cell of S's triangulation beyond it is a kept tet.
  std::vector<DT::Vertex_handle> handle;
  if (pr && cells) {
    handle.assign(in.pos.size(), DT::Vertex_handle());
    for (auto v = dt.finite_vertices_begin(); v != dt.finite_vertices_end(); ++v) handle[local(v)] = v;
  }
  for (size_t t = 0; pr && res.uncertified == 0 && t < pr->tets.size(); ++t) {
    const auto& q = pr->tets[t];
    const bool stored = pr->stored[t] != 0;
    if (!stored && q[0] >= in.owned && q[1] >= in.owned && q[2] >= in.owned && q[3] >= in.owned) continue;
    for (size_t i = 0; i < 4 && res.uncertified == 0; ++i) {
      std::array<uint32_t, 3> f;
      for (size_t j = 0, m = 0; j < 4; ++j)
        if (j != i) f[m++] = q[j];
      if (pr->out[f[0]] || pr->out[f[1]] || pr->out[f[2]] || pattern_faces(f) >= 2) continue;
      const uint32_t apex = q[i];
      std::optional<DT::Cell_handle> nb;
      DT::Cell_handle c;
      int a = 0, b = 0, d = 0;
      if (cells && handle[f[0]] != DT::Vertex_handle() && handle[f[1]] != DT::Vertex_handle() &&
          handle[f[2]] != DT::Vertex_handle() && dt.is_facet(handle[f[0]], handle[f[1]], handle[f[2]], c, a, b, d)) {
        // of the face's two cells, the one on the side away from the apex
        const int l = 6 - a - b - d;
        DT::Cell_handle other = c->neighbor(l);
        DT::Cell_handle probe = dt.is_infinite(c->vertex(l)) ? other : c;
        const DT::Vertex_handle o = probe == c ? c->vertex(l) : other->vertex(other->index(c));
        const Point pa = to_point(in.pos[f[0]]), pb = to_point(in.pos[f[1]]), pc = to_point(in.pos[f[2]]);
        const bool same = CGAL::orientation(pa, pb, pc, o->point()) ==
                          CGAL::orientation(pa, pb, pc, to_point(in.pos[apex]));
        const DT::Cell_handle beyond_probe = probe == c ? other : c;
        nb = same ? beyond_probe : probe;
      }
      if (!surface_beyond(nb, f)) continue;
      // outward: the apex on its negative side; from the lowest row
      if (CGAL::orientation(to_point(in.pos[f[0]]), to_point(in.pos[f[1]]), to_point(in.pos[f[2]]),
                            to_point(in.pos[apex])) == CGAL::POSITIVE)
        std::swap(f[1], f[2]);
      std::rotate(f.begin(), std::min_element(f.begin(), f.end(), vless), f.end());
      if (stored) faces.push_back({{in.row[f[0]], in.row[f[1]], in.row[f[2]]}, pack_images(in, f), f});
      add_normal(f, face_cross(f));
    }
  }
  if (res.uncertified == 0) assemble_mesh(in, tets, faces, normal_parts, face_cross, res.mesh);
  res.cells_s = clock.seconds();
  return res;
}

LocalStar local_star(const std::vector<Vec3>& points, uint32_t center, double alpha) {
  LocalStar star;
  std::vector<uint32_t> keep(points.size());
  std::iota(keep.begin(), keep.end(), 0u);
  DT dt = build(points, keep);
  if (dt.dimension() < 3) return star;
  DT::Vertex_handle v;
  for (auto w = dt.finite_vertices_begin(); w != dt.finite_vertices_end(); ++w)
    if (w->info() == center) v = w;
  if (v == DT::Vertex_handle()) return star;
  std::vector<DT::Cell_handle> cells;
  dt.incident_cells(v, std::back_inserter(cells));
  // kept: finite with a sphere within alpha; a radius this close to alpha
  // could round the other way in a brick (other vertex order)
  auto kept = [&](DT::Cell_handle c, bool& close) {
    if (dt.is_infinite(c)) return false;
    const auto sp = circumsphere(points[c->vertex(0)->info()], points[c->vertex(1)->info()],
                                 points[c->vertex(2)->info()], points[c->vertex(3)->info()]);
    if (!sp) return false;
    if (std::abs(sp->radius - alpha) <= 1e-6 * alpha) close = true;
    return sp->radius <= alpha;
  };
  bool close = false;
  for (DT::Cell_handle c : cells) {
    if (!kept(c, close)) continue;
    std::array<uint32_t, 4> q;
    for (int i = 0; i < 4; ++i) q[static_cast<size_t>(i)] = c->vertex(i)->info();
    star.kept.push_back(q);
    const int at = c->index(v);
    for (int i = 0; i < 4; ++i) {
      if (i == at) continue;
      if (kept(c->neighbor(i), close)) continue;
      std::array<uint32_t, 5> f;
      for (int j = 0, m = 0; j < 4; ++j)
        if (j != i) f[static_cast<size_t>(m++)] = c->vertex(j)->info();
      f[3] = c->vertex(i)->info();
      f[4] = static_cast<uint32_t>(star.kept.size() - 1);
      star.faces.push_back(f);
    }
  }
  star.valid = !close;
  return star;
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

std::vector<PeriodicTet> periodic_global_delaunay(const std::vector<Vec3>& points, double L) {
  using Gt = CGAL::Periodic_3_Delaunay_triangulation_traits_3<K>;
  using PVb = CGAL::Triangulation_vertex_base_with_info_3<
      uint32_t, Gt, CGAL::Triangulation_vertex_base_3<Gt, CGAL::Periodic_3_triangulation_ds_vertex_base_3<>>>;
  using PCb = CGAL::Triangulation_cell_base_3<Gt, CGAL::Periodic_3_triangulation_ds_cell_base_3<>>;
  using PTds = CGAL::Triangulation_data_structure_3<PVb, PCb>;
  using P3DT3 = CGAL::Periodic_3_Delaunay_triangulation_3<Gt, PTds>;
  P3DT3 t(Gt::Iso_cuboid_3(0, 0, 0, L, L, L));
  for (uint32_t i = 0; i < points.size(); ++i) t.insert(to_point(points[i]))->info() = i;
  std::vector<PeriodicTet> out;
  if (!t.is_triangulation_in_1_sheet()) return out;
  t.convert_to_1_sheeted_covering();
  for (auto c = t.cells_begin(); c != t.cells_end(); ++c) {
    std::array<std::pair<uint32_t, ImageShift>, 4> v;
    for (int i = 0; i < 4; ++i) {
      const auto off = t.get_offset(c, i);
      v[static_cast<size_t>(i)] = {c->vertex(i)->info(), ImageShift{off.x(), off.y(), off.z()}};
    }
    std::sort(v.begin(), v.end());
    PeriodicTet pt;
    for (size_t i = 0; i < 4; ++i) {
      pt.first[i] = v[i].first;
      for (size_t a = 0; a < 3; ++a) pt.second[i][a] = v[i].second[a] - v[0].second[a];
    }
    out.push_back(pt);
  }
  std::sort(out.begin(), out.end());
  return out;
}

std::vector<Vec3> extreme_points(const std::vector<Vec3>& points) {
  std::vector<Point> pts;
  pts.reserve(points.size());
  for (const Vec3& p : points) pts.push_back(to_point(p));
  std::vector<Point> ext;
  CGAL::extreme_points_3(pts, std::back_inserter(ext));
  std::vector<Vec3> out;
  out.reserve(ext.size());
  for (const Point& p : ext) out.push_back({p.x(), p.y(), p.z()});
  std::sort(out.begin(), out.end());
  out.erase(std::unique(out.begin(), out.end()), out.end());
  return out;
}

SampleStats sample_delaunay(const std::vector<Vec3>& points) {
  SampleStats out;
  if (points.size() < 2) return out;
  std::vector<uint32_t> keep(points.size());
  std::iota(keep.begin(), keep.end(), 0u);
  DT dt = build(points, keep);
  // every edge through the cells that hold it (CGAL's edge iterator walks
  // around each edge to find it once, which costs more than the repeats)
  std::vector<double> nn(points.size(), kInf);
  auto edge = [&](uint32_t a, uint32_t b) {
    const double d = norm(points[a] - points[b]);
    nn[a] = std::min(nn[a], d);
    nn[b] = std::min(nn[b], d);
  };
  if (dt.dimension() == 3) {
    for (auto c = dt.finite_cells_begin(); c != dt.finite_cells_end(); ++c)
      for (int i = 0; i < 4; ++i)
        for (int j = i + 1; j < 4; ++j) edge(c->vertex(i)->info(), c->vertex(j)->info());
  } else {
    for (auto e = dt.finite_edges_begin(); e != dt.finite_edges_end(); ++e)
      edge(e->first->vertex(e->second)->info(), e->first->vertex(e->third)->info());
  }
  std::vector<double> v;
  for (double d : nn)
    if (std::isfinite(d) && d > 0) v.push_back(d);
  if (!v.empty()) {
    std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2), v.end());
    out.nearest = v[v.size() / 2];
  }
  // Cells whose sphere lies two nearest-neighbour distances inside the
  // sample's bounding box: the slivers along the sample's own faces are
  // artefacts of cutting the sample out.
  Vec3 lo = points[0], hi = points[0];
  for (const Vec3& p : points)
    for (int k = 0; k < 3; ++k) {
      lo[k] = std::min(lo[k], p[k]);
      hi[k] = std::max(hi[k], p[k]);
    }
  if (dt.dimension() == 3)
    for (auto c = dt.finite_cells_begin(); c != dt.finite_cells_end(); ++c) {
      auto sp = circumsphere(points[c->vertex(0)->info()], points[c->vertex(1)->info()],
                             points[c->vertex(2)->info()], points[c->vertex(3)->info()]);
      bool inside = sp.has_value();
      for (int k = 0; k < 3 && inside; ++k)
        inside = sp->center[k] - sp->radius >= lo[k] + 2 * out.nearest &&
                 sp->center[k] + sp->radius <= hi[k] - 2 * out.nearest;
      if (inside) out.radii.push_back(sp->radius);
    }
  std::sort(out.radii.begin(), out.radii.end());
  return out;
}

}  // namespace mvis
