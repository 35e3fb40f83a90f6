/// @file crystal.h
/// @brief The perfect crystal a sample is compared against: primitive
/// vectors, basis sites, orientation and origin. Written by the lattice
/// generators, read by defect quantification and pattern tetrahedralization.
#pragma once

#include <string>
#include <vector>

#include "io/box.h"

namespace mvis {

struct BasisSite {
  std::string species;
  Vec3 fractional;  ///< in units of the primitive vectors
};

struct CrystalSpec {
  std::string name;                 ///< e.g. "fcc Cu"
  Mat3 primitive{};                 ///< rows: primitive (or conventional) cell vectors, Å
  std::vector<BasisSite> basis;
  Mat3 orientation{{{1, 0, 0}, {0, 1, 0}, {0, 0, 1}}};  ///< rotation applied to the lattice
  Vec3 origin{0, 0, 0};             ///< position of the lattice origin in the sample

  /// Conventional cubic cells (lattice constant a, Å).
  static CrystalSpec fcc(const std::string& species, double a);
  static CrystalSpec bcc(const std::string& species, double a);
  static CrystalSpec diamond(const std::string& species, double a);
  static CrystalSpec rocksalt(const std::string& cation, const std::string& anion, double a);

  /// Cartesian position of basis site s in cell (i, j, k).
  Vec3 site_position(int i, int j, int k, size_t s) const;

  std::string to_toml() const;
  /// @throws InputError naming `source` and the field that is wrong.
  static CrystalSpec from_toml(const std::string& text, const std::string& source);
};

void write_crystal_toml(const CrystalSpec& spec, const std::string& path);
CrystalSpec read_crystal_toml(const std::string& path);
/// A crystal spec from a TOML spec (*.toml) or a VASP unit cell (POSCAR,
/// CONTCAR, *.vasp, *.poscar: the cell becomes the primitive vectors, its
/// atoms the basis). @throws InputError / IoError naming the file.
CrystalSpec read_crystal(const std::string& path);
/// "1,0,0;0,1,0;0,0,1" (rows) -> a rotation; checks it is one (orthonormal,
/// det +1, 1e-6). @throws UsageError naming `what`.
Mat3 parse_orientation(const std::string& text, const std::string& what);
/// "x,y,z" -> a vector. @throws UsageError naming `what`.
Vec3 parse_vec3(const std::string& text, const std::string& what);

}  // namespace mvis
