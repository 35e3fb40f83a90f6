/// @file cmd_export.cpp
/// @brief `mvis export STORE --to FORMAT -o FILE`: the atoms (LAMMPS dump,
/// extended XYZ, H5MD), the mesh (VTU, XDMF) or density grids (OpenVDB)
/// of a store.
#include <CLI/CLI.hpp>
#include <fmt/format.h>
#include <fmt/ranges.h>

#include <memory>
#include <string>

#include "io/export.h"
#include "io/mesh.h"
#include "io/mesh_export.h"
#include "io/error.h"
#include "io/progress.h"
#include "io/store.h"
#include "prep/density.h"
#include "tools/cli_common.h"
#include "tools/commands.h"

namespace mvis {

namespace {

struct ExportArgs {
  std::string store, to, output;
  bool force = false;
  VdbExportOptions vdb;
  bool vdb_options = false;  ///< --voxel, --grids or --radius-scale given
};

void execute_vdb(ExportArgs& a, const GlobalOptions& g) {
  VdbExportOptions& o = a.vdb;
  o.store = a.store;
  o.output = a.output;
  o.force = a.force;
  o.mem_bytes = g.mem_bytes;
  const VdbExportReport r = export_vdb(o);
  if (g.quiet) return;
  fmt::print("exported {} atoms to {} (vdb: grids {}; voxel {:.4g}, sigma {:.4g}, {} active voxels, {}, {:.2f} s: "
             "bricks {:.2f} s (splat {:.2f}, merge {:.2f} task s), grids and file {:.2f} s)\n",
             r.atoms, a.output, fmt::join(r.grids, ","), r.voxel, r.sigma, r.active_voxels,
             format_bytes(double(r.bytes)), r.seconds, r.bricks_seconds, r.splat_cpu, r.merge_cpu, r.write_seconds);
}

void execute(ExportArgs& a, const GlobalOptions& g) {
  const auto lock = lock_store(a.store, FileLock::Mode::Shared, "export");
  if (a.to == "vdb") return execute_vdb(a, g);
  if (a.vdb_options) throw UsageError("--voxel, --grids and --radius-scale apply to --to vdb only");
  auto store = Store::open(a.store);
  export_atoms(*store, a.to, a.output, a.force);
  if (g.quiet) return;
  if (a.to == "vtu" || a.to == "xdmf") {
    MeshInfo mi;
    read_mesh_info(*store, mi);
    fmt::print("exported {} atoms, {} tets and {} surface triangles to {} ({}{})\n", store->meta().atoms, mi.tets,
               mi.triangles, a.output, a.to, a.to == "xdmf" ? ", data in " + xdmf_heavy_path(a.output) : "");
  } else {
    fmt::print("exported {} atoms to {} ({})\n", store->meta().atoms, a.output, a.to);
  }
}

}  // namespace

Command add_export(CLI::App& app, const GlobalOptions& g) {
  auto a = std::make_shared<ExportArgs>();
  auto* sub = app.add_subcommand(
      "export",
      "Write the atoms of a store as a LAMMPS dump, extended XYZ or H5MD file, its mesh as VTU or XDMF, or "
      "density grids as OpenVDB");
  sub->add_option("store", a->store, "Store (.h5)")->required();
  sub->add_option("--to", a->to,
                  "lammps-dump, extxyz, h5md (atoms), vtu (tets + surface triangles in one VTK grid) or xdmf "
                  "(FILE.xmf + FILE.xmf.h5, ParaView), vdb (sparse float grids: density, per-species densities, defect "
                  "channels; Blender, Houdini, ParaView)")
      ->required();
  sub->add_option("-o,--output", a->output, "Output file (.xmf for xdmf)")->required();
  sub->add_flag("--force", a->force, "Overwrite an existing output");
  auto* voxel = sub->add_option("--voxel", a->vdb.voxel,
                                "vdb: voxel edge (default: half the median nearest-neighbour distance)")
                    ->check(CLI::PositiveNumber);
  auto* grids = sub->add_option("--grids", a->vdb.grids,
                                "vdb: comma list of grids: density, density_SPECIES, defect_* channels, store "
                                "scalars (default: density, per-species densities, every defect channel)");
  auto* scale = sub->add_option("--radius-scale", a->vdb.radius_scale,
                                "vdb: Gaussian sigma as a multiple of half the median nearest-neighbour distance")
                    ->capture_default_str()
                    ->check(CLI::PositiveNumber);
  return {sub, [a, &g, voxel, grids, scale] {
            a->vdb_options = voxel->count() + grids->count() + scale->count() > 0;
            execute(*a, g);
          }};
}

}  // namespace mvis
