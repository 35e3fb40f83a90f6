/// @file cli_common.h
/// @brief Small parsers the commands share (cmd_*.cpp).
#pragma once

#include <cstdint>
#include <string>

namespace mvis {

/// The --format help of import and info, which read the same formats.
constexpr const char* kInputFormatHelp =
    "Input format: auto, lammps-dump, lammps-data, extxyz, poscar, cif, h5md, pos, epos, apt, mvis-text";

/// `--frame`: a 0-based index, "first" (0) or "last" (-1).
/// @throws UsageError for anything else.
int64_t parse_frame(const std::string& s);

}  // namespace mvis
