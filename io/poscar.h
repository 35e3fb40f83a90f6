/// @file poscar.h
/// @brief VASP POSCAR / CONTCAR: VASP 5 species line (or VASP 4 with names
/// from --types), one or three scale factors (a negative single one is the
/// cell volume), Selective dynamics, Direct or Cartesian coordinates.
/// Read whole: POSCAR files hold unit cells to a few 10^5 atoms.
#pragma once

#include <string>

#include "io/reader.h"

namespace mvis {

class PoscarReader final : public WholeFileReader {
 public:
  PoscarReader(const std::string& path, const ReadOptions& opt);
  std::string format() const override { return "poscar"; }
  std::string atom_location(uint64_t i) const override;

 private:
  uint64_t first_line_ = 0;
};

/// True when the file name looks like a VASP structure (POSCAR, CONTCAR,
/// *.vasp, *.poscar).
bool looks_like_poscar_name(const std::string& path);

}  // namespace mvis
