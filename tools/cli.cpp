#include "tools/cli.h"

#include <CLI/CLI.hpp>
#include <fmt/format.h>
#include <tbb/global_control.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <memory>
#include <optional>
#include <thread>

#include "io/crystal.h"
#include "io/error.h"
#include "io/defects.h"
#include "io/export.h"
#include "io/mesh_export.h"
#include "io/text_numbers.h"
#include "io/progress.h"
#include "io/reader.h"
#include "io/store.h"
#include "io/temp_files.h"
#include "io/text_numbers.h"
#include "partition/import.h"
#include "stream/reduce.h"
#include "tools/gen.h"
#include "tools/render_cmd.h"
#include "tools/stats.h"
#include "io/json.h"
#include "io/mesh.h"
#include "prep/defects.h"
#include "prep/prep.h"

#ifndef MVIS_VERSION
#define MVIS_VERSION "0.0.0"
#endif

namespace mvis {

namespace {

struct Global {
  int threads = 0;
  std::string mem = "2G";
  bool quiet = false;
};


int64_t parse_frame(const std::string& s) {
  if (s == "first") return 0;
  if (s == "last") return -1;
  try {
    size_t used = 0;
    long long v = std::stoll(s, &used);
    if (used == s.size() && v >= 0) return v;
  } catch (const std::exception&) {
  }
  throw UsageError(fmt::format("--frame: '{}' is not a frame (use a 0-based number, first or last)", s));
}

double box_volume(const Box& b) { return std::abs(det(b.edges)); }

void json_vec(JsonWriter& j, const Vec3& v) {
  j.begin_array();
  for (double x : v) j.value(x);
  j.end_array();
}

void json_box(JsonWriter& j, const Box& b) {
  j.begin_object();
  j.key("origin");
  json_vec(j, b.origin);
  j.key("edges").begin_array();
  for (const auto& e : b.edges) json_vec(j, e);
  j.end_array();
  j.key("periodic").begin_array();
  for (bool p : b.periodic) j.value(p);
  j.end_array();
  j.key("triclinic").value(!b.is_orthogonal());
  j.key("defined").value(b.defined);
  j.end_object();
}

std::string box_text(const Box& b) {
  if (!b.defined) return "none in the input (non-periodic; the atoms' bounds are used)";
  std::string s = fmt::format("origin ({:g}, {:g}, {:g}), ", b.origin[0], b.origin[1], b.origin[2]);
  if (b.is_orthogonal())
    s += fmt::format("orthogonal {:g} x {:g} x {:g}", b.edges[0][0], b.edges[1][1], b.edges[2][2]);
  else
    s += fmt::format("triclinic a=({:g},{:g},{:g}) b=({:g},{:g},{:g}) c=({:g},{:g},{:g})", b.edges[0][0],
                     b.edges[0][1], b.edges[0][2], b.edges[1][0], b.edges[1][1], b.edges[1][2], b.edges[2][0],
                     b.edges[2][1], b.edges[2][2]);
  s += fmt::format(", periodic {}{}{}", b.periodic[0] ? 'p' : 'f', b.periodic[1] ? 'p' : 'f',
                   b.periodic[2] ? 'p' : 'f');
  return s;
}

struct InfoData {
  std::string file, kind;
  uint64_t atoms = 0;
  size_t bricks = 0;
  Vec3 lo{}, hi{};
  Box box;
  std::vector<std::pair<std::string, uint64_t>> species;
  std::vector<std::string> scalars;
  std::map<std::string, StageStatus> stages;
  std::optional<CrystalSpec> crystal;
  int64_t timestep = 0;
  std::string units;
  std::string params;
  std::optional<MeshInfo> mesh;
  std::optional<DefectInfo> defects;
  /// per channel: atoms at exactly 0, then 10 bins over (0, 1] of the
  /// normalised value
  std::vector<std::pair<std::string, std::array<uint64_t, 11>>> defect_hist;
};

/// Adds to the histogram of a normalised channel: [0] = exactly zero, [1..10] = (0,0.1], ..., (0.9,1].
void histogram01(const float* v, size_t n, std::array<uint64_t, 11>& h) {
  for (size_t i = 0; i < n; ++i) {
    const float x = v[i];
    if (x <= 0) {
      ++h[0];
      continue;
    }
    const int bin = std::clamp(static_cast<int>(std::ceil(x * 10.0f)), 1, 10);
    ++h[static_cast<size_t>(bin)];
  }
}

void print_info(const InfoData& d, bool json) {
  if (json) {
    JsonWriter j;
    j.begin_object();
    j.key("file").value(d.file);
    j.key("kind").value(d.kind);
    j.key("atoms").value(d.atoms);
    j.key("bricks").value(static_cast<uint64_t>(d.bricks));
    j.key("bounds").begin_array();
    json_vec(j, d.lo);
    json_vec(j, d.hi);
    j.end_array();
    j.key("box");
    json_box(j, d.box);
    j.key("species").begin_object();
    for (const auto& [n, c] : d.species) j.key(n).value(c);
    j.end_object();
    j.key("scalars").begin_array();
    for (const auto& s : d.scalars) j.value(s);
    j.end_array();
    j.key("stages").begin_object();
    for (const auto& [n, s] : d.stages) j.key(n).value(to_string(s));
    j.end_object();
    j.key("timestep").value(d.timestep);
    j.key("units").value(d.units);
    if (d.mesh) {
      const MeshInfo& m = *d.mesh;
      j.key("mesh").begin_object();
      j.key("tets").value(m.tets);
      j.key("surface_triangles").value(m.triangles);
      j.key("volume").value(m.volume);
      j.key("surface_area").value(m.area);
      j.key("volume_fraction").value(m.volume / box_volume(d.box));
      j.key("alpha").value(std::isfinite(m.alpha) ? fmt::format("{}", m.alpha) : std::string("none"));
      j.key("alpha_rule").value(m.alpha_rule);
      j.key("halo").value(m.halo);
      j.key("dropped_duplicates").value(m.dropped);
      j.end_object();
    }
    if (d.defects) {
      const DefectInfo& x = *d.defects;
      j.key("defects").begin_object();
      j.key("crystal").value(x.crystal);
      j.key("lnr").value(x.lnr);
      j.key("tolerance").value(x.tolerance);
      j.key("multipliers").begin_array();
      for (double v : {x.mult_positional, x.mult_extra, x.mult_vacancy}) j.value(v);
      j.end_array();
      j.key("nonzero").value(x.flagged);
      j.key("histograms").begin_object();
      for (const auto& [name, h] : d.defect_hist) {
        j.key(name).begin_array();
        for (uint64_t c : h) j.value(c);
        j.end_array();
      }
      j.end_object();
      j.end_object();
    }
    if (d.crystal) {
      j.key("crystal").begin_object();
      j.key("name").value(d.crystal->name);
      j.key("sites").value(static_cast<uint64_t>(d.crystal->basis.size()));
      j.key("primitive").begin_array();
      for (const auto& e : d.crystal->primitive) json_vec(j, e);
      j.end_array();
      j.key("origin");
      json_vec(j, d.crystal->origin);
      j.end_object();
    }
    j.end_object();
    fmt::print("{}\n", j.str());
    return;
  }
  fmt::print("file:      {} ({})\n", d.file, d.kind);
  fmt::print("atoms:     {}\n", d.atoms);
  if (d.kind == "store") fmt::print("bricks:    {}\n", d.bricks);
  fmt::print("bounds:    [{:g}, {:g}, {:g}] .. [{:g}, {:g}, {:g}]\n", d.lo[0], d.lo[1], d.lo[2], d.hi[0], d.hi[1],
             d.hi[2]);
  fmt::print("box:       {}\n", box_text(d.box));
  std::string sp;
  for (const auto& [n, c] : d.species) sp += fmt::format("{}{} {}", sp.empty() ? "" : ", ", n, c);
  fmt::print("species:   {}\n", sp);
  fmt::print("scalars:   {}\n", d.scalars.empty() ? "(none)" : fmt::format("{}", fmt::join(d.scalars, ", ")));
  fmt::print("timestep:  {}{}\n", d.timestep, d.units.empty() ? "" : ", units " + d.units);
  if (d.crystal)
    fmt::print("crystal:   {} ({} basis sites, a = {:g} {:g} {:g})\n", d.crystal->name, d.crystal->basis.size(),
               norm(d.crystal->primitive[0]), norm(d.crystal->primitive[1]), norm(d.crystal->primitive[2]));
  if (d.kind == "store") {
    std::string st;
    for (const auto& [n, s] : d.stages) st += fmt::format("{}{} {}", st.empty() ? "" : ", ", n, to_string(s));
    fmt::print("stages:    {}\n", st);
  }
  if (d.mesh) {
    const MeshInfo& m = *d.mesh;
    fmt::print("mesh:      {} tets, {} surface triangles\n", m.tets, m.triangles);
    fmt::print("volume:    {:.6g} A^3 ({:.4g} of the box; porosity {:.4g})\n", m.volume, m.volume / box_volume(d.box),
               1 - m.volume / box_volume(d.box));
    fmt::print("surface:   {:.6g} A^2 ({:.4g} A^-1 per solid volume)\n", m.area, m.area / m.volume);
    fmt::print("alpha:     {} ({}), halo {:.4g} A\n", std::isfinite(m.alpha) ? fmt::format("{:.6g} A", m.alpha) : "none",
               m.alpha_rule, m.halo);
    if (m.dropped) fmt::print("dropped:   {} coincident atoms (--merge-duplicates)\n", m.dropped);
  }
  if (d.defects) {
    const DefectInfo& x = *d.defects;
    fmt::print("defects:   against {}, LNR {:.4g} A, tolerance {:.4g} A, multipliers {:g},{:g},{:g}; {} atoms non-zero\n",
               x.crystal, x.lnr, x.tolerance, x.mult_positional, x.mult_extra, x.mult_vacancy, x.flagged);
    fmt::print("           normalised value histograms: =0 | (0,.1] (.1,.2] ... (.9,1]\n");
    for (const auto& [name, h] : d.defect_hist) {
      std::string row = fmt::format("  {:<12} {} |", name, h[0]);
      for (size_t b = 1; b < h.size(); ++b) row += fmt::format(" {}", h[b]);
      fmt::print("{}\n", row);
    }
  }
}

InfoData info_store(const std::string& path) {
  auto store = Store::open(path);
  const StoreMeta& m = store->meta();
  InfoData d;
  d.file = path;
  d.kind = "store";
  d.atoms = m.atoms;
  d.bricks = store->bricks().size();
  d.lo = m.bounds_lo;
  d.hi = m.bounds_hi;
  d.box = m.box;
  for (size_t i = 0; i < m.species.size(); ++i) d.species.push_back({m.species[i].name, m.species_count.at(i)});
  d.scalars = m.scalar_names;
  d.stages = store->stages();
  d.crystal = m.crystal;
  d.timestep = m.timestep;
  d.units = m.units;
  d.params = m.params_json;
  MeshInfo mi;
  if (read_mesh_info(*store, mi)) d.mesh = mi;
  DefectInfo di;
  if (read_defect_info(*store, di)) {
    d.defects = di;
    for (const char* c : {"positional", "vacancy", "extra", "scalar"}) {
      std::array<uint64_t, 11> h{};
      visit_defect_channel(*store, std::string(c) + (std::string(c) == "scalar" ? "" : "_norm"),
                           [&](const float* v, size_t n) { histogram01(v, n, h); });
      d.defect_hist.push_back({c, h});
    }
  }
  return d;
}

InfoData info_input(const std::string& path, const ReadOptions& ro) {
  auto r = open_reader(path, ro);
  InfoData d;
  d.file = path;
  d.kind = r->format();
  const double inf = std::numeric_limits<double>::infinity();
  d.lo = {inf, inf, inf};
  d.hi = {-inf, -inf, -inf};
  std::vector<uint64_t> counts;
  Progress prog("info: reading", r->header().atoms, "atoms");
  r->stream([&](const AtomBatch& b, uint64_t) {
    for (size_t i = 0; i < b.size(); ++i) {
      const size_t s = static_cast<size_t>(b.species[i]);
      if (s >= counts.size()) counts.resize(s + 1, 0);
      ++counts[s];
      for (int a = 0; a < 3; ++a) {
        d.lo[a] = std::min(d.lo[a], b.position[3 * i + a]);
        d.hi[a] = std::max(d.hi[a], b.position[3 * i + a]);
      }
    }
    d.atoms += b.size();
    prog.update(d.atoms);
  });
  prog.finish();
  SpeciesTable final_table;
  auto remap = r->final_species_order(final_table);
  std::vector<uint64_t> fc(final_table.size(), 0);
  for (size_t i = 0; i < counts.size(); ++i) fc[remap[i]] += counts[i];
  for (size_t i = 0; i < final_table.size(); ++i) d.species.push_back({final_table[i].name, fc[i]});
  d.box = r->header().box;
  d.scalars = r->header().scalar_names;
  d.timestep = r->header().timestep;
  d.units = r->header().units;
  return d;
}

}  // namespace

int run_cli(int argc, char** argv) {
  CLI::App app{"mvis: atoms to tetrahedral volume, surface and defect renderings, out of core.\n"
               "Run 'mvis help COMMAND' for the options of one command."};
  app.name("mvis");
  app.set_version_flag("--version", std::string("mvis ") + MVIS_VERSION);
  app.fallthrough();
  app.require_subcommand(0, 1);
  Global g;
  app.add_option("--threads", g.threads, "Worker threads (0 = all cores)")->check(CLI::NonNegativeNumber);
  app.add_option("--mem", g.mem, "Memory budget, e.g. 512M, 2G")->capture_default_str();
  app.add_flag("--quiet,-q", g.quiet, "No progress output");
  app.set_config("--config", "", "Read options from a TOML file ([import] brick-atoms = ..., ...)");

  // help
  std::string help_cmd;
  auto* help = app.add_subcommand("help", "Show help for mvis or one command");
  help->add_option("command", help_cmd, "Command to describe");

  // gen
  GenOptions gen;
  std::string gen_species;
  auto* gen_cmd = app.add_subcommand(
      "gen", "Generate a sample (the paper's ten datasets or a plain lattice) with its crystal spec and ground truth");
  gen_cmd->add_option("sample", gen.kind, "Sample name (see the list below)")->required();
  gen_cmd->add_option("-o,--output", gen.output, "Output file (.gz compresses text; .h5 selects H5MD)")->required();
  gen_cmd->add_option("--atoms,-n", gen.atoms, "Number of atoms (default: the sample's, the paper's size)")
      ->check(CLI::PositiveNumber);
  gen_cmd->add_option("--seed", gen.seed, "Random seed")->capture_default_str();
  gen_cmd->add_option("--format", gen.format, "lammps-dump, extxyz or h5md (default: from the file name)");
  gen_cmd->add_option("--lattice", gen.lattice, "Lattice constant in Angstrom (plain lattices; random: mean spacing)");
  gen_cmd->add_option("--species", gen_species, "Element(s) to use, comma separated (plain lattices; rocksalt: cation,anion)");
  gen_cmd->add_flag("--force", gen.force, "Overwrite existing outputs");
  gen_cmd->footer(gen_help());

  // prep
  PrepOptions prep;
  auto* prep_cmd = app.add_subcommand("prep", "Tetrahedralize a store and extract its surface (stages tetra, surface)");
  prep_cmd->add_option("store", prep.store, "Brick store made by mvis import")->required();
  prep_cmd->add_option("--alpha", prep.alpha,
                       "Drop tets with circumradius > R: auto (2 x median nearest-neighbour distance), none "
                       "(keep the convex hull) or R in Angstrom")
      ->capture_default_str();
  prep_cmd->add_flag("--merge-duplicates", prep.merge_duplicates,
                     "Drop coincident atoms (all but the lowest id) instead of stopping");
  prep_cmd->add_flag("--keep-work", prep.keep_work, "Keep the per-brick results in STORE.prep/ after the merge");
  prep_cmd->add_option("--halo", prep.halo,
                       "Starting halo width in Angstrom, at least 2 x alpha (default: chosen from a sample of "
                       "the store; bricks that need more widen, so the mesh does not depend on it)")
      ->check(CLI::PositiveNumber);
  DefectOptions defects;
  std::string defect_mult;
  bool no_defects = false;
  prep_cmd->add_option("--crystal", defects.crystal,
                       "Crystal spec for the defects stage (.toml or a POSCAR unit cell); default: the store's own "
                       "(import --crystal). Without any, the defects stage is skipped");
  prep_cmd->add_option("--lnr", defects.lnr,
                       "Local neighbourhood radius in Angstrom (default: the longest primitive vector)")
      ->check(CLI::PositiveNumber);
  prep_cmd->add_option("--defect-tolerance", defects.tolerance,
                       "A neighbour within this many Angstrom of a perfect-crystal site occupies it (default: 0.3 x "
                       "the nearest site distance; below half of it)")
      ->check(CLI::PositiveNumber);
  prep_cmd->add_option("--defect-multipliers", defect_mult,
                       "P,E,V: weights of the positional, extra-atom and vacancy channels in the combined scalar "
                       "(default 1,1,1)");
  bool prep_json = false;
  prep_cmd->add_flag("--json", prep_json,
                     "Print the report as JSON (mesh, defects and the seconds of each phase) instead of text");
  prep_cmd->add_flag("--no-defects", no_defects, "Skip the defects stage even when a crystal spec is known");
  std::string defect_from;
  prep_cmd->add_option("--defect-from", defect_from,
                       "COLUMN[,COLUMN,COLUMN]: take the positional, extra-atom and vacancy channels from store "
                       "scalars (amorphous samples; e.g. species_value from import --scalar), normalised by their "
                       "range");
  prep_cmd->add_flag("--fit-orientation", defects.fit_orientation,
                     "Per atom, remove the local lattice rotation (fitted on its matched neighbours) before "
                     "measuring offsets, so rotated grains and bent crystals are not flagged");
  prep_cmd->add_option("--crystal-orientation", defects.orientation,
                       "auto: fit the rotation of the crystal in the sample (on atoms near its middle); given: use "
                       "the spec's (default: what import --crystal-orientation chose)");

  // import
  ImportOptions imp;
  std::string imp_frame = "first", imp_types;
  auto* imp_cmd = app.add_subcommand("import", "Partition an atom file into an HDF5 brick store");
  imp_cmd->add_option("input", imp.input, "Input atom file (LAMMPS dump or data, extended XYZ, POSCAR; plain or .gz)")
      ->required();
  imp_cmd->add_option("-o,--output", imp.output, "Output store (.h5)")->required();
  imp_cmd->add_option("--brick-atoms", imp.brick_atoms, "Target atoms per brick")->capture_default_str();
  imp_cmd->add_option("--format", imp.read.format, "Input format: auto, lammps-dump, lammps-data, extxyz, poscar, cif, h5md, pos, epos, apt, mvis-text")
      ->capture_default_str();
  imp_cmd->add_option("--atom-style", imp.read.atom_style,
                      "LAMMPS data file atom style when its Atoms line names none: atomic, charge, full, molecular");
  imp_cmd->add_option("--frame", imp_frame, "Frame of a multi-frame file: 0-based index, first or last")
      ->capture_default_str();
  imp_cmd->add_option("--types", imp_types, "Element names of LAMMPS types 1,2,... e.g. Cu,Ni");
  imp_cmd->add_option("--tmp", imp.tmp_dir, "Directory for the temporary spill (default: beside the output)");
  imp_cmd->add_flag("--force", imp.force, "Overwrite an existing store");
  std::string imp_mask, imp_scalar, imp_crystal, imp_orient, imp_origin;
  std::vector<int> imp_repeat;
  imp_cmd->add_option("--repeat", imp_repeat, "CIF: unit cells along a, b, c (NX NY NZ)")->expected(3);
  std::string imp_reduce;
  imp_cmd->add_option("--reduce", imp_reduce,
                      "DIST[:FRACTION]: keep boundary atoms, atoms with another species within DIST, and a uniform "
                      "sample (default 0.05) of the rest");
  imp_cmd->add_option("--ranges", imp.read.ranges, "Atom probe: .rng or .rrng range file for .pos/.epos input");
  imp_cmd->add_flag("--drop-unranged", imp.read.drop_unranged,
                    "Atom probe: leave out ions outside every range (else species 'unranged')");
  imp_cmd->add_option("--crystal", imp_crystal, "Crystal spec: a .toml spec or a POSCAR/.vasp unit cell");
  imp_cmd->add_option("--crystal-orientation", imp_orient,
                      "Rotation of the lattice, rows 'a,b,c;d,e,f;g,h,i', or auto (fitted by the defects stage)");
  imp_cmd->add_option("--crystal-origin", imp_origin, "Position of the lattice origin in the sample: x,y,z");
  imp_cmd->add_option("--mask", imp_mask, "Species to leave out, comma separated (e.g. As)");
  imp_cmd->add_option("--scalar", imp_scalar,
                      "Per-species value stored as scalar 'species_value', e.g. Ga=0,In=1 (others 0)");

  // info
  std::string info_file, info_frame = "first", info_types, info_format = "auto", info_style;
  bool info_json = false;
  auto* info_cmd = app.add_subcommand("info", "Describe a store or an input file");
  info_cmd->add_option("file", info_file, "Store (.h5) or input atom file")->required();
  info_cmd->add_flag("--json", info_json, "Machine-readable output");
  info_cmd->add_option("--frame", info_frame, "Frame of a multi-frame input")->capture_default_str();
  info_cmd->add_option("--types", info_types, "Element names of LAMMPS types 1,2,...");
  info_cmd->add_option("--format", info_format, "Input format: auto, lammps-dump, lammps-data, extxyz, poscar, cif, h5md, pos, epos, apt, mvis-text")
      ->capture_default_str();
  info_cmd->add_option("--atom-style", info_style, "LAMMPS data file atom style when its Atoms line names none");
  std::string info_ranges;
  bool info_drop = false;
  info_cmd->add_option("--ranges", info_ranges, "Atom probe: .rng or .rrng range file");
  info_cmd->add_flag("--drop-unranged", info_drop, "Atom probe: leave out unranged ions");

  // export
  std::string exp_store, exp_to, exp_out;
  bool exp_force = false;
  auto* exp_cmd = app.add_subcommand(
      "export", "Write the atoms of a store as a LAMMPS dump, extended XYZ or H5MD file, or its mesh as VTU or XDMF");
  exp_cmd->add_option("store", exp_store, "Store (.h5)")->required();
  exp_cmd->add_option("--to", exp_to,
                      "lammps-dump, extxyz, h5md (atoms), vtu (tets + surface triangles in one VTK grid) or xdmf "
                      "(FILE.xmf + FILE.xmf.h5, ParaView)")
      ->required();
  exp_cmd->add_option("-o,--output", exp_out, "Output file (.xmf for xdmf)")->required();
  exp_cmd->add_flag("--force", exp_force, "Overwrite an existing output");

  // render
  RenderCommand rc;
  auto* render_cmd = app.add_subcommand("render", "Render a store to a PNG in one of five modes: volume-surface, xray (CPU), volume, surface, atoms (GL)");
  render_cmd->add_option("store", rc.store, "Store (.h5) after mvis prep")->required();
  render_cmd->add_option("-o,--output", rc.output, "Output PNG; the effective scene goes beside it as IMAGE.scene.toml")
      ->required();
  render_cmd->add_option("--mode", rc.mode, "volume-surface (default) or xray on the CPU; volume, surface or atoms on GL (OSMesa)");
  render_cmd->add_option("--scene", rc.scene_file, "TOML scene file (every parameter; options below override it)");
  render_cmd->add_option("--size", rc.size, "Image size WIDTHxHEIGHT (default 1280x960)");
  render_cmd->add_option("--tile", rc.tile, "Rows rendered and written at a time (default 256): memory does not grow with the image");
  render_cmd->add_option("--view", rc.view, "Camera preset: iso (default), +x, -x, +y, -y, +z, -z (looking from there)");
  render_cmd->add_option("--azimuth", rc.azimuth, "Degrees around the up axis, after the preset and auto-fit");
  render_cmd->add_option("--elevation", rc.elevation, "Degrees towards the up axis");
  render_cmd->add_option("--fov", rc.fov, "Vertical field of view in degrees (default 30)");
  render_cmd->add_flag("--ortho", rc.ortho, "Orthographic projection");
  render_cmd->add_option("--zoom", rc.zoom, "Closer (> 1) or further (< 1) than the auto-fit");
  render_cmd->add_option("--eye", rc.eye, "Explicit camera position x,y,z (with --target and --up)");
  render_cmd->add_option("--target", rc.target, "Point looked at x,y,z");
  render_cmd->add_option("--up", rc.up, "Up direction x,y,z");
  render_cmd->add_option("--color-by", rc.color_by,
                         "auto (default: defects when the store has defect values, else species), defects (the "
                         "paper's colour formula), species, a defect channel (defect_scalar, defect_positional, ...) "
                         "or a store scalar, through the colour map");
  render_cmd->add_option("--colormap", rc.colormap, "viridis (default), inferno, coolwarm, grey");
  render_cmd->add_option("--range", rc.range, "Colour map range lo,hi (default: the channel's min and max)");
  render_cmd->add_option("--density", rc.density, "Scales every volume opacity (default 1)");
  render_cmd->add_option("--cut", rc.cuts,
                         "Cut plane px,py,pz,nx,ny,nz: removes the side the normal points to, showing the cut face "
                         "as surface (repeat for several)");
  render_cmd->add_flag("--no-surface", rc.no_surface, "Volume only");
  render_cmd->add_flag("--flat", rc.flat, "Flat shading (face normals) instead of smooth");
  render_cmd->add_option("--xray-map", rc.xray_map, "XRAY: linear (path length / max, default) or beer-lambert");
  render_cmd->add_option("--mu", rc.mu, "XRAY beer-lambert attenuation, 1/A (default 0.02)");
  render_cmd->add_option("--xray-max", rc.xray_max, "XRAY linear: the path length shown fully dark (default: the sample's diagonal)");
  render_cmd->add_option("--orbit", rc.orbit, "Turntable: N frames IMAGE-0000.png ... around the up axis");
  render_cmd->add_flag("--no-legend", rc.no_legend, "Leave out the colour legend");
  render_cmd->add_option("--exr", rc.exr,
                         "Also write float RGBA (premultiplied, no background) and Z (distance to the first material) "
                         "to this OpenEXR file (CPU modes)");
  render_cmd->add_flag("--force", rc.force, "Overwrite existing images and scene files");

  // stats
  std::string stats_store, stats_plot;
  int stats_bins = 40;
  bool stats_json_out = false, stats_force = false;
  auto* stats_cmd = app.add_subcommand("stats", "Distribution of every defect channel, as text, JSON or a PNG plot");
  stats_cmd->add_option("store", stats_store, "Store (.h5) with defect values (mvis prep --crystal)")->required();
  stats_cmd->add_option("--bins", stats_bins,
                        "Histogram bins over [min, max] (default 40); whole-number channels with a smaller range "
                        "get one bin per value");
  stats_cmd->add_option("--plot", stats_plot, "Write the histograms (logarithmic counts) to this PNG");
  stats_cmd->add_flag("--json", stats_json_out, "Machine-readable output");
  stats_cmd->add_flag("--force", stats_force, "Overwrite an existing plot");

  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForVersion& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    throw UsageError(fmt::format("{} (see 'mvis help')", e.what()));
  }

  Progress::set_quiet(g.quiet);
  const uint64_t mem = parse_size(g.mem, "--mem");
  const int threads = g.threads > 0 ? g.threads : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  tbb::global_control tbb_threads(tbb::global_control::max_allowed_parallelism, static_cast<size_t>(threads));

  if (app.got_subcommand(help) || app.get_subcommands().empty()) {
    if (help_cmd.empty()) {
      // App::help() would describe the selected subcommand ("help" itself).
      fmt::print("{}", app.get_formatter()->make_help(&app, "mvis", CLI::AppFormatMode::Normal));
      return 0;
    }
    for (auto* sc : app.get_subcommands({})) {
      if (sc->get_name() == help_cmd) {
        fmt::print("{}", sc->help());
        return 0;
      }
    }
    throw UsageError(fmt::format("help: unknown command '{}'", help_cmd));
  }

  if (app.got_subcommand(gen_cmd)) {
    gen.species = split_commas(gen_species);
    gen.mem_bytes = mem;
    GenReport r = generate(gen);
    if (!g.quiet) {
      fmt::print("wrote {} atoms of {} to {} ({}, box {:.2f} x {:.2f} x {:.2f} A)\n", r.atoms, gen.kind, gen.output,
                 r.format, r.size[0], r.size[1], r.size[2]);
      if (!r.crystal_path.empty()) fmt::print("crystal spec: {}\n", r.crystal_path);
      if (!r.truth_path.empty())
        fmt::print("ground truth: {} (displaced {}, interstitial {}, substitutional {}, vacancy-neighbour {}, "
                   "surface {}; {} empty sites)\n",
                   r.truth_path, r.defects[0], r.defects[1], r.defects[2], r.defects[3], r.defects[4], r.vacancies);
    }
    return 0;
  }

  if (app.got_subcommand(prep_cmd)) {
    prep.mem_bytes = mem;
    defects.store = prep.store;
    defects.mem_bytes = mem;
    defects.keep_work = prep.keep_work;
    if (!defect_mult.empty()) {
      const auto m = split_commas(defect_mult);
      std::array<double, 3> v{};
      if (m.size() != 3 || !parse_double(m[0], v[0]) || !parse_double(m[1], v[1]) || !parse_double(m[2], v[2]))
        throw UsageError(fmt::format("--defect-multipliers: '{}' is not three numbers P,E,V", defect_mult));
      defects.mult_positional = v[0];
      defects.mult_extra = v[1];
      defects.mult_vacancy = v[2];
    }
    defects.from_columns = split_commas(defect_from);
    // the crystal spec, checked before the long tetra stage
    const bool want_defects = !no_defects && (!defects.crystal.empty() || !defects.from_columns.empty() ||
                                              Store::open(prep.store)->meta().crystal);
    if (!defects.crystal.empty() && no_defects) throw UsageError("--crystal and --no-defects contradict each other");
    if (!defects.crystal.empty()) read_crystal(defects.crystal);
    const PrepReport r = run_prep(prep);
    const PrepTimes& t = r.times;
    if (!g.quiet && !prep_json) {
      if (r.already_done) fmt::print("{}: tetra and surface already done with these settings\n", prep.store);
      fmt::print("{}: {} tets, {} surface triangles, volume {:.6g} A^3, area {:.6g} A^2 ({} bricks, {} reused, "
                 "{} widened halos)\n",
                 prep.store, r.mesh.tets, r.mesh.triangles, r.mesh.volume, r.mesh.area, r.bricks, r.reused,
                 r.widened);
      if (r.mesh.dropped) fmt::print("dropped {} coincident atoms\n", r.mesh.dropped);
      if (!r.already_done)
        fmt::print("tetra+surface: {:.2f} s (sample {:.2f} s, bricks {:.2f} s, merge {:.2f} s; task seconds: load "
                   "{:.2f}, Delaunay {:.2f}, cells and surface {:.2f}, write {:.2f})\n",
                   t.total, t.sample, t.bricks, t.merge, t.load_cpu, t.delaunay_cpu, t.cells_cpu, t.write_cpu);
    }
    std::optional<DefectReport> d;
    if (want_defects) {
      d = run_defects(defects);
      if (!g.quiet && !prep_json) {
        if (d->already_done) fmt::print("{}: defects already done with these settings\n", prep.store);
        fmt::print("{}: defects against {} (LNR {:.4g} A, tolerance {:.4g} A): {} atoms with a non-zero defect "
                   "value\n",
                   prep.store, d->info.crystal, d->info.lnr, d->info.tolerance, d->flagged);
        if (d->fitted) {
          const Mat3& rot = d->fit.rotation;
          fmt::print("fitted rotation (rows): {:.6f},{:.6f},{:.6f};{:.6f},{:.6f},{:.6f};{:.6f},{:.6f},{:.6f}\n",
                     rot[0][0], rot[0][1], rot[0][2], rot[1][0], rot[1][1], rot[1][2], rot[2][0], rot[2][1], rot[2][2]);
        }
        if (!d->already_done)
          fmt::print("defects: {:.2f} s (set-up {:.2f} s, bricks {:.2f} s, merge {:.2f} s)\n", d->total_s,
                     d->setup_s, d->bricks_s, d->merge_s);
      }
    } else if (!g.quiet && !no_defects && !prep_json) {
      fmt::print("{}: no crystal spec, defects stage skipped (pass --crystal SPEC)\n", prep.store);
    }
    if (prep_json) {
      JsonWriter j;
      j.begin_object();
      j.key("store").value(prep.store);
      j.key("tetra_surface").begin_object();
      j.key("already_done").value(r.already_done);
      j.key("tets").value(r.mesh.tets);
      j.key("surface_triangles").value(r.mesh.triangles);
      j.key("bricks").value(static_cast<uint64_t>(r.bricks));
      j.key("reused").value(static_cast<uint64_t>(r.reused));
      j.key("widened").value(static_cast<uint64_t>(r.widened));
      // a JSON object of named numbers
      auto numbers = [&](const char* name, std::initializer_list<std::pair<const char*, double>> kv) {
        j.key(name).begin_object();
        for (const auto& [k, v] : kv) j.key(k).value(v);
        j.end_object();
      };
      numbers("seconds", {{"total", t.total}, {"sample", t.sample}, {"bricks", t.bricks}, {"merge", t.merge}});
      numbers("task_seconds", {{"load", t.load_cpu},
                               {"delaunay", t.delaunay_cpu},
                               {"cells_surface", t.cells_cpu},
                               {"write", t.write_cpu}});
      j.end_object();
      if (d) {
        j.key("defects").begin_object();
        j.key("already_done").value(d->already_done);
        j.key("crystal").value(d->info.crystal);
        j.key("flagged").value(d->flagged);
        numbers("seconds",
                {{"total", d->total_s}, {"setup", d->setup_s}, {"bricks", d->bricks_s}, {"merge", d->merge_s}});
        j.end_object();
      }
      j.end_object();
      fmt::print("{}\n", j.str());
    }
    return 0;
  }

  if (app.got_subcommand(imp_cmd)) {
    imp.read.frame = parse_frame(imp_frame);
    imp.read.type_names = split_commas(imp_types);
    imp.mask = split_commas(imp_mask);
    if (!imp_repeat.empty()) {
      for (int k = 0; k < 3; ++k)
        if (imp_repeat[k] < 1) throw UsageError(fmt::format("--repeat: '{}' is not a positive count", imp_repeat[k]));
      imp.read.repeat = {imp_repeat[0], imp_repeat[1], imp_repeat[2]};
    }
    if (imp_crystal.empty() && (!imp_orient.empty() || !imp_origin.empty()))
      throw UsageError("--crystal-orientation and --crystal-origin need --crystal");
    if (!imp_crystal.empty()) {
      CrystalSpec c = read_crystal(imp_crystal);
      if (imp_orient == "auto") imp.crystal_orientation_auto = true;
      else if (!imp_orient.empty()) c.orientation = parse_orientation(imp_orient, "--crystal-orientation");
      if (!imp_origin.empty()) c.origin = parse_vec3(imp_origin, "--crystal-origin");
      imp.crystal = c;
    }
    for (const auto& item : split_commas(imp_scalar)) {
      const size_t eq = item.find('=');
      double v = 0;
      if (eq == std::string::npos || eq == 0 || !parse_double(std::string_view(item).substr(eq + 1), v) || !std::isfinite(v))
        throw UsageError(fmt::format("--scalar: '{}' is not SPECIES=VALUE", item));
      imp.species_values.push_back({item.substr(0, eq), v});
    }
    imp.mem_bytes = mem;
    std::optional<ReduceOptions> reduce;
    if (!imp_reduce.empty()) {
      ReduceOptions ro;
      const size_t colon = imp_reduce.find(':');
      const std::string dist = imp_reduce.substr(0, colon);
      if (!parse_double(dist, ro.distance) || !(ro.distance > 0))
        throw UsageError(fmt::format("--reduce: '{}' is not a positive distance", dist));
      if (colon != std::string::npos) {
        const std::string frac = imp_reduce.substr(colon + 1);
        if (!parse_double(frac, ro.fraction) || ro.fraction < 0 || ro.fraction > 1)
          throw UsageError(fmt::format("--reduce: fraction '{}' is not in [0, 1]", frac));
      }
      ro.mem_bytes = mem;
      reduce = ro;
    }
    const std::string final_out = imp.output;
    if (reduce) {
      // Import beside the output, reduce into it, drop the full store.
      if (!imp.force && std::filesystem::exists(final_out))
        throw UsageError(fmt::format("{}: exists; pass --force to overwrite it", final_out));
      imp.output = final_out + ".unreduced.tmp";
      imp.force = true;
    }
    struct Cleanup {
      std::string path;
      std::unique_ptr<TempFileGuard> guard;  // also on Ctrl-C
      ~Cleanup() {
        if (!path.empty()) std::remove(path.c_str());
      }
    } cleanup{reduce ? imp.output : std::string(),
              reduce ? std::make_unique<TempFileGuard>(imp.output) : nullptr};
    ImportReport r = import_atoms(imp);
    if (reduce) {
      auto full = Store::open(imp.output);
      ReduceReport rr = reduce_store(*full, final_out, true, *reduce);
      if (!g.quiet)
        fmt::print("reduced {} atoms to {} ({:.1f} %: {} on the boundary, {} next to another species, {} sampled)\n",
                   rr.atoms_in, rr.kept, 100.0 * rr.kept / rr.atoms_in, rr.boundary, rr.mixed, rr.sampled);
      r.atoms = rr.kept;
      imp.output = final_out;
    }
    if (!g.quiet)
      fmt::print("imported {} atoms{} into {} bricks ({}..{} atoms each) in {:.2f} s ({:.2f} M atoms/s, "
                 "{} round(s)) -> {}\n",
                 r.atoms, r.masked ? fmt::format(" ({} masked)", r.masked) : std::string(), r.bricks, r.min_brick, r.max_brick, r.seconds, r.atoms / r.seconds / 1e6, r.rounds,
                 imp.output);
    return 0;
  }

  if (app.got_subcommand(exp_cmd)) {
    auto store = Store::open(exp_store);
    export_atoms(*store, exp_to, exp_out, exp_force);
    if (!g.quiet) {
      if (exp_to == "vtu" || exp_to == "xdmf") {
        MeshInfo mi;
        read_mesh_info(*store, mi);
        fmt::print("exported {} atoms, {} tets and {} surface triangles to {} ({}{})\n", store->meta().atoms, mi.tets,
                   mi.triangles, exp_out, exp_to, exp_to == "xdmf" ? ", data in " + xdmf_heavy_path(exp_out) : "");
      } else {
        fmt::print("exported {} atoms to {} ({})\n", store->meta().atoms, exp_out, exp_to);
      }
    }
    return 0;
  }

  if (app.got_subcommand(render_cmd)) {
    rc.mem = mem;
    rc.quiet = g.quiet;
    run_render(rc);
    return 0;
  }

  if (app.got_subcommand(stats_cmd)) {
    if (!Store::is_store(stats_store)) Store::open(stats_store);  // its one-line error
    if (!stats_plot.empty() && !stats_force && std::filesystem::exists(stats_plot))
      throw UsageError(fmt::format("{}: exists; pass --force to overwrite it", stats_plot));
    const auto st = defect_stats(stats_store, stats_bins);
    fmt::print("{}", stats_json_out ? stats_json(stats_store, st) : stats_text(stats_store, st));
    if (!stats_plot.empty()) {
      plot_stats(st, stats_plot);
      if (!g.quiet && !stats_json_out) fmt::print("plot: {}\n", stats_plot);
    }
    return 0;
  }

  if (app.got_subcommand(info_cmd)) {
    InfoData d;
    if (Store::is_store(info_file)) {
      d = info_store(info_file);
    } else {
      ReadOptions ro;
      ro.format = info_format;
      ro.frame = parse_frame(info_frame);
      ro.type_names = split_commas(info_types);
      ro.atom_style = info_style;
      ro.ranges = info_ranges;
      ro.drop_unranged = info_drop;
      d = info_input(info_file, ro);
    }
    print_info(d, info_json);
    return 0;
  }
  return 0;
}

}  // namespace mvis
