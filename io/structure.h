/// @file structure.h
/// @brief Where the structure stage keeps its per-atom channels (`cna`,
/// `acna`, `csp`): one small binary file per brick in `STORE.prep/` while
/// `mvis prep --structure` runs (resumable, like the defects), merged at the
/// end into the stage file `STORE.d/structure.h5` (shown in the store as
/// `/mvis/structure`), published by rename (io/stage.h). The channels read
/// like store scalars: by name, a range of rows at a time.
#pragma once

#include <array>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

namespace mvis {

class Store;

/// Structure types of the `cna` and `acna` channels. 1-5 are LAMMPS
/// `compute cna/atom`'s numbering; both channels use the same codes, so one
/// colour table and one legend serve both.
enum class StructureType : uint8_t {
  Fcc = 1,
  Hcp = 2,
  Bcc = 3,
  Icosahedral = 4,
  Other = 5,
  CubicDiamond = 6,    ///< acna only
  HexagonalDiamond = 7 ///< acna only
};
/// Codes 0..kStructureTypes-1 (0 is unused).
inline constexpr int kStructureTypes = 8;
/// "fcc", "hcp", "bcc", "icosahedral", "other", "cubic diamond", "hexagonal
/// diamond"; "?" for any other code.
const char* structure_type_name(int code);
/// OVITO's colours of the types (RGB 0-1), the convention users know.
std::array<float, 3> structure_type_color(int code);

/// The channels of a brick's atoms, in store row order; a channel not asked
/// for is empty.
struct BrickStructure {
  std::vector<uint8_t> cna, acna;
  std::vector<float> csp;
};

/// @throws IoError. Written via `path.tmp`, renamed when complete.
void write_brick_structure(const std::string& path, const std::string& params, const BrickStructure& s);
/// False when missing, incomplete or made with other params.
bool read_brick_structure(const std::string& path, const std::string& params, BrickStructure& s);

struct StructureInfo {
  double cna_cutoff = 0;    ///< 0: no `cna` channel
  bool acna = false;        ///< an `acna` channel
  int csp_neighbours = 0;   ///< 0: no `csp` channel
  std::string params;       ///< the measures as asked ("cna:3.0,csp:12")
  /// atoms of each type code (index = code), per categorical channel
  std::array<uint64_t, kStructureTypes> cna_counts{}, acna_counts{};
  /// the channels present, in dataset order: cna, acna, csp
  std::vector<std::string> channels() const;
};

/// Merges the per-brick files (brick order) into structure.h5 and marks the
/// stage done; fills info's counts. @throws IoError.
void commit_structure(const Store& store, const std::vector<std::string>& files, const std::string& params,
                      StructureInfo& info);
/// The attributes only; false when the store has no structure channels.
bool read_structure_info(const Store& store, StructureInfo& info);

/// True for the channels whose values are type codes (cna, acna).
bool is_structure_category(const std::string& channel);
/// True when `name` is a channel the structure stage can make (cna, acna,
/// csp), present or not.
bool is_structure_channel(const std::string& name);
/// Rows [offset, offset + count) of the channels `names` (each one the
/// store has: see StructureInfo::channels), as floats.
/// @throws InputError naming the channel and the prep to run.
std::vector<std::vector<float>> read_structure_rows(const Store& store, uint64_t offset, uint64_t count,
                                                    const std::vector<std::string>& names);
/// One channel in store row order, a million rows at a time.
/// @throws InputError (no such channel yet).
void visit_structure_channel(const Store& store, const std::string& name,
                             const std::function<void(const float* values, size_t n)>& f);

}  // namespace mvis
