/// @file cmd_export.cpp
/// @brief `mvis export STORE --to FORMAT -o FILE`: the atoms (LAMMPS dump,
/// extended XYZ, H5MD) or the mesh (VTU, XDMF) of a store.
#include <CLI/CLI.hpp>
#include <fmt/format.h>

#include <memory>
#include <string>

#include "io/export.h"
#include "io/mesh.h"
#include "io/mesh_export.h"
#include "io/store.h"
#include "tools/cli_common.h"
#include "tools/commands.h"

namespace mvis {

namespace {

struct ExportArgs {
  std::string store, to, output;
  bool force = false;
};

void execute(const ExportArgs& a, const GlobalOptions& g) {
  const auto lock = lock_store(a.store, FileLock::Mode::Shared, "export");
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
      "export", "Write the atoms of a store as a LAMMPS dump, extended XYZ or H5MD file, or its mesh as VTU or XDMF");
  sub->add_option("store", a->store, "Store (.h5)")->required();
  sub->add_option("--to", a->to,
                  "lammps-dump, extxyz, h5md (atoms), vtu (tets + surface triangles in one VTK grid) or xdmf "
                  "(FILE.xmf + FILE.xmf.h5, ParaView)")
      ->required();
  sub->add_option("-o,--output", a->output, "Output file (.xmf for xdmf)")->required();
  sub->add_flag("--force", a->force, "Overwrite an existing output");
  return {sub, [a, &g] { execute(*a, g); }};
}

}  // namespace mvis
