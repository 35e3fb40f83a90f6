/// @file simplified.h
/// @brief Where the simplify stage keeps its mesh: the tets left after
/// lossless edge collapses (prep/simplify.h), one small binary file per brick
/// in `STORE.prep/` while `mvis prep --simplify` runs (resumable), merged at
/// the end into the stage file `STORE.d/simplified.h5` (shown in the store as
/// `/mvis/simplified`), published by rename (io/stage.h). The surface is the
/// full mesh's, untouched, so only tets are stored; MeshReader serves them
/// in place of the full mesh's (io/mesh.h).
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "io/mesh.h"

namespace mvis {

class Store;

/// One brick's simplified tets: store rows ascending per tet (by row, then
/// image shift), owned by the brick like the full mesh's (lowest row in it).
struct BrickSimplified {
  std::vector<std::array<int64_t, 4>> tets;
  std::vector<TetImages> tet_images;  ///< per tet; empty unless the cell is periodic
  double volume = 0;                  ///< Å^3, the same as the brick's full tets
  uint64_t full_tets = 0;             ///< the brick's tets before
};

/// @throws IoError. Written via `path.tmp`, renamed when complete.
void write_brick_simplified(const std::string& path, const std::string& params, const BrickSimplified& s);
/// False when missing, incomplete or made with other params.
bool read_brick_simplified(const std::string& path, const std::string& params, BrickSimplified& s);

struct SimplifiedInfo {
  uint64_t tets = 0, full_tets = 0;
  double volume = 0;          ///< Å^3
  std::string channel;        ///< the colouring it is lossless for ("defects", "species", a channel)
  std::string mesh_params;    ///< the full mesh it was made from (MeshInfo::params)
  std::string values;         ///< the values it was made with (the defects' or structure's settings)
  std::string params;         ///< the stage's settings
  /// --simplify-flat LO:HI: the atoms whose values (for the defect formula:
  /// each of positional_norm, extra_norm and vacancy_norm) lie in [LO, HI]
  /// counted as one value by the lossless rule, so the mesh is lossless
  /// only for a transfer function constant (or clear) over [LO, HI]
  /// (render/mesh_choice.h checks it). Absent: bitwise-equal values only.
  std::optional<std::pair<double, double>> flat;
};
/// "[LO, HI]", each the shortest text that reads back as the stored double.
std::string flat_text(const std::pair<double, double>& flat);

/// Merges the per-brick files (brick order) into simplified.h5 and marks
/// stage `simplify` done; fills info's totals. @throws IoError.
void commit_simplified(const Store& store, const std::vector<std::string>& files, SimplifiedInfo& info);
/// The attributes only; false when the store has no simplified mesh.
bool read_simplified_info(const Store& store, SimplifiedInfo& info);

}  // namespace mvis

namespace mvis {

/// The channel name `name` stands for ("auto": "defects" when the store has
/// defect values, else "species"), checked to exist in the store.
/// @throws InputError naming the channel and the prep to run.
std::string simplify_channel(const Store& store, const std::string& name);
/// What the values of `channel` were made with (the defects' or the
/// structure stage's settings; empty for atom data): a simplified mesh made
/// for other values is stale.
std::string channel_values_signature(const Store& store, const std::string& channel);
/// Whether the store's simplified mesh can stand in for the full one when
/// colouring by `channel` ("" for renders that read only the geometry, as
/// XRAY): it exists, was made from the current mesh, and is lossless for this
/// channel with its current values. `why` says why not.
bool simplified_serves(const Store& store, const std::string& channel, std::string* why = nullptr);

}  // namespace mvis
