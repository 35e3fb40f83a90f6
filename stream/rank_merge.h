/// @file rank_merge.h
/// @brief A stage merge spread over the ranks of an mpirun job
/// (io/chunk_merge.h): every rank packs (filters) its share of the stage
/// file's chunks from the brick files on the shared file system and sends
/// them to rank 0, which writes them raw in the single process's order.
#pragma once

#include <functional>

#include "io/chunk_merge.h"
#include "stream/comm.h"

namespace mvis {

/// Collective: every rank calls it with the same plan. Rank 0 runs
/// commit(fetch), whose fetch(c, k) gives chunk k of column c packed (by
/// this rank or received from its owner, Plan::owner); the other ranks pack
/// their chunks in the plan's order, in batches of about `batch_bytes` raw
/// bytes (in parallel over the rank's threads), and send them. A failure on
/// any rank (a brick file cut short, a write of rank 0) is thrown on every
/// rank, as on_root does, once rank 0 has taken every message sent to it.
void merge_on_ranks(const Comm& c, const chunk_merge::Plan& plan,
                    const std::function<void(const chunk_merge::Fetch&)>& commit, size_t batch_bytes = 8u << 20);

}  // namespace mvis
