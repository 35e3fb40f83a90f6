/// @file reduce.h
/// @brief The paper's input reduction (§6): keep the atoms on the sample's
/// boundary, every atom with an atom of another species within a distance,
/// and a uniform sample of the rest. Periodic cells have no boundary along
/// their periodic axes, and neighbours are found across periodic faces. Runs store to store, brick by brick
/// with a halo, so it works out of core; the brick layout is kept.
#pragma once

#include <cstdint>
#include <string>

#include "io/store.h"

namespace mvis {

struct ReduceOptions {
  double distance = 0;      ///< DIST: neighbour distance and boundary layer width
  double fraction = 0.05;   ///< share of the remaining atoms kept as a uniform sample
  uint64_t seed = 1;        ///< the sample is a hash of (seed, atom id): thread-independent
  uint64_t mem_bytes = 1ull << 30;
};

struct ReduceReport {
  uint64_t atoms_in = 0, kept = 0;
  uint64_t boundary = 0, mixed = 0, sampled = 0;  ///< why atoms were kept (first reason)
};

/// Writes the kept atoms of `in` to a new store at `out_path`.
ReduceReport reduce_store(const Store& in, const std::string& out_path, bool force, const ReduceOptions& opt);

/// True when the atom with this id belongs to the uniform sample.
bool in_uniform_sample(int64_t id, uint64_t seed, double fraction);

}  // namespace mvis
