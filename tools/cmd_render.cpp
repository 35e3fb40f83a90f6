/// @file cmd_render.cpp
/// @brief `mvis render STORE -o IMAGE.png`: the options; building the scene
/// and rendering it is render_cmd.h.
#include <CLI/CLI.hpp>

#include <memory>

#include "stream/comm.h"
#include "tools/cli_common.h"
#include "tools/commands.h"
#include "tools/render_cmd.h"

namespace mvis {

namespace {

void execute(RenderCommand& rc, const GlobalOptions& g) {
  rc.mem = g.mem_bytes;
  rc.quiet = g.quiet;
  // under mpirun rank 0 holds the lock for the job (the CPU modes render
  // on every rank, render_cmd.cpp)
  std::unique_ptr<FileLock> lock;
  on_root(world(), [&] { lock = lock_store(rc.store, FileLock::Mode::Shared, "render"); });
  run_render(rc);
}

}  // namespace

Command add_render(CLI::App& app, const GlobalOptions& g) {
  auto rc = std::make_shared<RenderCommand>();
  auto* sub = app.add_subcommand(
      "render",
      "Render a store to a PNG in one of five modes: volume-surface, xray (CPU), volume, surface, atoms (GL)");
  sub->add_option("store", rc->store, "Store (.h5) after mvis prep")->required();
  sub->add_option("-o,--output", rc->output, "Output PNG; the effective scene goes beside it as IMAGE.scene.toml")
      ->required();
  sub->add_option("--mode", rc->mode,
                  "volume-surface (default) or xray on the CPU; volume, surface or atoms on GL (OSMesa)");
  sub->add_option("--scene", rc->scene_file, "TOML scene file (every parameter; options below override it)");
  sub->add_option("--size", rc->size, "Image size WIDTHxHEIGHT (default 1280x960)");
  sub->add_option("--tile", rc->tile,
                  "Rows rendered and written at a time (default 256; fewer where --mem asks): memory does not "
                  "grow with the image");
  sub->add_option("--view", rc->view,
                  "Camera preset: iso (default), +x, -x, +y, -y, +z, -z (looking from there)");
  sub->add_option("--azimuth", rc->azimuth, "Degrees around the up axis, after the preset and auto-fit");
  sub->add_option("--elevation", rc->elevation, "Degrees towards the up axis");
  sub->add_option("--fov", rc->fov, "Vertical field of view in degrees (default 30)");
  sub->add_flag("--ortho", rc->ortho, "Orthographic projection");
  sub->add_option("--zoom", rc->zoom, "Closer (> 1) or further (< 1) than the auto-fit");
  sub->add_option("--eye", rc->eye, "Explicit camera position x,y,z (with --target and --up)");
  sub->add_option("--target", rc->target, "Point looked at x,y,z");
  sub->add_option("--up", rc->up, "Up direction x,y,z");
  sub->add_option("--color-by", rc->color_by,
                  "auto (default: defects when the store has defect values, else species), defects (the "
                  "paper's colour formula), species, a defect channel (defect_scalar, defect_positional, ...), "
                  "a structure channel (cna, acna: OVITO's colours per type, with a legend naming them; csp) "
                  "or a store scalar, through the colour map; a channel colours the atoms mode's balls too");
  sub->add_option("--mesh", rc->mesh,
                  "simplified (default: the simplify stage's tets when lossless for this colouring, else the full "
                  "mesh) or full");
  sub->add_option("--colormap", rc->colormap, "viridis (default), inferno, coolwarm, grey");
  sub->add_option("--range", rc->range, "Colour map range lo,hi (default: the channel's min and max)");
  sub->add_option("--density", rc->density, "Scales every volume opacity (default 1)");
  sub->add_option("--cut", rc->cuts,
                  "Cut plane px,py,pz,nx,ny,nz: removes the side the normal points to, showing the cut face "
                  "as surface (repeat for several)");
  sub->add_flag("--no-surface", rc->no_surface, "Volume only");
  sub->add_flag("--no-clear-skip", rc->no_clear_skip,
                "CPU volume modes: set up every tet, also those the transfer function makes fully transparent "
                "(skipped by default: the image is the same; for comparisons)");
  sub->add_flag("--flat", rc->flat, "Flat shading (face normals) instead of smooth");
  sub->add_option("--xray-map", rc->xray_map, "XRAY: linear (path length / max, default) or beer-lambert");
  sub->add_option("--mu", rc->mu, "XRAY beer-lambert attenuation, 1/A (default 0.02)");
  sub->add_option("--xray-max", rc->xray_max,
                  "XRAY linear: the path length shown fully dark (default: the sample's diagonal)");
  sub->add_option("--orbit", rc->orbit, "Turntable: N frames IMAGE-0000.png ... around the up axis");
  sub->add_option("--views", rc->views,
                  "TOML file of [[view]] cameras: one image IMAGE-0000.png ... each, in one pass (set-up kept)");
  sub->add_flag("--no-legend", rc->no_legend, "Leave out the colour legend");
  sub->add_flag("--wrap", rc->wrap,
                "Atoms mode, periodic cell: draw every periodic image of an atom whose ball reaches into the "
                "cell, cut flat at the cell faces (default: each atom once, wrapped into the cell)");
  sub->add_option("--exr", rc->exr,
                  "Also write float RGBA (premultiplied, no background) and Z (distance to the first material) "
                  "to this OpenEXR file (CPU modes)");
  sub->add_flag("--force", rc->force, "Overwrite existing images and scene files");
  return {sub, [rc, &g] { execute(*rc, g); }, true};
}

}  // namespace mvis
