/// @file gen.h
/// @brief Dataset generators: random points and perfect cubic lattices,
/// streamed to a LAMMPS dump a slab at a time, deterministic for a seed.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace mvis {

struct GenOptions {
  std::string kind;     ///< random, fcc, bcc, diamond, rocksalt
  std::string output;   ///< LAMMPS dump path (.gz compresses)
  uint64_t atoms = 0;
  uint64_t seed = 1;
  double lattice = 0;   ///< Å; 0 = the kind's default
  std::vector<std::string> species;  ///< override the default element(s)
  bool force = false;
};

struct GenReport {
  uint64_t atoms = 0;
  std::string crystal_path;  ///< "" for random
  double lattice = 0;
  int cells = 0;             ///< cells per axis
};

/// Kinds and their defaults, for help text.
std::vector<std::string> gen_kinds();
std::string gen_help();
GenReport generate(const GenOptions& opt);

/// Uniform double in [0, 1) from (seed, index, stream): counter-based, so
/// any slab can be made without the ones before it.
double hash_uniform(uint64_t seed, uint64_t index, uint64_t stream);

}  // namespace mvis
