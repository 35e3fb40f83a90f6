/// @file vdb_module.h
/// @brief Between io/vdb.cpp and the OpenVDB module (io/vdb_openvdb.cpp,
/// built as libmvis_openvdb.so beside the mvis executable). libopenvdb is
/// large (57 MB, 74,000 relocations: ~30 MB of RSS and ~30 ms at start-up
/// for every process that links it), so only `mvis export --to vdb` loads
/// it, with dlopen. No exception crosses the boundary: errors come back as
/// text.
#pragma once

#include <string>
#include <vector>

#include "io/vdb.h"

namespace mvis {

class VdbModule {
 public:
  virtual ~VdbModule() = default;
  /// Adds a block's nonzero sums (quantity counts already checked); false
  /// with `error` set when memory runs out.
  virtual bool add(const VoxelBlock& block, std::string& error) = 0;
  /// Builds the float grids, frees the sums and writes `path`; false with
  /// `error` set when OpenVDB fails.
  virtual bool write(const std::string& path, const std::vector<VdbGridSpec>& grids, const VdbFileInfo& info,
                     VdbWriteReport& report, std::string& error) = 0;
  /// Meshes the density (quantity 0 times `req.scale`) at `req.iso` with
  /// openvdb::tools::volumeToMesh and frees the sums; false with `error`
  /// set when OpenVDB fails.
  virtual bool mesh(const VdbMeshRequest& req, VdbMesh& out, std::string& error) = 0;
};

/// The module's one entry point (extern "C", found with dlsym).
using VdbModuleCreate = VdbModule* (*)(size_t quantities);
inline constexpr const char* kVdbModuleCreate = "mvis_vdb_module_create";
inline constexpr const char* kVdbModuleFile = "libmvis_openvdb.so";

}  // namespace mvis
