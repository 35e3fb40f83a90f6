#include "stream/brick_cache.h"

#include "stream/huge_pages.h"

#include <algorithm>
#include <cmath>
#include <tuple>
#include <utility>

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
        // room for the atoms, advised for huge pages before the read fills
        // them (stream/huge_pages.h)
        const size_t n = store_.bricks().at(brick).count;
        reserve_fresh(data->position, 3 * n, false);
        reserve_fresh(data->species, n, false);
        reserve_fresh(data->id, n, false);
        store_.read_brick(brick, *data, scalars_);
        return std::shared_ptr<const AtomBatch>(std::move(data));
      },
      bytes_of);
}

void BrickCache::prefetch(const std::vector<size_t>& bricks, size_t start) {
  const auto& info = store_.bricks();
  uint64_t bytes = 0;
  for (size_t o : bricks) bytes += info.at(o).count * (3 * 8 + 4 + 8);
  if (bytes > budget() / 2) return;
  // the unclaimed first, each list from `start` on (callers on different
  // bricks start at different places)
  const size_t n = info.size();
  std::vector<std::tuple<bool, size_t, size_t>> order;  // claimed, place after start, brick
  for (size_t o : bricks) order.emplace_back(present_or_loading(o), (o + n - start % n) % n, o);
  std::sort(order.begin(), order.end());
  for (const auto& [claimed, place, o] : order) get(o);
}

uint64_t BrickCache::bytes() const { return cache_.bytes(); }
uint64_t BrickCache::loads() const { return cache_.loads(); }
uint64_t BrickCache::peak_bytes() const { return cache_.peak_bytes(); }

namespace {
/// Whether atoms with these bounds may lie within h of the region, measured
/// as `shape` says.
bool atoms_near(const Bounds3& region, const Bounds3& atoms, double h, HaloShape shape) {
  double d2 = 0, dmax = 0;
  for (size_t a = 0; a < 3; ++a) {
    const double d = std::max({region.lo[a] - atoms.hi[a], 0.0, atoms.lo[a] - region.hi[a]});
    d2 += d * d;
    dmax = std::max(dmax, d);
  }
  return shape == HaloShape::Box ? dmax <= h : d2 <= h * h;
}
}  // namespace

std::vector<size_t> neighbour_bricks(const Store& store, size_t b, double h, HaloShape shape) {
  const auto& bricks = store.bricks();
  const BrickInfo& me = bricks.at(b);
  std::vector<size_t> out;
  for (size_t o = 0; o < bricks.size(); ++o) {
    if (o == b || bricks[o].count == 0) continue;
    if (atoms_near(me.region, bricks[o].atoms, h, shape)) out.push_back(o);
  }
  return out;
}

bool has_periodic_axes(const StoreMeta& meta) {
  return meta.box.defined && (meta.box.periodic[0] || meta.box.periodic[1] || meta.box.periodic[2]);
}

namespace {
/// The range of fractional coordinates over the corners of a box.
std::pair<Vec3, Vec3> fractional_range(const Box& box, const Bounds3& b) {
  Vec3 lo{Bounds3::kInf, Bounds3::kInf, Bounds3::kInf}, hi{-Bounds3::kInf, -Bounds3::kInf, -Bounds3::kInf};
  for (int c = 0; c < 8; ++c) {
    const Vec3 p{c & 1 ? b.hi[0] : b.lo[0], c & 2 ? b.hi[1] : b.lo[1], c & 4 ? b.hi[2] : b.lo[2]};
    const Vec3 f = box.to_fractional(p);
    for (size_t a = 0; a < 3; ++a) {
      lo[a] = std::min(lo[a], f[a]);
      hi[a] = std::max(hi[a], f[a]);
    }
  }
  return {lo, hi};
}
}  // namespace

std::vector<ImageShift> image_shifts_near(const Box& box, const Bounds3& atoms, const Bounds3& region, double h) {
  // An image shifted by n has fractional coordinates f + n, and the box of
  // the grown region spans [glo, ghi] in fractional coordinates (the
  // corners bound it: the map is affine). Overlap needs
  // flo + n <= ghi and fhi + n >= glo along every axis.
  std::array<int64_t, 3> n0{0, 0, 0}, n1{0, 0, 0};
  if (!atoms.empty() && box.defined) {
    const auto [flo, fhi] = fractional_range(box, atoms);
    const auto [glo, ghi] = fractional_range(box, region.grown(h));
    for (size_t a = 0; a < 3; ++a) {
      if (!box.periodic[a]) continue;
      n0[a] = static_cast<int64_t>(std::ceil(glo[a] - fhi[a] - 1e-9));
      n1[a] = static_cast<int64_t>(std::floor(ghi[a] - flo[a] + 1e-9));
    }
  }
  std::vector<ImageShift> out;
  for (int64_t i = n0[0]; i <= n1[0]; ++i)
    for (int64_t j = n0[1]; j <= n1[1]; ++j)
      for (int64_t k = n0[2]; k <= n1[2]; ++k)
        out.push_back({static_cast<int32_t>(i), static_cast<int32_t>(j), static_cast<int32_t>(k)});
  return out;
}

Halo halo_query(const Store& store, BrickCache& cache, size_t b, double h, HaloShape shape, HaloImages images) {
  Halo halo;
  const BrickInfo& me = store.bricks().at(b);
  const double h2 = h * h;
  const Bounds3 grown = me.region.grown(h);
  const bool box = shape == HaloShape::Box;
  auto near = [&](const Vec3& p) { return box ? grown.contains(p) : me.region.distance2(p) <= h2; };
  auto add = [&](const AtomBatch& atoms, size_t i, const Vec3& p, uint64_t row, const ImageShift& n) {
    halo.atoms.position.insert(halo.atoms.position.end(), {p[0], p[1], p[2]});
    halo.atoms.species.push_back(atoms.species[i]);
    halo.atoms.id.push_back(atoms.id[i]);
    halo.row.push_back(row);
    halo.image.push_back(n);
  };
  // The atoms of a brick lie along a Morton curve, so each run of kBlock
  // of them is a compact region: a scan tests the runs' bounds first and
  // skips those that cannot come within h (the same atoms in the same
  // order as testing every atom: the bound is grown by a rounding margin,
  // and an atom's distance is never below its run's)
  constexpr size_t kBlock = 128;
  thread_local std::vector<Bounds3> blocks;
  auto blocks_of = [&](const AtomBatch& atoms, std::vector<Bounds3>& out) {
    out.assign((atoms.size() + kBlock - 1) / kBlock, Bounds3{});
    for (size_t i = 0; i < atoms.size(); ++i) out[i / kBlock].extend(atoms.pos(i));
  };
  double scale = h;
  for (size_t a = 0; a < 3; ++a) scale = std::max({scale, std::abs(me.region.lo[a]), std::abs(me.region.hi[a])});
  const double margin = 1e-9 * scale;
  auto scan = [&](const AtomBatch& atoms, const Vec3& t, auto&& take) {
    for (size_t k = 0; k < blocks.size(); ++k) {
      const Bounds3& q = blocks[k];
      const Vec3 e{margin, margin, margin};
      if (!atoms_near(me.region, Bounds3(q.lo + t - e, q.hi + t + e), h, shape)) continue;
      const size_t i1 = std::min(atoms.size(), (k + 1) * kBlock);
      for (size_t i = k * kBlock; i < i1; ++i) {
        const Vec3 p = atoms.pos(i) + t;
        if (near(p)) take(i, p);
      }
    }
  };
  if (images == HaloImages::None || !has_periodic_axes(store.meta())) {
    const std::vector<size_t> near_bricks = neighbour_bricks(store, b, h, shape);
    cache.prefetch(near_bricks, b + 1);
    for (size_t o : near_bricks) {
      auto atoms = cache.get(o);
      const uint64_t base = store.bricks()[o].offset;
      blocks_of(*atoms, blocks);
      scan(*atoms, Vec3{0, 0, 0}, [&](size_t i, const Vec3& p) { add(*atoms, i, p, base + i, {0, 0, 0}); });
    }
    return halo;
  }
  // Periodic: every brick (b itself too) under every image shift that can
  // bring its atoms close; n = 0 of brick b is the brick itself.
  const Box& cell = store.meta().box;
  const auto& bricks = store.bricks();
  size_t blocks_for = bricks.size();  // the brick `blocks` holds the runs of
  // f(n, t) for every image shift n (offset t) under which brick o's
  // atoms come within reach (brick b itself unshifted excluded)
  auto near_shifts = [&](size_t o, const auto& f) {
    const BrickInfo& x = bricks[o];
    if (x.count == 0) return;
    for (const ImageShift& n : image_shifts_near(cell, x.atoms, me.region, h)) {
      if (o == b && n == ImageShift{0, 0, 0}) continue;
      const Vec3 t = image_offset(cell, n);
      if (atoms_near(me.region, Bounds3(x.atoms.lo + t, x.atoms.hi + t), h, shape)) f(n, t);
    }
  };
  {
    std::vector<size_t> wanted;
    for (size_t o = 0; o < bricks.size(); ++o) {
      bool reached = false;
      near_shifts(o, [&](const ImageShift&, const Vec3&) { reached = true; });
      if (reached) wanted.push_back(o);
    }
    cache.prefetch(wanted, b + 1);
  }
  for (size_t o = 0; o < bricks.size(); ++o)
    near_shifts(o, [&](const ImageShift& n, const Vec3& t) {
      auto atoms = cache.get(o);
      if (blocks_for != o) {
        blocks_of(*atoms, blocks);
        blocks_for = o;
      }
      scan(*atoms, t, [&](size_t i, const Vec3& p) { add(*atoms, i, p, bricks[o].offset + i, n); });
    });
  return halo;
}

}  // namespace mvis
