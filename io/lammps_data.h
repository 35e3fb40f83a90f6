/// @file lammps_data.h
/// @brief LAMMPS data files (`write_data`, `read_data`): header counts and
/// box (with `xy xz yz` tilt), `Masses` (species guessed from the mass, or
/// from a comment naming the element), `Atoms # atomic|charge|full|
/// molecular|bond|angle` with optional image flags. The Atoms section is
/// parsed in parallel blocks.
#pragma once

#include <memory>
#include <string>

#include "io/column_text.h"
#include "io/reader.h"

namespace mvis {

class LammpsDataReader final : public ColumnTextReader {
 public:
  LammpsDataReader(const std::string& path, const ReadOptions& opt, size_t block_lines = 1u << 15);
  ~LammpsDataReader() override;
  std::string format() const override { return "lammps-data"; }
  void stream(const AtomSink& sink) override;

 private:
  std::string first_atom_text_;  ///< the first atom line, read to count its columns
  bool streamed_ = false;
};

/// The element whose standard atomic weight is within 0.1 u of `mass`
/// (the closest), or "" when none is.
std::string element_from_mass(double mass);

}  // namespace mvis
