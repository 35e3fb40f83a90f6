// The sample generators against their own claims: counts, species ratios,
// a ground truth consistent with the atoms' geometry, determinism, formats
// that agree, and bounded memory.
#include <gtest/gtest.h>
#include <tbb/global_control.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <mutex>
#include <set>
#include <unordered_map>

#include "io/crystal.h"
#include "io/error.h"
#include "io/reader.h"
#include "tests/test_util.h"
#include "tools/gen.h"
#include "tools/samples.h"

namespace mvis {
namespace {

using test::TempDir;

struct Atoms {
  std::vector<int64_t> id;
  std::vector<std::string> species;
  std::vector<Vec3> pos;
  Box box;
  size_t size() const { return id.size(); }
};

Atoms load(const std::string& path) {
  auto r = open_reader(path, ReadOptions{});
  std::vector<std::tuple<int64_t, int32_t, Vec3>> rows;
  std::mutex m;
  r->stream([&](const AtomBatch& b, uint64_t) {
    std::lock_guard<std::mutex> l(m);
    for (size_t i = 0; i < b.size(); ++i) rows.emplace_back(b.id[i], b.species[i], b.pos(i));
  });
  std::sort(rows.begin(), rows.end(), [](const auto& a, const auto& b) { return std::get<0>(a) < std::get<0>(b); });
  Atoms a;
  a.box = r->header().box;
  for (const auto& [id, sp, p] : rows) {
    a.id.push_back(id);
    a.species.push_back(r->species()[static_cast<size_t>(sp)].name);
    a.pos.push_back(p);
  }
  return a;
}

using test::load_truth;

bool has(const std::string& kinds, const char* k) {
  std::istringstream s(kinds);
  std::string x;
  while (std::getline(s, x, ','))
    if (x == k) return true;
  return false;
}

/// Uniform grid over the atoms for radius queries.
class Grid {
 public:
  Grid(const std::vector<Vec3>& p, double cell) : p_(p), cell_(cell) {
    for (size_t i = 0; i < p.size(); ++i) map_[key(p[i])].push_back(i);
  }
  template <class F>
  void near(const Vec3& x, double r, F&& f) const {
    const int64_t c[3] = {idx(x[0]), idx(x[1]), idx(x[2])};
    const int64_t reach = static_cast<int64_t>(std::ceil(r / cell_));
    for (int64_t a = -reach; a <= reach; ++a)
      for (int64_t b = -reach; b <= reach; ++b)
        for (int64_t d = -reach; d <= reach; ++d) {
          auto it = map_.find(pack(c[0] + a, c[1] + b, c[2] + d));
          if (it == map_.end()) continue;
          for (size_t j : it->second)
            if (norm(p_[j] - x) <= r) f(j);
        }
  }
  bool any_within(const Vec3& x, double r) const {
    bool found = false;
    near(x, r, [&](size_t) { found = true; });
    return found;
  }

 private:
  int64_t idx(double v) const { return static_cast<int64_t>(std::floor(v / cell_)); }
  static uint64_t pack(int64_t a, int64_t b, int64_t c) {
    return (static_cast<uint64_t>(a + (1 << 20)) << 42) | (static_cast<uint64_t>(b + (1 << 20)) << 21) |
           static_cast<uint64_t>(c + (1 << 20));
  }
  uint64_t key(const Vec3& x) const { return pack(idx(x[0]), idx(x[1]), idx(x[2])); }
  const std::vector<Vec3>& p_;
  double cell_;
  std::unordered_map<uint64_t, std::vector<size_t>> map_;
};

/// The nearest perfect lattice site to x: basis index, position.
std::pair<size_t, Vec3> nearest_site(const CrystalSpec& spec, const Vec3& x) {
  double best = 1e300;
  std::pair<size_t, Vec3> out{0, {}};
  for (size_t s = 0; s < spec.basis.size(); ++s) {
    int c[3];
    for (int a = 0; a < 3; ++a)
      c[a] = static_cast<int>(std::lround(x[a] / spec.primitive[a][a] - spec.basis[s].fractional[a]));
    const Vec3 p = spec.site_position(c[0], c[1], c[2], s);
    if (norm(p - x) < best) {
      best = norm(p - x);
      out = {s, p};
    }
  }
  return out;
}

/// Perfect bond vectors (to sites within rc) from basis site s.
std::vector<Vec3> bonds_of(const CrystalSpec& spec, size_t s, double rc) {
  std::vector<Vec3> v;
  const Vec3 o = spec.site_position(0, 0, 0, s);
  for (int i = -3; i <= 3; ++i)
    for (int j = -3; j <= 3; ++j)
      for (int k = -3; k <= 3; ++k)
        for (size_t q = 0; q < spec.basis.size(); ++q) {
          const Vec3 d = spec.site_position(i, j, k, q) - o;
          if (norm(d) > 1e-9 && norm(d) <= rc) v.push_back(d);
        }
  return v;
}

struct Generated {
  GenReport rep;
  Atoms atoms;
  std::map<int64_t, std::string> truth;
};

Generated make(const TempDir& d, const std::string& kind, uint64_t atoms, const std::string& ext = ".dump",
               uint64_t seed = 1) {
  GenOptions o;
  o.kind = kind;
  o.output = d.file(kind + ext);
  o.atoms = atoms;
  o.seed = seed;
  o.force = true;
  Generated g;
  g.rep = generate(o);
  g.atoms = load(o.output);
  if (!g.rep.truth_path.empty()) g.truth = load_truth(g.rep.truth_path);
  return g;
}

std::map<std::string, double> fractions(const Atoms& a) {
  std::map<std::string, double> f;
  for (const auto& s : a.species) f[s] += 1.0 / static_cast<double>(a.size());
  return f;
}

struct Sizes {
  const char* name;
  uint64_t atoms;
};
// Scaled down from the paper's sizes so the suite stays quick; the default
// sizes are checked by CountsAtTheDefaultSize.
const Sizes kSmall[] = {{"nacl-cracked", 20000},    {"cu-line-defect", 30000},  {"diamond-vacancy", 30000},
                        {"diamond-a-centers", 40000}, {"graphite-slided", 30000}, {"pd-hydrogen", 30000},
                        {"cacuo2-spiral", 40000},   {"qdot", 60000},           {"qdot-alloy", 60000}};

/// Checks every truth entry against the atoms and every atom without one:
/// the truth must neither invent nor miss a defect that the lattice
/// geometry shows.
void check_truth(const Generated& g, const std::string& kind) {
  SCOPED_TRACE(kind);
  const CrystalSpec spec = read_crystal_toml(g.rep.crystal_path);
  auto sample = gen::make_sample(kind, {});
  const double rc = sample->truth_cutoff, tol = sample->displaced_tol;
  const Atoms& a = g.atoms;
  Grid grid(a.pos, 2.0);
  std::vector<bool> inter(a.size(), false);
  for (size_t i = 0; i < a.size(); ++i) {
    auto it = g.truth.find(a.id[i]);
    inter[i] = it != g.truth.end() && has(it->second, "interstitial");
  }
  for (const auto& [id, kinds] : g.truth) ASSERT_TRUE(id >= 1 && static_cast<size_t>(id) <= a.size()) << id;
  // A displacement field moves the far field of the dislocation and the
  // dot's surroundings too: site-based checks only where it is small.
  const bool global_field = kind == "cu-line-defect" || kind == "qdot" || kind == "qdot-alloy";
  std::vector<std::vector<Vec3>> wide, bonded;
  for (size_t b = 0; b < spec.basis.size(); ++b) {
    wide.push_back(bonds_of(spec, b, rc + 1.5));
    bonded.push_back(bonds_of(spec, b, rc));
  }
  size_t checked = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    auto it = g.truth.find(a.id[i]);
    const std::string kinds = it == g.truth.end() ? "" : it->second;
    const auto [s, site] = nearest_site(spec, a.pos[i]);
    if (has(kinds, "interstitial")) {
      ASSERT_GT(norm(site - a.pos[i]), 0.5) << "interstitial " << a.id[i] << " sits on a lattice site";
      continue;
    }
    const bool on_site = norm(site - a.pos[i]) < 0.3;
    if (has(kinds, "substitutional")) {
      ASSERT_TRUE(on_site || global_field) << a.id[i];
      ASSERT_NE(a.species[i], spec.basis[s].species) << "substitutional " << a.id[i] << " has the site's species";
    } else if (on_site) {
      ASSERT_EQ(a.species[i], spec.basis[s].species) << a.id[i] << " has the wrong species but no truth entry";
    }
    // bonds: the worst mismatch of a bond to a lattice atom. Perfect bonds
    // a little beyond the cutoff are known too, so an atom that moved into
    // the shell does not count as a bent bond.
    const auto& bonds = wide[s];
    double worst = 0;
    grid.near(a.pos[i], rc + 2 * tol, [&](size_t j) {
      if (j == i || inter[j]) return;
      const Vec3 v = a.pos[j] - a.pos[i];
      double m = 1e300;
      for (const Vec3& b : bonds) m = std::min(m, norm(v - b));
      worst = std::max(worst, m);
    });
    if (has(kinds, "displaced")) {
      ASSERT_GT(worst, 0.5 * tol) << "displaced " << a.id[i] << " has perfect bonds";
      continue;
    }
    ASSERT_LT(worst, 2 * tol) << a.id[i] << " has a bond off by " << worst << " A but is not displaced";
    // empty neighbour sites, relative to the atom (a far field moves it)
    ++checked;
    bool empty = false;
    for (const Vec3& b : bonded[s]) empty |= !grid.any_within(a.pos[i] + b, 0.3);
    const bool flagged = has(kinds, "vacancy-neighbour") || has(kinds, "surface");
    ASSERT_EQ(empty, flagged) << a.id[i] << " (" << kinds << "): an empty neighbour site "
                              << (empty ? "but no" : "reported but none") << " vacancy/surface entry";
  }
  EXPECT_GT(checked, a.size() / 3);
}

TEST(Gen, CountsWithinOnePercent) {
  TempDir d;
  for (const auto& [name, n] : kSmall) {
    const auto g = make(d, name, n);
    EXPECT_NEAR(static_cast<double>(g.atoms.size()), static_cast<double>(n), 0.01 * static_cast<double>(n)) << name;
    EXPECT_EQ(g.rep.atoms, g.atoms.size()) << name;
  }
}

TEST(Gen, CountsAtTheDefaultSize) {
  TempDir d;
  for (const char* name : {"nacl-cracked", "diamond-vacancy", "diamond-a-centers", "graphite-slided", "pd-hydrogen",
                           "cacuo2-spiral", "cu-line-defect"}) {
    GenOptions o;
    o.kind = name;
    o.output = d.file("x.h5");
    o.force = true;
    const GenReport r = generate(o);
    const double want = static_cast<double>(gen::sample_info(name).default_atoms);
    EXPECT_NEAR(static_cast<double>(r.atoms), want, 0.01 * want) << name;
  }
}

TEST(Gen, TruthMatchesGeometry) {
  TempDir d;
  for (const auto& [name, n] : kSmall) check_truth(make(d, name, n), name);
}

TEST(Gen, EveryDefectSampleHasItsDefects) {
  TempDir d;
  const std::map<std::string, std::vector<int>> expect = {
      {"nacl-cracked", {0}},   {"cu-line-defect", {0}}, {"diamond-vacancy", {3}}, {"diamond-a-centers", {2}},
      {"graphite-slided", {0}}, {"pd-hydrogen", {1}},   {"cacuo2-spiral", {4}},   {"qdot", {0, 2}},
      {"qdot-alloy", {2}}};
  for (const auto& [name, n] : kSmall) {
    const auto g = make(d, name, n);
    for (int k : expect.at(name)) EXPECT_GT(g.rep.defects[static_cast<size_t>(k)], 20u) << name << " kind " << k;
  }
}

TEST(Gen, SpeciesRatiosAsDesigned) {
  TempDir d;
  auto f = fractions(make(d, "nacl-cracked", 20000).atoms);
  EXPECT_NEAR(f["Na"], 0.5, 1e-9);
  EXPECT_NEAR(f["Cl"], 0.5, 1e-9);
  // A centres: anchors on 1/2 of the sites at 0.005, each a pair of N
  f = fractions(make(d, "diamond-a-centers", 45005).atoms);
  EXPECT_NEAR(f["N"], 0.005, 0.0015);
  // vacancies: 1 % of the sites
  const auto v = make(d, "diamond-vacancy", 44982);
  EXPECT_NEAR(static_cast<double>(v.rep.vacancies) / static_cast<double>(v.atoms.size() + v.rep.vacancies), 0.01,
              0.002);
  // H/Pd: 4 sites per Pd cell * mean of 0.6 exp(-depth / 0.3 Lz) = 0.6 * 0.3 (1 - e^(-1/0.3))
  f = fractions(make(d, "pd-hydrogen", 137549).atoms);
  EXPECT_NEAR(f["H"] / f["Pd"], 0.6 * 0.3 * (1 - std::exp(-1 / 0.3)), 0.01);
  // zinc blende: anions are half; the dot and wetting layer hold the In
  const auto q = make(d, "qdot", 300000);
  f = fractions(q.atoms);
  EXPECT_NEAR(f["As"], 0.5, 0.002);
  EXPECT_GT(f["In"], 0.001);
  f = fractions(make(d, "qdot-alloy", 300000).atoms);
  EXPECT_NEAR(f["As"], 0.5, 0.002);
  EXPECT_LT(f["In"], fractions(q.atoms)["In"]);
  // the sponge: SiO overall from 30 vol% Si in SiO2
  const auto sp = make(d, "sponge", 200000);
  f = fractions(sp.atoms);
  EXPECT_NEAR(f["Si"] / f["O"], 1.0, 0.1);
}

TEST(Gen, SpongeInterfaceIsTheTruth) {
  TempDir d;
  const auto g = make(d, "sponge", 100000);
  const Atoms& a = g.atoms;
  std::vector<Vec3> oxygen;
  for (size_t i = 0; i < a.size(); ++i)
    if (a.species[i] == "O") oxygen.push_back(a.pos[i]);
  Grid og(oxygen, 2.0);
  size_t surface = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    if (a.species[i] != "Si" || og.any_within(a.pos[i], 2.0)) continue;  // oxide Si has O at 1.55 A
    bool face = false;  // the box faces are surface too
    for (int k = 0; k < 3; ++k)
      face |= a.pos[i][k] < a.box.origin[k] + 3 || a.pos[i][k] > a.box.origin[k] + a.box.edges[k][k] - 3;
    if (face) continue;
    const bool flagged = g.truth.count(a.id[i]) > 0;
    surface += flagged;
    // an interface atom has oxide within cutoff + both gaps + an oxide bond
    if (flagged) {
      ASSERT_TRUE(og.any_within(a.pos[i], 2.6 + 1.6 + 2.0)) << a.id[i];
    } else {
      ASSERT_FALSE(og.any_within(a.pos[i], 2.6)) << a.id[i] << " touches the oxide but is not flagged";
    }
  }
  EXPECT_GT(surface, 100u);
}

TEST(Gen, SameSeedSameBytesAnyThreads) {
  TempDir d;
  for (const char* name : {"diamond-vacancy", "qdot-alloy", "sponge", "random"}) {
    GenOptions o;
    o.kind = name;
    o.atoms = 30000;
    o.force = true;
    o.output = d.file("a.dump");
    const GenReport ra = generate(o);
    {
      tbb::global_control one(tbb::global_control::max_allowed_parallelism, 1);
      o.output = d.file("b.dump");
      o.mem_bytes = 1u << 20;  // small groups of slabs
      generate(o);
    }
    o.output = d.file("c.dump");
    o.seed = 2;
    generate(o);
    const std::string a = test::read_file(d.file("a.dump")), b = test::read_file(d.file("b.dump"));
    EXPECT_EQ(a, b) << name;
    EXPECT_NE(a, test::read_file(d.file("c.dump"))) << name;
    if (!ra.truth_path.empty()) {
      EXPECT_EQ(test::read_file(d.file("a.truth.txt")), test::read_file(d.file("b.truth.txt"))) << name;
    }
  }
}

TEST(Gen, FormatsAgree) {
  TempDir d;
  const auto a = make(d, "pd-hydrogen", 20000, ".dump");
  const auto b = make(d, "pd-hydrogen", 20000, ".xyz");
  const auto c = make(d, "pd-hydrogen", 20000, ".h5");
  EXPECT_EQ(a.rep.format, "lammps-dump");
  EXPECT_EQ(b.rep.format, "extxyz");
  EXPECT_EQ(c.rep.format, "h5md");
  ASSERT_EQ(a.atoms.size(), b.atoms.size());
  ASSERT_EQ(a.atoms.size(), c.atoms.size());
  for (size_t i = 0; i < a.atoms.size(); ++i) {
    ASSERT_EQ(a.atoms.id[i], c.atoms.id[i]);
    ASSERT_EQ(a.atoms.species[i], b.atoms.species[i]);
    ASSERT_EQ(a.atoms.species[i], c.atoms.species[i]);
    ASSERT_LT(norm(a.atoms.pos[i] - b.atoms.pos[i]), 1e-9);
    ASSERT_LT(norm(a.atoms.pos[i] - c.atoms.pos[i]), 1e-6);  // text has 6 decimals
  }
  EXPECT_EQ(a.truth, c.truth);
}

TEST(Gen, RefusesToOverwriteAndRejectsBadOptions) {
  TempDir d;
  GenOptions o;
  o.kind = "nacl-cracked";
  o.atoms = 5000;
  o.output = d.file("n.dump");
  generate(o);
  EXPECT_THROW(generate(o), UsageError);  // outputs exist
  o.force = true;
  o.format = "pdb";
  EXPECT_THROW(generate(o), UsageError);
  o.format = "";
  o.lattice = 5.0;  // fixed for the paper's samples
  EXPECT_THROW(generate(o), UsageError);
}

/// The a/4 grid point of p, modulo the periodic box of rep.cells cubic
/// cells of spec (every site of fcc, bcc, diamond and rock salt is one).
std::array<int64_t, 3> quarter_site(const Vec3& p, const CrystalSpec& spec, const GenReport& rep) {
  std::array<int64_t, 3> k{};
  for (size_t ax = 0; ax < 3; ++ax) {
    const int64_t n = 4 * rep.cells[ax];
    k[ax] = ((std::llround(4 * p[ax] / spec.primitive[ax][ax]) % n) + n) % n;
  }
  return k;
}

// --periodic: whole cells (atoms at fractional 0, none at 1), the box
// exactly those cells with its flags set, in every format. The tiling is
// checked directly: each atom moved by one lattice constant along an axis,
// taken modulo the box, lands on another atom.
TEST(Gen, PeriodicLatticesAreWholeCellsInEveryFormat) {
  TempDir d;
  for (const char* kind : {"fcc", "bcc", "diamond", "rocksalt"}) {
    for (const char* ext : {".dump", ".xyz", ".h5"}) {
      GenOptions o;
      o.kind = kind;
      o.output = d.file(std::string(kind) + ext);
      o.atoms = 1001;  // not a whole number of cells: gen picks the nearest that is
      o.periodic = {true, true, true};
      o.force = true;
      const GenReport rep = generate(o);
      const Atoms a = load(o.output);
      const CrystalSpec spec = read_crystal_toml(rep.crystal_path);
      const std::string what = std::string(kind) + ext;
      EXPECT_EQ(rep.periodic, (std::array<bool, 3>{true, true, true})) << what;
      EXPECT_EQ(a.box.periodic, (std::array<bool, 3>{true, true, true})) << what;
      ASSERT_TRUE(a.box.is_orthogonal()) << what;
      uint64_t cells = 1;
      for (size_t ax = 0; ax < 3; ++ax) {
        const double c = spec.primitive[ax][ax];
        EXPECT_EQ(a.box.origin[ax], 0.0) << what;
        EXPECT_EQ(a.box.edges[ax][ax], static_cast<double>(rep.cells[ax]) * c) << what;
        cells *= static_cast<uint64_t>(rep.cells[ax]);
      }
      EXPECT_EQ(a.size(), cells * spec.basis.size()) << what;
      EXPECT_NEAR(static_cast<double>(a.size()), 1001, 0.2 * 1001) << what;
      // every site of these lattices lies on a grid of a/4: key atoms by it,
      // modulo the box
      const Vec3 L{a.box.edges[0][0], a.box.edges[1][1], a.box.edges[2][2]};
      auto key = [&](const Vec3& p) { return quarter_site(p, spec, rep); };
      std::set<std::array<int64_t, 3>> at;
      Vec3 lo{1e9, 1e9, 1e9}, hi{-1e9, -1e9, -1e9};
      for (const Vec3& p : a.pos) {
        at.insert(key(p));
        for (size_t ax = 0; ax < 3; ++ax) {
          lo[ax] = std::min(lo[ax], p[ax]);
          hi[ax] = std::max(hi[ax], p[ax]);
        }
      }
      ASSERT_EQ(at.size(), a.size()) << what << ": two atoms on one site modulo the box";
      for (size_t ax = 0; ax < 3; ++ax) {
        EXPECT_EQ(lo[ax], 0.0) << what << " axis " << ax << ": an atom at fractional 0";
        EXPECT_LT(hi[ax], L[ax] - 0.1) << what << " axis " << ax << ": none at fractional 1";
      }
      for (const Vec3& p : a.pos)
        for (size_t ax = 0; ax < 3; ++ax) {
          Vec3 q = p;
          q[ax] += spec.primitive[ax][ax];
          ASSERT_TRUE(at.count(key(q))) << what << ": the image of " << p[0] << " " << p[1] << " " << p[2]
                                        << " along axis " << ax << " is no atom";
        }
    }
  }
}

TEST(Gen, PeriodicAxesAndRandomPoints) {
  TempDir d;
  EXPECT_EQ(parse_periodic_axes(""), (std::array<bool, 3>{true, true, true}));
  EXPECT_EQ(parse_periodic_axes("xy"), (std::array<bool, 3>{true, true, false}));
  EXPECT_EQ(parse_periodic_axes("zx"), (std::array<bool, 3>{true, false, true}));
  EXPECT_EQ(parse_periodic_axes("true"), (std::array<bool, 3>{true, true, true}));  // periodic = true in a config
  EXPECT_EQ(parse_periodic_axes("false"), (std::array<bool, 3>{false, false, false}));
  for (const char* bad : {"xx", "w", "xyzx", "x,y", "XYZ"}) EXPECT_THROW(parse_periodic_axes(bad), UsageError) << bad;
  // mixed: flags on x and y only, still whole cells
  GenOptions o;
  o.kind = "bcc";
  o.atoms = 2000;
  o.periodic = {true, true, false};
  o.force = true;
  o.output = d.file("b.xyz");
  const GenReport rb = generate(o);
  const Atoms b = load(o.output);
  EXPECT_EQ(b.box.periodic, (std::array<bool, 3>{true, true, false}));
  EXPECT_EQ(b.size(), static_cast<size_t>(2 * rb.cells[0] * rb.cells[1] * rb.cells[2]));
  // random points: a periodic cube with no point on a far face as written
  o.kind = "random";
  o.atoms = 50000;
  o.periodic = {true, true, true};
  o.output = d.file("r.dump");
  generate(o);
  const Atoms r = load(o.output);
  EXPECT_EQ(r.size(), 50000u);
  EXPECT_EQ(r.box.periodic, (std::array<bool, 3>{true, true, true}));
  for (const Vec3& p : r.pos)
    for (size_t ax = 0; ax < 3; ++ax) {
      ASSERT_GE(p[ax], 0.0);
      ASSERT_LT(p[ax], r.box.edges[ax][ax]);
    }
  // without --periodic nothing changes: an exact count, partial top layer
  GenOptions plain;
  plain.kind = "fcc";
  plain.atoms = 1001;
  plain.force = true;
  plain.output = d.file("f.dump");
  EXPECT_EQ(generate(plain).atoms, 1001u);
  EXPECT_EQ(load(plain.output).box.periodic, (std::array<bool, 3>{true, true, false}));
}

// diamond-vacancy --periodic: whole cells, and the ground truth looks
// across the faces: no atom is "surface", and an atom is a
// vacancy-neighbour exactly when one of its bond sites, taken modulo the
// box, holds no atom (for some, that site lies across a face).
TEST(Gen, PeriodicDiamondVacancyTruthLooksAcrossFaces) {
  TempDir d;
  GenOptions o;
  o.kind = "diamond-vacancy";
  o.atoms = 30000;
  o.periodic = {true, true, true};
  o.force = true;
  o.output = d.file("dv.dump");
  const GenReport rep = generate(o);
  const Atoms a = load(o.output);
  const auto truth = load_truth(rep.truth_path);
  const CrystalSpec spec = read_crystal_toml(rep.crystal_path);
  EXPECT_EQ(a.box.periodic, (std::array<bool, 3>{true, true, true}));
  EXPECT_EQ(rep.defects[4], 0u) << "no surface in a periodic crystal";
  EXPECT_GT(rep.vacancies, 100u);
  Vec3 L;
  for (size_t ax = 0; ax < 3; ++ax) {
    L[ax] = a.box.edges[ax][ax];
    EXPECT_EQ(L[ax], static_cast<double>(rep.cells[ax]) * spec.primitive[ax][ax]);
  }
  EXPECT_EQ(a.size() + rep.vacancies, static_cast<size_t>(8 * rep.cells[0] * rep.cells[1] * rep.cells[2]));
  auto key = [&](const Vec3& p) { return quarter_site(p, spec, rep); };
  std::set<std::array<int64_t, 3>> at;
  for (const Vec3& p : a.pos) at.insert(key(p));
  const double rc = gen::make_sample("diamond-vacancy", {})->truth_cutoff;
  std::vector<std::vector<Vec3>> bonded;
  for (size_t b = 0; b < spec.basis.size(); ++b) bonded.push_back(bonds_of(spec, b, rc));
  size_t across = 0, flagged = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    auto it = truth.find(a.id[i]);
    const std::string kinds = it == truth.end() ? "" : it->second;
    bool empty = false, empty_across = false;
    for (const Vec3& b : bonded[nearest_site(spec, a.pos[i]).first]) {
      const Vec3 q = a.pos[i] + b;
      if (at.count(key(q))) continue;
      empty = true;
      for (size_t ax = 0; ax < 3; ++ax) empty_across |= q[ax] < 0 || q[ax] >= L[ax];
    }
    ASSERT_FALSE(has(kinds, "surface")) << a.id[i];
    ASSERT_EQ(empty, has(kinds, "vacancy-neighbour")) << a.id[i] << " (" << kinds << ")";
    flagged += empty;
    across += empty_across;
  }
  EXPECT_EQ(flagged, rep.defects[3]);
  EXPECT_GT(across, 0u) << "no vacancy next to a face: the test would not see the wrap";
}

TEST(Gen, PeriodicRefusesSamplesThatDoNotTile) {
  TempDir d;
  for (const char* kind :
       {"nacl-cracked", "cu-line-defect", "diamond-a-centers", "graphite-slided", "cacuo2-spiral", "sponge", "qdot"}) {
    GenOptions o;
    o.kind = kind;
    o.atoms = 5000;
    o.periodic = {true, true, true};
    o.output = d.file("x.dump");
    try {
      generate(o);
      ADD_FAILURE() << kind << " made periodic";
    } catch (const UsageError& e) {
      EXPECT_NE(std::string(e.what()).find("--periodic"), std::string::npos) << e.what();
    }
    EXPECT_FALSE(std::filesystem::exists(o.output)) << kind;
  }
}

}  // namespace
}  // namespace mvis
