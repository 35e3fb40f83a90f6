/// @file export.h
/// @brief `mvis export`: the atoms of a store, brick by brick, as a LAMMPS
/// dump, extended XYZ or H5MD file, with every per-atom scalar, so other
/// tools (and mvis itself) read them back exactly; or its mesh as VTU or
/// XDMF (io/mesh_export.h).
#pragma once

#include <string>

#include "io/store.h"

namespace mvis {

/// Formats `mvis export --to` understands.
std::vector<std::string> export_formats();
/// Writes `path` (via path.tmp, renamed at the end). @throws UsageError for
/// an unknown format or an existing path without force.
void export_atoms(const Store& store, const std::string& format, const std::string& path, bool force);

}  // namespace mvis
