#include "io/atoms.h"

namespace mvis {

void AtomBatch::clear() {
  position.clear();
  species.clear();
  id.clear();
  for (auto& s : scalars) s.clear();
}

void AtomBatch::reserve(size_t n) {
  position.reserve(3 * n);
  species.reserve(n);
  id.reserve(n);
  for (auto& s : scalars) s.reserve(n);
}

std::string length_unit(const std::string& units) {
  if (units == "nm" || units == "nano") return "nm";
  if (units == "lj") return "sigma";
  if (units == "si") return "m";
  if (units == "cgs") return "cm";
  if (units == "electron") return "Bohr";
  if (units == "micro") return "um";
  return "A";
}

double angstrom_per_unit(const std::string& units) {
  const std::string u = length_unit(units);
  return u == "nm" ? 10.0 : u == "m" ? 1e10 : u == "cm" ? 1e8 : u == "Bohr" ? 0.529177210903 : u == "um" ? 1e4
         : u == "sigma" ? 0.0 : 1.0;
}

}  // namespace mvis
