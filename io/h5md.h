/// @file h5md.h
/// @brief H5MD files (nongnu.org/h5md): the reader takes a particles group
/// with time-dependent elements (`position/value` [frames, N, 3], as LAMMPS
/// `dump h5md` and pyh5md write) or time-independent ones (`position`
/// [N, 3], as mvis stores and exports), in chunks; the writer makes the
/// time-independent form.
#pragma once

#include <memory>
#include <string>

#include "io/reader.h"
#include "io/store.h"

namespace mvis {

class H5mdReader final : public AtomReader {
 public:
  H5mdReader(const std::string& path, const ReadOptions& opt, uint64_t chunk_atoms = 1u << 20);
  ~H5mdReader() override;
  const std::string& path() const override;
  std::string format() const override { return "h5md"; }
  const SampleHeader& header() const override;
  void stream(const AtomSink& sink) override;
  const SpeciesTable& species() const override;
  std::vector<int32_t> final_species_order(SpeciesTable& final_table) const override;
  std::string atom_location(uint64_t i) const override;
  uint64_t disk_offset() const override;
  uint64_t file_size() const override;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// True when the HDF5 file has an /h5md group (a store has one too).
bool is_h5md(const std::string& path);

}  // namespace mvis
