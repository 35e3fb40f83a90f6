/// @file reader.h
/// @brief The one entry point for reading atoms from any supported input
/// format: format detection and the streaming reader interface.
#pragma once

#include <array>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "io/atoms.h"

namespace mvis {

/// Called in file order with consecutive batches; `first` is the 0-based
/// index of the batch's first atom.
using AtomSink = std::function<void(const AtomBatch& batch, uint64_t first)>;

struct ReadOptions {
  std::string format = "auto";  ///< "auto" or "lammps-dump"
  int64_t frame = 0;            ///< 0-based frame, -1 = last
  std::vector<std::string> type_names;  ///< names of LAMMPS types 1, 2, ...
  std::string atom_style;  ///< LAMMPS data files whose Atoms line names none
  std::string ranges;      ///< atom probe: .rng / .rrng range file
  bool drop_unranged = false;  ///< atom probe: leave unranged ions out
  std::array<int, 3> repeat{1, 1, 1};  ///< CIF: unit cells along a, b, c
  std::string block;  ///< CIF: data block name or 0-based index ("" = the first with atom sites)
};

class AtomReader {
 public:
  virtual ~AtomReader() = default;
  virtual const std::string& path() const = 0;
  virtual std::string format() const = 0;
  /// Box, atom count, scalar names, timestep; the species fill while streaming.
  virtual const SampleHeader& header() const = 0;
  /// Streams every atom once, in file order. May be called once.
  virtual void stream(const AtomSink& sink) = 0;
  /// Species in the order the streamed indices use.
  virtual const SpeciesTable& species() const = 0;
  /// After stream(): permutation streamed index -> final index, and the
  /// final table (LAMMPS types sorted by number).
  virtual std::vector<int32_t> final_species_order(SpeciesTable& final_table) const = 0;
  /// "line 1234" style location of the i-th atom, for error messages.
  virtual std::string atom_location(uint64_t i) const = 0;
  virtual uint64_t disk_offset() const = 0;
  virtual uint64_t file_size() const = 0;
};

/// final_species_order() of readers whose species are final as read: the
/// identity permutation and a copy of `table`.
std::vector<int32_t> identity_species_order(const SpeciesTable& table, SpeciesTable& final_table);

/// Base of readers that read their (small) file whole in the constructor
/// into one batch (POSCAR, CIF).
class WholeFileReader : public AtomReader {
 public:
  const std::string& path() const override { return path_; }
  const SampleHeader& header() const override { return header_; }
  void stream(const AtomSink& sink) override { sink(atoms_, 0); }
  const SpeciesTable& species() const override { return header_.species; }
  std::vector<int32_t> final_species_order(SpeciesTable& final_table) const override {
    return identity_species_order(header_.species, final_table);
  }
  uint64_t disk_offset() const override { return size_; }
  uint64_t file_size() const override { return size_; }

 protected:
  explicit WholeFileReader(const std::string& path) : path_(path) {}

  std::string path_;
  SampleHeader header_;
  AtomBatch atoms_;
  uint64_t size_ = 0;
};

/// Names the formats open_reader understands.
std::vector<std::string> supported_formats();
/// Opens `path`, detecting the format from its content and extension
/// unless opt.format says otherwise. @throws InputError / IoError.
std::unique_ptr<AtomReader> open_reader(const std::string& path, const ReadOptions& opt);

}  // namespace mvis
