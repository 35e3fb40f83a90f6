// gemmi's CIF parser is header-only and heavy: it is compiled here only.
#include "io/cif.h"

#include <fmt/format.h>

#include <cmath>
#include <fstream>
// Debian's gemmi-dev ships without its bundled stb_sprintf: use snprintf.
#define USE_STD_SNPRINTF 1
#include <gemmi/cif.hpp>
#include <gemmi/smcif.hpp>
#include <numeric>

#include "io/error.h"
#include "io/progress.h"

namespace mvis {

namespace {

struct Cell {
  CrystalSpec spec;  ///< primitive = cell edges, basis = all sites of the unit cell
  std::vector<double> occupancy;
};

Cell read_cell(const std::string& path) {
  std::ifstream probe(path);
  if (!probe) throw IoError(fmt::format("{}: cannot open", path));
  gemmi::SmallStructure st;
  try {
    gemmi::cif::Document doc = gemmi::cif::read_file(path);
    if (doc.blocks.empty()) throw InputError(fmt::format("{}: no data block", path));
    const gemmi::cif::Block& block = doc.sole_block();
    for (const char* tag : {"_cell_length_a", "_cell_length_b", "_cell_length_c"})
      if (!block.find_value(tag)) throw InputError(fmt::format("{}: {} is missing", path, tag));
    st = gemmi::make_small_structure_from_block(block);
  } catch (const InputError&) {
    throw;
  } catch (const std::exception& e) {
    // gemmi's messages carry the line ("file.cif:12:3: ...") or the item
    std::string m = e.what();
    for (auto& c : m)
      if (c == '\n') c = ' ';
    throw InputError(m.rfind(path, 0) == 0 ? m : fmt::format("{}: {}", path, m));
  }
  if (!(st.cell.a > 0 && st.cell.b > 0 && st.cell.c > 0))
    throw InputError(fmt::format("{}: _cell_length_a/b/c missing or not positive", path));
  if (st.sites.empty()) throw InputError(fmt::format("{}: no _atom_site loop", path));
  if (!st.spacegroup_hm.empty() && !st.find_spacegroup())
    throw InputError(fmt::format("{}: unknown space group '{}'", path, st.spacegroup_hm));
  Cell c;
  c.spec.name = st.name.empty() ? path : st.name;
  // gemmi's orthogonalisation matrix has the cell vectors as columns
  const auto& m = st.cell.orth.mat;
  for (int i = 0; i < 3; ++i) c.spec.primitive[i] = {m[0][i], m[1][i], m[2][i]};
  for (const auto& s : st.get_all_unit_cell_sites()) {
    std::string el = s.element == gemmi::El::X ? s.type_symbol : std::string(s.element.name());
    if (el.empty()) throw InputError(fmt::format("{}: site '{}' has no element", path, s.label));
    Vec3 f{s.fract.x, s.fract.y, s.fract.z};
    for (auto& x : f) x -= std::floor(x);
    c.spec.basis.push_back({el, f});
    c.occupancy.push_back(s.occ);
  }
  return c;
}

}  // namespace

CrystalSpec read_cif_crystal(const std::string& path) { return read_cell(path).spec; }

CifReader::CifReader(const std::string& path, const ReadOptions& opt) : WholeFileReader(path) {
  {
    std::ifstream f(path, std::ios::binary | std::ios::ate);
    size_ = f ? static_cast<uint64_t>(f.tellg()) : 0;
  }
  const Cell cell = read_cell(path);
  const auto& r = opt.repeat;
  if (r[0] < 1 || r[1] < 1 || r[2] < 1) throw UsageError("--repeat needs three positive counts");
  Box box;
  for (int i = 0; i < 3; ++i) box.edges[i] = static_cast<double>(r[i]) * cell.spec.primitive[i];
  box.periodic = {true, true, true};
  box.defined = true;
  header_.box = box;
  bool partial = false;
  for (double o : cell.occupancy) partial |= o < 1.0;
  header_.scalar_names = {"occupancy"};
  atoms_.scalar_names = header_.scalar_names;
  atoms_.scalars.assign(1, {});
  int64_t id = 0;
  for (int k = 0; k < r[2]; ++k)
    for (int j = 0; j < r[1]; ++j)
      for (int i = 0; i < r[0]; ++i)
        for (size_t s = 0; s < cell.spec.basis.size(); ++s) {
          const Vec3 p = cell.spec.site_position(i, j, k, s);
          atoms_.position.insert(atoms_.position.end(), {p[0], p[1], p[2]});
          atoms_.species.push_back(header_.species.intern(cell.spec.basis[s].species));
          atoms_.id.push_back(++id);
          atoms_.scalars[0].push_back(cell.occupancy[s]);
        }
  header_.atoms = atoms_.size();
  if (partial) warn(fmt::format("{}: sites with occupancy below 1 are all kept (scalar 'occupancy')", path));
}

std::string CifReader::atom_location(uint64_t i) const { return fmt::format("{}: site {} (0-based)", path_, i); }

}  // namespace mvis
