/// @file structure.h
/// @brief Stage `structure` of `mvis prep --structure LIST`: per-atom
/// structure identification that needs no crystal spec. Conventional common
/// neighbour analysis (`cna:CUTOFF`, as LAMMPS `compute cna/atom`),
/// adaptive CNA (`acna`, Stukowski 2012, as OVITO) and the centrosymmetry
/// parameter (`csp[:N]`, as LAMMPS `compute centro/atom`). One neighbour
/// pass per brick serves every measure asked for; each brick sees its halo
/// and the periodic images of the cell, so an atom at a brick or periodic
/// face is classified like an interior one.
/// @note The per-atom functions take the neighbours of one atom sorted by
/// distance (then id, then position), the order the stage gives them, so a
/// value never depends on the brick layout or the thread count.
#pragma once

#include <array>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "io/box.h"
#include "io/structure.h"

namespace mvis {

struct SharedBricks;  // stream/brick_cache.h

/// What `--structure LIST` asks for.
struct StructureMeasures {
  double cna_cutoff = 0;  ///< > 0: the `cna` channel with this cutoff
  bool acna = false;      ///< the `acna` channel
  int csp = 0;            ///< > 0: the `csp` channel over this many neighbours
  /// The list as the stage records it ("cna:3,acna,csp:12").
  std::string canonical() const;
  bool empty() const { return cna_cutoff <= 0 && !acna && csp <= 0; }
};
/// Parses "cna:3.0,acna,csp" (csp alone is csp:12). Each measure at most
/// once. @throws UsageError, one line naming the bad item.
StructureMeasures parse_structure_list(const std::string& list);

/// One atom's neighbours, nearest first: positions (periodic images at
/// their shifted positions) and squared distances from the atom at x.
struct SortedNeighbours {
  Vec3 x;
  const Vec3* pos;
  const double* d2;
  size_t size;
};

/// LAMMPS `cna/atom`: the neighbours within `cutoff` (d2 < cutoff^2) give
/// fcc, hcp, bcc, icosahedral or other (StructureType codes 1-5).
/// `nb` must hold every atom within the cutoff.
uint8_t cna_atom(const SortedNeighbours& nb, double cutoff);
/// For acna's diamond test: the nearest neighbours (at most 4, nearest
/// first, ties by id then position) of the atom's neighbour j (0-3, in nb's
/// order), as positions. Returns how many it gives (fewer than 4 only when
/// the sample has no more), or -1 when the atoms at hand cannot tell (a
/// halo too small: the atom is then done again with a wider one).
using NearestOfNeighbour = std::function<int(size_t j, std::array<Vec3, 4>& out)>;
/// Adaptive CNA: codes 1-4, 6 (cubic diamond), 7 (hexagonal diamond) or 5
/// (other). `nb` must hold the 14 nearest (fewer only when the sample has
/// fewer). An atom that is none of fcc, hcp, icosahedral and bcc is tested
/// for diamond (Maras et al., Comput. Phys. Commun. 205, 13, 2016, as
/// OVITO's "identify diamond structure"): its 4 nearest neighbours and the
/// 3 nearest of each of them other than the atom give 12 second neighbours,
/// whose CNA with the local cutoff (1 + sqrt 2)/2 times their mean distance
/// is 12 x 421 (cubic) or 6 x 421 + 6 x 422 (hexagonal). nullopt when
/// `nearest_of` returned -1.
std::optional<uint8_t> acna_atom(const SortedNeighbours& nb, const NearestOfNeighbour& nearest_of);
/// LAMMPS `centro/atom` over the n nearest: the sum of the n/2 smallest
/// |r_j + r_k|^2 over pairs of them (summed smallest first); 0 when the
/// atom has fewer than n neighbours.
double csp_atom(const SortedNeighbours& nb, int n);

struct StructureOptions {
  std::string store;
  StructureMeasures measures;
  uint64_t mem_bytes = 2ull << 30;
  bool keep_work = false;
  /// The brick cache to read through (shared with the defects stage of the
  /// same run); null: a cache of its own, mem_bytes / 2.
  std::shared_ptr<SharedBricks> bricks;
};

struct StructureReport {
  size_t bricks = 0, reused = 0;
  bool already_done = false;
  StructureInfo info;
  /// Wall seconds: the bricks, the merge into the stage file, the stage.
  double bricks_s = 0, merge_s = 0, total_s = 0;
};

/// @throws UsageError (nothing asked for), IoError.
StructureReport run_structure(const StructureOptions& opt);

}  // namespace mvis
