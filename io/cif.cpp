// gemmi's CIF parser is header-only and heavy: it is compiled here only.
#include "io/cif.h"

#include <fmt/format.h>
#include <fmt/ranges.h>

#include <cmath>
#include <fstream>
// Debian's gemmi-dev ships without its bundled stb_sprintf: use snprintf.
#define USE_STD_SNPRINTF 1
#include <gemmi/cif.hpp>
#include <gemmi/smcif.hpp>
#include <numeric>

#include "io/error.h"
#include "io/progress.h"
#include "io/text_numbers.h"

namespace mvis {

namespace {

struct Cell {
  CrystalSpec spec;  ///< primitive = cell edges, basis = all sites of the unit cell
  std::vector<double> occupancy;
};

/// The data block to read: `want` names one (by name, else a 0-based
/// index); without it the first block that has atom sites, said in a
/// warning when the file has several.
const gemmi::cif::Block& choose_block(const gemmi::cif::Document& doc, const std::string& path,
                                      const std::string& want) {
  std::vector<std::string> names;
  for (const auto& b : doc.blocks) names.push_back(b.name);
  if (!want.empty()) {
    for (const auto& b : doc.blocks)
      if (b.name == want) return b;
    uint64_t i = 0;
    if (parse_uint(want, i) && i < doc.blocks.size()) return doc.blocks[i];
    throw UsageError(fmt::format("--block {}: {} has no such data block (it has {}: {})", want, path,
                                 doc.blocks.size(), fmt::join(names, ", ")));
  }
  if (doc.blocks.size() == 1) return doc.blocks[0];
  for (size_t i = 0; i < doc.blocks.size(); ++i) {
    const auto& b = doc.blocks[i];
    if (!const_cast<gemmi::cif::Block&>(b).find_values("_atom_site_fract_x")) continue;
    warn(fmt::format("{}: {} data blocks ({}); reading '{}' (block {}), the first with atom sites; choose one with "
                     "--block NAME|N",
                     path, doc.blocks.size(), fmt::join(names, ", "), b.name, i));
    return b;
  }
  throw InputError(fmt::format("{}: none of its {} data blocks has an _atom_site loop", path, doc.blocks.size()));
}

/// The symmetry operations the block lists (_space_group_symop_operation_xyz,
/// or the older _symmetry_equiv_pos_as_xyz); empty when it lists none.
std::vector<gemmi::Op> listed_symops(const gemmi::cif::Block& block_, const std::string& path, std::string& tag) {
  auto& block = const_cast<gemmi::cif::Block&>(block_);
  std::vector<gemmi::Op> ops;
  for (const char* t : {"_space_group_symop_operation_xyz", "_symmetry_equiv_pos_as_xyz"}) {
    gemmi::cif::Column col = block.find_values(t);
    if (!col || col.length() == 0) continue;
    tag = t;
    for (int i = 0; i < col.length(); ++i) {
      const std::string xyz = gemmi::cif::as_string(col[i]);
      try {
        ops.push_back(gemmi::parse_triplet(xyz));
      } catch (const std::exception& e) {
        throw InputError(fmt::format("{}: {} '{}' is not a symmetry operation ({})", path, t, xyz, e.what()));
      }
    }
    break;
  }
  return ops;
}

/// gemmi reads a malformed number ("0.375|0", "?", "1e999") as NaN or
/// infinity and carries on: such a site would become atoms at NaN
/// positions. Every coordinate and occupancy of the _atom_site loop must
/// be a finite CIF number (an uncertainty in brackets allowed).
void check_site_numbers(const gemmi::cif::Block& block_, const std::string& path) {
  auto& block = const_cast<gemmi::cif::Block&>(block_);
  gemmi::cif::Table t = block.find("_atom_site_", {"label", "?fract_x", "?fract_y", "?fract_z", "?occupancy"});
  if (!t.ok()) return;
  const gemmi::cif::Item* loop = block.find_loop_item("_atom_site_label");
  const std::string at = loop ? fmt::format("{}:{}", path, loop->line_number) : path;
  const char* names[] = {"_atom_site_fract_x", "_atom_site_fract_y", "_atom_site_fract_z", "_atom_site_occupancy"};
  for (int k = 1; k <= 3; ++k)
    if (!t.has_column(k)) throw InputError(fmt::format("{}: the _atom_site loop has no {}", at, names[k - 1]));
  for (size_t r = 0; r < t.length(); ++r) {
    gemmi::cif::Table::Row row = t[r];
    for (int k = 1; k <= 4; ++k) {
      if (!row.has(k)) continue;
      const std::string& v = row[k];
      if (k == 4 && gemmi::cif::is_null(v)) continue;  // unknown occupancy: 1
      const double x = gemmi::cif::as_number(v);
      if (!std::isfinite(x) || (k == 4 && !(x >= 0 && x <= 1)))
        throw InputError(fmt::format("{}: site '{}' (row {} of the _atom_site loop): {} '{}' is not {}", at,
                                     gemmi::cif::as_string(row[0]), r + 1, names[k - 1], v,
                                     k == 4 ? "an occupancy between 0 and 1" : "a finite number"));
    }
  }
}

Cell read_cell(const std::string& path, const std::string& want_block = {}) {
  std::ifstream probe(path);
  if (!probe) throw IoError(fmt::format("{}: cannot open", path));
  gemmi::SmallStructure st;
  std::vector<gemmi::Op> ops;
  std::string ops_tag;
  try {
    gemmi::cif::Document doc = gemmi::cif::read_file(path);
    if (doc.blocks.empty()) throw InputError(fmt::format("{}: no data block", path));
    const gemmi::cif::Block& block = choose_block(doc, path, want_block);
    for (const char* tag : {"_cell_length_a", "_cell_length_b", "_cell_length_c"})
      if (!block.find_value(tag)) throw InputError(fmt::format("{}: {} is missing", path, tag));
    check_site_numbers(block, path);
    st = gemmi::make_small_structure_from_block(block);
    ops = listed_symops(block, path, ops_tag);
  } catch (const Error&) {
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
  if (!ops.empty()) {
    // The listed operations are the file's own word: they win over the
    // H-M name, which may be one gemmi does not know ("R -3 c R").
    st.cell.images.clear();
    for (const gemmi::Op& op : ops) {
      gemmi::Op w = op;
      w.wrap();  // "x+1,y,z" is the identity too
      if (w == gemmi::Op::identity()) continue;
      st.cell.images.push_back(gemmi::Transform{gemmi::rot_as_mat33(w), gemmi::tran_as_vec3(w)});
    }
    st.cell.cs_count = static_cast<short>(st.cell.images.size());
  } else if (!st.spacegroup_hm.empty()) {
    if (!st.find_spacegroup())
      throw InputError(fmt::format("{}: unknown space group '{}' and no _space_group_symop_operation_xyz loop", path,
                                   st.spacegroup_hm));
  } else {
    warn(fmt::format("{}: no symmetry operations and no space group name: read as P1 (the sites as listed)", path));
  }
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

CrystalSpec read_cif_crystal(const std::string& path, const std::string& block) { return read_cell(path, block).spec; }

CifReader::CifReader(const std::string& path, const ReadOptions& opt) : WholeFileReader(path) {
  {
    std::ifstream f(path, std::ios::binary | std::ios::ate);
    size_ = f ? static_cast<uint64_t>(f.tellg()) : 0;
  }
  const Cell cell = read_cell(path, opt.block);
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
