/// @file lammps_dump.h
/// @brief LAMMPS text dumps (`dump atom` / `dump custom`), plain or gzip:
/// a streaming reader that never holds the whole file, and a writer.
/// @note Box bounds of a triclinic dump are the bounding box including the
/// tilt; the reader converts them to the true cell (LAMMPS Howto triclinic).
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "io/atoms.h"
#include "io/column_text.h"
#include "io/reader.h"
#include "io/text_reader.h"

namespace mvis {

struct DumpOptions {
  /// Frame to read: 0-based index, or -1 for the last frame.
  int64_t frame = 0;
  /// Names for LAMMPS types 1, 2, ... when the dump has no `element` column.
  std::vector<std::string> type_names;
  /// Atom lines per parallel parse block.
  size_t block_lines = 1u << 15;
};

class LammpsDumpReader final : public ColumnTextReader {
 public:
  /// Opens the file and parses the header of the chosen frame: box, atom
  /// count, scalar names, timestep. The species table fills while
  /// streaming (species(): order of first appearance; final_species_order()
  /// sorts LAMMPS types by number). @throws InputError / IoError with file
  /// and line.
  LammpsDumpReader(const std::string& path, DumpOptions opt = {});
  ~LammpsDumpReader() override;

  std::string format() const override { return "lammps-dump"; }
  /// Streams the atoms of the frame through `sink`, parsing blocks in
  /// parallel (TBB) and delivering them in order. Can be called once.
  void stream(const AtomSink& sink) override;
  bool splittable() const override { return !in_->source().compressed(); }
  /// Line number (1-based) of the i-th atom line of the frame.
  uint64_t atom_line(uint64_t i) const { return body_.first_line + i; }
  /// Number of frames in a dump (reads the whole file).
  static uint64_t count_frames(const std::string& path);

 private:
  void parse_frame_header(bool keep);
  void parse_columns(const std::string& line);

  DumpOptions opt_;
  bool streamed_ = false;
};

/// The "ITEM: BOX BOUNDS ..." item with its three lines (triclinic boxes
/// as the bounding box plus tilts, the way LAMMPS writes them).
std::string lammps_box_bounds(const Box& box);

/// Writes a LAMMPS text dump (gzip when the path ends in .gz) in blocks.
class LammpsDumpWriter {
 public:
  /// @param columns e.g. {"id","type","element","x","y","z"}
  LammpsDumpWriter(const std::string& path, const Box& box, uint64_t atoms, int64_t timestep,
                   const std::vector<std::string>& columns);
  ~LammpsDumpWriter();
  /// Appends text that holds whole atom lines.
  void write(const std::string& text);
  /// Flushes, checks the atom count and renames into place.
  void close();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace mvis
