/// @file brick_cache.h
/// @brief Bricks of a store held in memory under a byte budget (LRU), and
/// halo queries: the atoms of neighbouring bricks within a distance.
#pragma once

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


struct Halo {
  AtomBatch atoms;            ///< halo atoms, brick by brick in store order
  std::vector<uint64_t> row;  ///< store row of each halo atom
};

/// How a halo of width h is measured from the brick's region.
enum class HaloShape {
  Ball,  ///< Euclidean distance <= h (neighbour searches)
  Box,   ///< inside the region grown by h along every axis (Delaunay certificates)
};

/// Every atom outside brick `b` within h of b's region (measured as
/// `shape` says), read through the cache, in store order (deterministic).
Halo halo_query(const Store& store, BrickCache& cache, size_t b, double h, HaloShape shape = HaloShape::Ball);
/// Bricks (other than b) whose atoms may lie within h of b's region.
std::vector<size_t> neighbour_bricks(const Store& store, size_t b, double h, HaloShape shape = HaloShape::Ball);

}  // namespace mvis
