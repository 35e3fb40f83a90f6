/// @file column_text.h
/// @brief The shared engine of the text formats whose atoms are one line
/// each with whitespace-separated columns (LAMMPS dumps and data files,
/// extended XYZ): blocks of lines are parsed in parallel (TBB) and handed
/// on in file order; the first error in file order is the one reported.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "io/atoms.h"
#include "io/reader.h"
#include "io/text_reader.h"

namespace mvis {

enum class ColumnRole {
  Id,       ///< integer atom id
  Type,     ///< positive integer type -> species "typeN" or a given name (index >= 0: also that scalar slot)
  Element,  ///< species name
  Pos,      ///< coordinate, index = axis
  Scalar,   ///< number kept as a per-atom scalar, index = scalar slot
  Bool,     ///< T/F (or 1/0) kept as a 0/1 scalar, index = scalar slot
  Skip      ///< read and ignored
};

struct ColumnSpec {
  std::string name;
  ColumnRole role = ColumnRole::Skip;
  int index = -1;
};

/// Species in order of first appearance, with the LAMMPS type that named
/// each (or -1), so tables can be put in type order at the end.
class SpeciesRegistry {
 public:
  int32_t by_name(const std::string& name);
  /// @throws InputError when `names` is given but too short for t.
  int32_t by_type(int64_t t, const std::vector<std::string>& names, const std::string& path);
  const SpeciesTable& table() const { return table_; }
  /// Permutation raw -> final (LAMMPS types by number; names keep their
  /// order) and the final table.
  std::vector<int32_t> final_order(SpeciesTable& final_table) const;

 private:
  SpeciesTable table_;
  std::vector<int64_t> type_;
};

struct ColumnBody {
  std::string path;
  uint64_t atoms = 0;       ///< atom lines to read
  uint64_t first_line = 0;  ///< line number of the first atom line
  std::vector<ColumnSpec> columns;
  std::vector<std::string> scalar_names;
  bool scaled = false;      ///< Pos columns are fractional: converted with `box`
  Box box;
  bool check_box = false;   ///< atoms must lie inside the box along non-periodic axes
  std::vector<std::string> type_names;
  std::string default_species = "type1";  ///< when no Type/Element column
  size_t block_lines = 1u << 15;
  std::string count_what = "NUMBER OF ATOMS";  ///< how the header names the count (messages)
  std::string end_marker;   ///< a line starting with this ends the body early (e.g. "ITEM:")
  bool hash_comments = false;  ///< '#' ends an atom line (LAMMPS data files: "1 1 0 0 0 # O")
};

/// Reads body.atoms lines from `in` (positioned at the first atom line).
/// `taken` holds atom lines already read from `in` ('\n'-terminated), which
/// come first.
void stream_columns(LineReader& in, const ColumnBody& body, SpeciesRegistry& species, const AtomSink& sink,
                    const std::string& taken = {});

/// Base of the readers whose atoms go through stream_columns (extended
/// XYZ, LAMMPS data, native text): the state and the AtomReader answers
/// they share. A derived constructor parses the header and fills body_.
class ColumnTextReader : public AtomReader {
 public:
  ~ColumnTextReader() override;
  const std::string& path() const override { return path_; }
  const SampleHeader& header() const override { return header_; }
  const SpeciesTable& species() const override { return species_.table(); }
  std::vector<int32_t> final_species_order(SpeciesTable& final_table) const override {
    return species_.final_order(final_table);
  }
  std::string atom_location(uint64_t i) const override;
  uint64_t disk_offset() const override { return in_->source().disk_offset(); }
  uint64_t file_size() const override { return in_->source().file_size(); }

 protected:
  explicit ColumnTextReader(const std::string& path);

  std::string path_;
  std::unique_ptr<LineReader> in_;
  SampleHeader header_;
  SpeciesRegistry species_;
  ColumnBody body_;
};

/// Splits on spaces and tabs.
std::vector<std::string_view> split_ws(std::string_view s);

}  // namespace mvis
