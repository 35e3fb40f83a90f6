/// @file import.h
/// @brief Out-of-core import of an atom file into a brick store.
///
/// Pass 1 parses the input once (in parallel, in order) into a binary spill
/// file next to the output and finds the bounds. Then cheap passes over the
/// spill build the occupancy histogram, count atoms per brick and check
/// atom ids, and write the bricks in rounds that fit the memory budget, each
/// brick sorted along a Morton curve. Peak memory follows --mem, not the
/// input size.
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "io/crystal.h"
#include "io/reader.h"

namespace mvis {

struct ReadParts;

struct ImportOptions {
  std::string input;
  std::string output;
  ReadOptions read;
  uint64_t brick_atoms = 1u << 18;
  uint64_t mem_bytes = 2ull << 30;
  bool force = false;
  std::string tmp_dir;  ///< where the spill goes; "" = beside the output
  /// Species left out (the paper's --mask, e.g. As in InGaAs).
  std::vector<std::string> mask;
  /// A per-species value stored as the scalar `species_value` (the
  /// paper's --scalar, e.g. Ga=0,In=1); unlisted species get 0.
  std::vector<std::pair<std::string, double>> species_values;
  /// Crystal spec stored with the atoms (--crystal, with orientation and
  /// origin already applied), and whether the orientation is to be fitted.
  std::optional<CrystalSpec> crystal;
  bool crystal_orientation_auto = false;
  /// mpirun import (tools/cmd_import.cpp): the input's atom lines come in
  /// byte-range shares, this process parsing the first (io/column_text.h).
  std::shared_ptr<const ReadParts> parts;
  /// mpirun import (--sort-on-ranks): every rank sorts its own bricks, the
  /// records exchanged by brick, when the shares fit --mem; else rank 0
  /// sorts them all from the share files (faster on one node: see README)
  bool sort_on_ranks = false;
};

struct ImportReport {
  uint64_t atoms = 0;
  uint64_t masked = 0;   ///< atoms left out by --mask
  uint64_t wrapped = 0;  ///< atoms outside a periodic cell, wrapped into it
  size_t bricks = 0;
  uint64_t min_brick = 0, max_brick = 0;
  int rounds = 0;
  double seconds = 0;
  uint64_t input_bytes = 0;
  int shares = 1;  ///< mpirun: byte-range shares the input was parsed in (tools/cmd_import.cpp)
  int sorted_on = 1;  ///< mpirun: ranks the bricks were sorted on (import_atoms_over_ranks)
};

/// @throws InputError / IoError / UsageError; on any error no output file
/// exists (or the previous one is untouched) and temporary files are removed.
ImportReport import_atoms(const ImportOptions& opt);

class Comm;

/// The byte-range share of the input one rank of an `mpirun mvis import`
/// parses: share `rank` of the ranks, `lines` atom lines from atom
/// `first_atom` of the frame (io/column_text.h).
struct RankShare {
  uint64_t first_atom = 0, lines = 0;
};

/// `mpirun -np N mvis import` of a text file split in byte-range shares,
/// one per rank, with the import's sort spread over the ranks as well:
/// every rank parses its share into records in memory; the ranks meet to
/// add up the bounds, the species (merged by rank 0 in share order) and
/// the occupancy histogram, so every rank builds the same brick layout;
/// ids are checked for duplicates at the rank owning their range; bricks
/// are dealt in contiguous runs of about equal atom counts
/// (rank_bricks), and one all-to-all exchange gives each rank its bricks'
/// records, in file order. Each rank sorts its bricks (as import_atoms
/// does), and rank 0 writes them all in brick order: its own, then each
/// other rank's, as they come. The store is the same bytes as
/// import_atoms'. Collective.
/// @return the report (rank 0's; empty on the others), or nullopt on
/// every rank when any rank failed: nothing is written then, and the caller
/// imports alone to report the single process's error.
std::optional<ImportReport> import_atoms_over_ranks(const ImportOptions& opt, const Comm& c, const RankShare& share);
/// Whether a rank of import_atoms_over_ranks holds a share of `max_lines`
/// atom lines with `nscalars` scalar columns within --mem (records, their
/// copy binned for the exchange, the records received); else rank 0 sorts
/// alone, out of core.
bool import_fits_over_ranks(const ImportOptions& opt, size_t nscalars, uint64_t max_lines);

/// 63-bit Morton key of p inside [lo, hi) (21 bits per axis).
uint64_t morton_key(const Vec3& p, const Vec3& lo, const Vec3& hi);

/// An atom of a brick on its way to the store: its Morton key, its id
/// (the tie-break: ids are unique, so the order is total) and its row in
/// the round buffer.
struct MortonEntry {
  uint64_t key;
  int64_t id;
  uint32_t row;
};

/// Sorts a[0, n) by (key, id), the order std::sort with that comparator
/// gives: one counting pass on the top key bits (about 8 atoms a bucket),
/// then an insertion sort of each bucket. `tmp` is scratch, grown as needed.
void sort_morton(MortonEntry* a, size_t n, std::vector<MortonEntry>& tmp);

}  // namespace mvis
