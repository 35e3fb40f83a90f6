/// @file atoms.h
/// @brief A batch of atoms as plain arrays (struct of arrays), the unit that
/// readers produce, the store reads and writes, and TBB ranges split.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "io/box.h"
#include "io/crystal.h"
#include "io/species.h"

namespace mvis {

struct AtomBatch {
  std::vector<double> position;  ///< x0 y0 z0 x1 y1 z1 ...
  std::vector<int32_t> species;  ///< index into the sample's SpeciesTable
  std::vector<int64_t> id;       ///< atom id from the input (or 1..N)
  std::vector<std::string> scalar_names;
  std::vector<std::vector<double>> scalars;  ///< scalars[k][i], parallel to scalar_names

  size_t size() const { return id.size(); }
  void clear();
  void reserve(size_t n);
  Vec3 pos(size_t i) const { return {position[3 * i], position[3 * i + 1], position[3 * i + 2]}; }
};

/// The length unit of coordinates recorded as `units` (SampleHeader,
/// StoreMeta): "nm" for atom probe data and H5MD unit="nm", the LAMMPS
/// style's ("lj" -> "sigma", "si" -> "m", "cgs" -> "cm", "electron" ->
/// "Bohr", "micro" -> "um", "nano" -> "nm"), else "A" (Å: metal, real and
/// unknown). Every length mvis reports carries it.
std::string length_unit(const std::string& units);
/// Ångström per `length_unit(units)`, for the Å defaults (covalent radii);
/// 0 when the unit has no fixed length (LJ's sigma).
double angstrom_per_unit(const std::string& units);

/// What a reader learns about a sample before (or while) streaming its atoms.
struct SampleHeader {
  Box box;
  SpeciesTable species;
  std::vector<std::string> scalar_names;
  uint64_t atoms = 0;
  int64_t timestep = 0;
  double time = 0;
  bool has_time = false;
  std::string units;  ///< LAMMPS units style, "nm" (atom probe, H5MD unit="nm"), or "" when unknown
  std::optional<CrystalSpec> crystal;  ///< a crystal block in the input (native format)
};

}  // namespace mvis
