/// @file store.h
/// @brief The brick store: one HDF5 file per sample. Atoms sorted by brick
/// (a brick is one hyperslab) under an H5MD-compatible `/particles/all`,
/// the brick table and per-stage status under `/mvis`. See README, "The
/// store".
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "io/atoms.h"
#include "io/box.h"
#include "io/crystal.h"
#include "io/species.h"

namespace mvis {

struct BrickInfo {
  Bounds3 region;       ///< the half-open region the brick owns: lo <= x < hi
  Bounds3 atoms;        ///< tight bounds of its atoms (lo > hi when empty)
  uint64_t offset = 0;  ///< first atom (row) of the brick
  uint64_t count = 0;   ///< number of atoms

  bool owns(const Vec3& p) const { return region.owns(p); }
};

struct StoreMeta {
  Box box;
  SpeciesTable species;
  std::vector<uint64_t> species_count;  ///< atoms of each species (filled by the writer)
  std::vector<std::string> scalar_names;
  uint64_t atoms = 0;
  Bounds3 bounds;  ///< of all atoms
  int64_t timestep = 0;
  double time = 0;
  bool has_time = false;
  std::string units;
  std::string source;       ///< input file as given
  std::string params_json;  ///< effective parameters of the import
  /// Deflate the coordinates too (about 15 % smaller, import several
  /// times slower); the other atom datasets are always compressed.
  bool compress_positions = false;
  /// The perfect crystal the sample is compared against (--crystal).
  std::optional<CrystalSpec> crystal;
  /// --crystal-orientation auto: the defects stage fits the orientation.
  bool crystal_orientation_auto = false;
};

enum class StageStatus { Absent, Partial, Done };
const char* to_string(StageStatus s);

/// Rows per chunk of the atom datasets: a brick read touches few chunks and
/// a chunk stays around a megabyte.
constexpr uint64_t kAtomChunkRows = 1u << 15;

/// Creates a store under a temporary name; commit() renames it into place.
/// Destroying an uncommitted writer removes the temporary file.
class StoreWriter {
 public:
  /// @throws UsageError when `path` exists and !force; IoError when the
  /// temporary file cannot be created.
  StoreWriter(const std::string& path, bool force, const StoreMeta& meta, size_t bricks);
  ~StoreWriter();
  StoreWriter(const StoreWriter&) = delete;
  StoreWriter& operator=(const StoreWriter&) = delete;

  /// Appends atoms [begin, begin+n) of `batch` (species already final).
  void append_atoms(const AtomBatch& batch, size_t begin, size_t n);
  void set_bricks(const std::vector<BrickInfo>& bricks);
  /// Bounds of all atoms, when they were not known at construction.
  void set_bounds(const Bounds3& bounds);
  /// Finishes every dataset, marks stage `import` done, closes and renames.
  void commit();
  const std::string& temp_path() const;

 private:
  void create_layout();
  void append_atoms_unchecked(const AtomBatch& batch, size_t begin, size_t n);
  void commit_unchecked();
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// Removes the files in STORE.d/ that belong to no store with this id
/// (left by a store imported over, or by a killed stage). Best effort.
void remove_stale_stage_files(const std::string& store_path, const std::string& id);

class Store {
 public:
  /// @throws IoError when missing/unreadable, InputError when not a store.
  static std::unique_ptr<Store> open(const std::string& path);
  ~Store();
  /// True when the file looks like an HDF5 file (magic bytes).
  static bool is_hdf5(const std::string& path);
  /// True when the file is an HDF5 file with an mvis /mvis group.
  static bool is_store(const std::string& path);

  const std::string& path() const;
  /// Identifies the atoms and brick table (checksums written at import):
  /// stage files carry it, so those of an older store at the same path
  /// are not taken for this one's.
  const std::string& id() const;
  const StoreMeta& meta() const;
  const std::vector<BrickInfo>& bricks() const;
  /// The status of every stage, read from the stage files (see io/stage.h).
  std::map<std::string, StageStatus> stages() const;
  /// The HDF5 handle of stage file `file` ("mesh", "defects"), opened once
  /// and kept; -1 when the stage has not run for this store. For io/.
  int64_t stage_file(const std::string& file) const;
  /// Closes the kept handle of `file` (its file was replaced).
  void forget_stage_file(const std::string& file) const;

  /// Reads rows [offset, offset+count) into `out` (replacing its content).
  /// Thread-safe (HDF5 calls are serialised).
  void read_atoms(uint64_t offset, uint64_t count, AtomBatch& out, bool scalars = true) const;
  void read_brick(size_t brick, AtomBatch& out, bool scalars = true) const;

 private:
  Store();
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace mvis
