/// @file lock.h
/// @brief Advisory locks (flock) that keep two mvis processes from writing
/// one store: prep holds the store exclusively, import holds the store it
/// replaces and its temporary file, readers (render, export, verify) hold
/// the store shared. A lock that is taken is refused at once with a clear
/// message, never waited for. The kernel drops the lock when the process
/// dies (kill -9 included), so no stale lock is left behind.
/// @note HDF5's own file locking is turned off (h5::init): it locks only
/// while a file is open, and two preps would still truncate each other's
/// temporary stage files before it refused them.
#pragma once

#include <string>

namespace mvis {

class FileLock {
 public:
  enum class Mode { Shared, Exclusive };
  /// Locks `path` (created empty when `create` and missing).
  /// @throws IoError naming `path` and `who` when another process holds a
  /// conflicting lock, or when the file cannot be opened.
  FileLock(const std::string& path, Mode mode, const std::string& who, bool create = false);
  ~FileLock();
  FileLock(const FileLock&) = delete;
  FileLock& operator=(const FileLock&) = delete;

 private:
  int fd_ = -1;
};

}  // namespace mvis
