/// @file cmd_prep.cpp
/// @brief `mvis prep STORE`: the tetra and surface stages, then the defects
/// stage when a crystal spec (or --defect-from) is known; text or JSON report.
#include <CLI/CLI.hpp>
#include <fmt/format.h>

#include <algorithm>
#include <array>
#include <filesystem>
#include <initializer_list>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "io/crystal.h"
#include "io/density_surface.h"
#include "io/error.h"
#include "io/json.h"
#include "io/progress.h"
#include "io/simplified.h"
#include "io/store.h"
#include "io/structure.h"
#include "io/text_numbers.h"
#include "prep/defects.h"
#include "prep/density.h"
#include "prep/density_surface.h"
#include "prep/prep.h"
#include "prep/simplify.h"
#include "prep/structure.h"
#include "stream/brick_cache.h"
#include "stream/comm.h"
#include "tools/cli_common.h"
#include "tools/commands.h"

namespace mvis {

namespace {

struct PrepArgs {
  PrepOptions prep;
  DefectOptions defects;
  std::string defect_mult, defect_from;
  std::string structure;  ///< --structure LIST
  bool structure_given = false;
  bool no_defects = false;
  bool json = false;
  bool simplify = false;  ///< --simplify
  SimplifyOptions simplify_opt;
  std::string simplify_flat;  ///< --simplify-flat LO:HI
  /// --tetra none: the first option given that needs the mesh or shapes it
  /// (empty: none)
  std::string mesh_option;
  /// the first option given that shapes the simplify stage (empty: none)
  std::string simplify_option;
  std::string surface = "alpha";  ///< --surface
  DensitySurfaceOptions density;
};

/// "fcc 4000, other 12" for the types present in `counts`.
std::string type_counts(const std::array<uint64_t, kStructureTypes>& counts) {
  std::string s;
  for (int t = 1; t < kStructureTypes; ++t)
    if (counts[static_cast<size_t>(t)])
      s += fmt::format("{}{} {}", s.empty() ? "" : ", ", structure_type_name(t), counts[static_cast<size_t>(t)]);
  return s.empty() ? "no atoms" : s;
}

void print_json(const std::string& store, const std::optional<PrepReport>& r,
                const std::optional<StructureReport>& st, const std::optional<DefectReport>& d,
                const std::optional<SimplifyReport>& sr, const std::optional<DensitySurfaceReport>& ds) {
  JsonWriter j;
  j.begin_object();
  j.key("store").value(store);
  // a JSON object of named numbers
  auto numbers = [&](const char* name, std::initializer_list<std::pair<const char*, double>> kv) {
    j.key(name).begin_object();
    for (const auto& [k, v] : kv) j.key(k).value(v);
    j.end_object();
  };
  if (r) {  // (none with --tetra none)
    const PrepTimes& t = r->times;
    j.key("tetra_surface").begin_object();
    j.key("already_done").value(r->already_done);
    j.key("tets").value(r->mesh.tets);
    j.key("method").value(r->mesh.method);
    j.key("pattern_tets").value(r->mesh.pattern_tets);
    j.key("surface_triangles").value(r->mesh.triangles);
    j.key("bricks").value(static_cast<uint64_t>(r->bricks));
    j.key("reused").value(static_cast<uint64_t>(r->reused));
    j.key("widened").value(static_cast<uint64_t>(r->widened));
    j.key("star_points").value(static_cast<uint64_t>(r->star_points));
    numbers("seconds", {{"total", t.total}, {"sample", t.sample}, {"bricks", t.bricks}, {"merge", t.merge}});
    numbers("task_seconds", {{"load", t.load_cpu},
                             {"delaunay", t.delaunay_cpu},
                             {"cells_surface", t.cells_cpu},
                             {"write", t.write_cpu}});
    j.end_object();
  }
  if (ds) {
    j.key("density_surface").begin_object();
    j.key("already_done").value(ds->already_done);
    j.key("sampled").value(ds->sampled);
    j.key("bricks").value(static_cast<uint64_t>(ds->bricks));
    j.key("reused").value(static_cast<uint64_t>(ds->reused));
    j.key("vertices").value(ds->vertices);
    j.key("triangles").value(ds->triangles);
    j.key("iso").value(ds->iso);
    j.key("voxel").value(ds->voxel);
    j.key("sigma").value(ds->sigma);
    numbers("seconds", {{"total", ds->seconds},
                        {"check", ds->check_seconds},
                        {"splat", ds->splat_seconds},
                        {"mesh", ds->mesh_seconds}});
    j.end_object();
  }
  if (st) {
    j.key("structure").begin_object();
    j.key("already_done").value(st->already_done);
    j.key("measures").value(st->info.params);
    j.key("bricks").value(static_cast<uint64_t>(st->bricks));
    j.key("reused").value(static_cast<uint64_t>(st->reused));
    auto counts = [&](const char* name, const std::array<uint64_t, kStructureTypes>& c) {
      j.key(name).begin_object();
      for (int k = 1; k < kStructureTypes; ++k)
        if (c[static_cast<size_t>(k)]) j.key(structure_type_name(k)).value(c[static_cast<size_t>(k)]);
      j.end_object();
    };
    if (st->info.cna_cutoff > 0) counts("cna", st->info.cna_counts);
    if (st->info.acna) counts("acna", st->info.acna_counts);
    numbers("seconds", {{"total", st->total_s}, {"bricks", st->bricks_s}, {"merge", st->merge_s}});
    j.end_object();
  }
  if (d) {
    j.key("defects").begin_object();
    j.key("already_done").value(d->already_done);
    j.key("crystal").value(d->info.crystal);
    j.key("flagged").value(d->flagged);
    numbers("seconds", {{"total", d->total_s}, {"setup", d->setup_s}, {"bricks", d->bricks_s}, {"merge", d->merge_s}});
    j.end_object();
  }
  if (sr) {
    j.key("simplify").begin_object();
    j.key("already_done").value(sr->already_done);
    j.key("channel").value(sr->info.channel);
    if (sr->info.flat) j.key("flat").begin_array().value(sr->info.flat->first).value(sr->info.flat->second).end_array();
    j.key("tets").value(sr->info.tets);
    j.key("full_tets").value(sr->info.full_tets);
    j.key("volume").value(sr->info.volume);
    j.key("reused").value(static_cast<uint64_t>(sr->reused));
    j.key("blocks").value(sr->blocks);
    j.key("blocks_tried").value(sr->blocks_tried);
    numbers("seconds", {{"total", sr->total_s}, {"bricks", sr->bricks_s}, {"merge", sr->merge_s}});
    j.end_object();
  }
  j.end_object();
  fmt::print("{}\n", j.str());
}

/// The text report of the tetra and surface stages.
void print_mesh(const std::string& store, const PrepReport& r, const std::string& L) {
  const PrepTimes& t = r.times;
  if (r.already_done) fmt::print("{}: tetra and surface already done with these settings\n", store);
  fmt::print("{}: {} tets, {} surface triangles, volume {:.6g} {}^3, area {:.6g} {}^2 ({} bricks, {} reused, "
             "{} widened halos)\n",
             store, r.mesh.tets, r.mesh.triangles, r.mesh.volume, L, r.mesh.area, L, r.bricks, r.reused,
             r.widened);
  if (r.mesh.dropped) fmt::print("dropped {} coincident atoms\n", r.mesh.dropped);
  if (r.mesh.method == "pattern")
    fmt::print("tetra: pattern {}, {} of the tets implied by the unit-cell pattern ({} stored)\n",
               r.mesh.pattern_id, r.mesh.pattern_tets, r.mesh.tets - r.mesh.pattern_tets);
  if (!r.already_done)
    fmt::print("tetra+surface: {:.2f} s (sample {:.2f} s, bricks {:.2f} s, merge {:.2f} s; task seconds: load "
               "{:.2f}, Delaunay {:.2f}, cells and surface {:.2f}, write {:.2f})\n",
               t.total, t.sample, t.bricks, t.merge, t.load_cpu, t.delaunay_cpu, t.cells_cpu, t.write_cpu);
}

void execute(PrepArgs& a, const GlobalOptions& g) {
  PrepOptions& prep = a.prep;
  // under mpirun every rank reads the store and writes STORE.prep/ beside it
  require_shared_folder(world(), std::filesystem::absolute(prep.store).parent_path().string(), prep.store);
  // one writer per store: rank 0 holds the lock for the whole job (the
  // other ranks work for it); a refusal reaches every rank
  std::unique_ptr<FileLock> lock;
  on_root(world(), [&] { lock = lock_store(prep.store, FileLock::Mode::Exclusive, "prep"); });
  DefectOptions& defects = a.defects;
  prep.mem_bytes = g.mem_bytes;
  defects.store = prep.store;
  defects.mem_bytes = g.mem_bytes;
  defects.keep_work = prep.keep_work;
  if (!a.defect_mult.empty()) {
    const auto m = split_commas(a.defect_mult);
    std::array<double, 3> v{};
    if (m.size() != 3 || !parse_double(m[0], v[0]) || !parse_double(m[1], v[1]) || !parse_double(m[2], v[2]))
      throw UsageError(fmt::format("--defect-multipliers: '{}' is not three numbers P,E,V", a.defect_mult));
    defects.mult_positional = v[0];
    defects.mult_extra = v[1];
    defects.mult_vacancy = v[2];
  }
  defects.from_columns = split_commas(a.defect_from);
  // the crystal spec, checked before the long tetra stage
  const bool want_defects = !a.no_defects && (!defects.crystal.empty() || !defects.from_columns.empty() ||
                                              Store::open(prep.store)->meta().crystal);
  if (!defects.crystal.empty() && a.no_defects && (prep.tetra == "delaunay" || prep.tetra == "none"))
    throw UsageError("--crystal and --no-defects contradict each other");
  prep.crystal = defects.crystal;  // the pattern's spec too
  if (!defects.crystal.empty()) read_crystal(defects.crystal);
  // the structure measures, checked before the long tetra stage too
  std::optional<StructureOptions> structure;
  if (a.structure_given) {
    structure.emplace();
    structure->store = prep.store;
    structure->measures = parse_structure_list(a.structure);
    structure->mem_bytes = g.mem_bytes;
    structure->keep_work = prep.keep_work;
  }
  // --tetra none: no mesh, so nothing that makes, shapes or reads one, and
  // something else to do (checked before any stage runs)
  if (prep.tetra == "none") {
    if (!a.mesh_option.empty())
      throw UsageError(fmt::format("--tetra none makes no mesh, and {} makes, shapes or reads one: drop one of them",
                                   a.mesh_option));
    if (!structure && !want_defects)
      throw UsageError("--tetra none: nothing to do (give --structure LIST, a crystal spec or --defect-from)");
  }
  // --tetra auto with --simplify: Delaunay. The stage takes a pattern mesh
  // (--tetra pattern), but simplifies it less far: it keeps the defect
  // shell under free faces whole (16.6 % against 8.8 % of the tets, 1M fcc)
  if (a.simplify && prep.tetra == "auto") prep.tetra = "auto-delaunay";
  // an atom channel to simplify by, checked before the long stages too (the
  // defect and structure channels may be made by this run)
  const std::string& sc = a.simplify_opt.channel;
  if (a.simplify && sc != "auto" && sc != "defects" && sc.rfind("defect_", 0) != 0 && !is_structure_channel(sc))
    simplify_channel(*Store::open(prep.store), sc);
  if (!a.simplify && !a.simplify_option.empty())
    throw UsageError(fmt::format("{}: it shapes the simplify stage; give --simplify too", a.simplify_option));
  if (!a.simplify_flat.empty()) a.simplify_opt.flat = parse_simplify_flat(a.simplify_flat);
  const int block = a.simplify_opt.block_cells;
  if (block < 0 || block > 64)
    throw UsageError(fmt::format("--simplify-block: {} is not a block edge of 0 to 64 cells", block));
  // the density surface's options and memory, checked before the long tetra stage too
  if (a.surface != "alpha" && a.surface != "density")
    throw UsageError(fmt::format("--surface: '{}' is not alpha or density", a.surface));
  a.density.store = prep.store;
  a.density.mem_bytes = g.mem_bytes;
  a.density.keep_work = prep.keep_work;
  double density_check_s = 0;
  bool density_sampled = false;
  if (a.surface == "density")
    on_root(world(), [&] {
      Stopwatch clock;
      a.density.nearest = check_density_surface(a.density, &density_sampled);
      density_check_s = clock.seconds();
    });
  const std::string L = length_unit(Store::open(prep.store)->meta().units);  // lengths in the coordinates' unit
  const bool text = !g.quiet && !a.json;
  std::optional<PrepReport> r;
  if (prep.tetra == "none") {
    if (text) fmt::print("{}: tetra and surface skipped (--tetra none)\n", prep.store);
  } else {
    r = run_prep(prep);
    if (text) print_mesh(prep.store, *r, L);
  }
  // the density surface, made by rank 0 (it meshes the merged grid); a
  // run with --surface alpha drops an older one, so the renders and
  // `mvis info` show the surface of the last prep
  std::optional<DensitySurfaceReport> ds;
  if (r)  // (--tetra none leaves the mesh and its surfaces as they are)
    on_root(world(), [&] {
      if (a.surface == "density") {
        ds = run_density_surface(a.density, r->mesh);
        ds->check_seconds = density_check_s;
        ds->sampled = density_sampled;
      } else {
        remove_density_surface(*Store::open(prep.store));
      }
    });
  if (ds && text) {
    if (ds->already_done) fmt::print("{}: density surface already done with these settings\n", prep.store);
    fmt::print("{}: density surface at {:.6g} atoms/{}^3: {} triangles, {} vertices (voxel {:.4g} {}, sigma {:.4g} {})\n",
               prep.store, ds->iso, L, ds->triangles, ds->vertices, ds->voxel, L, ds->sigma, L);
    if (!ds->already_done)
      fmt::print("density surface: {:.2f} s (splat {:.2f} s, mesh and store {:.2f} s; its checks before the tetra "
                 "stage {:.2f} s; {} bricks, {} reused)\n",
                 ds->seconds, ds->splat_seconds, ds->mesh_seconds, ds->check_seconds, ds->bricks, ds->reused);
  }
  // both stages: one brick cache, so each brick is read and decoded once
  if (structure && want_defects) {
    structure->bricks = defects.bricks = std::make_shared<SharedBricks>(prep.store, g.mem_bytes / 2);
  }
  std::optional<StructureReport> st;
  if (structure) {
    st = run_structure(*structure);
    if (text) {
      if (st->already_done) fmt::print("{}: structure already done with these settings\n", prep.store);
      if (st->info.cna_cutoff > 0)
        fmt::print("{}: cna (cutoff {:g} {}): {}\n", prep.store, st->info.cna_cutoff, L, type_counts(st->info.cna_counts));
      if (st->info.acna) fmt::print("{}: acna: {}\n", prep.store, type_counts(st->info.acna_counts));
      if (st->info.csp_neighbours > 0)
        fmt::print("{}: csp over {} neighbours\n", prep.store, st->info.csp_neighbours);
      if (!st->already_done)
        fmt::print("structure: {:.2f} s (bricks {:.2f} s, merge {:.2f} s)\n", st->total_s, st->bricks_s, st->merge_s);
    }
  }
  std::optional<DefectReport> d;
  if (want_defects) {
    d = run_defects(defects);
    if (text) {
      if (d->already_done) fmt::print("{}: defects already done with these settings\n", prep.store);
      fmt::print("{}: defects against {} (LNR {:.4g} {}, tolerance {:.4g} {}): {} atoms with a non-zero defect "
                 "value\n",
                 prep.store, d->info.crystal, d->info.lnr, L, d->info.tolerance, L, d->flagged);
      if (d->fitted) {
        const Mat3& rot = d->fit.rotation;
        fmt::print("fitted rotation (rows): {:.6f},{:.6f},{:.6f};{:.6f},{:.6f},{:.6f};{:.6f},{:.6f},{:.6f}\n",
                   rot[0][0], rot[0][1], rot[0][2], rot[1][0], rot[1][1], rot[1][2], rot[2][0], rot[2][1], rot[2][2]);
      }
      if (!d->already_done)
        fmt::print("defects: {:.2f} s (set-up {:.2f} s, bricks {:.2f} s, merge {:.2f} s)\n", d->total_s, d->setup_s,
                   d->bricks_s, d->merge_s);
    }
  } else if (text && !a.no_defects) {
    fmt::print("{}: no crystal spec, defects stage skipped (pass --crystal SPEC)\n", prep.store);
  }
  std::optional<SimplifyReport> sr;
  if (a.simplify) {
    a.simplify_opt.store = prep.store;
    a.simplify_opt.mem_bytes = g.mem_bytes;
    a.simplify_opt.keep_work = prep.keep_work;
    sr = run_simplify(a.simplify_opt);
    if (text) {
      if (sr->already_done) fmt::print("{}: simplify already done with these settings\n", prep.store);
      fmt::print("{}: simplified to {} tets ({:.1f} % of {}), lossless for colouring by {}{}\n", prep.store,
                 sr->info.tets, 100.0 * double(sr->info.tets) / double(std::max<uint64_t>(sr->info.full_tets, 1)),
                 sr->info.full_tets, sr->info.channel,
                 sr->info.flat ? fmt::format(" through a transfer function flat over {}", flat_text(*sr->info.flat))
                               : std::string());
      if (!sr->already_done)
        fmt::print("simplify: {:.2f} s (bricks {:.2f} s, merge {:.2f} s)\n", sr->total_s, sr->bricks_s, sr->merge_s);
      if (sr->blocks_tried)
        fmt::print("simplify: {} of {} pattern blocks made cones\n", sr->blocks, sr->blocks_tried);
    }
  }
  if (a.json) print_json(prep.store, r, st, d, sr, ds);
}

}  // namespace

Command add_prep(CLI::App& app, const GlobalOptions& g) {
  auto a = std::make_shared<PrepArgs>();
  PrepOptions& prep = a->prep;
  DefectOptions& defects = a->defects;
  auto* sub = app.add_subcommand("prep", "Tetrahedralize a store and extract its surface (stages tetra, surface)");
  sub->add_option("store", prep.store, "Brick store made by mvis import")->required();
  sub->add_option("--alpha", prep.alpha,
                  "Drop tets with circumradius > R: auto (2 x median nearest-neighbour distance), none "
                  "(keep the convex hull) or R in Angstrom")
      ->capture_default_str();
  sub->add_flag("--merge-duplicates", prep.merge_duplicates,
                "Drop coincident atoms (all but the lowest id) instead of stopping");
  sub->add_option("--duplicate-tolerance", prep.duplicate_tolerance,
                  "Atoms closer than this (Angstrom, or the coordinates' unit) are coincident")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  sub->add_option("--surface", a->surface,
                  "alpha: the alpha shape's boundary triangles over the atoms; density: also the isosurface of "
                  "the Gaussian density (as export --to vdb), which the surface renders then draw")
      ->capture_default_str();
  sub->add_option("--density-voxel", a->density.voxel,
                  "Voxel edge of the density surface's grid (default: sigma, the Gaussian width)")
      ->check(CLI::PositiveNumber);
  sub->add_option("--density-radius-scale", a->density.radius_scale,
                  "Gaussian width sigma of the density surface: this x half the median nearest-neighbour distance "
                  "(2: sigma = that distance, smooth enough for atom-probe noise)")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  sub->add_option("--density-iso", a->density.iso,
                  "Isovalue of the density surface in atoms per cubic length unit (default: half the bulk "
                  "density, the atoms over the alpha mesh's volume: a dense block's surface then lies about on "
                  "the alpha surface)")
      ->check(CLI::PositiveNumber);
  sub->add_flag("--keep-work", prep.keep_work, "Keep the per-brick results in STORE.prep/ after the merge");
  sub->add_option("--tetra", prep.tetra,
                  "auto, delaunay, pattern or none: pattern makes the tets of the crystal's unit-cell pattern where "
                  "atoms sit on its sites (needs a crystal spec), stored implicitly; auto uses it when a spec is "
                  "known and the sample matches it; none skips the mesh stages (structure and defects only)")
      ->capture_default_str();
  sub->add_option("--halo", prep.halo,
                  "Starting halo width in Angstrom, at least 2 x alpha (default: chosen from a sample of "
                  "the store; bricks that need more widen, so the mesh does not depend on it)")
      ->check(CLI::PositiveNumber);
  sub->add_option("--crystal", defects.crystal,
                  "Crystal spec for the defects stage (.toml or a POSCAR unit cell); default: the store's own "
                  "(import --crystal). Without any, the defects stage is skipped");
  sub->add_option("--lnr", defects.lnr, "Local neighbourhood radius in Angstrom (default: the longest primitive vector)")
      ->check(CLI::PositiveNumber);
  sub->add_option("--defect-tolerance", defects.tolerance,
                  "A neighbour within this many Angstrom of a perfect-crystal site occupies it (default: 0.3 x "
                  "the nearest site distance; below half of it)")
      ->check(CLI::PositiveNumber);
  sub->add_option("--defect-multipliers", a->defect_mult,
                  "P,E,V: weights of the positional, extra-atom and vacancy channels in the combined scalar "
                  "(default 1,1,1)");
  sub->add_flag("--json", a->json,
                "Print the report as JSON (mesh, defects and the seconds of each phase) instead of text");
  sub->add_flag("--no-defects", a->no_defects, "Skip the defects stage even when a crystal spec is known");
  sub->add_option("--defect-from", a->defect_from,
                  "COLUMN[,COLUMN,COLUMN]: take the positional, extra-atom and vacancy channels from store "
                  "scalars (amorphous samples; e.g. species_value from import --scalar), normalised by their "
                  "range");
  sub->add_flag("--fit-orientation", defects.fit_orientation,
                "Per atom, remove the local lattice rotation (fitted on its matched neighbours) before "
                "measuring offsets, so rotated grains and bent crystals are not flagged");
  sub->add_option("--crystal-orientation", defects.orientation,
                  "auto: fit the rotation of the crystal in the sample (on atoms near its middle); given: use "
                  "the spec's (default: what import --crystal-orientation chose)");
  auto* structure = sub->add_option("--structure", a->structure,
                  "LIST: per-atom structure channels without a crystal spec: cna:CUTOFF (LAMMPS cna/atom: 1 fcc, "
                  "2 hcp, 3 bcc, 4 icosahedral, 5 other), acna (adaptive CNA, same codes, and 6 cubic, 7 hexagonal diamond), csp[:N] "
                  "(centrosymmetry over N neighbours, default 12), e.g. cna:3.0,csp");
  sub->add_flag("--simplify", a->simplify,
                "Stage simplify (after the defects): lossless edge collapses where every atom around has the same "
                "value of the colouring channel; renders use the simplified mesh for that channel");
  sub->add_option("--simplify-for", a->simplify_opt.channel,
                  "The colouring the simplified mesh is lossless for: auto (defects when the store has defect "
                  "values, else species), defects, a defect channel, species, a structure channel or a store scalar")
      ->capture_default_str();
  sub->add_option("--simplify-flat", a->simplify_flat,
                  "LO:HI: also collapse where every atom around has its value in [LO, HI] (the defect formula: "
                  "each of its three channels); renders use that mesh only when their transfer function is "
                  "constant or clear over [LO, HI]");
  sub->add_flag("--simplify-quality", a->simplify_opt.quality_floor,
                "Make no tet worse (volume / RMS edge^3) than the worst tet it replaces");
  sub->add_option("--simplify-block", a->simplify_opt.block_cells,
                  "A --tetra pattern mesh: blocks of NxNxN perfect lattice cells whose pattern tets become one cone "
                  "each before the collapses (0: none)")
      ->capture_default_str();
  sub->add_option("--simplify-group-atoms", a->simplify_opt.group_atoms,
                  "A Delaunay mesh: simplify consecutive bricks of at most N atoms in all as one, freezing only the "
                  "faces between such groups (about 1.5 kB of memory per atom of a group; 0: each brick alone)")
      ->capture_default_str();
  // the options --tetra none refuses: they make, shape or read the mesh
  std::vector<CLI::Option*> mesh_options;
  for (const char* name : {"--alpha", "--surface", "--density-voxel", "--density-radius-scale", "--density-iso", "--halo",
                           "--merge-duplicates", "--duplicate-tolerance", "--simplify", "--simplify-for",
                           "--simplify-flat", "--simplify-quality", "--simplify-block", "--simplify-group-atoms"})
    mesh_options.push_back(sub->get_option(name));
  return {sub,
          [a, &g, structure, mesh_options] {
            a->structure_given = structure->count() > 0;
            for (const CLI::Option* o : mesh_options) {
              if (o->count() == 0) continue;
              if (a->mesh_option.empty()) a->mesh_option = o->get_name();
              const std::string& n = o->get_name();
              if (n != "--simplify" && n.rfind("--simplify", 0) == 0 && a->simplify_option.empty())
                a->simplify_option = n;
            }
            execute(*a, g);
          },
          true};
}

}  // namespace mvis
