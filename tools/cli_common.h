/// @file cli_common.h
/// @brief Small parsers the commands share (cmd_*.cpp).
#pragma once

#include <cstdint>
#include <memory>
#include <string>

#include "io/lock.h"

namespace mvis {

/// The --format help of import and info, which read the same formats.
constexpr const char* kInputFormatHelp =
    "Input format: auto, lammps-dump, lammps-data, extxyz, poscar, cif, h5md, pos, epos, apt, mvis-text";

/// `--frame`: a 0-based index, "first" (0) or "last" (-1).
/// @throws UsageError for anything else.
int64_t parse_frame(const std::string& s);

/// The lock a command holds on the store it works on (io/lock.h): prep
/// exclusive, the readers shared. Null when `store` does not exist (the
/// command's Store::open reports that). @throws IoError when it is taken.
std::unique_ptr<FileLock> lock_store(const std::string& store, FileLock::Mode mode, const std::string& who);

}  // namespace mvis
