/// @file brick_cache.h
/// @brief Bricks of a store held in memory under a byte budget (LRU), and
/// halo queries: the atoms of neighbouring bricks within a distance.
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <vector>

#include "io/store.h"
#include "stream/lru_cache.h"

namespace mvis {

class BrickCache {
 public:
  /// @param budget bytes of atom data to keep; a brick larger than the
  /// budget is still loaded for its caller, just not kept.
  BrickCache(const Store& store, uint64_t budget, bool scalars = false);
  /// The brick's atoms, loaded on a miss. Thread-safe. The pointer keeps the
  /// data alive after eviction.
  std::shared_ptr<const AtomBatch> get(size_t brick);
  /// Loads the bricks not yet in the cache, those no other thread is
  /// loading first, when they fit half the budget with the rest (else
  /// nothing: the caller's gets load them in turn). Two threads starting
  /// on neighbouring bricks thus read different halo bricks side by side
  /// rather than one waiting on the other's. What it returns is unchanged.
  void prefetch(const std::vector<size_t>& bricks, size_t start);
  /// True when the brick is cached or being loaded.
  bool present_or_loading(size_t brick) const { return cache_.present_or_loading(brick); }
  uint64_t bytes() const;
  uint64_t budget() const { return cache_.budget(); }
  uint64_t loads() const;
  uint64_t peak_bytes() const;
  static uint64_t bytes_of(const AtomBatch& b);

 private:
  const Store& store_;
  bool scalars_;
  LruCache<size_t, AtomBatch> cache_;
};

/// The bricks of one store kept for several stages of one run (prep's
/// structure stage, then its defects stage): each brick is read from the
/// file and decoded once. The stages' values do not change (the atoms are
/// the same); the cache keeps the one budget both stages would each take.
struct SharedBricks {
  SharedBricks(const std::string& path, uint64_t budget) : store(Store::open(path)), cache(*store, budget) {}
  std::unique_ptr<Store> store;
  BrickCache cache;
};


struct Halo {
  AtomBatch atoms;                ///< halo atoms at their (image) positions, brick by brick in store order
  std::vector<uint64_t> row;      ///< store row of each halo atom
  std::vector<ImageShift> image;  ///< the image each halo atom is (all zero without periodic images)
};

/// How a halo of width h is measured from the brick's region.
enum class HaloShape {
  Ball,  ///< Euclidean distance <= h (neighbour searches)
  Box,   ///< inside the region grown by h along every axis (Delaunay certificates)
};

/// Whether a halo crosses the periodic faces of the cell.
enum class HaloImages {
  None,      ///< stored positions only: periodic faces are treated as free surfaces
  Periodic,  ///< plus the periodic images of every atom (the brick's own included) on the box's periodic axes
};

/// Every atom outside brick `b` within h of b's region (measured as
/// `shape` says), read through the cache, in store order (deterministic).
/// With HaloImages::Periodic also every periodic image of any atom within h
/// of the region: ordered by brick, then image shift (lexicographic), then
/// row. A cell thinner than h along an axis gives several images.
Halo halo_query(const Store& store, BrickCache& cache, size_t b, double h, HaloShape shape = HaloShape::Ball,
                HaloImages images = HaloImages::None);
/// Bricks (other than b) whose atoms may lie within h of b's region.
std::vector<size_t> neighbour_bricks(const Store& store, size_t b, double h, HaloShape shape = HaloShape::Ball);

/// True when the store's cell is periodic along some axis (a cell from the
/// input, not the atoms' bounds).
bool has_periodic_axes(const StoreMeta& meta);

/// The image shifts (n = 0 included, n_a = 0 on non-periodic axes) that can
/// bring an atom of the closed box `atoms` within h of `region`, in
/// lexicographic order. Conservative: a shift may bring no atom close.
std::vector<ImageShift> image_shifts_near(const Box& box, const Bounds3& atoms, const Bounds3& region, double h);

}  // namespace mvis
