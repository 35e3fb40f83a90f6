/// @file cif.h
/// @brief Small-molecule / inorganic CIF through gemmi: the asymmetric unit
/// expanded to the full cell by the listed symmetry operations
/// (_space_group_symop_operation_xyz / _symmetry_equiv_pos_as_xyz), else by
/// the H-M name, optionally repeated to a block (--repeat NX NY NZ). Read
/// whole (unit cells are small).
#pragma once

#include <array>
#include <string>

#include "io/crystal.h"
#include "io/reader.h"

namespace mvis {

class CifReader final : public WholeFileReader {
 public:
  CifReader(const std::string& path, const ReadOptions& opt);
  std::string format() const override { return "cif"; }
  std::string atom_location(uint64_t i) const override;
};

/// The full unit cell of a CIF as a crystal spec (every symmetry copy a
/// basis site). `block`: a data block's name or 0-based index (default:
/// the first with atom sites). @throws InputError naming the file.
CrystalSpec read_cif_crystal(const std::string& path, const std::string& block = {});

}  // namespace mvis
