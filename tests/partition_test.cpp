#include <gtest/gtest.h>
#include <tbb/global_control.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <random>
#include <set>

#include "io/error.h"
#include "io/lammps_dump.h"
#include "io/store.h"
#include "partition/import.h"
#include "partition/layout.h"
#include "test_util.h"

namespace mvis {
namespace {

using test::TempDir;

/// A dump with clustered points (a dense ball and a sparse cloud) so the
/// k-d split has to balance, plus an extra scalar column.
std::string make_dump(uint64_t n, uint64_t seed, bool shuffle_ids = true) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0, 1);
  std::vector<int64_t> ids(n);
  for (uint64_t i = 0; i < n; ++i) ids[i] = static_cast<int64_t>(i + 1);
  if (shuffle_ids) std::shuffle(ids.begin(), ids.end(), rng);
  std::string s = fmt::format("ITEM: TIMESTEP\n5\nITEM: NUMBER OF ATOMS\n{}\nITEM: BOX BOUNDS ff ff ff\n0 100\n0 50\n0 20\n"
                              "ITEM: ATOMS id type x y z c_pe\n",
                              n);
  for (uint64_t i = 0; i < n; ++i) {
    double x, y, z;
    if (i % 3 == 0) {
      x = 100 * u(rng), y = 50 * u(rng), z = 20 * u(rng);
    } else {  // dense ball around (20, 25, 10)
      double r = 8 * std::cbrt(u(rng)), th = std::acos(2 * u(rng) - 1), ph = 2 * M_PI * u(rng);
      x = 20 + r * std::sin(th) * std::cos(ph), y = 25 + r * std::sin(th) * std::sin(ph), z = 10 + r * std::cos(th);
    }
    s += fmt::format("{} {} {:.6f} {:.6f} {:.6f} {:.4f}\n", ids[i], 1 + i % 2, x, y, z, -3.5 + u(rng));
  }
  return s;
}

struct Atom {
  Vec3 p;
  int32_t species;
  double pe;
};

std::map<int64_t, Atom> read_input(const std::string& path) {
  LammpsDumpReader r(path);
  std::map<int64_t, Atom> out;
  r.stream([&](const AtomBatch& b, uint64_t) {
    for (size_t i = 0; i < b.size(); ++i) out[b.id[i]] = Atom{b.pos(i), b.species[i], b.scalars[0][i]};
  });
  SpeciesTable t;
  auto remap = r.final_species_order(t);
  for (auto& [id, a] : out) a.species = remap[a.species];
  return out;
}

ImportOptions opts(const std::string& in, const std::string& out, uint64_t brick_atoms, uint64_t mem) {
  ImportOptions o;
  o.input = in;
  o.output = out;
  o.brick_atoms = brick_atoms;
  o.mem_bytes = mem;
  o.force = true;
  return o;
}

TEST(Histogram, CellAgreesWithPlanes) {
  Histogram h(Bounds3({0, 0, 0}, {1, 3, 7}), 1000);
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> u(-0.1, 1.1);
  for (int t = 0; t < 20000; ++t) {
    Vec3 p{u(rng), 3 * u(rng), 7 * u(rng)};
    // also exactly on planes
    if (t % 4 == 0) p[0] = h.plane(0, t % h.dims()[0]);
    const size_t c = h.cell(p);
    const int i = static_cast<int>(c % h.dims()[0]);
    const int j = static_cast<int>((c / h.dims()[0]) % h.dims()[1]);
    const int k = static_cast<int>(c / (static_cast<size_t>(h.dims()[0]) * h.dims()[1]));
    const int idx[3] = {i, j, k};
    for (int a = 0; a < 3; ++a) {
      if (idx[a] > 0) {
        ASSERT_GE(p[a], h.plane(a, idx[a]));
      }
      if (idx[a] < h.dims()[a] - 1) {
        ASSERT_LT(p[a], h.plane(a, idx[a] + 1));
      }
    }
  }
}

TEST(Import, ReadBackMatchesInputAndBricksPartitionAtoms) {
  TempDir d;
  const uint64_t n = 30000;
  test::write_file(d.file("in.dump"), make_dump(n, 11));
  const auto input = read_input(d.file("in.dump"));
  ImportReport rep = import_atoms(opts(d.file("in.dump"), d.file("s.h5"), 2000, 64u << 20));
  EXPECT_EQ(rep.atoms, n);
  EXPECT_GE(rep.bricks, 15u);
  EXPECT_LE(rep.max_brick, 2 * 2000u) << "bricks should be balanced by atom count";
  auto st = Store::open(d.file("s.h5"));
  EXPECT_EQ(st->meta().atoms, n);
  EXPECT_EQ(st->meta().timestep, 5);
  ASSERT_EQ(st->meta().scalar_names, std::vector<std::string>{"c_pe"});
  EXPECT_EQ(st->meta().species[0].name, "type1");
  std::set<int64_t> seen;
  uint64_t total = 0;
  for (size_t b = 0; b < st->bricks().size(); ++b) {
    const BrickInfo& br = st->bricks()[b];
    AtomBatch a;
    st->read_brick(b, a);
    ASSERT_EQ(a.size(), br.count);
    total += a.size();
    for (size_t i = 0; i < a.size(); ++i) {
      const Vec3 p = a.pos(i);
      ASSERT_TRUE(br.owns(p)) << "atom " << a.id[i] << " outside brick " << b;
      for (int ax = 0; ax < 3; ++ax) {
        ASSERT_GE(p[ax], br.atoms.lo[ax]);
        ASSERT_LE(p[ax], br.atoms.hi[ax]);
      }
      // no other brick owns it
      int owners = 0;
      for (const auto& o : st->bricks()) owners += o.owns(p);
      ASSERT_EQ(owners, 1);
      ASSERT_TRUE(seen.insert(a.id[i]).second) << "atom " << a.id[i] << " twice";
      const Atom& in = input.at(a.id[i]);
      ASSERT_EQ(p, in.p);  // identical doubles: stored as float64
      ASSERT_EQ(a.species[i], in.species);
      ASSERT_EQ(a.scalars[0][i], in.pe);
    }
  }
  EXPECT_EQ(total, n);
  EXPECT_EQ(seen.size(), n);
}

TEST(Import, SameBytesForThreadsAndMemory) {
  TempDir d;
  test::write_file(d.file("in.dump"), make_dump(60000, 5));
  std::string ref;
  int run = 0;
  for (int threads : {1, 2}) {
    for (uint64_t mem : {uint64_t{32} << 20, uint64_t{2} << 30}) {
      tbb::global_control c(tbb::global_control::max_allowed_parallelism, threads);
      // one name: the store names its stage files (STORE.d/) in its links
      const std::string out = d.file("s.h5");
      ++run;
      ImportOptions o = opts(d.file("in.dump"), out, 1000, mem);
      o.force = true;
      import_atoms(o);
      const std::string bytes = test::read_file(out);
      if (ref.empty()) ref = bytes;
      else EXPECT_TRUE(bytes == ref) << "threads " << threads << " mem " << mem;
    }
  }
}

TEST(Import, SpillRoundsGiveTheSameStoreAsInMemory) {
  // 32M budget with tiny bricks forces the on-disk spill and many rounds.
  TempDir d;
  test::write_file(d.file("in.dump"), make_dump(200000, 9));
  // one name: the store names its stage files (STORE.d/) in its links
  import_atoms(opts(d.file("in.dump"), d.file("a.h5"), 5000, 32u << 20));
  const std::string spilled = test::read_file(d.file("a.h5"));
  ImportOptions o = opts(d.file("in.dump"), d.file("a.h5"), 5000, 4ull << 30);
  o.force = true;
  import_atoms(o);
  EXPECT_TRUE(spilled == test::read_file(d.file("a.h5")));
  // the spill is gone
  for (const auto& e : std::filesystem::directory_iterator(d.path()))
    EXPECT_EQ(e.path().string().find("spill"), std::string::npos) << e.path();
}

TEST(Import, DuplicateIdsAreReportedWithBothLines) {
  TempDir d;
  const std::string head = "ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n4\nITEM: BOX BOUNDS pp pp pp\n0 1\n0 1\n0 1\nITEM: ATOMS id type x y z\n";
  for (const char* ids : {"5 6 7 6", "-5 9000000000000000000 7 -5"}) {  // bitmap and sorting paths
    int64_t v[4];
    std::sscanf(ids, "%ld %ld %ld %ld", &v[0], &v[1], &v[2], &v[3]);
    std::string s = head;
    for (int i = 0; i < 4; ++i) s += fmt::format("{} 1 0.{} 0.5 0.5\n", v[i], i + 1);
    test::write_file(d.file("dup.dump"), s);
    try {
      import_atoms(opts(d.file("dup.dump"), d.file("dup.h5"), 100, 64u << 20));
      FAIL() << "no error for " << ids;
    } catch (const InputError& e) {
      const std::string m = e.what();
      EXPECT_NE(m.find("duplicate atom id"), std::string::npos) << m;
      EXPECT_NE(m.find(d.file("dup.dump") + ":13"), std::string::npos) << m;  // second occurrence
    }
    EXPECT_FALSE(std::filesystem::exists(d.file("dup.h5")));
  }
}

TEST(Import, ExistingOutputNeedsForce) {
  TempDir d;
  test::write_file(d.file("in.dump"), make_dump(100, 1));
  test::write_file(d.file("s.h5"), "precious");
  ImportOptions o = opts(d.file("in.dump"), d.file("s.h5"), 100, 64u << 20);
  o.force = false;
  EXPECT_THROW(import_atoms(o), UsageError);
  EXPECT_EQ(test::read_file(d.file("s.h5")), "precious");
}

TEST(Import, BadInputLeavesNoOutput) {
  TempDir d;
  std::string s = make_dump(5000, 2);
  s.resize(s.size() / 2);  // truncated
  test::write_file(d.file("cut.dump"), s);
  EXPECT_THROW(import_atoms(opts(d.file("cut.dump"), d.file("o.h5"), 100, 64u << 20)), InputError);
  EXPECT_EQ(std::distance(std::filesystem::directory_iterator(d.path()), {}), 1) << "only the input remains";
  EXPECT_FALSE(std::filesystem::exists(d.file("o.h5")));
}

TEST(Import, ParametersAreCheckedFirst) {
  TempDir d;
  test::write_file(d.file("in.dump"), make_dump(100, 1));
  EXPECT_THROW(import_atoms(opts(d.file("in.dump"), d.file("s.h5"), 4, 64u << 20)), UsageError);
  EXPECT_THROW(import_atoms(opts(d.file("in.dump"), d.file("s.h5"), 100, 1u << 20)), UsageError);
  EXPECT_THROW(import_atoms(opts(d.file("in.dump"), d.file("s.h5"), 10000000, 32u << 20)), UsageError);
  EXPECT_THROW(import_atoms(opts(d.file("missing.dump"), d.file("s.h5"), 100, 64u << 20)), IoError);
  EXPECT_THROW(import_atoms(opts(d.file("in.dump"), d.file("nodir/s.h5"), 100, 64u << 20)), IoError);
}

/// Atoms of a store by id.
std::map<int64_t, Vec3> stored_positions(const std::string& path) {
  auto st = Store::open(path);
  std::map<int64_t, Vec3> out;
  for (size_t b = 0; b < st->bricks().size(); ++b) {
    AtomBatch a;
    st->read_brick(b, a);
    for (size_t i = 0; i < a.size(); ++i) out[a.id[i]] = a.pos(i);
  }
  return out;
}

std::string dump_of(const std::string& bounds, const std::vector<Vec3>& p) {
  std::string s = fmt::format("ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n{}\nITEM: BOX BOUNDS {}ITEM: ATOMS id type x y z\n",
                              p.size(), bounds);
  for (size_t i = 0; i < p.size(); ++i) s += fmt::format("{} 1 {} {} {}\n", i + 1, p[i][0], p[i][1], p[i][2]);
  return s;
}

// Orthogonal pp box [0, 10) x [-5, 15) x [2, 6): positions come back as
// x - k L exactly, the far face and a coordinate that rounds onto it go to
// the near face, atoms inside keep their bits, and the bounds follow.
TEST(Import, WrapsAtomsIntoAnOrthogonalPeriodicBox) {
  TempDir d;
  const std::vector<Vec3> in = {
      {10.5, 0, 3},          // one period over along x
      {-0.5, 16.25, 3},      // under along x, over along y
      {25.25, -45, 8.5},     // two periods along x and y, over along z
      {10, 15, 6},           // on the far faces: fractional 1 -> 0
      {-1e-17, 1, 2 - 1e-16},  // rounds onto the far face once wrapped: -> 0
      {3.3, 7.7, 4.4},       // inside: untouched
  };
  const std::vector<Vec3> want = {{0.5, 0, 3}, {9.5, -3.75, 3}, {5.25, -5, 4.5}, {0, -5, 2}, {0, 1, 2},
                                  {3.3, 7.7, 4.4}};
  test::write_file(d.file("w.dump"), dump_of("pp pp pp\n0 10\n-5 15\n2 6\n", in));
  const ImportReport rep = import_atoms(opts(d.file("w.dump"), d.file("w.h5"), 100, 64u << 20));
  EXPECT_EQ(rep.wrapped, 5u);
  const auto got = stored_positions(d.file("w.h5"));
  ASSERT_EQ(got.size(), in.size());
  Bounds3 bounds;
  for (size_t i = 0; i < in.size(); ++i) {
    const Vec3& p = got.at(static_cast<int64_t>(i + 1));
    EXPECT_EQ(p, want[i]) << "atom " << i + 1;
    EXPECT_TRUE(p[0] >= 0 && p[0] < 10 && p[1] >= -5 && p[1] < 15 && p[2] >= 2 && p[2] < 6) << "atom " << i + 1;
    bounds.extend(p);
  }
  auto st = Store::open(d.file("w.h5"));
  EXPECT_EQ(st->meta().bounds, bounds) << "bounds of the wrapped positions";
  for (const BrickInfo& b : st->bricks()) EXPECT_TRUE(bounds.contains(b.atoms.lo) && bounds.contains(b.atoms.hi));
}

// A triclinic pp cell: wrapping is in fractional coordinates, so an atom
// inside the bounding box of the tilted cell but outside the cell moves,
// and the result is r minus whole edge vectors.
TEST(Import, WrapsAtomsOfATriclinicCellInFractionalSpace) {
  TempDir d;
  // a = (10, 0, 0), b = (3, 10, 0), c = (2, 1, 10): bounds lines hold the
  // tilted cell's bounding box, as LAMMPS writes them
  const Box box = Box::lammps_triclinic({0, 0, 0}, {10, 10, 10}, 3, 2, 1, {true, true, true});
  const std::vector<Vec3> frac = {{1.25, 0.5, 0.5}, {-0.1785, 0.895, 0.05}, {0.5, -0.25, 1.5}, {0.3, 0.4, 0.5}};
  std::vector<Vec3> in;
  for (const Vec3& f : frac) in.push_back(box.to_cartesian(f));
  test::write_file(d.file("t.dump"), dump_of("xy xz yz pp pp pp\n0 15 3\n0 11 2\n0 10 1\n", in));
  const ImportReport rep = import_atoms(opts(d.file("t.dump"), d.file("t.h5"), 100, 64u << 20));
  EXPECT_EQ(rep.wrapped, 3u);
  const auto got = stored_positions(d.file("t.h5"));
  auto st = Store::open(d.file("t.h5"));
  ASSERT_EQ(st->meta().box.edges, box.edges);
  for (size_t i = 0; i < in.size(); ++i) {
    const Vec3& p = got.at(static_cast<int64_t>(i + 1));
    Vec3 want = in[i];
    for (size_t a = 0; a < 3; ++a) want = want - std::floor(frac[i][a]) * box.edges[a];
    EXPECT_LT(norm(p - want), 1e-12) << "atom " << i + 1;
    const Vec3 f = box.to_fractional(p);
    for (size_t a = 0; a < 3; ++a) EXPECT_TRUE(f[a] >= 0 && f[a] < 1) << "atom " << i + 1 << " axis " << a << " " << f[a];
  }
  // the second atom lies inside the cell's bounding box along x: only the
  // fractional test sees it is out
  EXPECT_GE(in[1][0], 0.0);
  EXPECT_EQ(got.at(4), in[3]);
}

// pp ff pp: x and z wrap, y does not; an atom outside along y is still the
// reader's error.
TEST(Import, MixedFlagsWrapOnlyThePeriodicAxes) {
  TempDir d;
  const std::string bounds = "pp ff pp\n0 10\n0 10\n0 10\n";
  test::write_file(d.file("m.dump"), dump_of(bounds, {{12, 10, -3}, {5, 0, 5}, {-2, 7.5, 11}}));
  const ImportReport rep = import_atoms(opts(d.file("m.dump"), d.file("m.h5"), 100, 64u << 20));
  EXPECT_EQ(rep.wrapped, 2u);
  const auto got = stored_positions(d.file("m.h5"));
  EXPECT_EQ(got.at(1), (Vec3{2, 10, 7}));  // y = 10 on the non-periodic face stays
  EXPECT_EQ(got.at(2), (Vec3{5, 0, 5}));
  EXPECT_EQ(got.at(3), (Vec3{8, 7.5, 1}));
  test::write_file(d.file("bad.dump"), dump_of(bounds, {{12, 10.5, -3}}));
  try {
    import_atoms(opts(d.file("bad.dump"), d.file("bad.h5"), 100, 64u << 20));
    FAIL() << "an atom outside the non-periodic y";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("outside the non-periodic box along y"), std::string::npos) << e.what();
  }
}

// Wrapping is per atom: the store is the same bytes for any thread count
// and any --mem (in memory, or spilled to disk and written in rounds: 700k
// atoms of 44 bytes do not fit 3/4 of 32M).
TEST(Import, WrappedStoreSameBytesForThreadsAndMemory) {
  TempDir d;
  std::mt19937_64 rng(17);
  std::uniform_real_distribution<double> u(-30, 60);  // a box of 30: most atoms outside
  std::vector<Vec3> p(700000);
  for (auto& x : p) x = {u(rng), u(rng), u(rng)};
  test::write_file(d.file("in.dump"), dump_of("xy xz yz pp pp pp\n0 34 4\n-1 30 0\n0 30 -1\n", p));
  std::string ref;
  for (int threads : {1, 2}) {
    for (uint64_t mem : {uint64_t{32} << 20, uint64_t{2} << 30}) {
      tbb::global_control c(tbb::global_control::max_allowed_parallelism, threads);
      const ImportReport rep = import_atoms(opts(d.file("in.dump"), d.file("s.h5"), 5000, mem));
      EXPECT_GT(rep.wrapped, 500000u);
      if (mem < (1u << 30)) {
        EXPECT_GT(rep.rounds, 1) << "the spill went to disk";
      }
      const std::string bytes = test::read_file(d.file("s.h5"));
      if (ref.empty()) ref = bytes;
      else EXPECT_TRUE(bytes == ref) << "threads " << threads << " mem " << mem;
    }
  }
  auto st = Store::open(d.file("s.h5"));
  const Box& box = st->meta().box;
  for (const auto& [id, q] : stored_positions(d.file("s.h5"))) {
    const Vec3 f = box.to_fractional(q);
    for (size_t a = 0; a < 3; ++a) ASSERT_TRUE(f[a] >= 0 && f[a] < 1) << id;
  }
}

// A flat or left-handed cell is refused before any work, naming the file
// (the readers refuse an orthogonal flat box and a flat Lattice
// themselves; import refuses the others).
TEST(Import, ZeroVolumeAndLeftHandedCellsAreErrors) {
  TempDir d;
  struct Case {
    const char* name;
    std::string text;
    const char* needle;
  };
  const std::vector<Case> cases = {
      {"flat.dump", dump_of("pp pp pp\n0 10\n0 10\n3 3\n", {{1, 1, 3}}), "zero"},
      {"tilted.dump", dump_of("abc origin pp pp pp\n10 0 0 0\n0 10 0 0\n20 0 1e-14 0\n", {{1, 1, 0}}),
       "zero volume"},
      {"flat.xyz", "1\nLattice=\"10 0 0 0 10 0 0 0 0\" Properties=species:S:1:pos:R:3\nCu 1 1 0\n", "zero"},
      {"left.xyz", "1\nLattice=\"10 0 0 0 0 10 0 10 0\" Properties=species:S:1:pos:R:3\nCu 1 1 1\n", "left-handed"},
      {"left.dump", dump_of("abc origin pp pp pp\n10 0 0 0\n0 10 0 0\n0 0 -10 0\n", {{1, 1, -1}}), "left-handed"},
  };
  for (const Case& c : cases) {
    test::write_file(d.file(c.name), c.text);
    try {
      import_atoms(opts(d.file(c.name), d.file("o.h5"), 100, 64u << 20));
      ADD_FAILURE() << c.name << " imported";
    } catch (const InputError& e) {
      const std::string m = e.what();
      EXPECT_EQ(m.rfind(d.file(c.name) + ":", 0), 0u) << m;
      EXPECT_NE(m.find(c.needle), std::string::npos) << m;
    }
    EXPECT_FALSE(std::filesystem::exists(d.file("o.h5"))) << c.name;
  }
}

TEST(Morton, OrdersAlongTheCurve) {
  const Vec3 lo{0, 0, 0}, hi{1, 1, 1};
  EXPECT_EQ(morton_key({0, 0, 0}, lo, hi), 0u);
  EXPECT_LT(morton_key({0.1, 0.1, 0.1}, lo, hi), morton_key({0.9, 0.9, 0.9}, lo, hi));
  EXPECT_EQ(morton_key({0.5, 0, 0}, lo, hi), 1ull << 60);  // top bit of x sits at 3*20+0
}

// sort_morton must give exactly what std::sort by (key, id) gives: random
// keys, keys with many ties (a few distinct values), keys bunched in one
// top-bit bucket, all sizes around the small-input cut.
TEST(Morton, SortMatchesStdSort) {
  std::mt19937_64 rng(11);
  auto less = [](const MortonEntry& x, const MortonEntry& y) { return x.key != y.key ? x.key < y.key : x.id < y.id; };
  std::vector<MortonEntry> tmp;
  for (size_t n : {0u, 1u, 2u, 63u, 64u, 65u, 1000u, 4097u, 100000u, 262144u})
    for (int kind = 0; kind < 4; ++kind) {
      std::vector<int64_t> ids(n);
      for (size_t i = 0; i < n; ++i) ids[i] = static_cast<int64_t>(i) * 7 - 3000;
      std::shuffle(ids.begin(), ids.end(), rng);
      std::vector<MortonEntry> v(n);
      for (size_t i = 0; i < n; ++i) {
        uint64_t k = rng() >> 1;                              // a 63-bit Morton key
        if (kind == 1) k = (rng() % 5) << 40;                 // heavy ties
        if (kind == 2) k = (uint64_t{3} << 60) | (rng() % 1000);  // one top bucket
        if (kind == 3) k = rng();                             // full 64 bits
        v[i] = {k, ids[i], static_cast<uint32_t>(i)};
      }
      std::vector<MortonEntry> want = v;
      std::sort(want.begin(), want.end(), less);
      sort_morton(v.data(), v.size(), tmp);
      ASSERT_EQ(v.size(), want.size());
      for (size_t i = 0; i < n; ++i) {
        ASSERT_EQ(v[i].key, want[i].key) << "n " << n << " kind " << kind << " at " << i;
        ASSERT_EQ(v[i].id, want[i].id) << "n " << n << " kind " << kind << " at " << i;
        ASSERT_EQ(v[i].row, want[i].row) << "n " << n << " kind " << kind << " at " << i;
      }
    }
}

}  // namespace
}  // namespace mvis
