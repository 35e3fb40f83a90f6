/// @file mesh_export.h
/// @brief `mvis export --to vtu|xdmf`: the store's tetrahedra and surface
/// triangles over its atoms, with per-atom scalars (species, id, every
/// store scalar and defect channel, surface vertex normals), for ParaView
/// and VTK. Both stream the store in pieces, so memory does not grow with
/// the sample.
#pragma once

#include <string>

#include "io/store.h"

namespace mvis {

/// VTK XML UnstructuredGrid (.vtu), binary appended data: one grid whose
/// cells are the tets (VTK_TETRA) followed by the surface triangles
/// (VTK_TRIANGLE); cell array `surface` is 0 for a tet, 1 for a triangle;
/// field array `species_names` maps the point array `species` to names.
/// Written via path.tmp, renamed at the end. @throws InputError without a
/// mesh, IoError.
void export_vtu(const Store& store, const std::string& path);

/// XDMF 3: `path` (.xmf, the light XML) and its data beside it (`path`
/// plus .h5): a spatial collection of two grids over the same points, `volume`
/// (Tetrahedron) and `surface` (Triangle), with the same node attributes.
void export_xdmf(const Store& store, const std::string& path, bool force);

/// The data file an XDMF export writes beside `path`.
std::string xdmf_heavy_path(const std::string& path);

}  // namespace mvis
