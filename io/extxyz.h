/// @file extxyz.h
/// @brief Extended XYZ (and plain XYZ): a count line, a comment line of
/// key=value pairs (Lattice, Properties, pbc, Origin), one line per atom.
/// Multi-frame files: one frame is chosen, the others are skipped unparsed.
#pragma once

#include <memory>
#include <string>

#include "io/column_text.h"
#include "io/reader.h"

namespace mvis {

class ExtXyzReader final : public AtomReader {
 public:
  ExtXyzReader(const std::string& path, const ReadOptions& opt, size_t block_lines = 1u << 15);
  ~ExtXyzReader() override;
  const std::string& path() const override { return path_; }
  std::string format() const override { return "extxyz"; }
  const SampleHeader& header() const override { return header_; }
  void stream(const AtomSink& sink) override;
  const SpeciesTable& species() const override { return species_.table(); }
  std::vector<int32_t> final_species_order(SpeciesTable& final_table) const override {
    return species_.final_order(final_table);
  }
  std::string atom_location(uint64_t i) const override;
  uint64_t disk_offset() const override { return in_->source().disk_offset(); }
  uint64_t file_size() const override { return in_->source().file_size(); }

 private:
  void parse_comment(std::string_view line);

  std::string path_;
  std::unique_ptr<LineReader> in_;
  SampleHeader header_;
  SpeciesRegistry species_;
  ColumnBody body_;
  bool streamed_ = false;
};

/// Splits an extxyz comment line into key=value pairs (values may be
/// quoted with "" or ''; a bare key means key=T). Keys keep their case.
std::vector<std::pair<std::string, std::string>> parse_extxyz_comment(std::string_view line,
                                                                      const std::string& where);

}  // namespace mvis
