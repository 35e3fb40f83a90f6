#include "prep/prep.h"

#include <fmt/format.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <atomic>
#include <exception>
#include <cmath>
#include <filesystem>
#include <limits>
#include <mutex>
#if defined(__GLIBC__)
#include <malloc.h>
#endif

#include "io/error.h"
#include "io/progress.h"
#include "io/store.h"
#include "io/text_numbers.h"
#include "prep/certify.h"
#include "prep/delaunay.h"
#include "prep/pattern.h"
#include "stream/brick_cache.h"
#include "stream/brick_pipeline.h"
#include "stream/rank_merge.h"

namespace mvis {

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

}  // namespace

/// Delaunay statistics of up to 8 cubes of about 20000 atoms each, placed
/// at fixed fractions (1/4, 3/4) of the atoms' bounds: the median of their
/// median nearest-neighbour distances, and every circumradius. The cubes
/// are defined in space and their atoms ordered by id, so the statistics
/// (and with them --alpha auto) do not depend on the brick layout. The few
/// atoms at a cube's face see a farther neighbour, which the median ignores.
namespace {

/// The atoms of sample_store's cubes, each cube's by id.
std::vector<std::vector<Vec3>> sample_cubes(const Store& store) {
  const StoreMeta& m = store.meta();
  const auto& bricks = store.bricks();
  constexpr double kTarget = 20000;
  Vec3 ext = m.bounds.hi - m.bounds.lo;
  double volume = 1;
  for (int k = 0; k < 3; ++k) volume *= std::max(ext[k], 1e-9);
  const double side = std::cbrt(kTarget * volume / std::max<double>(1, double(m.atoms)));
  std::vector<std::pair<Vec3, Vec3>> cubes;
  if (double(m.atoms) <= 2 * kTarget) {
    cubes.push_back({m.bounds.lo, m.bounds.hi});
  } else {
    for (int c = 0; c < 8; ++c) {
      Vec3 lo, hi;
      for (int k = 0; k < 3; ++k) {
        const double centre = m.bounds.lo[k] + ext[k] * ((c >> k) & 1 ? 0.75 : 0.25);
        const double half = std::min(side, ext[k]) / 2;
        lo[k] = centre - half;
        hi[k] = centre + half;
      }
      cubes.push_back({lo, hi});
    }
  }
  // the bricks under the cubes are read in turn (HDF5 is serial), each once
  // for all its cubes, then the cubes are triangulated in parallel; the
  // results are combined in cube order
  std::vector<std::vector<std::pair<int64_t, Vec3>>> atoms(cubes.size());  // (id, position)
  AtomBatch b;
  std::vector<size_t> under;  // the cubes brick i overlaps
  for (size_t i = 0; i < bricks.size(); ++i) {
    const BrickInfo& bi = bricks[i];
    under.clear();
    for (size_t c = 0; c < cubes.size() && bi.count > 0; ++c) {
      const auto& [lo, hi] = cubes[c];
      bool overlap = true;
      for (int k = 0; k < 3 && overlap; ++k) overlap = bi.atoms.lo[k] <= hi[k] && bi.atoms.hi[k] >= lo[k];
      if (overlap) under.push_back(c);
    }
    if (under.empty()) continue;
    store.read_brick(i, b, false);
    for (size_t a = 0; a < b.size(); ++a) {
      const Vec3 p = b.pos(a);
      for (size_t c : under) {
        const auto& [lo, hi] = cubes[c];
        if (p[0] >= lo[0] && p[0] <= hi[0] && p[1] >= lo[1] && p[1] <= hi[1] && p[2] >= lo[2] && p[2] <= hi[2])
          atoms[c].push_back({b.id[a], p});
      }
    }
  }
  std::vector<std::vector<Vec3>> points(cubes.size());
  for (size_t c = 0; c < cubes.size(); ++c) {
    std::sort(atoms[c].begin(), atoms[c].end(), [](const auto& x, const auto& y) { return x.first < y.first; });
    if (atoms[c].size() > 3 * kTarget) atoms[c].resize(size_t(3 * kTarget));  // a dense corner: the lowest ids
    for (const auto& a : atoms[c]) points[c].push_back(a.second);
  }
  return points;
}

/// The median distance from a point to its nearest other point, as
/// sample_delaunay measures it from the Delaunay edges (the nearest
/// neighbour is always one: the same doubles), found on a grid; points
/// equal to an earlier one count once. 0 with fewer than two points.
double nearest_median(const std::vector<Vec3>& points) {
  if (points.size() < 2) return 0;
  Vec3 lo = points[0], hi = points[0];
  for (const Vec3& p : points)
    for (size_t k = 0; k < 3; ++k) {
      lo[k] = std::min(lo[k], p[k]);
      hi[k] = std::max(hi[k], p[k]);
    }
  double volume = 1;
  for (size_t k = 0; k < 3; ++k) volume *= std::max(hi[k] - lo[k], 1e-9);
  double g = std::cbrt(volume / double(points.size()));
  if (!(g > 0) || !std::isfinite(g)) g = 1;
  auto key = [&](const Vec3& p) {
    return std::array<int64_t, 3>{static_cast<int64_t>(std::floor((p[0] - lo[0]) / g)),
                                  static_cast<int64_t>(std::floor((p[1] - lo[1]) / g)),
                                  static_cast<int64_t>(std::floor((p[2] - lo[2]) / g))};
  };
  std::array<int64_t, 3> n{};
  for (;; g *= 2) {  // (a flat or thin sample: coarser cells)
    double total = 1;
    for (size_t k = 0; k < 3; ++k) total *= std::floor((hi[k] - lo[k]) / g) + 1;
    if (total <= 4.0 * double(points.size()) + 64) break;
  }
  for (size_t k = 0; k < 3; ++k) n[k] = key(hi)[k] + 1;
  // a counting sort of the points into the cells
  auto cell = [&](const std::array<int64_t, 3>& c) { return static_cast<size_t>((c[0] * n[1] + c[1]) * n[2] + c[2]); };
  const size_t cells = static_cast<size_t>(n[0] * n[1] * n[2]);
  std::vector<uint32_t> start(cells + 1, 0), order(points.size());
  for (const Vec3& p : points) ++start[cell(key(p)) + 1];
  for (size_t c = 0; c < cells; ++c) start[c + 1] += start[c];
  {
    std::vector<uint32_t> fill(start.begin(), start.end() - 1);
    for (uint32_t i = 0; i < points.size(); ++i) order[fill[cell(key(points[i]))]++] = i;
  }
  std::vector<double> v;
  v.reserve(points.size());
  const double kInfD = std::numeric_limits<double>::infinity();
  for (uint32_t i = 0; i < points.size(); ++i) {
    const auto c = key(points[i]);
    double best = kInfD;
    bool twin = false;  // an earlier point at the same place
    for (int64_t r = 1;; ++r) {
      for (int64_t x = std::max<int64_t>(0, c[0] - r); x <= std::min(n[0] - 1, c[0] + r); ++x)
        for (int64_t y = std::max<int64_t>(0, c[1] - r); y <= std::min(n[1] - 1, c[1] + r); ++y)
          for (int64_t z = std::max<int64_t>(0, c[2] - r); z <= std::min(n[2] - 1, c[2] + r); ++z) {
            // only the new shell of cells after the first ring
            if (r > 1 && std::abs(x - c[0]) < r && std::abs(y - c[1]) < r && std::abs(z - c[2]) < r) continue;
            const size_t cc = cell({x, y, z});
            for (uint32_t k = start[cc]; k < start[cc + 1]; ++k) {
              const uint32_t j = order[k];
              if (j == i) continue;
              if (points[j] == points[i]) {
                twin |= j < i;
                continue;
              }
              best = std::min(best, norm(points[i] - points[j]));
            }
          }
      // every point not yet seen lies more than r cells away
      const bool all = c[0] - r <= 0 && c[1] - r <= 0 && c[2] - r <= 0 && c[0] + r >= n[0] - 1 &&
                       c[1] + r >= n[1] - 1 && c[2] + r >= n[2] - 1;
      if (best <= double(r) * g || all) break;
    }
    if (!twin && std::isfinite(best) && best > 0) v.push_back(best);
  }
  if (v.empty()) return 0;
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2), v.end());
  return v[v.size() / 2];
}

/// The median over sample_store's cubes of nearest_median: sample_store's
/// `nearest` without its triangulations.
double sample_nearest(const Store& store) {
  const auto points = sample_cubes(store);
  std::vector<double> med(points.size());
  tbb::parallel_for(size_t(0), points.size(), size_t(1), [&](size_t c) { med[c] = nearest_median(points[c]); });
  std::vector<double> d;
  for (double x : med)
    if (x > 0) d.push_back(x);
  if (d.empty()) return 0;
  std::sort(d.begin(), d.end());
  return d[d.size() / 2];
}

}  // namespace

SampleStats sample_store(const Store& store) {
  const auto points = sample_cubes(store);
  std::vector<SampleStats> stats(points.size());
  tbb::parallel_for(size_t(0), points.size(), size_t(1), [&](size_t c) { stats[c] = sample_delaunay(points[c]); });
  std::vector<double> d;
  SampleStats all;
  for (const SampleStats& s : stats) {
    if (s.nearest > 0) d.push_back(s.nearest);
    all.radii.insert(all.radii.end(), s.radii.begin(), s.radii.end());
  }
  std::sort(all.radii.begin(), all.radii.end());
  if (!d.empty()) {
    std::sort(d.begin(), d.end());
    all.nearest = d[d.size() / 2];
  }
  return all;
}

namespace {

/// What one point costs while its brick is triangulated (CGAL vertex and
/// cells with their circumspheres, the input arrays, the result).
constexpr uint64_t kBytesPerPoint = 1024;

std::string brick_file(const std::string& dir, size_t b) { return fmt::format("{}/brick-{:07d}.bin", dir, b); }

/// The mesh in the store was made with these alpha settings and is done:
/// then prep has nothing to do (decided before the sample triangulations,
/// which cost a second on a large lattice).
bool mesh_up_to_date(const Store& store, const PrepOptions& opt, MeshInfo& have) {
  if (!read_mesh_info(store, have)) return false;
  auto st = store.stages();
  double given = 0;
  const bool same = opt.alpha == "auto"   ? have.alpha_rule.rfind(fmt::format("auto: {} x", kAutoAlphaFactor), 0) == 0
                    : opt.alpha == "none" ? have.alpha_rule == "none"
                                          : have.alpha_rule == "given" && parse_double(opt.alpha, given) &&
                                                given == have.alpha;
  // and with these duplicate settings
  const bool dups = have.params.find(fmt::format(" merge={} tol={:.17g} ", opt.merge_duplicates,
                                                 opt.duplicate_tolerance)) != std::string::npos;
  // (auto that fell back to Delaunay says tetra=auto-delaunay)
  const bool method = have.params.find(fmt::format(" tetra={}", opt.tetra)) != std::string::npos;
  return same && dups && method && st["tetra"] == StageStatus::Done && st["surface"] == StageStatus::Done;
}

/// Where atoms (or their images) can be: the atoms' bounds, unbounded
/// along the Cartesian axes a periodic cell vector runs along.
Bounds3 sample_extent(const StoreMeta& meta) {
  Bounds3 e = meta.bounds;
  if (!has_periodic_axes(meta)) return e;
  for (size_t k = 0; k < 3; ++k)
    for (size_t v = 0; v < 3; ++v)
      if (meta.box.periodic[v] && meta.box.edges[v][k] != 0) {
        e.lo[k] = -kInf;
        e.hi[k] = kInf;
      }
  return e;
}

/// The alpha radius and the halos a run uses.
struct HaloPolicy {
  double alpha = kInf;  ///< inf: no alpha filter (convex hull)
  std::string rule = "none";
  double start = 0;  ///< the halo every brick starts with
  double sure = 0;   ///< with alpha: the halo that always certifies (4.5 alpha)
};

/// Halo: 2 alpha certifies the kept tets; a surface face of a kept tet of
/// circumradius r is decided exactly once the halo reaches 2 alpha beyond
/// its atoms, which lie within 2 r of the brick (see triangulate_local).
/// So start with 2 alpha + 2 r_max, r_max the largest kept circumradius in
/// a sample (a crystal: 0.6-0.7 nearest-neighbour distances, far below
/// alpha), and redo a brick where that is not enough with 4.5 alpha, which
/// always is (4 alpha plus a margin for ties). Without alpha, start at four
/// nearest-neighbour distances or twice a large sample radius, and widen
/// where certification fails.
HaloPolicy halo_policy(const PrepOptions& opt, const SampleStats& sample, double diag) {
  HaloPolicy h;
  if (opt.alpha == "auto") {
    if (sample.nearest <= 0) throw InputError(fmt::format("{}: cannot measure nearest-neighbour distances", opt.store));
    h.alpha = kAutoAlphaFactor * sample.nearest;
    h.rule = fmt::format("auto: {} x median nearest-neighbour distance {:.6g} A", kAutoAlphaFactor, sample.nearest);
  } else if (opt.alpha != "none") {
    if (!parse_double(opt.alpha, h.alpha) || !(h.alpha > 0) || !std::isfinite(h.alpha))
      throw UsageError(fmt::format("--alpha: '{}' is not auto, none or a positive radius in A", opt.alpha));
    h.rule = "given";
  }
  // r_max: the 99th percentile of the kept radii (a few large tets around
  // a sample's corners are artefacts; a brick that needs more widens)
  std::vector<double> kept_r;
  for (double r : sample.radii)
    if (r <= h.alpha) kept_r.push_back(r);
  const double r_max =
      kept_r.empty() ? h.alpha : kept_r[static_cast<size_t>(0.99 * static_cast<double>(kept_r.size() - 1))];
  h.start = std::min(4 * h.alpha, 2 * h.alpha + 2.1 * r_max);
  h.sure = 4.5 * h.alpha;
  // Without alpha every tet around an owned atom is needed, and its sphere
  // reaches up to two radii beyond the brick: start at twice the sample's
  // 99.99th-percentile radius where that is more than four nearest-neighbour
  // distances (random points: about 6), so that most bricks certify at the
  // first go and the rest widen by a thin shell.
  if (!std::isfinite(h.alpha)) {
    const double r_far =
        sample.radii.empty() ? 0 : sample.radii[static_cast<size_t>(0.9999 * double(sample.radii.size() - 1))];
    h.start = std::max({4 * sample.nearest, 2 * r_far, 1e-6 * diag});
  }
  // --halo: never below 2 alpha, which every kept tet needs to be seen at
  // all (a narrower halo could hide one behind an uncertified dropped tet)
  if (opt.halo > 0) h.start = std::isfinite(h.alpha) ? std::clamp(opt.halo, 2 * h.alpha, h.sure) : opt.halo;
  return h;
}

/// The points a brick triangulates, estimated: its atoms times the grown
/// region's volume over its own (also the cost that spreads bricks over ranks).
double brick_points(const BrickInfo& b, const StoreMeta& meta, double halo) {
  double grow = 1;
  for (int k = 0; k < 3; ++k) {
    const double len = std::max(b.region.hi[k] - b.region.lo[k], 1e-9);
    const double lo = std::max(b.region.lo[k] - halo, meta.bounds.lo[k]);
    const double hi = std::min(b.region.hi[k] + halo, meta.bounds.hi[k]);
    grow *= std::max(1.0, (hi - lo) / len);
  }
  return static_cast<double>(b.count) * grow;
}

/// Memory of the largest brick in flight: a CGAL triangulation with its
/// circumspheres costs about 1 KB per point, and a brick triangulates its
/// atoms plus the halo (the grown region's volume over the brick's).
uint64_t brick_bytes(const std::vector<BrickInfo>& bricks, const StoreMeta& meta, double halo) {
  uint64_t per_brick = 1;
  for (const auto& b : bricks)
    per_brick = std::max(per_brick, static_cast<uint64_t>(brick_points(b, meta, halo) * kBytesPerPoint));
  return per_brick;
}

/// Without alpha, hull faces are certified against the extreme points of
/// all atoms: those of each brick, then of their union.
std::vector<Vec3> hull_extremes(const std::vector<BrickInfo>& bricks, BrickCache& cache) {
  std::vector<std::vector<Vec3>> part(bricks.size());
  tbb::parallel_for(size_t(0), bricks.size(), size_t(1), [&](size_t b) {
    auto own = cache.get(b);
    std::vector<Vec3> p(own->size());
    for (size_t i = 0; i < own->size(); ++i) p[i] = own->pos(i);
    part[b] = extreme_points(p);
  });
  std::vector<Vec3> all;
  for (const auto& p : part) all.insert(all.end(), p.begin(), p.end());
  return extreme_points(all);
}

/// Coordinates of a periodic store on a dyadic grid (2^-k, fine enough
/// that no atom moves by more than about 1e-8 of the sample's extent), so
/// that an image, atom + n a + m b + l c on the grid, is an exact translate
/// of the atom: the exact predicates then decide every copy of a tet alike
/// (a perfect lattice is full of cospherical atoms, where rounded
/// translates would split the same octahedron differently in two bricks).
struct PeriodicGrid {
  double scale = 1;  ///< 2^k
  Mat3 edges{};      ///< the cell vectors on the grid
  double snap(double x) const { return std::nearbyint(x * scale) / scale; }
  Vec3 snap(const Vec3& p) const { return {snap(p[0]), snap(p[1]), snap(p[2])}; }
  Vec3 image(const Vec3& p, const ImageShift& n) const {
    Vec3 q = snap(p);
    for (size_t v = 0; v < 3; ++v)
      if (n[v] != 0) q = q + double(n[v]) * edges[v];
    return q;
  }
};

PeriodicGrid periodic_grid(const StoreMeta& meta) {
  double m = 1;
  for (size_t a = 0; a < 3; ++a) m = std::max({m, std::abs(meta.bounds.lo[a]), std::abs(meta.bounds.hi[a])});
  for (const Vec3& e : meta.box.edges) m = std::max(m, norm(e));
  // |coordinate| * 2^k below 2^45: sums with up to 127 cells of shift stay exact
  PeriodicGrid g;
  g.scale = std::ldexp(1.0, 45 - static_cast<int>(std::ceil(std::log2(m))));
  for (size_t v = 0; v < 3; ++v) g.edges[v] = g.snap(meta.box.edges[v]);
  return g;
}

/// A brick's atoms followed by its halo of width h (halo_query, a box),
/// with the periodic images of every atom on a periodic cell's axes (then
/// on the periodic grid).
void load_local_input(const Store& store, BrickCache& cache, size_t b, double h, LocalInput& in) {
  const BrickInfo& bi = store.bricks()[b];
  auto own = cache.get(b);
  const bool periodic = has_periodic_axes(store.meta());
  Halo halo = halo_query(store, cache, b, h, HaloShape::Box, HaloImages::Periodic);
  in.pos.clear();
  in.row.clear();
  in.id.clear();
  in.image.clear();
  const PeriodicGrid grid = periodic ? periodic_grid(store.meta()) : PeriodicGrid{};
  in.pos.reserve(own->size() + halo.atoms.size());
  for (size_t i = 0; i < own->size(); ++i) {
    in.pos.push_back(periodic ? grid.snap(own->pos(i)) : own->pos(i));
    in.row.push_back(static_cast<int64_t>(bi.offset + i));
    in.id.push_back(own->id[i]);
  }
  // periodic: an image from its atom's stored position (the halo's is
  // shifted, rounded), taken from the atom's brick; the halo lists atoms
  // brick by brick, so the brick is looked up once per run of rows
  const auto& bricks = store.bricks();
  std::shared_ptr<const AtomBatch> src;
  size_t src_brick = 0;
  for (size_t i = 0; i < halo.atoms.size(); ++i) {
    const uint64_t row = halo.row[i];
    if (!periodic) {
      in.pos.push_back(halo.atoms.pos(i));
    } else {
      if (!src || row < bricks[src_brick].offset || row >= bricks[src_brick].offset + bricks[src_brick].count) {
        src_brick = static_cast<size_t>(
            std::upper_bound(bricks.begin(), bricks.end(), row,
                             [](uint64_t r, const BrickInfo& x) { return r < x.offset; }) - bricks.begin() - 1);
        src = cache.get(src_brick);
      }
      in.pos.push_back(grid.image(src->pos(static_cast<size_t>(row - bricks[src_brick].offset)), halo.image[i]));
    }
    in.row.push_back(static_cast<int64_t>(row));
    in.id.push_back(halo.atoms.id[i]);
  }
  in.owned = own->size();
  in.halo = h;
  if (periodic) {
    in.image.assign(own->size(), ImageShift{0, 0, 0});
    in.image.insert(in.image.end(), halo.image.begin(), halo.image.end());
    in.cell_edges = grid.edges;
    // the grid moved each atom by at most half a step: certify a hair less
    in.halo = h - 2 / grid.scale;
  }
}

/// load_local_input with the pattern's modified points: the halo loaded
/// wider by the pattern's margin, then the matched atoms moved onto their
/// sites (prep/pattern.h) and the certified halo narrowed back.
void load_input(const Store& store, BrickCache& cache, size_t b, double h, LocalInput& in, const PatternPrep* pp,
                PatternLocal& pl) {
  load_local_input(store, cache, b, pp ? h + pp->margin : h, in);
  if (pp) {
    snap_to_sites(*pp, in, pl);
    pattern_region(*pp, in, pl);
  }
}

/// Widens `in` to a halo of h keeping its points first, in order, and
/// appending the wider halo's others: the number of points kept in front
/// (what LocalTriangulation extends), or 0 when `in` is loaded afresh (the
/// pattern moves atoms by what their neighbourhood holds).
size_t widen_input(const Store& store, BrickCache& cache, size_t b, double h, LocalInput& in, const PatternPrep* pp,
                   PatternLocal& pl) {
  if (pp) {
    load_input(store, cache, b, h, in, pp, pl);
    return 0;
  }
  LocalInput wide;
  load_local_input(store, cache, b, h, wide);
  // a point is (row, image); the wider halo holds every point of the narrower
  auto shift = [](const LocalInput& x, size_t i) { return x.image.empty() ? ImageShift{0, 0, 0} : x.image[i]; };
  std::vector<std::pair<int64_t, ImageShift>> have(in.pos.size());
  for (size_t i = 0; i < in.pos.size(); ++i) have[i] = {in.row[i], shift(in, i)};
  std::sort(have.begin(), have.end());
  const size_t unchanged = in.pos.size();
  for (size_t i = 0; i < wide.pos.size(); ++i) {
    if (std::binary_search(have.begin(), have.end(), std::make_pair(wide.row[i], shift(wide, i)))) continue;
    in.pos.push_back(wide.pos[i]);
    in.row.push_back(wide.row[i]);
    in.id.push_back(wide.id[i]);
    if (!wide.image.empty()) in.image.push_back(wide.image[i]);
  }
  in.halo = wide.halo;
  return unchanged;
}

/// What triangulate_brick reports besides the mesh.
struct BrickStats {
  size_t widened = 0, starred = 0;
  double delaunay_s = 0, cells_s = 0;
};

/// Triangulates brick b from `in` (its atoms and a halo), certifying every
/// kept tet and surface face; where certification fails the halo widens
/// (to the sure halo with alpha; else to what the uncertified spheres ask
/// for, at least 1.25 times, or doubling when a hull face failed) and the
/// wider halo's extra points are inserted into the brick's triangulation.
/// @throws InputError (coincident atoms without --merge-duplicates,
/// degenerate input, a brick that cannot be certified).
BrickMesh triangulate_brick(const Store& store, BrickCache& cache, const PrepOptions& opt, const HaloPolicy& hp,
                            size_t b, LocalInput& in, BrickStats& st, const PatternPrep* pp, PatternLocal& pl) {
  const StoreMeta& meta = store.meta();
  const double diag = norm(meta.bounds.hi - meta.bounds.lo);
  LocalTriangulation tri;
  size_t unchanged = 0;  // points of `in` the triangulation already has
  for (int attempt = 0;; ++attempt) {
    const double h = in.halo;
    if (pp) in.pattern = &pl.region;  // (the job may have moved since the load)
    LocalResult r = tri.triangulate(in, unchanged);
    st.delaunay_s += r.delaunay_s;
    st.cells_s += r.cells_s;
    if (!r.duplicates.empty() && !opt.merge_duplicates) {
      std::string ids;
      for (size_t k = 0; k < std::min<size_t>(r.duplicates.size(), 5); ++k)
        ids += fmt::format("{}{} = {}", k ? ", " : "", r.duplicates[k].first, r.duplicates[k].second);
      throw InputError(fmt::format("{}: {} coincident atoms (ids {}{}); pass --merge-duplicates to drop the "
                                   "later ones",
                                   opt.store, r.duplicates.size(), ids, r.duplicates.size() > 5 ? ", ..." : ""));
    }
    bool everything = !has_periodic_axes(meta);  // the grown brick holds every atom (never: images)
    for (int k = 0; k < 3; ++k)
      everything &= meta.bounds.lo[k] >= in.region.lo[k] - h && meta.bounds.hi[k] <= in.region.hi[k] + h;
    // periodic: once the halo spans a whole cell along every axis, the
    // images add no dimension the atoms lack (a sheet periodic in x and y)
    if (r.dimension < 3 && !everything && has_periodic_axes(meta)) {
      double span = 0;
      for (const Vec3& e : meta.box.edges) span = std::max(span, norm(e));
      everything = h >= span + norm(meta.bounds.hi - meta.bounds.lo);
    }
    if (r.dimension < 3 && everything)
      throw InputError(fmt::format("{}: all atoms are {}; no tetrahedra exist", opt.store,
                                   r.dimension == 2 ? "coplanar" : "collinear or coincident"));
    if (r.dimension == 3 && r.uncertified == 0) {
      if (pp) finish_pattern(*pp, in, pl, r);
      st.starred = pl.starred;
      return std::move(r.mesh);
    }
    if (std::isfinite(hp.alpha) && r.dimension == 3) {
      if (h >= hp.sure)
        throw InternalError(fmt::format("brick {}: {} kept tets or surface faces fail the 4.5-alpha halo "
                                        "certificate",
                                        b, r.uncertified));
      unchanged = widen_input(store, cache, b, hp.sure, in, pp, pl);
      ++st.widened;
      continue;
    }
    if (everything || attempt >= 12)
      throw InputError(fmt::format("{}: brick {} cannot be certified ({} tets or hull faces fail with a "
                                   "{:.4g} A halo)",
                                   opt.store, b, r.uncertified, h));
    // what the failed spheres ask for with a margin (the spheres that
    // replace them are smaller, but new ones may appear), else double it;
    // or just enough to hold every atom (with a margin for the rounding of
    // lo - h)
    const double next = std::isfinite(r.needed_halo) ? std::max(1.05 * r.needed_halo, 1.25 * h) : 2 * h;
    double h_all = has_periodic_axes(meta) ? kInf : 0;
    for (int k = 0; k < 3; ++k)
      h_all = std::max({h_all, in.region.lo[k] - meta.bounds.lo[k], meta.bounds.hi[k] - in.region.hi[k]});
    unchanged = widen_input(store, cache, b, std::min(next, h_all * (1 + 1e-9) + 1e-9 * diag), in, pp, pl);
    ++st.widened;
  }
}

}  // namespace

PrepReport run_prep(const PrepOptions& opt) {
#if defined(__GLIBC__)
  // Each brick allocates and frees the same large arrays (points, sites,
  // triangulation cells) again; glibc's defaults hand them back to the
  // kernel (mmap above a threshold, trimming the heap top), so every brick
  // faulted its pages in afresh (~14 % of the CPU of a 1M pattern prep).
  // Keep up to 128 MiB of freed memory for reuse instead.
  mallopt(M_MMAP_THRESHOLD, 64 << 20);
  mallopt(M_TOP_PAD, 64 << 20);
  mallopt(M_TRIM_THRESHOLD, 128 << 20);
#endif
  Stopwatch total_clock, clock;
  auto store = Store::open(opt.store);
  const StoreMeta& meta = store->meta();
  const auto& bricks = store->bricks();
  PrepReport rep;
  rep.bricks = bricks.size();
  if (meta.atoms < 4)
    throw InputError(fmt::format("{}: {} atoms; a tetrahedral mesh needs at least 4", opt.store, meta.atoms));
  if (mesh_up_to_date(*store, opt, rep.mesh)) {
    rep.already_done = true;
    rep.times.total = total_clock.seconds();
    return rep;
  }

  clock.lap();
  const double diag = norm(meta.bounds.hi - meta.bounds.lo);
  // Where the pattern may be used, the nearest-neighbour distance (the
  // alpha rule's) comes from a grid search, and the starting halo from the
  // pattern's largest circumradius (a crystal's tets): no sample
  // triangulations. Otherwise, and where no pattern is chosen after all,
  // sample_store's Delaunay statistics.
  SampleStats sample;
  std::optional<PatternPrep> pattern;
  const bool may_pattern = (opt.tetra == "pattern" || opt.tetra == "auto") && opt.alpha != "none" &&
                           !has_periodic_axes(meta) && (!opt.crystal.empty() || meta.crystal.has_value());
  if (may_pattern) {
    sample.nearest = sample_nearest(*store);
    pattern = choose_pattern(*store, opt, halo_policy(opt, sample, diag).alpha);
    if (pattern) sample.radii = {pattern->max_radius};
  }
  if (!pattern) sample = sample_store(*store);
  rep.times.sample = clock.lap();
  rep.nearest = sample.nearest;
  const HaloPolicy hp = halo_policy(opt, sample, diag);
  if (!std::isfinite(hp.alpha) && has_periodic_axes(meta) &&
      !(meta.box.periodic[0] && meta.box.periodic[1] && meta.box.periodic[2]))
    throw UsageError(fmt::format("{}: --alpha none on a cell periodic along some axes only: the convex hull of an "
                                 "endless slab or rod is no surface; use --alpha auto or a radius",
                                 opt.store));
  if (!may_pattern) pattern = choose_pattern(*store, opt, hp.alpha);  // (says why not, or nothing)
  const std::string params =
      fmt::format("alpha={:.17g} halo={:.17g} merge={} tol={:.17g} tetra={} {} atoms={} bricks={}", hp.alpha,
                  hp.start, opt.merge_duplicates, opt.duplicate_tolerance, opt.tetra,
                  pattern ? fmt::format("pattern={:016x} site_tol={:.17g}", pattern->pattern.id(),
                                        pattern->lattice.tolerance())
                          : std::string("delaunay"),
                  meta.atoms, bricks.size());
  const PatternPrep* pp = pattern ? &*pattern : nullptr;

  const std::string dir = opt.store + ".prep";
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) throw IoError(fmt::format("{}: cannot create ({})", dir, ec.message()));

  const uint64_t per_brick =
      brick_bytes(bricks, meta, (std::isfinite(hp.alpha) ? hp.sure : hp.start) + (pp ? pp->margin : 0));
  const size_t in_flight = bricks_in_flight(opt.mem_bytes * 3 / 4, per_brick);
  BrickCache cache(*store, opt.mem_bytes / 4);
  std::vector<std::string> files(bricks.size());
  for (size_t b = 0; b < bricks.size(); ++b) files[b] = brick_file(dir, b);
  const std::vector<Vec3> hull = std::isfinite(hp.alpha) ? std::vector<Vec3>{} : hull_extremes(bricks, cache);

  // Per brick (stream/brick_pipeline.h): load reads the brick and its halo
  // (or finds the brick's result from an earlier run); compute triangulates
  // and certifies it; write stores the brick's result so a killed run
  // resumes after it.
  struct Job {
    size_t b = 0;
    bool reused = false;  ///< from an earlier run
    bool skipped = false;  ///< auto: not done, the pattern folded in some brick
    LocalInput in;
    PatternLocal pl;
    BrickMesh mesh;
    BrickStats stats;
  };
  std::atomic<size_t> reused{0}, widened{0}, starred{0};
  std::atomic<uint64_t> dropped{0};
  std::mutex time_mu;  // triangulate_local's own step times, summed
  double delaunay_cpu = 0, cells_cpu = 0;
  // auto: a brick too deformed for the pattern sends the whole store to
  // Delaunay (a per-brick choice would not stitch); the bricks after it are
  // skipped, and the ranks of an mpirun job agree on it through one sum
  std::atomic<bool> folded{false};
  auto load = [&](size_t b, Job& j) {
    j.b = b;
    if (folded) {
      j.skipped = true;
      return;
    }
    if (read_brick_mesh(files[b], params, j.mesh)) {
      ++reused;
      j.reused = true;
      return;
    }
    j.in.region = bricks[b].region;
    j.in.all = sample_extent(meta);
    if (has_periodic_axes(meta)) j.in.periodic = meta.box.periodic;
    j.in.alpha = hp.alpha;
    j.in.merge_duplicates = opt.merge_duplicates;
    j.in.duplicate_tolerance = opt.duplicate_tolerance;
    j.in.hull = &hull;
    load_input(*store, cache, b, hp.start, j.in, pp, j.pl);
  };
  auto compute = [&](Job& j) {
    if (j.reused || j.skipped) return;
    if (folded) {
      j.skipped = true;
      return;
    }
    try {
      j.mesh = triangulate_brick(*store, cache, opt, hp, j.b, j.in, j.stats, pp, j.pl);
    } catch (const PatternInverted&) {
      if (opt.tetra != "auto") throw;
      folded = true;
      j.skipped = true;
      return;
    }
    j.in = LocalInput{};  // free the points before the write
    j.pl = PatternLocal{};
    widened += j.stats.widened;
    starred += j.stats.starred;
    std::lock_guard<std::mutex> l(time_mu);
    delaunay_cpu += j.stats.delaunay_s;
    cells_cpu += j.stats.cells_s;
  };
  auto write = [&](Job& j) {
    if (j.skipped) return;
    if (!j.reused) write_brick_mesh(files[j.b], params, j.mesh);
    dropped += j.mesh.dropped;
  };
  clock.lap();
  timing_mark("prep.tetra.start");
  // over the ranks of an mpirun job by estimated points (atoms + halo)
  std::vector<double> cost(bricks.size());
  for (size_t b = 0; b < bricks.size(); ++b) cost[b] = brick_points(bricks[b], meta, hp.start);
  const Comm& comm = world();
  const BrickPipelineTimes pt =
      run_bricks_on_ranks<Job>(cost, {"prep: tetra+surface", in_flight}, load, compute, write);
  if (sum(comm, folded ? 1 : 0) > 0) {
    PrepOptions d = opt;
    d.tetra = "auto-delaunay";
    PrepReport again = run_prep(d);
    again.times.total = total_clock.seconds();
    return again;
  }
  rep.times.bricks = clock.lap();
  timing_mark("prep.tetra.bricks");
  rep.times.load_cpu = pt.load;
  rep.times.delaunay_cpu = delaunay_cpu;
  rep.times.cells_cpu = cells_cpu;
  rep.times.write_cpu = pt.write;
  MeshInfo info;
  info.alpha = hp.alpha;
  info.alpha_rule = hp.rule;
  info.halo = hp.start;
  info.dropped = sum(comm, dropped);
  PatternStorage storage;
  if (pp) {
    storage.lattice = pp->lattice;
    storage.pattern = pp->pattern;
  }
  // rank 0 merges every rank's brick files (the exchange in
  // run_bricks_on_ranks saw them all written) and removes them, before any
  // rank goes on to the next stage, which reuses STORE.prep/
  {
    // every rank packs (deflates, checksums) its share of mesh.h5's chunks
    // from the brick files; rank 0 writes them (stream/rank_merge.h). One
    // process packs them all, in batches over its threads, reading only
    // the rows of each chunk: less copying than reading each brick file
    // whole and appending it (bench/RESULTS.md, 2026-12-24)
    chunk_merge::Plan plan;
    std::exception_ptr no_plan;
    try {
      plan = mesh_merge_plan(*store, files, params);
    } catch (...) {
      no_plan = std::current_exception();
    }
    rank_exchange(comm, "", no_plan);
    merge_on_ranks(comm, plan, [&](const chunk_merge::Fetch& fetch) {
      commit_mesh(*store, files, params, info, pp ? &storage : nullptr, &fetch);
      if (!opt.keep_work) std::filesystem::remove_all(dir, ec);
    });
  }
  if (comm.rank() != 0) store->forget_stage_file("mesh");
  timing_mark("prep.tetra.merge");
  read_mesh_info(*store, rep.mesh);
  rep.reused = sum(comm, reused);
  rep.widened = sum(comm, widened);
  rep.star_points = sum(comm, starred);
  rep.times.merge = clock.lap();
  rep.times.total = total_clock.seconds();
  return rep;
}

}  // namespace mvis
