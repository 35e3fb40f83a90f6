/// @file verify.h
/// @brief `mvis verify`: reads every chunk of a store and its stage files
/// (each checked against its Fletcher32 checksum by HDF5) and checks the
/// invariants the other commands rely on: the brick table against the atoms
/// (counts, regions, tight bounds), unique ids, species in range, mesh vertex
/// rows in range and owned by their brick, stage status against datasets.
/// @note Holds the ids of all atoms at once (8 bytes per atom) for the
/// uniqueness check; everything else is read a brick or a chunk at a time.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "io/store.h"

namespace mvis {

struct VerifyFile {
  std::string path;
  uint64_t datasets = 0;   ///< datasets read
  uint64_t chunks = 0;     ///< chunks read (each checksum-checked)
  uint64_t bytes = 0;      ///< bytes read, as stored
  uint64_t unchecked = 0;  ///< datasets without a checksum (read, not checked)
};

struct VerifyReport {
  std::string store;
  std::vector<VerifyFile> files;
  std::map<std::string, StageStatus> stages;
  uint64_t atoms = 0, bricks = 0;
  /// One line each, naming the file and dataset (empty: the store is sound).
  std::vector<std::string> problems;
};

/// @throws IoError / InputError when the store cannot be opened at all;
/// every later problem goes into the report.
VerifyReport verify_store(const std::string& path);

}  // namespace mvis
