/// @file cif.h
/// @brief Small-molecule / inorganic CIF through gemmi: the asymmetric unit
/// expanded by the space group to the full cell, optionally repeated to a
/// block (--repeat NX NY NZ). Read whole (unit cells are small).
#pragma once

#include <array>
#include <string>

#include "io/crystal.h"
#include "io/reader.h"

namespace mvis {

class CifReader final : public AtomReader {
 public:
  CifReader(const std::string& path, const ReadOptions& opt);
  const std::string& path() const override { return path_; }
  std::string format() const override { return "cif"; }
  const SampleHeader& header() const override { return header_; }
  void stream(const AtomSink& sink) override { sink(atoms_, 0); }
  const SpeciesTable& species() const override { return header_.species; }
  std::vector<int32_t> final_species_order(SpeciesTable& final_table) const override;
  std::string atom_location(uint64_t i) const override;
  uint64_t disk_offset() const override { return size_; }
  uint64_t file_size() const override { return size_; }

 private:
  std::string path_;
  SampleHeader header_;
  AtomBatch atoms_;
  uint64_t size_ = 0;
};

/// The full unit cell of a CIF as a crystal spec (every symmetry copy a
/// basis site). @throws InputError naming the file.
CrystalSpec read_cif_crystal(const std::string& path);

}  // namespace mvis
