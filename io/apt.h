/// @file apt.h
/// @brief Atom probe tomography reconstructions: `.pos` (records of four
/// big-endian float32: x y z m/n) and `.epos` (44-byte records: x y z m/n
/// TOF Vdc Vpulse det_x det_y as float32, pulse delta and multiplicity as
/// uint32), ranged with `.rng` (Oak Ridge) or `.rrng` (IVAS) files.
/// Coordinates stay in nm (units "nm"); m/n is kept as the scalar
/// `mass_to_charge`.
#pragma once

#include <array>
#include <memory>
#include <string>
#include <vector>

#include "io/reader.h"

namespace mvis {

struct IonRange {
  double lo = 0, hi = 0;     ///< Da, lo <= m/n < hi
  std::string ion;           ///< species name: "Fe", or "FeO", "H2O" for molecular ions
  std::array<float, 3> color{0.5f, 0.5f, 0.5f};
  bool has_color = false;
};

/// Ranges sorted by lo; no two overlap.
class RangeTable {
 public:
  /// Reads .rng or .rrng (by extension, else by content). Comma decimal
  /// separators are accepted. @throws InputError naming file and line.
  static RangeTable read(const std::string& path);
  /// Index into ranges() of the range holding m, or -1 (unranged).
  int find(double m) const;
  const std::vector<IonRange>& ranges() const { return ranges_; }
  void add(IonRange r) { ranges_.push_back(std::move(r)); }
  /// Sorts and rejects overlaps. @throws InputError naming `path`.
  void finish(const std::string& path);

 private:
  std::vector<IonRange> ranges_;
};

/// Ion -> species for the atom probe readers: one species per distinct
/// ion (range colours become species colours) plus "unranged", unless
/// unranged ions are dropped.
class IonRanging {
 public:
  /// Reads opt.ranges (when given) and adds the species to `species`.
  void setup(const ReadOptions& opt, SpeciesTable& species);
  /// Species of an ion with this m/n, or -1 for an unranged ion to drop.
  int32_t species_of(double mass_to_charge) const {
    const int r = table_.find(mass_to_charge);
    return r >= 0 ? range_species_[static_cast<size_t>(r)] : unranged_;
  }
  bool drops() const { return unranged_ < 0; }

 private:
  RangeTable table_;
  std::vector<int32_t> range_species_;  ///< range index -> species
  int32_t unranged_ = -1;
};

class PosReader final : public AtomReader {
 public:
  /// `.epos` by extension, `.pos` otherwise (or by opt.format).
  PosReader(const std::string& path, const ReadOptions& opt, bool epos);
  ~PosReader() override;
  const std::string& path() const override { return path_; }
  std::string format() const override { return epos_ ? "epos" : "pos"; }
  const SampleHeader& header() const override { return header_; }
  void stream(const AtomSink& sink) override;
  const SpeciesTable& species() const override { return header_.species; }
  std::vector<int32_t> final_species_order(SpeciesTable& final_table) const override;
  std::string atom_location(uint64_t i) const override;
  uint64_t disk_offset() const override { return offset_; }
  uint64_t file_size() const override { return size_; }

 private:
  std::string path_;
  bool epos_;
  SampleHeader header_;
  IonRanging ranging_;
  uint64_t records_ = 0, size_ = 0, offset_ = 0;
};

/// AP Suite `.apt` (Cameca, APT file format 2): a file header ("APT\0",
/// header size, version, UTF-16 file name[256], FILETIME, ion count) then
/// sections, each a header ("SEC\0", header size, version, UTF-16 type[32],
/// section version, relationship, record type, data type, data type bits,
/// record size, UTF-16 unit[16], record count, byte count) and byte count
/// bytes of little-endian records. Headers may be padded past their
/// fields (their size field says how far). Needs "Position" (3 x float32);
/// "Mass" (m/n) is ranged like .pos; every other one-to-one numeric
/// section is a scalar. Read in chunks by seeking into each section.
class AptSuiteReader final : public AtomReader {
 public:
  AptSuiteReader(const std::string& path, const ReadOptions& opt);
  ~AptSuiteReader() override;
  const std::string& path() const override { return path_; }
  std::string format() const override { return "apt"; }
  const SampleHeader& header() const override { return header_; }
  void stream(const AtomSink& sink) override;
  const SpeciesTable& species() const override { return header_.species; }
  std::vector<int32_t> final_species_order(SpeciesTable& final_table) const override;
  std::string atom_location(uint64_t i) const override;
  uint64_t disk_offset() const override { return size_; }
  uint64_t file_size() const override { return size_; }

  struct Section {
    std::string type;
    uint32_t data_type = 0;  ///< 1 int, 2 uint, 3 float
    uint32_t bits = 0;
    uint32_t record_size = 0;
    uint64_t records = 0, offset = 0;  ///< data start in the file
  };

 private:
  std::string path_;
  SampleHeader header_;
  IonRanging ranging_;
  uint64_t ions_ = 0, size_ = 0;
  Section position_;
  int mass_ = -1;                  ///< index into scalars_ of "Mass"
  std::vector<Section> scalars_;   ///< one scalar column per component
  std::vector<uint32_t> component_;
};

}  // namespace mvis
