// Round trips: store -> export -> import gives the same atoms, box and
// scalars, for every export format; --mask and --scalar at import.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <map>

#include "io/crystal.h"
#include "io/error.h"
#include "io/export.h"
#include "io/h5md.h"
#include "io/store.h"
#include "partition/import.h"
#include "test_util.h"

namespace mvis {
namespace {

using test::TempDir;

struct Atom {
  Vec3 p;
  std::string species;
  std::map<std::string, double> scalars;
};

std::map<int64_t, Atom> atoms_of(const std::string& store_path) {
  auto st = Store::open(store_path);
  AtomBatch b;
  st->read_atoms(0, st->meta().atoms, b);
  std::map<int64_t, Atom> out;
  for (size_t i = 0; i < b.size(); ++i) {
    Atom a{b.pos(i), st->meta().species[b.species[i]].name, {}};
    for (size_t k = 0; k < b.scalars.size(); ++k) a.scalars[b.scalar_names[k]] = b.scalars[k][i];
    out[b.id[i]] = a;
  }
  return out;
}

ImportOptions opts(const std::string& in, const std::string& out) {
  ImportOptions o;
  o.input = in;
  o.output = out;
  o.brick_atoms = 700;
  o.mem_bytes = 64u << 20;
  o.force = true;
  return o;
}

TEST(Export, RoundTripsEveryFormat) {
  TempDir d;
  // a triclinic, partially periodic sample with two species and scalars
  std::string s = "ITEM: TIMESTEP\n7\nITEM: NUMBER OF ATOMS\n3000\nITEM: BOX BOUNDS xy xz yz pp ff pp\n"
                  "-1 21 2\n0 15 -1\n0 12 0\nITEM: ATOMS id element x y z c_pe vx\n";
  for (int i = 0; i < 3000; ++i)
    s += fmt::format("{} {} {} {} {} {} {}\n", 5000 - i, i % 3 ? "Fe" : "Cr", 0.5 + (i % 17) * 1.1 + 0.1 * (i / 1000),
                     0.25 + (i % 13) * 1.05, 0.3 + (i % 11) * 1.01 + 1e-7 * i, -4.0 + 1e-4 * i, 0.1 * (i % 7) - 0.3);
  test::write_file(d.file("in.dump"), s);
  import_atoms(opts(d.file("in.dump"), d.file("a.h5")));
  const auto ref = atoms_of(d.file("a.h5"));
  auto st = Store::open(d.file("a.h5"));
  for (const std::string fmt_name : {"lammps-dump", "extxyz", "h5md"}) {
    const std::string out = d.file("x." + fmt_name);
    export_atoms(*st, fmt_name, out, false);
    EXPECT_THROW(export_atoms(*st, fmt_name, out, false), UsageError) << "no overwrite without --force";
    import_atoms(opts(out, d.file("b.h5")));
    const auto got = atoms_of(d.file("b.h5"));
    ASSERT_EQ(got.size(), ref.size()) << fmt_name;
    for (const auto& [id, a] : ref) {
      const Atom& b = got.at(id);
      ASSERT_EQ(a.p, b.p) << fmt_name << " atom " << id;  // exact: shortest round-trip text
      ASSERT_EQ(a.species, b.species) << fmt_name;
      for (const auto& [k, v] : a.scalars) ASSERT_EQ(b.scalars.at(k), v) << fmt_name << " " << k;
    }
    if (fmt_name == "h5md") {  // the exported file is itself a store: its own species counts
      EXPECT_EQ(Store::open(out)->meta().species_count, st->meta().species_count);
    }
    auto back = Store::open(d.file("b.h5"));
    for (int i = 0; i < 3; ++i) {
      EXPECT_EQ(back->meta().box.periodic[i], st->meta().box.periodic[i]) << fmt_name;
      for (int j = 0; j < 3; ++j) EXPECT_NEAR(back->meta().box.edges[i][j], st->meta().box.edges[i][j], 1e-12) << fmt_name;
      EXPECT_NEAR(back->meta().box.origin[i], st->meta().box.origin[i], 1e-12) << fmt_name;
    }
  }
  EXPECT_THROW(export_atoms(*st, "pdb", d.file("x.pdb"), false), UsageError);
}

TEST(Export, H5mdIsReadInChunks) {
  // A store exported as H5MD, read back in chunks of 700 atoms.
  TempDir d;
  std::string s = "ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n5000\nITEM: BOX BOUNDS pp pp pp\n0 50\n0 50\n0 50\n"
                  "ITEM: ATOMS id element x y z q\n";
  for (int i = 0; i < 5000; ++i)
    s += fmt::format("{} {} {} {} {} {}\n", i + 1, i % 2 ? "Zr" : "Cu", (i % 50) + 0.5, (i / 50 % 50) + 0.25,
                     (i / 2500) * 10 + 0.125, 0.01 * i);
  test::write_file(d.file("in.dump"), s);
  import_atoms(opts(d.file("in.dump"), d.file("a.h5")));
  auto st = Store::open(d.file("a.h5"));
  export_atoms(*st, "h5md", d.file("a.h5md"), false);
  H5mdReader r(d.file("a.h5md"), {}, 700);
  ASSERT_EQ(r.header().atoms, 5000u);
  AtomBatch ref;
  st->read_atoms(0, 5000, ref);
  size_t batches = 0, at = 0;
  r.stream([&](const AtomBatch& b, uint64_t first) {
    ++batches;
    EXPECT_EQ(first, at);
    for (size_t i = 0; i < b.size(); ++i, ++at) {
      ASSERT_EQ(b.pos(i), ref.pos(at));
      ASSERT_EQ(b.id[i], ref.id[at]);
      ASSERT_EQ(r.species()[b.species[i]].name, st->meta().species[ref.species[at]].name);
      ASSERT_EQ(b.scalars[0][i], ref.scalars[0][at]);
    }
  });
  EXPECT_EQ(batches, 8u);  // ceil(5000 / 700)
  EXPECT_EQ(at, 5000u);
}

TEST(Import, TypeBeyondTheNamesIsAnError) {
  TempDir d;
  test::write_file(d.file("t.dump"), "ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n2\nITEM: BOX BOUNDS pp pp pp\n0 1\n0 1\n0 1\n"
                                     "ITEM: ATOMS id type x y z\n1 1 0 0 0\n2 3 0.5 0.5 0.5\n");
  ImportOptions o = opts(d.file("t.dump"), d.file("t.h5"));
  o.read.type_names = {"Cu", "Ni"};
  try {
    import_atoms(o);
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("LAMMPS type 3 has no name in --types (2 given)"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(std::filesystem::exists(d.file("t.h5")));
}

TEST(Import, MaskAndSpeciesValues) {
  TempDir d;
  std::string s = "ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n6\nITEM: BOX BOUNDS pp pp pp\n0 10\n0 10\n0 10\n"
                  "ITEM: ATOMS id element x y z\n1 Ga 1 1 1\n2 As 2 2 2\n3 In 3 3 3\n4 As 4 4 4\n5 Ga 5 5 5\n6 As 6 6 6\n";
  test::write_file(d.file("in.dump"), s);
  ImportOptions o = opts(d.file("in.dump"), d.file("m.h5"));
  o.mask = {"As"};
  o.species_values = {{"Ga", 0.0}, {"In", 1.0}};
  ImportReport r = import_atoms(o);
  EXPECT_EQ(r.atoms, 3u);
  EXPECT_EQ(r.masked, 3u);
  const auto got = atoms_of(d.file("m.h5"));
  ASSERT_EQ(got.size(), 3u);
  EXPECT_FALSE(got.count(2));
  EXPECT_EQ(got.at(3).species, "In");
  EXPECT_EQ(got.at(3).scalars.at("species_value"), 1.0);
  EXPECT_EQ(got.at(5).scalars.at("species_value"), 0.0);
  auto st = Store::open(d.file("m.h5"));
  ASSERT_EQ(st->meta().species.size(), 2u) << "the masked species leaves the table";
  o.mask = {"Ga", "As", "In"};
  EXPECT_THROW(import_atoms(o), InputError);
  // duplicate ids are still reported at the right input line with a mask
  test::write_file(d.file("dup.dump"), "ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n3\nITEM: BOX BOUNDS pp pp pp\n"
                                       "0 1\n0 1\n0 1\nITEM: ATOMS id element x y z\n-1 As 0 0 0\n-7 Ga 0.1 0 0\n-7 Ga 0.2 0 0\n");
  ImportOptions od = opts(d.file("dup.dump"), d.file("dup.h5"));
  od.mask = {"As"};
  try {
    import_atoms(od);
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("dup.dump:12: duplicate atom id -7 (first at " + d.file("dup.dump") + ":11)"),
              std::string::npos)
        << e.what();
  }
}

TEST(Import, CrystalSpecIsStored) {
  TempDir d;
  test::write_file(d.file("in.dump"), "ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n1\nITEM: BOX BOUNDS pp pp pp\n0 1\n0 1\n0 1\n"
                                      "ITEM: ATOMS id element x y z\n1 Na 0 0 0\n");
  ImportOptions o = opts(d.file("in.dump"), d.file("c.h5"));
  CrystalSpec c = CrystalSpec::rocksalt("Na", "Cl", 5.64);
  c.orientation = parse_orientation("0,1,0;-1,0,0;0,0,1", "--crystal-orientation");
  c.origin = parse_vec3("0.5,-1,2", "--crystal-origin");
  o.crystal = c;
  o.crystal_orientation_auto = false;
  import_atoms(o);
  auto st = Store::open(d.file("c.h5"));
  ASSERT_TRUE(st->meta().crystal.has_value());
  const CrystalSpec& g = *st->meta().crystal;
  EXPECT_EQ(g.name, c.name);
  ASSERT_EQ(g.basis.size(), 8u);
  EXPECT_EQ(g.basis[1].species, "Cl");
  EXPECT_EQ(g.basis[1].fractional, c.basis[1].fractional);
  EXPECT_EQ(g.orientation, c.orientation);
  EXPECT_EQ(g.origin, c.origin);
  EXPECT_EQ(g.primitive, c.primitive);
  EXPECT_FALSE(st->meta().crystal_orientation_auto);
  // a store without --crystal has none
  import_atoms(opts(d.file("in.dump"), d.file("n.h5")));
  EXPECT_FALSE(Store::open(d.file("n.h5"))->meta().crystal.has_value());
}

TEST(Crystal, OrientationAndVectorsAreChecked) {
  EXPECT_THROW(parse_orientation("1,0,0;0,1,0", "o"), UsageError);
  EXPECT_THROW(parse_orientation("1,1,0;0,1,0;0,0,1", "o"), UsageError);
  EXPECT_THROW(parse_orientation("-1,0,0;0,1,0;0,0,1", "o"), UsageError);  // a reflection
  const double h = std::sqrt(0.5);
  Mat3 r = parse_orientation(fmt::format("{},{},0;{},{},0;0,0,1", h, -h, h, h), "o");
  EXPECT_NEAR(r[1][0], h, 1e-15);
  EXPECT_THROW(parse_vec3("1,2", "v"), UsageError);
  EXPECT_THROW(parse_vec3("1,x,2", "v"), UsageError);
  TempDir d;
  test::write_file(d.file("POSCAR"), "NaCl\n5.64\n1 0 0\n0 1 0\n0 0 1\nNa Cl\n1 1\nDirect\n0 0 0\n1.5 0 0\n");
  CrystalSpec c = read_crystal(d.file("POSCAR"));
  ASSERT_EQ(c.basis.size(), 2u);
  EXPECT_DOUBLE_EQ(c.basis[1].fractional[0], 0.5);  // wrapped into [0, 1)
  EXPECT_DOUBLE_EQ(c.primitive[0][0], 5.64);
  EXPECT_THROW(read_crystal(d.file("spec.xyz")), UsageError);  // not a spec format
  EXPECT_THROW(read_crystal(d.file("missing.cif")), IoError);
}

}  // namespace
}  // namespace mvis
