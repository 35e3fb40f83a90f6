#include "stream/brick_cache.h"

#include <algorithm>

namespace mvis {

BrickCache::BrickCache(const Store& store, uint64_t budget, bool scalars)
    : store_(store), scalars_(scalars), cache_(budget) {}

uint64_t BrickCache::bytes_of(const AtomBatch& b) {
  uint64_t s = b.position.size() * 8 + b.species.size() * 4 + b.id.size() * 8;
  for (const auto& v : b.scalars) s += v.size() * 8;
  return s;
}

std::shared_ptr<const AtomBatch> BrickCache::get(size_t brick) {
  return cache_.get(
      brick,
      [&] {
        auto data = std::make_shared<AtomBatch>();
        store_.read_brick(brick, *data, scalars_);  // the store serialises HDF5 itself
        return std::shared_ptr<const AtomBatch>(std::move(data));
      },
      bytes_of);
}

uint64_t BrickCache::bytes() const { return cache_.bytes(); }
uint64_t BrickCache::loads() const { return cache_.loads(); }
uint64_t BrickCache::peak_bytes() const { return cache_.peak_bytes(); }

std::vector<size_t> neighbour_bricks(const Store& store, size_t b, double h, HaloShape shape) {
  const auto& bricks = store.bricks();
  const BrickInfo& me = bricks.at(b);
  std::vector<size_t> out;
  for (size_t o = 0; o < bricks.size(); ++o) {
    if (o == b || bricks[o].count == 0) continue;
    const BrickInfo& x = bricks[o];
    // distance between me's region and x's atom bounds
    double d2 = 0, dmax = 0;
    for (int a = 0; a < 3; ++a) {
      const double d = std::max({me.region.lo[a] - x.atoms.hi[a], 0.0, x.atoms.lo[a] - me.region.hi[a]});
      d2 += d * d;
      dmax = std::max(dmax, d);
    }
    if (shape == HaloShape::Box ? dmax <= h : d2 <= h * h) out.push_back(o);
  }
  return out;
}

Halo halo_query(const Store& store, BrickCache& cache, size_t b, double h, HaloShape shape) {
  Halo halo;
  const BrickInfo& me = store.bricks().at(b);
  const double h2 = h * h;
  const Bounds3 grown = me.region.grown(h);
  const bool box = shape == HaloShape::Box;
  for (size_t o : neighbour_bricks(store, b, h, shape)) {
    auto atoms = cache.get(o);
    const uint64_t base = store.bricks()[o].offset;
    for (size_t i = 0; i < atoms->size(); ++i) {
      const Vec3 p = atoms->pos(i);
      const bool in = box ? grown.contains(p) : me.region.distance2(p) <= h2;
      if (in) {
        halo.atoms.position.insert(halo.atoms.position.end(), {p[0], p[1], p[2]});
        halo.atoms.species.push_back(atoms->species[i]);
        halo.atoms.id.push_back(atoms->id[i]);
        halo.row.push_back(base + i);
      }
    }
  }
  return halo;
}

}  // namespace mvis
