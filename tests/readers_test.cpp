// Readers of issue "formats": extended XYZ, POSCAR, LAMMPS data.
#include <gtest/gtest.h>

#include <cmath>

#include "io/error.h"
#include "io/extxyz.h"
#include "io/lammps_data.h"
#include "io/poscar.h"
#include "io/reader.h"
#include "test_util.h"

namespace mvis {
namespace {

using test::TempDir;
using test::write_file;

struct Read {
  SampleHeader header;
  AtomBatch atoms;
  SpeciesTable species;  ///< final order
  std::string format;
};

Read read_path(const std::string& path, ReadOptions opt = {}) {
  auto r = open_reader(path, opt);
  Read out;
  out.format = r->format();
  r->stream([&](const AtomBatch& b, uint64_t first) {
    EXPECT_EQ(first, out.atoms.size());
    for (size_t i = 0; i < b.size(); ++i) {
      out.atoms.position.insert(out.atoms.position.end(), {b.position[3 * i], b.position[3 * i + 1], b.position[3 * i + 2]});
      out.atoms.id.push_back(b.id[i]);
      out.atoms.species.push_back(b.species[i]);
    }
    out.atoms.scalars.resize(b.scalars.size());
    for (size_t k = 0; k < b.scalars.size(); ++k)
      out.atoms.scalars[k].insert(out.atoms.scalars[k].end(), b.scalars[k].begin(), b.scalars[k].end());
  });
  auto remap = r->final_species_order(out.species);
  for (auto& s : out.atoms.species) s = remap[s];
  out.header = r->header();
  return out;
}

std::string expect_error(const std::string& path, ReadOptions opt = {}) {
  try {
    read_path(path, opt);
  } catch (const InputError& e) {
    const std::string m = e.what();
    EXPECT_EQ(m.rfind(path, 0), 0u) << "message must start with the file: " << m;
    EXPECT_EQ(m.find('\n'), std::string::npos) << m;
    return m;
  }
  ADD_FAILURE() << "no InputError for " << path;
  return "";
}

TEST(ExtXyz, CommentParser) {
  auto kv = parse_extxyz_comment(R"(Lattice="1 0 0 0 2 0 0 0 3" Properties=species:S:1:pos:R:3 energy=-1.5 flag pbc='T F T')", "x");
  ASSERT_EQ(kv.size(), 5u);
  EXPECT_EQ(kv[0].second, "1 0 0 0 2 0 0 0 3");
  EXPECT_EQ(kv[3].first, "flag");
  EXPECT_EQ(kv[3].second, "T");
  EXPECT_EQ(kv[4].second, "T F T");
  EXPECT_THROW(parse_extxyz_comment("Lattice=\"1 2", "x"), InputError);
}

TEST(ExtXyz, PropertiesLatticeFramesAndScalars) {
  TempDir d;
  const std::string frame0 =
      "3\nLattice=\"10 0 0 0 11 0 1 0 12\" Properties=species:S:1:pos:R:3:q:R:1:f:R:3:fixed:L:1:tag:S:1 pbc=\"T T F\"\n"
      "Cu 1 2 3 0.5 1 2 3 T a\nNi 4 5 6 -0.5 4 5 6 F b\nCu 7 8 9 0 7 8 9 T c\n";
  const std::string frame1 = "2\nProperties=species:S:1:pos:R:3 Time=2.5\nO 0 0 0\nH 1 1 1\n";
  write_file(d.file("a.extxyz"), frame0 + frame1);
  Read r = read_path(d.file("a.extxyz"));
  EXPECT_EQ(r.format, "extxyz");
  ASSERT_EQ(r.atoms.size(), 3u);
  EXPECT_TRUE(r.header.box.defined);
  EXPECT_DOUBLE_EQ(r.header.box.edges[2][0], 1.0);
  EXPECT_TRUE(r.header.box.periodic[1]);
  EXPECT_FALSE(r.header.box.periodic[2]);
  EXPECT_EQ(r.header.scalar_names, (std::vector<std::string>{"q", "f_x", "f_y", "f_z", "fixed"}));
  EXPECT_DOUBLE_EQ(r.atoms.scalars[0][1], -0.5);
  EXPECT_DOUBLE_EQ(r.atoms.scalars[3][2], 9);
  EXPECT_EQ(r.atoms.scalars[4], (std::vector<double>{1, 0, 1}));
  EXPECT_EQ(r.species[r.atoms.species[1]].name, "Ni");
  EXPECT_EQ(r.atoms.id, (std::vector<int64_t>{1, 2, 3}));
  ReadOptions last;
  last.frame = -1;
  Read l = read_path(d.file("a.extxyz"), last);
  ASSERT_EQ(l.atoms.size(), 2u);
  EXPECT_FALSE(l.header.box.defined);
  EXPECT_TRUE(l.header.has_time);
  EXPECT_DOUBLE_EQ(l.header.time, 2.5);
  EXPECT_EQ(l.species[l.atoms.species[1]].name, "H");
}

TEST(ExtXyz, PlainXyzAndLatticeDefaultsToPeriodic) {
  TempDir d;
  write_file(d.file("p.xyz"), "2\nwater-ish\nO 0 0 0\nH 0.9 0 0\n");
  Read p = read_path(d.file("p.xyz"));
  EXPECT_FALSE(p.header.box.defined);
  EXPECT_DOUBLE_EQ(p.atoms.position[3], 0.9);
  write_file(d.file("l.xyz"), "1\nLattice=\"2 0 0 0 2 0 0 0 2\"\nFe 1 1 1\n");
  Read l = read_path(d.file("l.xyz"));
  EXPECT_TRUE(l.header.box.periodic[0] && l.header.box.periodic[2]);
}

TEST(ExtXyz, BadInput) {
  TempDir d;
  struct Case {
    const char* name;
    std::string text;
    std::string expect;
  };
  const std::vector<Case> cases = {
      {"truncated", "3\n\nCu 0 0 0\nCu 1 1 1\n", ":5: truncated"},
      {"too_many", "1\n\nCu 0 0 0\nCu 1 1 1\n", ":4: more atom lines than the atom count (1)"},
      {"count", "three\n\nCu 0 0 0\n", ":1: expected the atom count"},
      {"garbage", "2\n\nCu 0 0 0\nCu 1 x 1\n", ":4: column 'pos': 'x' is not a finite number"},
      {"nan", "1\n\nCu 0 nan 0\n", ":3: column 'pos': 'nan' is not a finite number"},
      {"columns", "1\n\nCu 0 0\n", ":3: expected 4 columns, found 3"},
      {"lattice", "1\nLattice=\"1 0 0 0 1 0\"\nCu 0 0 0\n", ":2: Lattice needs 9 numbers"},
      {"props", "1\nProperties=species:S:1:pos:R\nCu 0 0 0\n", ":2: Properties 'species:S:1:pos:R' is not"},
      {"nopos", "1\nProperties=species:S:1:r:R:3\nCu 0 0 0\n", ":2: Properties has no pos:R:3 column"},
      {"badtype", "1\nProperties=species:S:1:pos:R:3:w:Q:1\nCu 0 0 0 1\n", "unknown type 'Q'"},
      {"bool", "1\nProperties=species:S:1:pos:R:3:m:L:1\nCu 0 0 0 maybe\n", ":3: column 'm': 'maybe' is not T or F"},
      {"frame", "1\n\nCu 0 0 0\n", "frame 3 does not exist"},
  };
  for (const auto& c : cases) {
    write_file(d.file(c.name), c.text);
    ReadOptions o;
    o.format = "extxyz";
    if (std::string(c.name) == "frame") o.frame = 3;
    const std::string m = expect_error(d.file(c.name), o);
    EXPECT_NE(m.find(c.expect), std::string::npos) << c.name << ": " << m;
  }
}

TEST(Poscar, Vasp5DirectSelectiveAndScale) {
  TempDir d;
  write_file(d.file("POSCAR"),
             "GaAs\n2.0\n1 0 0\n0 1 0\n0 0 1\nGa As\n1 2\nSelective dynamics\nDirect\n"
             "0 0 0 T T F\n0.25 0.25 0.25 F F F\n0.5 0.5 0 T F T\n");
  Read r = read_path(d.file("POSCAR"));
  EXPECT_EQ(r.format, "poscar");
  ASSERT_EQ(r.atoms.size(), 3u);
  EXPECT_DOUBLE_EQ(r.header.box.edges[1][1], 2.0);
  EXPECT_DOUBLE_EQ(r.atoms.position[3], 0.5);  // 0.25 * 2
  EXPECT_EQ(r.species[r.atoms.species[2]].name, "As");
  EXPECT_EQ(r.header.scalar_names[0], "selective_x");
  EXPECT_EQ(r.atoms.scalars[2], (std::vector<double>{0, 0, 1}));
}

TEST(Poscar, CartesianNegativeScaleThreeScalesAndVasp4) {
  TempDir d;
  // negative scale = volume 27 -> cell 3x3x3 from a unit cube; Cartesian
  // coordinates are scaled too.
  write_file(d.file("a.vasp"), "c\n-27\n1 0 0\n0 1 0\n0 0 1\nSi\n1\nCartesian\n0.5 0.5 0.5\n");
  Read a = read_path(d.file("a.vasp"));
  EXPECT_NEAR(a.header.box.edges[0][0], 3.0, 1e-12);
  EXPECT_NEAR(a.atoms.position[0], 1.5, 1e-12);
  write_file(d.file("b.vasp"), "c\n1 2 3\n1 0 0\n0 1 0\n0 0 1\n2\nDirect\n0.5 0.5 0.5\n0 0 0\n");
  ReadOptions o;
  o.type_names = {"Fe"};
  Read b = read_path(d.file("b.vasp"), o);
  EXPECT_DOUBLE_EQ(b.header.box.edges[2][2], 3.0);
  EXPECT_DOUBLE_EQ(b.atoms.position[1], 1.0);
  EXPECT_EQ(b.species[0].name, "Fe");  // VASP 4: names from --types
}

TEST(Poscar, BadInput) {
  TempDir d;
  const std::string head = "x\n1\n1 0 0\n0 1 0\n0 0 1\nCu\n2\nDirect\n";
  const std::vector<std::pair<std::string, std::string>> cases = {
      {head + "0 0 0\n", ":10: truncated"},
      {head + "0 0 0\n0 y 0\n", ":10: coordinate 'y' is not a finite number"},
      {head + "0 0 0\n0 0\n", ":10: expected 3 columns, found 2"},
      {"x\n1\n1 0 0\n0 1 0\n0 0 0\nCu\n1\nDirect\n0 0 0\n", "zero volume"},
      {"x\n1\n1 0 0\n0 1 0\n0 0 1\nCu Ni\n1\nDirect\n0 0 0\n", ":7: 2 species names but 1 counts"},
      {"x\n1\n1 0 0\n0 1 0\n0 0 1\nCu\n1\nPolar\n0 0 0\n", ":8: expected 'Direct' or 'Cartesian'"},
      {"x\nnone\n", ":2: the scale line needs 1 or 3 numbers"},
  };
  for (size_t i = 0; i < cases.size(); ++i) {
    const std::string p = d.file(fmt::format("POSCAR_{}", i));
    write_file(p, cases[i].first);
    const std::string m = expect_error(p);
    EXPECT_NE(m.find(cases[i].second), std::string::npos) << i << ": " << m;
  }
}

TEST(LammpsData, StylesImageFlagsMassesAndTilt) {
  TempDir d;
  write_file(d.file("a.data"),
             "LAMMPS data file\n\n3 atoms\n2 atom types\n\n0 10 xlo xhi\n-1 9 ylo yhi\n0 5 zlo zhi\n1.5 0 -0.5 xy xz yz\n\n"
             "Masses\n\n1 26.98\n2 58.69 # Ni\n\nAtoms # full\n\n"
             "3 7 2 -0.5 1 2 3 0 1 -1\n1 7 1 0.25 4 5 1 0 0 0\n2 8 1 0.25 7 8 2 1 0 0\n\nVelocities\n\n1 0 0 0\n");
  Read r = read_path(d.file("a.data"));
  EXPECT_EQ(r.format, "lammps-data");
  ASSERT_EQ(r.atoms.size(), 3u);
  EXPECT_EQ(r.atoms.id, (std::vector<int64_t>{3, 1, 2}));
  EXPECT_EQ(r.header.scalar_names, (std::vector<std::string>{"mol", "q", "ix", "iy", "iz"}));
  EXPECT_EQ(r.species[0].name, "Al");  // from the mass
  EXPECT_EQ(r.species[1].name, "Ni");  // from the comment
  EXPECT_EQ(r.species[r.atoms.species[0]].name, "Ni");
  EXPECT_DOUBLE_EQ(r.atoms.scalars[1][0], -0.5);
  EXPECT_DOUBLE_EQ(r.atoms.scalars[4][0], -1);
  EXPECT_DOUBLE_EQ(r.header.box.edges[1][0], 1.5);
  EXPECT_DOUBLE_EQ(r.header.box.edges[2][1], -0.5);
  EXPECT_DOUBLE_EQ(r.header.box.origin[1], -1);
}

TEST(LammpsData, StyleFromColumnsOrOption) {
  TempDir d;
  const std::string head = "c\n\n2 atoms\n1 atom types\n0 1 xlo xhi\n0 1 ylo yhi\n0 1 zlo zhi\n\nAtoms\n\n";
  write_file(d.file("charge.data"), head + "1 1 0.5 0 0 0\n2 1 -0.5 1 1 1\n");
  Read c = read_path(d.file("charge.data"));
  EXPECT_EQ(c.header.scalar_names, std::vector<std::string>{"q"});
  write_file(d.file("mol.data"), head + "1 3 1 0 0 0\n2 3 1 1 1 1\n");
  expect_error(d.file("mol.data"));  // 6 integer-looking columns: ambiguous
  ReadOptions o;
  o.atom_style = "molecular";
  Read m = read_path(d.file("mol.data"), o);
  EXPECT_EQ(m.header.scalar_names, std::vector<std::string>{"mol"});
}

TEST(LammpsData, BadInput) {
  TempDir d;
  const std::string head = "c\n\n2 atoms\n1 atom types\n0 1 xlo xhi\n0 1 ylo yhi\n0 1 zlo zhi\n\nAtoms # atomic\n\n";
  const std::vector<std::pair<std::string, std::string>> cases = {
      {head + "1 1 0 0 0\n", ":12: truncated"},
      {head + "1 1 0 0 0\n2 1 1 1 1\n3 1 1 1 1\n", ":13: more atom lines than the header's 2 atoms"},
      {head + "1 1 0 0 0\n2 1 1 z 1\n", ":12: column 'y': 'z' is not a finite number"},
      {head + "1 1 0 0 0\n2 1 1 1\n", ":12: expected 5 columns, found 4"},
      {"c\n\n2 atoms\n0 1 xlo xhi\n0 1 ylo yhi\n\nAtoms\n\n", "no 'zlo zhi' line"},
      {"c\n\n0 1 xlo xhi\n", "truncated: no 'Atoms' section"},
      {"c\n\n1 atoms\n0 1 xlo xhi\n0 1 ylo yhi\n0 1 zlo zhi\n\nAtoms # ellipsoid\n\n1 1 1 1 0 0 0\n", "atom style 'ellipsoid' is not supported"},
  };
  for (size_t i = 0; i < cases.size(); ++i) {
    const std::string p = d.file(fmt::format("{}.data", i));
    write_file(p, cases[i].first);
    ReadOptions o;
    o.format = "lammps-data";
    const std::string m = expect_error(p, o);
    EXPECT_NE(m.find(cases[i].second), std::string::npos) << i << ": " << m;
  }
}

// Issue 18 item 1: naming types by mass must not merge distinct types.
TEST(LammpsData, TypesOfOneMassStayApart) {
  // LAMMPS write_data in LJ units: types 1 and 2 both of mass 1 (hydrogen's, within 0.1 u)
  Read lj = read_path(std::string(MVIS_TEST_DATA) + "/lammps_lj_two_types.data");
  ASSERT_EQ(lj.atoms.size(), 4u);
  ASSERT_EQ(lj.species.size(), 2u);
  EXPECT_EQ(lj.species[0].name, "type1");
  EXPECT_EQ(lj.species[1].name, "type2");
  EXPECT_EQ(lj.species[lj.atoms.species[0]].name, "type1");
  EXPECT_EQ(lj.species[lj.atoms.species[3]].name, "type2");
  // a molecular file whose types 1 and 4 are both hydrogen by mass
  const std::string mol = std::string(MVIS_TEST_DATA) + "/lammps_full_two_h_types.data";
  Read m = read_path(mol);
  ASSERT_EQ(m.species.size(), 4u);
  EXPECT_EQ(m.species[0].name, "type1");
  EXPECT_EQ(m.species[1].name, "C");
  EXPECT_EQ(m.species[2].name, "O");
  EXPECT_EQ(m.species[3].name, "type4");
  // named alike on purpose (--types, or '# H' comments): one species, the type kept as a scalar
  ReadOptions o;
  o.type_names = {"H", "C", "O", "H"};
  Read h = read_path(mol, o);
  ASSERT_EQ(h.species.size(), 3u);
  EXPECT_EQ(h.species[h.atoms.species[0]].name, "H");
  EXPECT_EQ(h.species[h.atoms.species[3]].name, "H");
  ASSERT_EQ(h.header.scalar_names.back(), "type");
  EXPECT_EQ(h.atoms.scalars.back(), (std::vector<double>{1, 2, 3, 4}));
  TempDir d;
  std::string text = test::read_file(mol);
  text.replace(text.find("1 1.008\n"), 8, "1 1.008 # H\n");
  text.replace(text.find("4 1.008\n"), 8, "4 1.008 # H\n");
  write_file(d.file("named.data"), text);
  Read c = read_path(d.file("named.data"));
  ASSERT_EQ(c.species.size(), 3u);
  EXPECT_EQ(c.species[c.atoms.species[3]].name, "H");
  ASSERT_EQ(c.header.scalar_names.back(), "type");
  EXPECT_EQ(c.atoms.scalars.back()[3], 4);
}

// Issue 18 item 9: a trailing '# comment' (msi2lmp) or trailing blanks are no columns.
TEST(LammpsData, TrailingCommentsAndBlanksOnAtomLines) {
  TempDir d;
  const std::string head = "c\n\n3 atoms\n2 atom types\n0 10 xlo xhi\n0 10 ylo yhi\n0 10 zlo zhi\n\n"
                           "Masses\n\n1 15.999 # O\n2 1.008 # H\n\nAtoms # full\n\n";
  write_file(d.file("msi.data"), head +
                                     "1 1 1 -0.8 1.0 1.0 1.0 # O\n"
                                     "2 1 2 0.4 1.9 1.0 1.0   # H\t\n"
                                     "3 1 2 0.4 0.8 2.0 1.0#H\n\nBonds\n\n1 1 1 2\n");
  Read r = read_path(d.file("msi.data"));
  ASSERT_EQ(r.atoms.size(), 3u);
  EXPECT_EQ(r.header.scalar_names, (std::vector<std::string>{"mol", "q"}));
  EXPECT_EQ(r.species[r.atoms.species[0]].name, "O");
  EXPECT_EQ(r.species[r.atoms.species[2]].name, "H");
  EXPECT_DOUBLE_EQ(r.atoms.position[3], 1.9);
  EXPECT_DOUBLE_EQ(r.atoms.position[6], 0.8);
  // trailing blanks after the first atom line, no style comment: still 5 columns (atomic)
  write_file(d.file("blank.data"), "c\n\n2 atoms\n1 atom types\n0 1 xlo xhi\n0 1 ylo yhi\n0 1 zlo zhi\n\nAtoms\n\n"
                                   "1 1 0 0 0   \n2 1 0.5 0.5 0.5 \t\n");
  Read b = read_path(d.file("blank.data"));
  EXPECT_EQ(b.atoms.size(), 2u);
  EXPECT_TRUE(b.header.scalar_names.empty());
  // a comment does not hide a missing column
  write_file(d.file("short.data"), head + "1 1 1 -0.8 1.0 1.0 # O\n2 1 2 0.4 1.9 1.0 1.0\n3 1 2 0.4 0.8 2.0 1.0\n");
  const std::string m = expect_error(d.file("short.data"));
  EXPECT_NE(m.find(":16: atom style 'full' has 7 columns"), std::string::npos) << m;
}

TEST(LammpsData, ElementFromMass) {
  EXPECT_EQ(element_from_mass(63.546), "Cu");
  EXPECT_EQ(element_from_mass(1.008), "H");
  EXPECT_EQ(element_from_mass(12.0), "C");
  EXPECT_EQ(element_from_mass(500.0), "");
}

const char* kNaCl =
    "data_NaCl\n_cell_length_a 5.64\n_cell_length_b 5.64\n_cell_length_c 5.64\n_cell_angle_alpha 90\n"
    "_cell_angle_beta 90\n_cell_angle_gamma 90\n_symmetry_space_group_name_H-M 'F m -3 m'\nloop_\n_atom_site_label\n"
    "_atom_site_type_symbol\n_atom_site_fract_x\n_atom_site_fract_y\n_atom_site_fract_z\nNa1 Na 0 0 0\nCl1 Cl 0.5 0.5 0.5\n";

TEST(Cif, SymmetryExpansionAndRepeat) {
  TempDir d;
  write_file(d.file("nacl.cif"), kNaCl);
  ReadOptions o;
  o.repeat = {2, 1, 3};
  Read r = read_path(d.file("nacl.cif"), o);
  EXPECT_EQ(r.format, "cif");
  ASSERT_EQ(r.atoms.size(), 8u * 6);
  EXPECT_DOUBLE_EQ(r.header.box.edges[2][2], 3 * 5.64);
  size_t na = 0;
  for (auto s : r.atoms.species) na += r.species[s].name == "Na";
  EXPECT_EQ(na, 24u);
  // nearest neighbour distance a/2
  double best = 1e9;
  for (size_t i = 0; i < 8; ++i)
    for (size_t j = i + 1; j < 8; ++j) best = std::min(best, norm(r.atoms.pos(i) - r.atoms.pos(j)));
  EXPECT_NEAR(best, 2.82, 1e-9);
}

TEST(Cif, BadInput) {
  TempDir d;
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"data_x\n_cell_length_a 5\nloop_\n_atom_site_label\n_atom_site_fract_x\n_atom_site_fract_y\n_atom_site_fract_z\nA 0 0 0\n",
       "_cell_length"},
      {std::string(kNaCl).replace(std::string(kNaCl).find("F m -3 m"), 8, "Q q q q "), "unknown space group"},
      {"data_x\n_cell_length_a 5\n_cell_length_b 5\n_cell_length_c 5\n", "no _atom_site loop"},
      {"data_x\nloop_\n_a\n'unterminated\n", "bad.cif"},
      // issue 24: gemmi reads a malformed number as NaN; the sites were
      // imported at NaN positions (and crashed the import)
      {std::string(kNaCl).replace(std::string(kNaCl).find("Cl 0.5"), 6, "Cl 0.5|0"),
       ":9: site 'Cl1' (row 2 of the _atom_site loop): _atom_site_fract_x '0.5|0' is not a finite number"},
      {std::string(kNaCl).replace(std::string(kNaCl).find("Na 0 0"), 6, "Na 0 ?"), "_atom_site_fract_y '?'"},
      {std::string(kNaCl).replace(std::string(kNaCl).find("Na 0 0 0"), 8, "Na 0 0 1e999"), "_atom_site_fract_z '1e999'"},
  };
  for (size_t i = 0; i < cases.size(); ++i) {
    const std::string p = d.file(i == 3 ? "bad.cif" : fmt::format("c{}.cif", i));
    write_file(p, cases[i].first);
    const std::string m = expect_error(p);
    EXPECT_NE(m.find(cases[i].second), std::string::npos) << i << ": " << m;
  }
}

TEST(Native, RadiiColoursBoxAndCrystal) {
  TempDir d;
  write_file(d.file("a.mvis"),
             "# a comment\nmvis-atoms 1\nspecies Ga radius 1.3 color 1 0 0\nbox 10 0 0 0 10 0 0 0 10 origin 1 2 3 pbc T T F\n"
             "crystal zinc blende\nprimitive 5.65 0 0 0 5.65 0 0 0 5.65\nbasis Ga 0 0 0\nbasis As 0.25 0.25 0.25\nend\n"
             "atoms 3\nGa 1 2 3\nAs 2.4 3.4 4.4\nGa 3 4 3\n");
  auto r = open_reader(d.file("a.mvis"), {});
  EXPECT_EQ(r->format(), "mvis-text");
  ASSERT_TRUE(r->header().crystal.has_value());
  EXPECT_EQ(r->header().crystal->name, "zinc blende");
  EXPECT_EQ(r->header().crystal->basis[1].species, "As");
  Read g = read_path(d.file("a.mvis"));
  ASSERT_EQ(g.atoms.size(), 3u);
  EXPECT_DOUBLE_EQ(g.header.box.origin[1], 2.0);
  EXPECT_FALSE(g.header.box.periodic[2]);
  EXPECT_DOUBLE_EQ(g.species[0].radius, 1.3);  // declared
  EXPECT_FLOAT_EQ(g.species[0].color[1], 0.0f);
  EXPECT_DOUBLE_EQ(g.species[1].radius, 1.19);  // As: covalent radius default
  EXPECT_DOUBLE_EQ(g.atoms.position[4], 3.4);
}

TEST(Native, BadInput) {
  TempDir d;
  const std::string head = "mvis-atoms 1\n";
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"atoms 1\nCu 0 0 0\n", ":1: expected 'mvis-atoms 1'"},
      {head + "atoms 2\nCu 0 0 0\n", ":4: truncated"},
      {head + "atoms 1\nCu 0 0 0\nCu 1 1 1\n", ":4: more atom lines than 'atoms 1'"},
      {head + "atoms 1\nCu 0 q 0\n", ":3: column 'y': 'q' is not a finite number"},
      {head + "box 1 0 0 0 1 0\natoms 0\n", ":2: box needs 9 numbers"},
      {head + "species Cu radius -1\natoms 0\n", ":2: radius must be positive"},
      {head + "crystal x\nprimitive 1 0 0 0 1 0 0 0 1\natoms 0\n", "unknown crystal key 'atoms'"},
      {head + "crystal x\nprimitive 1 0 0 0 1 0 0 0 1\nend\natoms 0\n", "needs 'primitive' and at least one 'basis'"},
      {head + "colour red\n", ":2: unknown line 'colour'"},
  };
  for (size_t i = 0; i < cases.size(); ++i) {
    const std::string p = d.file(fmt::format("{}.mvis", i));
    write_file(p, cases[i].first);
    ReadOptions o;
    o.format = "mvis-text";
    const std::string m = expect_error(p, o);
    EXPECT_NE(m.find(cases[i].second), std::string::npos) << i << ": " << m;
  }
}

}  // namespace
}  // namespace mvis
