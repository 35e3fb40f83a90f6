/// @file column_text.h
/// @brief The shared engine of the text formats whose atoms are one line
/// each with whitespace-separated columns (LAMMPS dumps and data files,
/// extended XYZ): blocks of lines are parsed in parallel (TBB) and handed
/// on in file order; the first error in file order is the one reported.
#pragma once

#include <array>
#include <cstdint>
#include <functional>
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
  /// Registers the species of `later` (read from a later part of the same
  /// file) as if they had been met here in its order; returns its index ->
  /// this registry's index.
  std::vector<int32_t> merge(const SpeciesRegistry& later, const std::vector<std::string>& names,
                             const std::string& path);
  /// (LAMMPS type or -1, name) of each species, in order: what merge needs.
  std::vector<std::pair<int64_t, std::string>> entries() const;
  static SpeciesRegistry from_entries(const std::vector<std::pair<int64_t, std::string>>& e);

 private:
  SpeciesTable table_;
  std::vector<int64_t> type_;
};

struct ColumnBody {
  std::string path;
  uint64_t atoms = 0;       ///< atom lines to read
  uint64_t first_atom = 0;  ///< index in the frame of the first of them (a share of the frame, mpirun import)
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

/// `mpirun mvis import` (tools/cmd_import.cpp): the atom lines of a frame
/// split by byte ranges. The atom section runs from the frame's first atom
/// line to the end of the file; share k of n is its k-th n-th by bytes and
/// holds the lines that start inside it; the first `atoms` lines of the
/// shares, in share order, are the frame's atoms.
struct ReadParts {
  uint64_t own_lines = 0;           ///< the lines of share 0, parsed by this process
  std::vector<std::string> files;   ///< shares 1.., parsed by the other ranks (write_share)
  std::function<void()> wait;       ///< returns once every file is whole (throws when a rank failed)
};

/// Base of the readers whose atoms go through stream_columns (extended
/// XYZ, LAMMPS data, native text): the state and the AtomReader answers
/// they share. A derived constructor parses the header and fills body_.
class ColumnTextReader : public AtomReader {
 public:
  /// Whether the atoms can be split into byte-range shares (ReadParts): a
  /// plain (not gzip) file of a format whose frame is its atom lines.
  virtual bool splittable() const { return false; }
  /// How many lines start in share k of n. @throws IoError.
  uint64_t count_share_lines(int k, int n);
  /// Parses `lines` lines from the start of share k of n (atoms
  /// first_atom ... of the frame) into `file`: the batches, then the
  /// share's species and the offset where its last line ends.
  /// @throws InputError (as stream() would), IoError.
  void write_share(int k, int n, uint64_t first_atom, uint64_t lines, const std::string& file);
  /// stream() parses share 0 and then reads the other shares' files.
  void use_parts(std::shared_ptr<const ReadParts> p) { parts_ = std::move(p); }
  /// stream() parses only `lines` lines from the start of share k of n
  /// (atoms first_atom ... of the frame), for an import whose ranks each
  /// parse their own share (partition/import.h). Share k > 0 meets its
  /// species in a registry of its own (species() is that), which rank 0
  /// merges in share order (merge_share_species). The check of what
  /// follows the frame runs on the share where the frame ends.
  void use_share(int k, int n, uint64_t first_atom, uint64_t lines) { own_share_ = {k, n, first_atom, lines}; }
  /// (LAMMPS type or -1, name) of each species met so far, in order.
  std::vector<std::pair<int64_t, std::string>> species_entries() const { return species_.entries(); }
  /// Registers a later share's species (its species_entries()) as if met
  /// here, in its order, as stream() with use_parts does; returns its
  /// index -> this reader's index. @throws InputError (a type beyond --types).
  std::vector<int32_t> merge_share_species(const std::vector<std::pair<int64_t, std::string>>& later);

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

  /// stream_columns over the frame's atoms, or (use_parts) over share 0
  /// and then the other shares' files; `in_` ends after the frame's last
  /// atom line either way.
  void stream_body(const AtomSink& sink);

  std::string path_;
  std::unique_ptr<LineReader> in_;
  SampleHeader header_;
  SpeciesRegistry species_;
  ColumnBody body_;

 private:
  /// Share k of n: where its first line starts (or its end, when no line
  /// starts in it) and how many lines start in it.
  std::pair<uint64_t, uint64_t> share(int k, int n);
  uint64_t body_offset_ = UINT64_MAX;  ///< the first atom line's byte (before streaming)
  std::array<uint64_t, 4> last_share_{UINT64_MAX, 0, 0, 0};  ///< k, n, first, lines of the last share() (one scan)
  std::shared_ptr<const ReadParts> parts_;
  struct OwnShare {
    int k = -1, n = 0;
    uint64_t first_atom = 0, lines = 0;
  } own_share_;
};

/// Splits on spaces and tabs.
std::vector<std::string_view> split_ws(std::string_view s);

}  // namespace mvis
