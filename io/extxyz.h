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

class ExtXyzReader final : public ColumnTextReader {
 public:
  ExtXyzReader(const std::string& path, const ReadOptions& opt, size_t block_lines = 1u << 15);
  ~ExtXyzReader() override;
  std::string format() const override { return "extxyz"; }
  void stream(const AtomSink& sink) override;
  bool splittable() const override { return !in_->source().compressed(); }

 private:
  void parse_comment(std::string_view line);

  bool streamed_ = false;
};

/// Splits an extxyz comment line into key=value pairs (values may be
/// quoted with "" or ''; a bare key means key=T). Keys keep their case.
std::vector<std::pair<std::string, std::string>> parse_extxyz_comment(std::string_view line,
                                                                      const std::string& where);

}  // namespace mvis
