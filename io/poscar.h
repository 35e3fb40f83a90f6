/// @file poscar.h
/// @brief VASP POSCAR / CONTCAR: VASP 5 species line (or VASP 4 with names
/// from --types), one or three scale factors (a negative single one is the
/// cell volume), Selective dynamics, Direct or Cartesian coordinates.
/// Read whole: POSCAR files hold unit cells to a few 10^5 atoms.
#pragma once

#include <string>

#include "io/reader.h"

namespace mvis {

class PoscarReader final : public AtomReader {
 public:
  PoscarReader(const std::string& path, const ReadOptions& opt);
  const std::string& path() const override { return path_; }
  std::string format() const override { return "poscar"; }
  const SampleHeader& header() const override { return header_; }
  void stream(const AtomSink& sink) override;
  const SpeciesTable& species() const override { return header_.species; }
  std::vector<int32_t> final_species_order(SpeciesTable& final_table) const override;
  std::string atom_location(uint64_t i) const override;
  uint64_t disk_offset() const override { return size_; }
  uint64_t file_size() const override { return size_; }

 private:
  std::string path_;
  SampleHeader header_;
  AtomBatch atoms_;
  uint64_t first_line_ = 0, size_ = 0;
};

/// True when the file name looks like a VASP structure (POSCAR, CONTCAR,
/// *.vasp, *.poscar).
bool looks_like_poscar_name(const std::string& path);

}  // namespace mvis
