#include "io/species.h"

#include <algorithm>
#include <cctype>

namespace mvis {

namespace {
// Radii: B. Cordero et al., "Covalent radii revisited", Dalton Trans. (2008)
// 2832-2838 (low-spin values for Mn, Fe, Co; sp3 for C).
// Colours: the CPK scheme as used by Jmol.
const std::vector<ElementInfo> kElements = {
    {1, "H", 0.31, 0xFFFFFF, 1.008},       {2, "He", 0.28, 0xD9FFFF, 4.0026},
    {3, "Li", 1.28, 0xCC80FF, 6.94},       {4, "Be", 0.96, 0xC2FF00, 9.0122},
    {5, "B", 0.84, 0xFFB5B5, 10.81},       {6, "C", 0.76, 0x909090, 12.011},
    {7, "N", 0.71, 0x3050F8, 14.007},      {8, "O", 0.66, 0xFF0D0D, 15.999},
    {9, "F", 0.57, 0x90E050, 18.998},      {10, "Ne", 0.58, 0xB3E3F5, 20.180},
    {11, "Na", 1.66, 0xAB5CF2, 22.990},    {12, "Mg", 1.41, 0x8AFF00, 24.305},
    {13, "Al", 1.21, 0xBFA6A6, 26.982},    {14, "Si", 1.11, 0xF0C8A0, 28.085},
    {15, "P", 1.07, 0xFF8000, 30.974},     {16, "S", 1.05, 0xFFFF30, 32.06},
    {17, "Cl", 1.02, 0x1FF01F, 35.45},     {18, "Ar", 1.06, 0x80D1E3, 39.948},
    {19, "K", 2.03, 0x8F40D4, 39.098},     {20, "Ca", 1.76, 0x3DFF00, 40.078},
    {21, "Sc", 1.70, 0xE6E6E6, 44.956},    {22, "Ti", 1.60, 0xBFC2C7, 47.867},
    {23, "V", 1.53, 0xA6A6AB, 50.942},     {24, "Cr", 1.39, 0x8A99C7, 51.996},
    {25, "Mn", 1.39, 0x9C7AC7, 54.938},    {26, "Fe", 1.32, 0xE06633, 55.845},
    {27, "Co", 1.26, 0xF090A0, 58.933},    {28, "Ni", 1.24, 0x50D050, 58.693},
    {29, "Cu", 1.32, 0xC88033, 63.546},    {30, "Zn", 1.22, 0x7D80B0, 65.38},
    {31, "Ga", 1.22, 0xC28F8F, 69.723},    {32, "Ge", 1.20, 0x668F8F, 72.630},
    {33, "As", 1.19, 0xBD80E3, 74.922},    {34, "Se", 1.20, 0xFFA100, 78.971},
    {35, "Br", 1.20, 0xA62929, 79.904},    {36, "Kr", 1.16, 0x5CB8D1, 83.798},
    {37, "Rb", 2.20, 0x702EB0, 85.468},    {38, "Sr", 1.95, 0x00FF00, 87.62},
    {39, "Y", 1.90, 0x94FFFF, 88.906},     {40, "Zr", 1.75, 0x94E0E0, 91.224},
    {41, "Nb", 1.64, 0x73C2C9, 92.906},    {42, "Mo", 1.54, 0x54B5B5, 95.95},
    {43, "Tc", 1.47, 0x3B9E9E, 98.0},      {44, "Ru", 1.46, 0x248F8F, 101.07},
    {45, "Rh", 1.42, 0x0A7D8C, 102.91},    {46, "Pd", 1.39, 0x006985, 106.42},
    {47, "Ag", 1.45, 0xC0C0C0, 107.87},    {48, "Cd", 1.44, 0xFFD98F, 112.41},
    {49, "In", 1.42, 0xA67573, 114.82},    {50, "Sn", 1.39, 0x668080, 118.71},
    {51, "Sb", 1.39, 0x9E63B5, 121.76},    {52, "Te", 1.38, 0xD47A00, 127.60},
    {53, "I", 1.39, 0x940094, 126.90},     {54, "Xe", 1.40, 0x429EB0, 131.29},
    {55, "Cs", 2.44, 0x57178F, 132.91},    {56, "Ba", 2.15, 0x00C900, 137.33},
    {57, "La", 2.07, 0x70D4FF, 138.91},    {58, "Ce", 2.04, 0xFFFFC7, 140.12},
    {59, "Pr", 2.03, 0xD9FFC7, 140.91},    {60, "Nd", 2.01, 0xC7FFC7, 144.24},
    {61, "Pm", 1.99, 0xA3FFC7, 145.0},     {62, "Sm", 1.98, 0x8FFFC7, 150.36},
    {63, "Eu", 1.98, 0x61FFC7, 151.96},    {64, "Gd", 1.96, 0x45FFC7, 157.25},
    {65, "Tb", 1.94, 0x30FFC7, 158.93},    {66, "Dy", 1.92, 0x1FFFC7, 162.50},
    {67, "Ho", 1.92, 0x00FF9C, 164.93},    {68, "Er", 1.89, 0x00E675, 167.26},
    {69, "Tm", 1.90, 0x00D452, 168.93},    {70, "Yb", 1.87, 0x00BF38, 173.05},
    {71, "Lu", 1.87, 0x00AB24, 174.97},    {72, "Hf", 1.75, 0x4DC2FF, 178.49},
    {73, "Ta", 1.70, 0x4DA6FF, 180.95},    {74, "W", 1.62, 0x2194D6, 183.84},
    {75, "Re", 1.51, 0x267DAB, 186.21},    {76, "Os", 1.44, 0x266696, 190.23},
    {77, "Ir", 1.41, 0x175487, 192.22},    {78, "Pt", 1.36, 0xD0D0E0, 195.08},
    {79, "Au", 1.36, 0xFFD123, 196.97},    {80, "Hg", 1.32, 0xB8B8D0, 200.59},
    {81, "Tl", 1.45, 0xA6544D, 204.38},    {82, "Pb", 1.46, 0x575961, 207.2},
    {83, "Bi", 1.48, 0x9E4FB5, 208.98},    {84, "Po", 1.40, 0xAB5C00, 209.0},
    {85, "At", 1.50, 0x754F45, 210.0},     {86, "Rn", 1.50, 0x428296, 222.0},
    {87, "Fr", 2.60, 0x420066, 223.0},     {88, "Ra", 2.21, 0x007D00, 226.0},
    {89, "Ac", 2.15, 0x70ABFA, 227.0},     {90, "Th", 2.06, 0x00BAFF, 232.04},
    {91, "Pa", 2.00, 0x00A1FF, 231.04},    {92, "U", 1.96, 0x008FFF, 238.03},
    {93, "Np", 1.90, 0x0080FF, 237.0},     {94, "Pu", 1.87, 0x006BFF, 244.0},
    {95, "Am", 1.80, 0x545CF2, 243.0},     {96, "Cm", 1.69, 0x785CE3, 247.0},
};

bool iequal(std::string_view a, std::string_view b) {
  return a.size() == b.size() && std::equal(a.begin(), a.end(), b.begin(), [](char x, char y) {
           return std::tolower(static_cast<unsigned char>(x)) ==
                  std::tolower(static_cast<unsigned char>(y));
         });
}
}  // namespace

const std::vector<ElementInfo>& elements() { return kElements; }

std::optional<ElementInfo> find_element(std::string_view symbol) {
  for (const auto& e : kElements)
    if (iequal(e.symbol, symbol)) return e;
  return std::nullopt;
}

std::optional<ElementInfo> find_element_exact(std::string_view symbol) {
  for (const auto& e : kElements)
    if (e.symbol == symbol) return e;
  return std::nullopt;
}

namespace {
Species species_of(const std::string& name, const std::optional<ElementInfo>& found) {
  Species s;
  s.name = name;
  if (const auto& e = found) {
    s.name = e->symbol;
    s.radius = e->covalent_radius;
    s.z = e->z;
    s.color = {((e->cpk_rgb >> 16) & 0xFF) / 255.0f, ((e->cpk_rgb >> 8) & 0xFF) / 255.0f,
               (e->cpk_rgb & 0xFF) / 255.0f};
  }
  return s;
}
}  // namespace

Species Species::from_name(const std::string& name) { return species_of(name, find_element(name)); }
Species Species::from_exact_name(const std::string& name) { return species_of(name, find_element_exact(name)); }

int32_t SpeciesTable::intern(const std::string& name) {
  Species s = Species::from_name(name);  // normalises "cu" to "Cu"
  if (auto i = find(s.name)) return *i;
  species_.push_back(std::move(s));
  return static_cast<int32_t>(species_.size() - 1);
}

int32_t SpeciesTable::intern_exact(const std::string& name) {
  if (auto i = find(name)) return *i;
  species_.push_back(Species::from_exact_name(name));
  return static_cast<int32_t>(species_.size() - 1);
}

std::optional<int32_t> SpeciesTable::find(const std::string& name) const {
  for (size_t i = 0; i < species_.size(); ++i)
    if (species_[i].name == name) return static_cast<int32_t>(i);
  return std::nullopt;
}

}  // namespace mvis
