/// @file stage.h
/// @brief Stage files: the results of every prep stage live in a file of
/// their own, `STORE.d/NAME.h5`, so a stage writes only its own data and the
/// atoms are never copied. The store carries HDF5 external links to them
/// (made at import: `/mvis/tetra` -> `STORE.d/mesh.h5:/tetra`, ...), so other
/// tools (h5py, h5dump) see one tree; mvis itself opens `STORE.d/` beside the
/// store it was given. A stage publishes its file through a StageTransaction:
/// written as `NAME.h5.tmp`, flushed, synced and renamed into place, so
/// `kill -9` at any moment leaves the old file or the new one, and a rerun
/// replaces the file instead of growing the store. Each stage file names the
/// store it belongs to (the store's id, a checksum of its atoms and brick
/// table), so the files of a store that was re-imported over are ignored.
/// @note Used inside io/ only (it hands out HDF5 handles).
#pragma once

#include <initializer_list>

#include <hdf5.h>

#include <memory>
#include <string>
#include <vector>

namespace mvis {

class Store;

/// One external link of the store into a stage file.
struct StageLink {
  const char* link;    ///< path in the store, e.g. "/mvis/tetra"
  const char* file;    ///< stage file, e.g. "mesh"
  const char* object;  ///< path inside the stage file, e.g. "/tetra"
};
/// Every link a store carries, stage by stage.
const std::vector<StageLink>& stage_links();

/// `STORE.d`, the folder of the stage files.
std::string stage_dir(const std::string& store_path);
/// `STORE.d/FILE.h5`.
std::string stage_path(const std::string& store_path, const std::string& file);

/// Writes one stage file of a store and publishes it atomically.
class StageTransaction {
 public:
  /// Creates `STORE.d/FILE.h5.tmp` (and `STORE.d/`). @throws IoError.
  StageTransaction(const Store& store, const std::string& file);
  /// Uncommitted: removes the temporary file; the published one is untouched.
  ~StageTransaction();
  StageTransaction(const StageTransaction&) = delete;
  StageTransaction& operator=(const StageTransaction&) = delete;

  /// The open temporary file: the stage creates its groups under its root.
  hid_t file() const;
  /// Writes /stages/NAME/status, every one of `bricks` bricks done, for
  /// each name: what the readers take as the stage's state.
  void mark_done(std::initializer_list<const char*> stages, size_t bricks);
  /// Flushes and closes the file, syncs it to disk and renames it over
  /// `STORE.d/FILE.h5`; the store's cached handle of it is dropped.
  /// @throws IoError (the published file unchanged).
  void commit();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace mvis
