/// @file temp_files.h
/// @brief Temporary files (a store being written, the import spill) are
/// registered here so that an interrupted run (Ctrl-C, SIGTERM from a batch
/// scheduler) removes them instead of leaving half-written files behind.
#pragma once

#include <string>

namespace mvis {

/// Registers `path` for removal on a fatal signal; unregisters on scope exit.
class TempFileGuard {
 public:
  explicit TempFileGuard(const std::string& path);
  ~TempFileGuard();
  TempFileGuard(const TempFileGuard&) = delete;
  TempFileGuard& operator=(const TempFileGuard&) = delete;

 private:
  int slot_ = -1;
};

/// Installs SIGINT/SIGTERM/SIGHUP handlers that unlink every registered file
/// and then die of the same signal (exit status 128 + signal).
void install_cleanup_handlers();

}  // namespace mvis
