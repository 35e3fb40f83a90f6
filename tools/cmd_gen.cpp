/// @file cmd_gen.cpp
/// @brief `mvis gen SAMPLE -o FILE`: its options and report; the generator
/// itself is gen.h.
#include <CLI/CLI.hpp>
#include <fmt/format.h>

#include <memory>
#include <string>

#include "io/text_numbers.h"
#include "tools/commands.h"
#include "tools/gen.h"

namespace mvis {

namespace {

struct GenArgs {
  GenOptions gen;
  std::string species;  ///< comma separated
  std::string periodic;  ///< --periodic AXES; "" with the bare flag
  bool periodic_given = false;
};

void execute(GenArgs& a, const GlobalOptions& g) {
  GenOptions& gen = a.gen;
  gen.species = split_commas(a.species);
  gen.mem_bytes = g.mem_bytes;
  if (a.periodic_given) gen.periodic = parse_periodic_axes(a.periodic);
  GenReport r = generate(gen);
  if (g.quiet) return;
  std::string axes;  // only when asked for: plain lattices set flags of their own
  for (size_t i = 0; i < 3; ++i)
    if (r.periodic[i] && gen.periodic[i]) axes += "xyz"[i];
  fmt::print("wrote {} atoms of {} to {} ({}, box {:.2f} x {:.2f} x {:.2f} A{})\n", r.atoms, gen.kind, gen.output,
             r.format, r.size[0], r.size[1], r.size[2], axes.empty() ? "" : ", periodic along " + axes);
  if (!r.crystal_path.empty()) fmt::print("crystal spec: {}\n", r.crystal_path);
  if (!r.truth_path.empty())
    fmt::print("ground truth: {} (displaced {}, interstitial {}, substitutional {}, vacancy-neighbour {}, "
               "surface {}; {} empty sites)\n",
               r.truth_path, r.defects[0], r.defects[1], r.defects[2], r.defects[3], r.defects[4], r.vacancies);
}

}  // namespace

Command add_gen(CLI::App& app, const GlobalOptions& g) {
  auto a = std::make_shared<GenArgs>();
  GenOptions& gen = a->gen;
  auto* sub = app.add_subcommand(
      "gen", "Generate a sample (the paper's ten datasets or a plain lattice) with its crystal spec and ground truth");
  sub->add_option("sample", gen.kind, "Sample name (see the list below)")->required();
  sub->add_option("-o,--output", gen.output, "Output file (.gz compresses text; .h5 selects H5MD)")->required();
  sub->add_option("--atoms,-n", gen.atoms, "Number of atoms (default: the sample's, the paper's size)")
      ->check(CLI::PositiveNumber);
  sub->add_option("--seed", gen.seed, "Random seed")->capture_default_str();
  sub->add_option("--format", gen.format, "lammps-dump, extxyz or h5md (default: from the file name)");
  sub->add_option("--lattice", gen.lattice, "Lattice constant in Angstrom (plain lattices; random: mean spacing)");
  sub->add_option("--species", a->species, "Element(s) to use, comma separated (plain lattices; rocksalt: cation,anion)");
  auto* per = sub->add_option("--periodic", a->periodic,
                              "Periodic along AXES (xyz when bare, or e.g. xy, z): whole cells, box flags set "
                              "(plain lattices, diamond-vacancy, random)")
                  ->expected(0, 1);
  sub->add_flag("--force", gen.force, "Overwrite existing outputs");
  sub->footer(gen_help());
  return {sub, [a, per, &g] {
            a->periodic_given = per->count() > 0;
            execute(*a, g);
          }};
}

}  // namespace mvis
