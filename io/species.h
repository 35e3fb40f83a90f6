/// @file species.h
/// @brief Chemical species: element data (covalent radius, CPK colour, mass)
/// and the per-sample species table.
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace mvis {

struct ElementInfo {
  int z;                    ///< atomic number
  const char* symbol;       ///< "Cu"
  double covalent_radius;   ///< Å, Cordero et al., Dalton Trans. (2008) 2832
  uint32_t cpk_rgb;         ///< 0xRRGGBB, Jmol's CPK colour scheme
  double mass;              ///< standard atomic weight (IUPAC 2013, abridged), u
};

/// Looks up an element by symbol, case-insensitively ("cu", "CU" and "Cu").
std::optional<ElementInfo> find_element(std::string_view symbol);
/// Looks up an element by its exact symbol ("Co", not "CO": atom probe ion
/// names, where "CO" is carbon monoxide and "PA" no protactinium).
std::optional<ElementInfo> find_element_exact(std::string_view symbol);
/// All elements known to mvis, in order of atomic number.
const std::vector<ElementInfo>& elements();

struct Species {
  std::string name;      ///< element symbol, or "type3" for an unnamed LAMMPS type
  double radius = 1.5;   ///< Å (or the input's length unit)
  std::array<float, 3> color{0.8f, 0.4f, 0.8f};  ///< linear RGB in [0,1]
  int z = 0;             ///< atomic number, 0 when not an element

  /// Species for a name: element data when the name is an element symbol,
  /// neutral defaults otherwise (unknown types are allowed).
  static Species from_name(const std::string& name);
  /// The same, matching element symbols case-sensitively; other names
  /// (molecular ions "CO", "H2O") keep the neutral defaults.
  static Species from_exact_name(const std::string& name);
};

class SpeciesTable {
 public:
  /// Index of the species with this name, adding it when new.
  int32_t intern(const std::string& name);
  /// The same without case folding: "CO" and "Co" are two species.
  int32_t intern_exact(const std::string& name);
  std::optional<int32_t> find(const std::string& name) const;
  const Species& operator[](size_t i) const { return species_.at(i); }
  Species& at(size_t i) { return species_.at(i); }
  size_t size() const { return species_.size(); }
  const std::vector<Species>& all() const { return species_; }
  void push_back(Species s) { species_.push_back(std::move(s)); }

 private:
  std::vector<Species> species_;
};

}  // namespace mvis
