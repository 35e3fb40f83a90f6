#include "stream/reduce.h"

#include <fmt/format.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_pipeline.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <exception>
#include <memory>
#include <mutex>

#include "io/error.h"
#include "stream/brick_pipeline.h"
#include "io/progress.h"
#include "stream/brick_cache.h"
#include "stream/cell_grid.h"

namespace mvis {

bool in_uniform_sample(int64_t id, uint64_t seed, double fraction) {
  uint64_t x = static_cast<uint64_t>(id) ^ (seed * 0x9E3779B97F4A7C15ULL);
  x += 0x9E3779B97F4A7C15ULL;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ULL;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBULL;
  x ^= x >> 31;
  return static_cast<double>(x >> 11) * 0x1.0p-53 < fraction;
}

namespace {

/// The Cartesian axes along which the sample has faces: all three without
/// a periodic cell; else an axis is free when a non-periodic cell vector
/// has a component along it (conservative for a tilted slab: its faces are
/// not axis planes, so the bounding box's faces along that axis are kept).
std::array<bool, 3> free_axes(const StoreMeta& m) {
  std::array<bool, 3> free{true, true, true};
  if (!has_periodic_axes(m)) return free;
  for (size_t k = 0; k < 3; ++k) {
    free[k] = false;
    for (size_t e = 0; e < 3; ++e) free[k] = free[k] || (!m.box.periodic[e] && m.box.edges[e][k] != 0);
  }
  return free;
}

struct Kept {
  size_t brick = 0;
  AtomBatch atoms;
  uint64_t boundary = 0, mixed = 0, sampled = 0;
};

/// Flags of one brick: own atoms first, halo atoms after them.
Kept reduce_brick(const Store& st, BrickCache& cache, size_t b, const ReduceOptions& opt) {
  const StoreMeta& m = st.meta();
  const double d = opt.distance, d2 = d * d;
  auto own = cache.get(b);
  Halo halo = halo_query(st, cache, b, d, HaloShape::Ball, HaloImages::Periodic);
  const std::array<bool, 3> free = free_axes(m);
  const size_t n_own = own->size(), n_all = n_own + halo.atoms.size();
  auto spec = [&](size_t i) { return i < n_own ? own->species[i] : halo.atoms.species[i - n_own]; };
  // Cell list with cells of edge d over the brick and its halo.
  std::vector<Vec3> points(n_all);
  for (size_t i = 0; i < n_all; ++i) points[i] = i < n_own ? own->pos(i) : halo.atoms.pos(i - n_own);
  const CellGrid grid(points, d);
  Kept out;
  out.brick = b;
  out.atoms.scalar_names = own->scalar_names;
  out.atoms.scalars.assign(own->scalars.size(), {});
  for (size_t i = 0; i < n_own; ++i) {
    const Vec3 p = points[i];
    bool keep = false;
    // 1. the boundary: within d of the faces of the sample's bounding box
    for (size_t a = 0; a < 3 && !keep; ++a)
      keep = free[a] && (p[a] - m.bounds.lo[a] <= d || m.bounds.hi[a] - p[a] <= d);
    if (keep) {
      ++out.boundary;
    } else {
      // 2. another species within d
      const int32_t s = spec(i);
      grid.for_each_near(p, [&](size_t k) {
        const uint32_t j = grid.original(k);
        if (spec(j) == s) return true;
        const Vec3 r = grid.position(k) - p;
        keep = dot(r, r) <= d2;
        return !keep;
      });
      if (keep) ++out.mixed;
    }
    // 3. a uniform sample of the rest
    if (!keep && in_uniform_sample(own->id[i], opt.seed, opt.fraction)) {
      keep = true;
      ++out.sampled;
    }
    if (!keep) continue;
    out.atoms.position.insert(out.atoms.position.end(), {p[0], p[1], p[2]});
    out.atoms.id.push_back(own->id[i]);
    out.atoms.species.push_back(own->species[i]);
    for (size_t k = 0; k < own->scalars.size(); ++k) out.atoms.scalars[k].push_back(own->scalars[k][i]);
  }
  return out;
}

}  // namespace

ReduceReport reduce_store(const Store& in, const std::string& out_path, bool force, const ReduceOptions& opt) {
  if (!(opt.distance > 0) || !std::isfinite(opt.distance))
    throw UsageError(fmt::format("--reduce: the distance must be a positive number, got {}", opt.distance));
  if (!(opt.fraction >= 0 && opt.fraction <= 1))
    throw UsageError(fmt::format("--reduce: the sample fraction must lie in [0, 1], got {}", opt.fraction));
  const auto& bricks = in.bricks();
  const size_t nb = bricks.size();
  BrickCache cache(in, opt.mem_bytes / 2, true);
  // Keep results until written, in brick order.
  std::vector<BrickInfo> out_bricks(nb);
  ReduceReport rep;
  rep.atoms_in = in.meta().atoms;
  // The output needs its atom count up front: flags first (a pass that
  // keeps only counts), then the kept atoms again when writing. Bricks are
  // recomputed rather than held, so memory stays bounded.
  std::vector<uint64_t> kept(nb, 0);
  struct Job {
    size_t b = 0;
    Kept k;
  };
  auto select = [&](size_t b, Job& j) { j.b = b; };
  auto compute = [&](Job& j) { j.k = reduce_brick(in, cache, j.b, opt); };
  run_bricks<Job>(nb, {"reduce: selecting", 0}, select, compute,
                  [&](Job& j) { kept[j.b] = j.k.atoms.size(); });
  uint64_t total = 0;
  for (size_t b = 0; b < nb; ++b) {
    out_bricks[b] = bricks[b];
    out_bricks[b].offset = total;
    out_bricks[b].count = kept[b];
    total += kept[b];
  }
  if (total == 0) throw InputError("--reduce keeps no atom (distance or fraction too small)");
  StoreMeta meta = in.meta();
  meta.atoms = total;
  meta.species_count.clear();
  meta.params_json = fmt::format("{{\"reduced_from\": {}, \"reduce_distance\": {}, \"reduce_fraction\": {}}}",
                                 in.meta().params_json, opt.distance, opt.fraction);
  StoreWriter w(out_path, force, meta, nb);
  run_bricks<Job>(nb, {"reduce: writing", 0}, select, compute, [&](Job& j) {
    const Kept& k = j.k;
    MVIS_CHECK(k.atoms.size() == kept[k.brick]);
    BrickInfo& ob = out_bricks[k.brick];
    ob.atoms.lo = {INFINITY, INFINITY, INFINITY};
    ob.atoms.hi = {-INFINITY, -INFINITY, -INFINITY};
    for (size_t i = 0; i < k.atoms.size(); ++i)
      for (int a = 0; a < 3; ++a) {
        ob.atoms.lo[a] = std::min(ob.atoms.lo[a], k.atoms.position[3 * i + a]);
        ob.atoms.hi[a] = std::max(ob.atoms.hi[a], k.atoms.position[3 * i + a]);
      }
    w.append_atoms(k.atoms, 0, k.atoms.size());
    rep.boundary += k.boundary;
    rep.mixed += k.mixed;
    rep.sampled += k.sampled;
  });
  w.set_bricks(out_bricks);
  w.commit();
  rep.kept = total;
  return rep;
}

}  // namespace mvis
