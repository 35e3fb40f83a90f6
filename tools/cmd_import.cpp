/// @file cmd_import.cpp
/// @brief `mvis import INPUT -o STORE`: partition an atom file into a brick
/// store, optionally reduced (--reduce) on the way.
#include <CLI/CLI.hpp>
#include <fmt/format.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "io/column_text.h"
#include "io/crystal.h"
#include "io/error.h"
#include "io/store.h"
#include "io/temp_files.h"
#include "io/text_numbers.h"
#include "partition/import.h"
#include "stream/comm.h"
#include "stream/reduce.h"
#include "tools/cli_common.h"
#include "tools/commands.h"

namespace mvis {

namespace {

struct ImportArgs {
  ImportOptions imp;
  std::string frame = "first", types, mask, scalar, crystal, orient, origin, reduce;
  std::vector<int> repeat;
};

/// --reduce DIST[:FRACTION]
ReduceOptions parse_reduce(const std::string& text, uint64_t mem_bytes) {
  ReduceOptions ro;
  const size_t colon = text.find(':');
  const std::string dist = text.substr(0, colon);
  if (!parse_double(dist, ro.distance) || !(ro.distance > 0))
    throw UsageError(fmt::format("--reduce: '{}' is not a positive distance", dist));
  if (colon != std::string::npos) {
    const std::string frac = text.substr(colon + 1);
    if (!parse_double(frac, ro.fraction) || ro.fraction < 0 || ro.fraction > 1)
      throw UsageError(fmt::format("--reduce: fraction '{}' is not in [0, 1]", frac));
  }
  ro.mem_bytes = mem_bytes;
  return ro;
}

/// `mpirun -np N mvis import`: a plain LAMMPS dump or extended XYZ is
/// parsed in N byte-range shares of its atom lines (io/column_text.h),
/// share k on rank k, after one exchange of each share's line count gives
/// every rank its first atom. When a share's records fit --mem, each rank
/// keeps its own, and the ranks exchange them by brick and sort their own
/// bricks (import_atoms_over_ranks, partition/import.h); rank 0 writes.
/// Else ranks 1.. write their atoms into share files beside the output;
/// rank 0 parses share 0 into the import, then reads the others' files in
/// order and does the rest of the import (bounds, histogram, id check,
/// Morton sort, store) as one process does, out of core. Either way the
/// store is the same bytes as one process's. Any failure (a bad line, a truncated frame, a
/// share file rank 0 cannot read) makes rank 0 import again alone from the
/// start, so the job stops with exactly the single process's error. Other
/// formats are imported by rank 0 alone. Collective; the report is rank 0's.
ImportReport import_over_ranks(const ImportOptions& imp) {
  const Comm& c = world();
  const int P = c.size(), r = c.rank();
  auto alone = [&] {
    ImportReport rep;
    on_root(c, [&] { rep = import_atoms(imp); });
    return rep;
  };
  // 1. every rank reads the header and counts the lines starting in its share
  std::exception_ptr failed;
  std::unique_ptr<AtomReader> reader;
  ColumnTextReader* text = nullptr;
  uint64_t lines = 0;
  try {
    reader = open_reader(imp.input, imp.read);
    text = dynamic_cast<ColumnTextReader*>(reader.get());
    if (text && !text->splittable()) text = nullptr;
    if (text) lines = text->count_share_lines(r, P);
  } catch (...) {
    failed = std::current_exception();
  }
  std::vector<std::string> counts;
  try {
    counts = rank_exchange(c, text ? std::to_string(lines) : "-", failed);
  } catch (const RankError&) {
    return alone();  // it says what is wrong, as without mpirun
  }
  uint64_t first = 0, total = 0;
  for (int k = 0; k < P; ++k) {
    if (counts[size_t(k)] == "-") return alone();
    if (k < r) first += std::stoull(counts[size_t(k)]);
    total += std::stoull(counts[size_t(k)]);
  }
  const uint64_t atoms = reader->header().atoms;
  if (total < atoms) return alone();  // a truncated frame: the single process's error
  const uint64_t mine = std::min(lines, atoms > first ? atoms - first : 0);
  // 2a. --sort-on-ranks, shares that fit --mem: every rank sorts its own bricks too
  uint64_t max_lines = 0;
  for (int k = 0; k < P; ++k) max_lines = std::max<uint64_t>(max_lines, std::stoull(counts[size_t(k)]));
  if (imp.sort_on_ranks && import_fits_over_ranks(imp, reader->header().scalar_names.size(), max_lines)) {
    reader.reset();
    if (auto rep = import_atoms_over_ranks(imp, c, {first, mine})) return *rep;
    return alone();  // some rank failed: the single process's error, from rank 0 alone
  }
  // 2b. else rank 0 sorts them all, out of core, reading the others' shares from files
  const std::filesystem::path out(imp.output);
  const std::filesystem::path dir = imp.tmp_dir.empty() ? out.parent_path() : std::filesystem::path(imp.tmp_dir);
  auto share_file = [&](int k) { return (dir / fmt::format(".{}.share-{}.tmp", out.filename().string(), k)).string(); };
  // ranks 1..: their share into a file; then rank 0's result
  if (r != 0) {
    const std::string file = share_file(r);
    TempFileGuard guard(file);
    try {
      text->write_share(r, P, first, mine, file);
    } catch (...) {
      failed = std::current_exception();
    }
    reader.reset();
    try {
      rank_exchange(c, "", failed);  // the shares are written (rank 0 waits for this in `wait`)
    } catch (const RankError&) {
      // rank 0 imports again alone and reports
    }
    struct Remove {  // once rank 0 has read it, whatever its result
      const std::string& f;
      ~Remove() { std::remove(f.c_str()); }
    } remove{file};
    rank_exchange(c, "");  // rank 0's result
    return {};
  }
  reader.reset();
  auto parts = std::make_shared<ReadParts>();
  parts->own_lines = mine;
  for (int k = 1; k < P; ++k) parts->files.push_back(share_file(k));
  bool waited = false;
  parts->wait = [&] {
    waited = true;
    rank_exchange(c, "");
  };
  ImportOptions split = imp;
  split.parts = parts;
  ImportReport rep;
  failed = nullptr;
  try {
    rep = import_atoms(split);
    rep.shares = P;
  } catch (...) {
    if (!waited) try {
        parts->wait();
      } catch (const RankError&) {
      }
    try {
      rep = import_atoms(imp);
    } catch (...) {
      failed = std::current_exception();
    }
  }
  for (const std::string& f : parts->files) std::remove(f.c_str());
  rank_exchange(c, "", failed);
  return rep;
}

void execute(ImportArgs& a, const GlobalOptions& g) {
  ImportOptions& imp = a.imp;
  imp.read.frame = parse_frame(a.frame);
  imp.read.type_names = split_commas(a.types);
  imp.mask = split_commas(a.mask);
  if (!a.repeat.empty()) {
    for (int k = 0; k < 3; ++k)
      if (a.repeat[k] < 1) throw UsageError(fmt::format("--repeat: '{}' is not a positive count", a.repeat[k]));
    imp.read.repeat = {a.repeat[0], a.repeat[1], a.repeat[2]};
  }
  if (a.crystal.empty() && (!a.orient.empty() || !a.origin.empty()))
    throw UsageError("--crystal-orientation and --crystal-origin need --crystal");
  if (!a.crystal.empty()) {
    CrystalSpec c = read_crystal(a.crystal);
    if (a.orient == "auto") imp.crystal_orientation_auto = true;
    else if (!a.orient.empty()) c.orientation = parse_orientation(a.orient, "--crystal-orientation");
    if (!a.origin.empty()) c.origin = parse_vec3(a.origin, "--crystal-origin");
    imp.crystal = c;
  }
  for (const auto& item : split_commas(a.scalar)) {
    const size_t eq = item.find('=');
    double v = 0;
    if (eq == std::string::npos || eq == 0 || !parse_double(std::string_view(item).substr(eq + 1), v) || !std::isfinite(v))
      throw UsageError(fmt::format("--scalar: '{}' is not SPECIES=VALUE", item));
    imp.species_values.push_back({item.substr(0, eq), v});
  }
  imp.mem_bytes = g.mem_bytes;
  std::optional<ReduceOptions> reduce;
  if (!a.reduce.empty()) reduce = parse_reduce(a.reduce, g.mem_bytes);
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
  } cleanup{reduce ? imp.output : std::string(), reduce ? std::make_unique<TempFileGuard>(imp.output) : nullptr};
  ImportReport r = world().size() > 1 ? import_over_ranks(imp) : import_atoms(imp);
  if (world().rank() != 0) return;  // rank 0 reduces and reports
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
               "{} round(s){}) -> {}\n",
               r.atoms, r.masked ? fmt::format(" ({} masked)", r.masked) : std::string(), r.bricks, r.min_brick,
               r.max_brick, r.seconds, r.atoms / r.seconds / 1e6, r.rounds,
               r.shares > 1 ? fmt::format(", parsed in {} byte-range shares{}", r.shares,
                                          r.sorted_on > 1 ? fmt::format(", bricks sorted on {} ranks", r.sorted_on) : "")
                            : std::string(),
               imp.output);
}

}  // namespace

Command add_import(CLI::App& app, const GlobalOptions& g) {
  auto a = std::make_shared<ImportArgs>();
  ImportOptions& imp = a->imp;
  auto* sub = app.add_subcommand("import", "Partition an atom file into an HDF5 brick store");
  sub->add_option("input", imp.input, "Input atom file (LAMMPS dump or data, extended XYZ, POSCAR; plain or .gz)")
      ->required();
  sub->add_option("-o,--output", imp.output, "Output store (.h5)")->required();
  sub->add_option("--brick-atoms", imp.brick_atoms, "Target atoms per brick")->capture_default_str();
  sub->add_option("--format", imp.read.format, kInputFormatHelp)->capture_default_str();
  sub->add_option("--atom-style", imp.read.atom_style,
                  "LAMMPS data file atom style when its Atoms line names none: atomic, charge, full, molecular");
  sub->add_option("--frame", a->frame, "Frame of a multi-frame file: 0-based index, first or last")
      ->capture_default_str();
  sub->add_option("--types", a->types, "Element names of LAMMPS types 1,2,... e.g. Cu,Ni");
  sub->add_option("--tmp", imp.tmp_dir, "Directory for the temporary spill (default: beside the output)");
  sub->add_flag("--force", imp.force, "Overwrite an existing store");
  sub->add_flag("--sort-on-ranks", imp.sort_on_ranks,
                "mpirun: every rank sorts its own bricks (records exchanged by brick) when the shares fit --mem, "
                "instead of rank 0 sorting them all; same store bytes");
  sub->add_option("--repeat", a->repeat, "CIF: unit cells along a, b, c (NX NY NZ)")->expected(3);
  sub->add_option("--block", imp.read.block, "CIF: the data block to read, by name or 0-based index");
  sub->add_option("--reduce", a->reduce,
                  "DIST[:FRACTION]: keep boundary atoms, atoms with another species within DIST, and a uniform "
                  "sample (default 0.05) of the rest");
  sub->add_option("--ranges", imp.read.ranges, "Atom probe: .rng or .rrng range file for .pos/.epos input");
  sub->add_flag("--drop-unranged", imp.read.drop_unranged,
                "Atom probe: leave out ions outside every range (else species 'unranged')");
  sub->add_option("--crystal", a->crystal, "Crystal spec: a .toml spec or a POSCAR/.vasp unit cell");
  sub->add_option("--crystal-orientation", a->orient,
                  "Rotation of the lattice, rows 'a,b,c;d,e,f;g,h,i', or auto (fitted by the defects stage)");
  sub->add_option("--crystal-origin", a->origin, "Position of the lattice origin in the sample: x,y,z");
  sub->add_option("--mask", a->mask, "Species to leave out, comma separated (e.g. As)");
  sub->add_option("--scalar", a->scalar,
                  "Per-species value stored as scalar 'species_value', e.g. Ga=0,In=1 (others 0)");
  return {sub, [a, &g] { execute(*a, g); }, true};
}

}  // namespace mvis
