/// @file gen.h
/// @brief `mvis gen`: makes a sample (tools/samples.h) a slab at a time and
/// streams it to a LAMMPS dump, an extended XYZ file or H5MD, with the
/// crystal spec and a ground-truth list of the defective atoms. Memory
/// stays bounded for any atom count; the bytes depend only on the sample,
/// the size and the seed.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

namespace mvis {

struct GenOptions {
  std::string kind;     ///< a name from gen::sample_catalogue()
  std::string output;
  std::string format;   ///< lammps-dump, extxyz, h5md; "" = from the file name
  uint64_t atoms = 0;   ///< 0 = the sample's default
  uint64_t seed = 1;
  double lattice = 0;   ///< Å; 0 = the kind's default (plain lattices only)
  std::vector<std::string> species;  ///< override the default element(s) (plain lattices only)
  uint64_t mem_bytes = 0;            ///< budget for slabs in flight; 0 = 256 MiB
  /// Axes along which the sample is periodic (--periodic): whole cells
  /// along every axis, the box exactly those cells, its flags set, the
  /// ground truth taken across the periodic faces. Samples whose atoms
  /// tile (Sample::tiles) and random only; all false = the sample's own box.
  std::array<bool, 3> periodic{false, false, false};
  bool force = false;
};

struct GenReport {
  uint64_t atoms = 0;
  std::string format;
  std::string crystal_path;  ///< "" when the sample is not one crystal
  std::string truth_path;    ///< "" for samples without defects
  std::array<int64_t, 3> cells{};  ///< cells of the main lattice per axis
  std::array<double, 3> size{};    ///< box edges, Å
  std::array<bool, 3> periodic{};  ///< the box's flags as written
  uint64_t vacancies = 0;          ///< lattice sites left empty (not counting shapes)
  std::array<uint64_t, 5> defects{};  ///< atoms of each ground-truth kind (gen::Defect bit order)
};

/// The axes of `--periodic AXES`: a non-empty set of the letters x, y, z
/// ("xyz", "xy", "z", ...), each at most once; "" and "true" (a TOML
/// boolean in a --config file) mean all three, "false" none.
/// @throws UsageError naming the option.
std::array<bool, 3> parse_periodic_axes(const std::string& axes);

/// Help text: the samples, their defaults and parameters.
std::string gen_help();
GenReport generate(const GenOptions& opt);

/// Uniform double in [0, 1) from (seed, index, stream): counter-based, so
/// any slab can be made without the ones before it.
double hash_uniform(uint64_t seed, uint64_t index, uint64_t stream);

}  // namespace mvis
