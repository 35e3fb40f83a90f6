// Stage `defects` of mvis prep: perfect crystals read zero away from their
// faces, across brick borders; every generator sample's defects are found
// against its ground truth; brick size and thread count do not change a
// value; bad use is a clear error.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <map>
#include <random>
#include <set>
#include <sstream>
#include <string>
#include <tuple>

#include "io/crystal.h"
#include "io/defects.h"
#include "io/error.h"
#include "io/png.h"
#include "prep/defects.h"
#include "tools/stats.h"
#include "io/store.h"
#include "tests/test_util.h"

namespace mvis {
namespace {

using test::run_mvis;
using test::TempDir;

struct Sample {
  std::vector<int64_t> id;
  std::vector<Vec3> pos;
  Defects defects;
};

Sample load(const std::string& store) {
  Sample s;
  auto st = Store::open(store);
  AtomBatch b;
  st->read_atoms(0, st->meta().atoms, b, false);
  s.id = b.id;
  for (size_t i = 0; i < b.size(); ++i) s.pos.push_back(b.pos(i));
  s.defects = read_defects(store);
  return s;
}

/// gen SAMPLE -> import with its crystal spec -> prep ARGS. Returns the store.
std::string make(const TempDir& d, const std::string& sample, int atoms, int brick_atoms, const std::string& args,
                 const std::string& pre = "") {
  const std::string base = d.file(sample);
  if (!std::filesystem::exists(base + ".dump")) {
    auto g = run_mvis(fmt::format("gen {} --atoms {} -o {}.dump", sample, atoms, base));
    EXPECT_EQ(g.code, 0) << g.err;
  }
  const std::string store = fmt::format("{}-{}.h5", base, brick_atoms);
  auto i = run_mvis(fmt::format("import {0}.dump -o {1} --crystal {0}.dump.crystal.toml --brick-atoms {2} --force",
                                base, store, brick_atoms));
  EXPECT_EQ(i.code, 0) << i.err;
  auto p = run_mvis(fmt::format("{} prep {} {}", pre, store, args));
  EXPECT_EQ(p.code, 0) << p.err;
  return store;
}


/// The truth file's lattice-neighbour cutoff (its third line).
double truth_cutoff(const std::string& path) {
  std::ifstream f(path);
  std::string line;
  for (int i = 0; i < 3; ++i) std::getline(f, line);
  std::istringstream s(line);
  std::string word;
  for (int i = 0; i < 4; ++i) s >> word;
  return std::stod(word);
}

bool flagged(const Defects& d, size_t i) {
  // the generators call a bond displaced beyond 0.1 A
  return d.raw.vacancy[i] > 0 || d.raw.extra[i] > 0 || d.raw.positional[i] > 0.1f;
}

/// Every channel of every atom is zero: the atom matched its site, saw
/// neighbours, and no site or extra atom is off.
void expect_all_zero(const Sample& s) {
  ASSERT_EQ(s.defects.scalar.size(), s.pos.size());
  size_t bad = 0;
  for (size_t i = 0; i < s.pos.size(); ++i) {
    const bool zero = s.defects.scalar[i] == 0.f && s.defects.raw.positional[i] == 0.f &&
                      s.defects.raw.vacancy[i] == 0.f && s.defects.raw.extra[i] == 0.f &&
                      s.defects.raw.site[i] >= 0 && s.defects.raw.neighbours[i] > 0;
    if (!zero && ++bad <= 5)
      ADD_FAILURE() << "atom " << s.id[i] << " at " << s.pos[i][0] << "," << s.pos[i][1] << "," << s.pos[i][2]
                    << ": scalar " << s.defects.scalar[i] << " vacancy " << s.defects.raw.vacancy[i] << " extra "
                    << s.defects.raw.extra[i] << " positional " << s.defects.raw.positional[i];
  }
  EXPECT_EQ(bad, 0u);
}

TEST(Defects, PerfectPeriodicCrystalsAreZeroOnEveryAtomAndFreeFacesStillShow) {
  TempDir d;
  // whole conventional cells, so the generator's cell is periodic on all
  // three axes: 4 x 13^3, 2 x 16^3, 8 x 10^3
  for (auto [sample, atoms] : std::vector<std::pair<std::string, int>>{
           {"fcc", 8788}, {"bcc", 8192}, {"diamond", 8000}, {"rocksalt", 8000}}) {
    SCOPED_TRACE(sample);
    const std::string store = make(d, sample, atoms, 1500, "");
    ASSERT_TRUE(Store::open(store)->meta().box.periodic == (std::array<bool, 3>{true, true, true}));
    expect_all_zero(load(store));
    // The same atoms with the cell's faces free: the faces show, their
    // atoms miss neighbours; inside stays zero.
    const std::string base = d.file(sample);
    std::string dump = test::read_file(base + ".dump");
    const size_t at = dump.find("BOX BOUNDS pp pp pp");
    ASSERT_NE(at, std::string::npos);
    dump.replace(at, 19, "BOX BOUNDS ff ff ff");
    test::write_file(base + "-free.dump", dump);
    const std::string free_store = base + "-free.h5";
    ASSERT_EQ(run_mvis(fmt::format("import {}-free.dump -o {} --crystal {}.dump.crystal.toml --brick-atoms 1500", base,
                                   free_store, base))
                  .code,
              0);
    ASSERT_EQ(run_mvis(fmt::format("prep {}", free_store)).code, 0);
    const Sample s = load(free_store);
    Vec3 lo = s.pos[0], hi = s.pos[0];
    for (const auto& p : s.pos)
      for (int k = 0; k < 3; ++k) {
        lo[k] = std::min(lo[k], p[k]);
        hi[k] = std::max(hi[k], p[k]);
      }
    const double margin = s.defects.info.lnr + s.defects.info.tolerance;
    size_t inner = 0, at_faces = 0;
    for (size_t i = 0; i < s.pos.size(); ++i) {
      bool in = true;
      for (int k = 0; k < 3; ++k) in &= s.pos[i][k] > lo[k] + margin && s.pos[i][k] < hi[k] - margin;
      if (!in) {
        at_faces += s.defects.raw.vacancy[i] > 0;
        continue;
      }
      ++inner;
      EXPECT_EQ(s.defects.scalar[i], 0.f) << "atom " << s.id[i];
    }
    EXPECT_GT(inner, 500u);
    EXPECT_GT(at_faces, 100u);  // the free faces do show: their atoms miss neighbours
  }
}

/// `cells`^3 primitive cells of `spec` as extended XYZ in a periodic cell
/// (the oriented primitive vectors times `cells`: triclinic for a primitive
/// fcc cell or a turned crystal), leaving out the atoms whose index is in
/// `skip`.
void write_periodic_block(const CrystalSpec& spec, int cells, const std::string& path,
                          const std::set<size_t>& skip = {}) {
  std::string body;
  size_t n = 0, index = 0;
  for (int i = 0; i < cells; ++i)
    for (int j = 0; j < cells; ++j)
      for (int k = 0; k < cells; ++k)
        for (size_t b = 0; b < spec.basis.size(); ++b, ++index) {
          if (skip.count(index)) continue;
          const Vec3 x = spec.site_position(i, j, k, b);
          body += fmt::format("{} {:.12f} {:.12f} {:.12f}\n", spec.basis[b].species, x[0], x[1], x[2]);
          ++n;
        }
  std::string lattice;  // the cell turns with the crystal
  for (const Vec3& v : spec.primitive)
    for (double c : spec.orientation * v) lattice += fmt::format("{}{:.12f}", lattice.empty() ? "" : " ", cells * c);
  test::write_file(path, fmt::format("{}\nLattice=\"{}\" Properties=species:S:1:pos:R:3 pbc=\"T T T\"\n{}", n,
                                     lattice, body));
}

CrystalSpec hcp_mg() {
  CrystalSpec s;
  s.name = "hcp Mg";
  const double a = 3.209, c = 5.211;
  s.primitive = {{{a, 0, 0}, {-a / 2, a * std::sqrt(3.0) / 2, 0}, {0, 0, c}}};
  s.basis = {{"Mg", {1.0 / 3, 2.0 / 3, 0.25}}, {"Mg", {2.0 / 3, 1.0 / 3, 0.75}}};
  return s;
}

CrystalSpec primitive_fcc_cu() {
  CrystalSpec s;
  s.name = "fcc Cu (primitive cell)";
  const double h = 3.615 / 2;
  s.primitive = {{{0, h, h}, {h, 0, h}, {h, h, 0}}};
  s.basis = {{"Cu", {0, 0, 0}}};
  return s;
}

TEST(Defects, PeriodicHcpGraphiteAndTriclinicPrimitiveCellsAreZeroOnEveryAtom) {
  TempDir d;
  ASSERT_EQ(run_mvis(fmt::format("gen graphite-slided --atoms 3000 -o {}", d.file("g.dump"))).code, 0);
  CrystalSpec graphite = read_crystal_toml(d.file("g.dump.crystal.toml"));
  graphite.origin = {0, 0, 0};
  graphite.orientation = {{{1, 0, 0}, {0, 1, 0}, {0, 0, 1}}};
  for (const auto& [name, spec, cells] : std::vector<std::tuple<std::string, CrystalSpec, int>>{
           {"hcp", hcp_mg(), 7}, {"graphite", graphite, 6}, {"fcc-primitive", primitive_fcc_cu(), 12}}) {
    SCOPED_TRACE(name);
    write_crystal_toml(spec, d.file(name + ".toml"));
    write_periodic_block(spec, cells, d.file(name + ".xyz"));
    const std::string store = d.file(name + ".h5");
    auto imp = run_mvis(fmt::format("import {} -o {} --crystal {} --brick-atoms 300", d.file(name + ".xyz"), store,
                                    d.file(name + ".toml")));
    ASSERT_EQ(imp.code, 0) << imp.err;
    ASSERT_GT(Store::open(store)->bricks().size(), 2u);
    auto prep = run_mvis(fmt::format("prep {} --alpha none", store));
    ASSERT_EQ(prep.code, 0) << prep.err;
    expect_all_zero(load(store));
  }
}

TEST(Defects, OrientationAutoAndBrickSizeWorkAcrossPeriodicFaces) {
  // A turned primitive fcc crystal filling its own (triclinic, periodic)
  // cell; the spec is the plain conventional cell. The fit finds the
  // rotation from the central atoms, and every atom, on the faces too,
  // reads zero; the values do not depend on the brick size or threads.
  TempDir d;
  const double c = std::cos(0.7), s = std::sin(0.7);  // 0.7 rad about (1, 2, 2)/3
  const Vec3 u{1 / 3.0, 2 / 3.0, 2 / 3.0};
  const Mat3 ux{{{0, -u[2], u[1]}, {u[2], 0, -u[0]}, {-u[1], u[0], 0}}};
  CrystalSpec turned = primitive_fcc_cu();
  for (size_t r = 0; r < 3; ++r)
    for (size_t q = 0; q < 3; ++q) turned.orientation[r][q] = (r == q ? c : 0) + (1 - c) * u[r] * u[q] + s * ux[r][q];
  write_periodic_block(turned, 12, d.file("turned.xyz"));
  write_crystal_toml(CrystalSpec::fcc("Cu", 3.615), d.file("cu.toml"));
  std::vector<std::map<int64_t, std::tuple<int32_t, float, float, float, float>>> runs;
  for (const auto& [brick, threads] : std::vector<std::pair<int, int>>{{300, 2}, {1728, 1}, {700, 1}}) {
    SCOPED_TRACE(brick);
    const std::string store = d.file(fmt::format("turned-{}.h5", brick));
    ASSERT_EQ(run_mvis(fmt::format("import {} -o {} --crystal {} --brick-atoms {}", d.file("turned.xyz"), store,
                                   d.file("cu.toml"), brick))
                  .code,
              0);
    auto prep = run_mvis(fmt::format("--threads {} prep {} --alpha none --crystal-orientation auto", threads, store));
    ASSERT_EQ(prep.code, 0) << prep.err;
    const Sample smp = load(store);
    expect_all_zero(smp);
    std::map<int64_t, std::tuple<int32_t, float, float, float, float>> m;
    for (size_t i = 0; i < smp.id.size(); ++i)
      m[smp.id[i]] = {smp.defects.raw.site[i], smp.defects.raw.positional[i], smp.defects.raw.vacancy[i],
                      smp.defects.raw.extra[i], smp.defects.scalar[i]};
    runs.push_back(m);
  }
  EXPECT_EQ(runs[0], runs[1]);
  EXPECT_EQ(runs[0], runs[2]);
}

TEST(Defects, AVacancyNextToAPeriodicFaceGivesTheValuesOfOneInTheMiddle) {
  TempDir d;
  const CrystalSpec fcc = CrystalSpec::fcc("Cu", 3.615);
  write_crystal_toml(fcc, d.file("cu.toml"));
  const int cells = 8;  // 2048 sites; site index = ((i * cells + j) * cells + k) * 4 + b
  auto site = [&](int i, int j, int k, int b) { return static_cast<size_t>(((i * cells + j) * cells + k) * 4 + b); };
  std::vector<std::vector<float>> values;
  for (const auto& [name, index] : std::vector<std::pair<std::string, size_t>>{
           {"corner", site(0, 0, 0, 0)}, {"face", site(0, 4, 4, 0)}, {"middle", site(4, 4, 4, 0)}}) {
    SCOPED_TRACE(name);
    write_periodic_block(fcc, cells, d.file(name + ".xyz"), {index});
    const std::string store = d.file(name + ".h5");
    ASSERT_EQ(run_mvis(fmt::format("import {} -o {} --crystal {} --brick-atoms 400", d.file(name + ".xyz"), store,
                                   d.file("cu.toml")))
                  .code,
              0);
    ASSERT_EQ(run_mvis(fmt::format("prep {} --alpha none", store)).code, 0);
    const Sample s = load(store);
    std::vector<float> v;
    for (size_t i = 0; i < s.pos.size(); ++i)
      if (s.defects.raw.vacancy[i] > 0) v.push_back(s.defects.raw.vacancy[i]);
    std::sort(v.begin(), v.end());
    // the 12 nearest neighbours and the 6 second neighbours within the LNR
    EXPECT_EQ(v.size(), 18u);
    values.push_back(v);
  }
  for (size_t c = 1; c < values.size(); ++c) {
    ASSERT_EQ(values[c].size(), values[0].size());
    for (size_t i = 0; i < values[0].size(); ++i) EXPECT_NEAR(values[c][i], values[0][i], 1e-5);
  }
}

/// A block of whole cells of `spec` as extended XYZ (no cell: the sample
/// ends where its atoms do).
void write_block(const CrystalSpec& spec, int cells, const std::string& path) {
  std::string body;
  size_t n = 0;
  for (int i = 0; i < cells; ++i)
    for (int j = 0; j < cells; ++j)
      for (int k = 0; k < cells; ++k)
        for (size_t b = 0; b < spec.basis.size(); ++b) {
          const Vec3 x = spec.site_position(i, j, k, b);
          body += fmt::format("{} {:.10f} {:.10f} {:.10f}\n", spec.basis[b].species, x[0], x[1], x[2]);
          ++n;
        }
  test::write_file(path, fmt::format("{}\nProperties=species:S:1:pos:R:3\n{}", n, body));
}

TEST(Defects, GraphiteZincBlendeAndARotatedCrystalAreZeroInside) {
  // Graphite and zinc blende from the generators' own specs (graphite-slided,
  // qdot), and fcc turned by an arbitrary rotation that the spec states.
  TempDir d;
  std::vector<std::pair<std::string, CrystalSpec>> cases;
  for (const char* sample : {"graphite-slided", "qdot"}) {
    ASSERT_EQ(run_mvis(fmt::format("gen {} --atoms 3000 -o {}", sample, d.file(std::string(sample) + ".dump"))).code,
              0);
    cases.emplace_back(sample, read_crystal_toml(d.file(std::string(sample) + ".dump.crystal.toml")));
  }
  CrystalSpec rot = CrystalSpec::fcc("Cu", 3.615);
  rot.name = "fcc Cu, rotated";
  const double c = std::cos(0.5), s = std::sin(0.5);  // 0.5 rad about (1, 1, 1)/sqrt(3)
  const Vec3 u{1 / std::sqrt(3.0), 1 / std::sqrt(3.0), 1 / std::sqrt(3.0)};
  for (int r = 0; r < 3; ++r)
    for (int q = 0; q < 3; ++q) {
      const double cross_term = (r == q) ? 0 : ((q - r + 3) % 3 == 1 ? -1 : 1) * u[static_cast<size_t>(3 - r - q)];
      rot.orientation[static_cast<size_t>(r)][static_cast<size_t>(q)] =
          (r == q ? c : 0) + (1 - c) * u[static_cast<size_t>(r)] * u[static_cast<size_t>(q)] + s * cross_term;
    }
  rot.origin = {1.25, -0.5, 3.0};
  cases.emplace_back("rotated-fcc", rot);
  for (const auto& [name, spec] : cases) {
    SCOPED_TRACE(name);
    write_crystal_toml(spec, d.file(name + ".toml"));
    write_block(spec, 8, d.file(name + ".xyz"));
    const std::string store = d.file(name + ".h5");
    auto imp = run_mvis(fmt::format("import {} -o {} --crystal {} --brick-atoms 900", d.file(name + ".xyz"), store,
                                    d.file(name + ".toml")));
    ASSERT_EQ(imp.code, 0) << imp.err;
    auto prep = run_mvis(fmt::format("prep {} --alpha none", store));
    ASSERT_EQ(prep.code, 0) << prep.err;
    const Sample smp = load(store);
    // inside: farther than LNR + tolerance from the block's bounding faces,
    // measured in the crystal's own frame (the block is a parallelepiped)
    const double margin = smp.defects.info.lnr + smp.defects.info.tolerance;
    size_t inner = 0;
    for (size_t i = 0; i < smp.pos.size(); ++i) {
      const Vec3 rel = smp.pos[i] - spec.origin;
      Vec3 lat{};  // back into the unrotated lattice frame
      for (int k = 0; k < 3; ++k)
        lat[k] = spec.orientation[0][k] * rel[0] + spec.orientation[1][k] * rel[1] + spec.orientation[2][k] * rel[2];
      bool in = true;
      for (int k = 0; k < 3; ++k) {
        // distance to the faces of the block of 8 cells along primitive k
        const Vec3 nrm = cross(spec.primitive[(k + 1) % 3], spec.primitive[(k + 2) % 3]);
        const double h = dot(spec.primitive[k], nrm) / norm(nrm);
        const double t = dot(lat, nrm) / norm(nrm);
        in &= t > margin && t < 7 * std::abs(h) - margin;
      }
      if (!in) continue;
      ++inner;
      EXPECT_EQ(smp.defects.scalar[i], 0.f) << "atom " << smp.id[i];
    }
    EXPECT_GT(inner, 20u);
  }
}

TEST(Defects, OrientationAutoFindsARotatedCrystal) {
  // Blocks of fcc and diamond turned by an arbitrary rotation; the spec says
  // nothing about it. With --crystal-orientation auto the inside reads zero
  // (without it, nearly every atom would be defective: checked too).
  TempDir d;
  const double c = std::cos(0.7), s = std::sin(0.7);  // 0.7 rad about (1, 2, 2)/3
  const Vec3 u{1 / 3.0, 2 / 3.0, 2 / 3.0};
  const Mat3 ux{{{0, -u[2], u[1]}, {u[2], 0, -u[0]}, {-u[1], u[0], 0}}};
  Mat3 rot{};
  for (int r = 0; r < 3; ++r)
    for (int q = 0; q < 3; ++q) rot[r][q] = (r == q ? c : 0) + (1 - c) * u[r] * u[q] + s * ux[r][q];
  for (CrystalSpec plain : {CrystalSpec::fcc("Cu", 3.615), CrystalSpec::diamond("C", 3.5668)}) {
    SCOPED_TRACE(plain.name);
    const std::string name = plain.name.substr(0, plain.name.find(' '));
    write_crystal_toml(plain, d.file(name + ".toml"));
    CrystalSpec turned = plain;
    turned.orientation = rot;
    write_block(turned, 8, d.file(name + ".xyz"));
    const std::string store = d.file(name + ".h5");
    ASSERT_EQ(run_mvis(fmt::format("import {} -o {} --crystal {} --brick-atoms 1200", d.file(name + ".xyz"), store,
                                   d.file(name + ".toml")))
                  .code,
              0);
    auto given = run_mvis(fmt::format("prep {} --alpha none --crystal-orientation given", store));
    ASSERT_EQ(given.code, 0) << given.err;
    const Sample wrong = load(store);
    size_t flagged_wrong = 0;
    for (float v : wrong.defects.scalar) flagged_wrong += v > 0;
    EXPECT_GT(flagged_wrong, wrong.id.size() * 9 / 10);
    auto fit = run_mvis(fmt::format("prep {} --crystal-orientation auto", store));
    ASSERT_EQ(fit.code, 0) << fit.err;
    EXPECT_NE(fit.out.find("orientation fitted"), std::string::npos) << fit.out;
    const Sample smp = load(store);
    const double margin = smp.defects.info.lnr + smp.defects.info.tolerance;
    size_t inner = 0;
    for (size_t i = 0; i < smp.pos.size(); ++i) {
      Vec3 lat{};
      for (int k = 0; k < 3; ++k) lat[k] = rot[0][k] * smp.pos[i][0] + rot[1][k] * smp.pos[i][1] + rot[2][k] * smp.pos[i][2];
      bool in = true;
      for (int k = 0; k < 3; ++k) in &= lat[k] > margin && lat[k] < 7 * plain.primitive[k][k] - margin;
      if (!in) continue;
      ++inner;
      EXPECT_EQ(smp.defects.scalar[i], 0.f) << "atom " << smp.id[i];
    }
    EXPECT_GT(inner, 100u);
  }
}

/// Bit-exact equality of two atoms' channels.
bool same_bits(const AtomDefects& a, const AtomDefects& b) {
  return a.site == b.site && a.neighbours == b.neighbours && std::memcmp(&a.positional, &b.positional, 4) == 0 &&
         std::memcmp(&a.vacancy, &b.vacancy, 4) == 0 && std::memcmp(&a.extra, &b.extra, 4) == 0;
}

TEST(Defects, SiteLookupMatchesTheDistanceScan) {
  // Atoms of perturbed crystals (offsets up to past the tolerance, some on
  // its sphere exactly, vacancies, interstitials, wrong species, duplicate
  // ids) get the same channels, bit for bit, from the lookup as from the
  // scan of quantify_atom, with and without the per-atom orientation fit.
  CrystalSpec turned = CrystalSpec::fcc("Cu", 3.615);
  turned.orientation = {{{0.36, 0.48, -0.8}, {-0.8, 0.6, 0}, {0.48, 0.64, 0.6}}};
  std::vector<std::pair<CrystalSpec, double>> specs = {{CrystalSpec::fcc("Cu", 3.615), 0},
                                                       {turned, 0},
                                                       {CrystalSpec::rocksalt("Na", "Cl", 5.64), 0},
                                                       {CrystalSpec::diamond("C", 3.5668), 5.0},
                                                       {CrystalSpec::bcc("Fe", 2.8665), 0}};
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> u(-1, 1), u01(0, 1);
  size_t atoms = 0, flagged = 0, matched_at_edge = 0;
  for (auto& [spec, lnr] : specs) {
    SCOPED_TRACE(spec.name);
    SpeciesTable species;
    for (const auto& b : spec.basis) species.intern(b.species);
    species.intern("H");  // a species no site has
    double longest = 0;
    for (const auto& v : spec.primitive) longest = std::max(longest, norm(v));
    DefectParams p;
    p.lnr = lnr > 0 ? lnr : longest;
    p.tolerance = 0.3 * nearest_site_distance(spec);
    const FeatureSet fs = feature_set(spec, species, p.lnr + 2 * p.tolerance);
    const SiteLookup lookup(fs, p);
    const double reach = p.lnr + p.tolerance;
    for (int trial = 0; trial < 3000; ++trial) {
      p.fit_orientation = trial % 3 == 0;
      const size_t s = static_cast<size_t>(rng() % spec.basis.size());
      const int32_t own = trial % 50 == 0 ? 2 : fs.site_species[s];
      const bool perfect = trial % 5 == 4;
      const double sigma = std::array<double, 4>{0.02, 0.3, 0.8, 1.2}[trial % 4] * p.tolerance;
      std::vector<Vec3> off;
      std::vector<int32_t> sp;
      std::vector<int64_t> id;
      for (const FeatureSite& f : fs.fv[s]) {
        Vec3 d = f.offset;
        if (perfect) {
          if (dot(d, d) <= reach * reach) {
            off.push_back(d);
            sp.push_back(f.species);
            id.push_back(static_cast<int64_t>(off.size()));
          }
          continue;
        }
        if (u01(rng) < 0.03) continue;  // a vacancy
        if (u01(rng) < 0.15) {
          // exactly on the tolerance sphere of its site
          const Vec3 v = normalized(Vec3{u(rng), u(rng), u(rng)});
          d = d + p.tolerance * v;
          ++matched_at_edge;
        } else {
          d = d + sigma * Vec3{u(rng), u(rng), u(rng)};
        }
        if (dot(d, d) > reach * reach || dot(d, d) == 0) continue;
        off.push_back(d);
        sp.push_back(u01(rng) < 0.03 ? static_cast<int32_t>(rng() % species.size()) : f.species);
        id.push_back(static_cast<int64_t>(rng() % 1000));
      }
      for (int k = perfect ? 0 : static_cast<int>(rng() % 3); k > 0; --k) {  // interstitials
        const Vec3 d = reach * Vec3{u(rng), u(rng), u(rng)};
        if (dot(d, d) > reach * reach || dot(d, d) == 0) continue;
        off.push_back(d);
        sp.push_back(static_cast<int32_t>(rng() % species.size()));
        id.push_back(static_cast<int64_t>(rng() % 1000));
      }
      std::vector<double> len(off.size());
      for (size_t j = 0; j < off.size(); ++j) len[j] = norm(off[j]);
      const AtomDefects want = quantify_atom(fs, p, own, off, sp, id);
      const AtomDefects got = quantify_atom(fs, lookup, p, own, {off.data(), len.data(), sp.data(), id.data(), off.size()});
      ASSERT_TRUE(same_bits(want, got)) << "trial " << trial << ": site " << want.site << "/" << got.site
                                        << " positional " << want.positional << "/" << got.positional << " vacancy "
                                        << want.vacancy << "/" << got.vacancy << " extra " << want.extra << "/"
                                        << got.extra;
      ++atoms;
      flagged += want.positional > 0 || want.vacancy > 0 || want.extra > 0;
    }
  }
  // the cases are mixed: most atoms flagged, some not, some sites taken at
  // exactly the tolerance
  EXPECT_EQ(atoms, 15000u);
  EXPECT_GT(flagged, 10000u);
  EXPECT_LT(flagged, 13000u);
  EXPECT_GT(matched_at_edge, 1000u);
}

TEST(Defects, BestRotationRecoversAKnownRotation) {
  std::mt19937_64 rng(3);
  std::normal_distribution<double> g(0, 1);
  for (int t = 0; t < 50; ++t) {
    // a random rotation from a random unit quaternion
    double w = g(rng), x = g(rng), y = g(rng), z = g(rng);
    const double l = std::sqrt(w * w + x * x + y * y + z * z);
    w /= l, x /= l, y /= l, z /= l;
    const Mat3 r{{{w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)},
                  {2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)},
                  {2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z}}};
    std::vector<std::pair<Vec3, Vec3>> pairs;
    for (int k = 0; k < 12; ++k) {
      const Vec3 a{g(rng), g(rng), g(rng)};
      pairs.emplace_back(a, Vec3{dot(r[0], a), dot(r[1], a), dot(r[2], a)});
    }
    const Mat3 fit = best_rotation(pairs);
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) ASSERT_NEAR(fit[i][j], r[i][j], 1e-9);
  }
}

TEST(Defects, FitOrientationAcceptsTwoGrainsAndFlagsTheirBoundary) {
  // A bicrystal: fcc turned by +8 and -8 degrees about z on either side of
  // x = 0 (atoms of the right grain closer than 0.6 nearest-neighbour
  // distances to the left grain dropped). Measured against the unrotated
  // spec, both grains are off by 0.35-0.5 A everywhere; with
  // --fit-orientation their insides read zero and the boundary still shows.
  TempDir d;
  CrystalSpec plain = CrystalSpec::fcc("Cu", 3.615);
  write_crystal_toml(plain, d.file("cu.toml"));
  auto turn = [](double deg) {
    const double c = std::cos(deg * 3.14159265358979 / 180), s = std::sin(deg * 3.14159265358979 / 180);
    return Mat3{{{c, -s, 0}, {s, c, 0}, {0, 0, 1}}};
  };
  std::vector<Vec3> left, right;
  for (int side = 0; side < 2; ++side) {
    CrystalSpec g = plain;
    g.orientation = turn(side == 0 ? 8 : -8);
    for (int i = -9; i <= 9; ++i)
      for (int j = -9; j <= 9; ++j)
        for (int k = 0; k < 6; ++k)
          for (size_t b = 0; b < 4; ++b) {
            const Vec3 x = g.site_position(i, j, k, b);
            if (std::abs(x[0]) > 22 || std::abs(x[1]) > 22) continue;
            if ((side == 0) != (x[0] < 0)) continue;
            (side == 0 ? left : right).push_back(x);
          }
  }
  std::string body;
  size_t n = 0;
  for (const auto& x : left) {
    body += fmt::format("Cu {:.10f} {:.10f} {:.10f}\n", x[0], x[1], x[2]);
    ++n;
  }
  for (const auto& x : right) {
    bool close = false;
    for (const auto& y : left) close |= norm(x - y) < 0.6 * 2.556;
    if (close) continue;
    body += fmt::format("Cu {:.10f} {:.10f} {:.10f}\n", x[0], x[1], x[2]);
    ++n;
  }
  test::write_file(d.file("bi.xyz"), fmt::format("{}\nProperties=species:S:1:pos:R:3\n{}", n, body));
  const std::string store = d.file("bi.h5");
  ASSERT_EQ(run_mvis(fmt::format("import {} -o {} --crystal {} --brick-atoms 1500", d.file("bi.xyz"), store,
                                 d.file("cu.toml")))
                .code,
            0);
  auto count = [&](const std::string& args) {
    auto r = run_mvis(fmt::format("prep {} --alpha none {}", store, args));
    EXPECT_EQ(r.code, 0) << r.err;
    const Sample s = load(store);
    const double margin = s.defects.info.lnr + s.defects.info.tolerance;
    size_t inside = 0, inside_flagged = 0, boundary = 0, boundary_flagged = 0;
    double zlo = 1e9, zhi = -1e9;
    for (const auto& x : s.pos) zlo = std::min(zlo, x[2]), zhi = std::max(zhi, x[2]);
    for (size_t i = 0; i < s.pos.size(); ++i) {
      const Vec3& x = s.pos[i];
      if (std::abs(x[1]) > 22 - 2 * margin || x[2] < zlo + margin || x[2] > zhi - margin ||
          std::abs(x[0]) > 22 - 2 * margin)
        continue;  // away from the free faces
      const bool f = flagged(s.defects, i);
      if (std::abs(x[0]) < 1.0) {
        ++boundary;
        boundary_flagged += f;
      } else if (std::abs(x[0]) > margin + 1.0) {
        ++inside;
        inside_flagged += f;
      }
    }
    EXPECT_GT(inside, 50u);
    EXPECT_GT(boundary, 10u);
    return std::array<double, 2>{static_cast<double>(inside_flagged) / static_cast<double>(inside),
                                 static_cast<double>(boundary_flagged) / static_cast<double>(boundary)};
  };
  const auto plain_run = count("--crystal-orientation given");
  EXPECT_GT(plain_run[0], 0.9) << "the turned grains read as defective without the fit";
  const auto fitted = count("--crystal-orientation given --fit-orientation");
  EXPECT_EQ(fitted[0], 0.0) << "grain insides must read zero with the fit";
  EXPECT_GT(fitted[1], 0.5) << "the grain boundary must still show";
}

TEST(Defects, GeneratorSamplesAgainstTheirGroundTruth) {
  // LNR = the truth's lattice-neighbour cutoff, flagged = a vacancy, an extra
  // atom or a neighbour off its site by more than 0.1 A: the truth's own
  // definitions. Every truth atom must be found (recall 1). Where the truth
  // and the paper's measure agree (a vacancy's, a crack's, a dislocation's or
  // a slid layer's atoms) precision must be >= 0.95. Where they differ by
  // construction - the truth lists a substituted or interstitial atom alone,
  // while its neighbours see an extra atom (and an empty site) in their own
  // neighbourhood - every flagged atom outside the truth must lie within LNR
  // of a truth atom.
  TempDir d;
  struct Case {
    const char* sample;
    bool same_definition;
  };
  for (const Case c : {Case{"diamond-vacancy", true}, Case{"nacl-cracked", true}, Case{"cu-line-defect", true},
                       Case{"graphite-slided", true}, Case{"cacuo2-spiral", true}, Case{"diamond-a-centers", false},
                       Case{"pd-hydrogen", false}, Case{"qdot", false}}) {
    SCOPED_TRACE(c.sample);
    const std::string base = d.file(c.sample);
    ASSERT_EQ(run_mvis(fmt::format("gen {} --atoms 20000 -o {}.dump", c.sample, base)).code, 0);
    const double cutoff = truth_cutoff(base + ".dump.truth.txt");
    const std::string store = make(d, c.sample, 20000, 5000, fmt::format("--lnr {}", cutoff));
    const Sample s = load(store);
    const auto truth = test::load_truth(base + ".dump.truth.txt");
    ASSERT_FALSE(truth.empty());
    size_t tp = 0, fp = 0, fn = 0;
    std::vector<Vec3> truth_pos;
    for (size_t i = 0; i < s.id.size(); ++i)
      if (truth.count(s.id[i])) truth_pos.push_back(s.pos[i]);
    for (size_t i = 0; i < s.id.size(); ++i) {
      const bool t = truth.count(s.id[i]) > 0, f = flagged(s.defects, i);
      tp += t && f;
      fn += t && !f;
      if (f && !t) {
        ++fp;
        if (!c.same_definition) {
          bool near = false;
          for (const auto& q : truth_pos) near |= norm(q - s.pos[i]) <= s.defects.info.lnr + s.defects.info.tolerance;
          EXPECT_TRUE(near) << "atom " << s.id[i] << " flagged far from every defect";
        }
      }
    }
    const double recall = static_cast<double>(tp) / static_cast<double>(tp + fn);
    const double precision = static_cast<double>(tp) / static_cast<double>(tp + fp);
    EXPECT_EQ(fn, 0u) << "recall " << recall;
    if (c.same_definition) {
      EXPECT_GE(precision, 0.95);
    }
    RecordProperty(std::string(c.sample) + "_precision", std::to_string(precision));
  }
}

TEST(Defects, SameValuesForAnyBrickSizeAndThreadCount) {
  TempDir d;
  const std::string a = make(d, "cu-line-defect", 12000, 12000, "", "--threads 1");
  const std::string b = make(d, "cu-line-defect", 12000, 1500, "", "--threads 2");
  const std::string c = make(d, "cu-line-defect", 12000, 4000, "", "--threads 1");
  const Sample sa = load(a), sb = load(b), sc = load(c);
  auto by_id = [](const Sample& s) {
    std::map<int64_t, std::tuple<int32_t, float, float, float, float>> m;
    for (size_t i = 0; i < s.id.size(); ++i)
      m[s.id[i]] = {s.defects.raw.site[i], s.defects.raw.positional[i], s.defects.raw.vacancy[i],
                    s.defects.raw.extra[i], s.defects.scalar[i]};
    return m;
  };
  EXPECT_GT(sb.defects.info.flagged, 100u);
  EXPECT_EQ(by_id(sa), by_id(sb));
  EXPECT_EQ(by_id(sa), by_id(sc));
}

/// Bytes this process has passed to write() so far (/proc/self/io wchar).
uint64_t bytes_written() {
  std::ifstream io("/proc/self/io");
  std::string key;
  uint64_t v = 0;
  while (io >> key >> v)
    if (key == "wchar:") return v;
  ADD_FAILURE() << "no wchar in /proc/self/io";
  return 0;
}

TEST(Defects, TheStageWritesOnlyItsOwnData) {
  // The defects stage adds its stage file: the atoms and the mesh are
  // neither rewritten nor copied, so what it writes is about its own data
  // (nine 4-byte channels per atom, plus the per-brick work files it
  // reads back once), not the store.
  TempDir d;
  const std::string store = make(d, "fcc", 60000, 8000, "");
  const std::string store_bytes = test::read_file(store), mesh_bytes = test::read_file(store + ".d/mesh.h5");
  ASSERT_GT(mesh_bytes.size(), 100000u);
  DefectOptions o;
  o.store = store;
  o.mult_vacancy = 2;  // other settings: the stage recomputes
  const uint64_t before = bytes_written();
  const DefectReport rep = run_defects(o);
  const uint64_t written = bytes_written() - before;
  EXPECT_FALSE(rep.already_done);
  EXPECT_EQ(rep.reused, 0u);
  const auto atoms = Store::open(store)->meta().atoms;
  const double per_atom = static_cast<double>(written) / static_cast<double>(atoms);
  std::printf("defects stage: %.1f bytes written per atom (%zu atoms)\n", per_atom, static_cast<size_t>(atoms));
  EXPECT_LT(per_atom, 64) << written << " bytes for " << atoms << " atoms";
  EXPECT_GT(per_atom, 4) << written;
  EXPECT_LE(written, 2 * std::filesystem::file_size(store + ".d/defects.h5") + 24 * atoms);
  EXPECT_TRUE(test::read_file(store) == store_bytes) << "the store itself was written";
  EXPECT_TRUE(test::read_file(store + ".d/mesh.h5") == mesh_bytes) << "the mesh was written";
  EXPECT_EQ(read_defects(store).info.mult_vacancy, 2);
}

TEST(Defects, AmorphousChannelsFromInputColumns) {
  // --defect-from: per-atom input columns are the channels, normalised by
  // their range over the sample; the scalar weighs only the channels given.
  TempDir d;
  std::string body;
  const int n = 3000;
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> u(0, 30);
  for (int i = 0; i < n; ++i) {
    const double x = u(rng), y = u(rng), z = u(rng);
    body += fmt::format("Si {} {} {} {} {}\n", x, y, z, std::sin(0.01 * i), i % 7 == 0 ? 1.0 : 0.0);
  }
  test::write_file(d.file("a.xyz"), fmt::format("{}\nProperties=species:S:1:pos:R:3:pe:R:1:hole:R:1\n{}", n, body));
  const std::string store = d.file("a.h5");
  ASSERT_EQ(run_mvis(fmt::format("import {} -o {} --brick-atoms 700", d.file("a.xyz"), store)).code, 0);
  auto bad = run_mvis(fmt::format("prep {} --defect-from energy", store));
  EXPECT_EQ(bad.code, 1);
  EXPECT_NE(bad.err.find("pe, hole"), std::string::npos) << bad.err;
  auto r = run_mvis(fmt::format("prep {} --defect-from pe,hole --defect-multipliers 1,3,1", store));
  ASSERT_EQ(r.code, 0) << r.err;
  const Sample s = load(store);
  auto st = Store::open(store);
  AtomBatch b;
  st->read_atoms(0, st->meta().atoms, b, true);
  const auto& names = st->meta().scalar_names;
  const size_t pe = static_cast<size_t>(std::find(names.begin(), names.end(), "pe") - names.begin());
  const size_t hole = static_cast<size_t>(std::find(names.begin(), names.end(), "hole") - names.begin());
  const auto [lo, hi] = std::minmax_element(b.scalars[pe].begin(), b.scalars[pe].end());
  for (size_t i = 0; i < b.size(); ++i) {
    EXPECT_FLOAT_EQ(s.defects.raw.positional[i], static_cast<float>(b.scalars[pe][i]));
    EXPECT_FLOAT_EQ(s.defects.raw.extra[i], static_cast<float>(b.scalars[hole][i]));
    EXPECT_EQ(s.defects.raw.vacancy[i], 0.f);
    const double norm_pe = (b.scalars[pe][i] - *lo) / (*hi - *lo);
    EXPECT_NEAR(s.defects.positional_norm[i], norm_pe, 1e-6);
    EXPECT_NEAR(s.defects.extra_norm[i], b.scalars[hole][i], 1e-6);
    // vacancy has no column: the weights are 1 and 3 only
    EXPECT_NEAR(s.defects.scalar[i], (norm_pe + 3 * b.scalars[hole][i]) / 4, 1e-6);
  }
}

TEST(Defects, BadUseIsAClearError) {
  TempDir d;
  ASSERT_EQ(run_mvis(fmt::format("gen fcc --atoms 2000 -o {}", d.file("f.dump"))).code, 0);
  ASSERT_EQ(run_mvis(fmt::format("import {} -o {}", d.file("f.dump"), d.file("f.h5"))).code, 0);
  // no spec in the store: the stage is skipped and says so
  auto skip = run_mvis(fmt::format("prep {}", d.file("f.h5")));
  EXPECT_EQ(skip.code, 0) << skip.err;
  EXPECT_NE(skip.out.find("defects stage skipped"), std::string::npos) << skip.out;
  // a spec file that does not exist: exit 3 before any work, naming it
  auto missing = run_mvis(fmt::format("prep {} --crystal {}", d.file("f.h5"), d.file("none.toml")));
  EXPECT_NE(missing.code, 0);
  EXPECT_NE(missing.err.find("none.toml"), std::string::npos) << missing.err;
  // a tolerance at or above half the nearest site distance (2.556 / 2)
  auto tol = run_mvis(fmt::format("prep {} --crystal {} --defect-tolerance 1.5", d.file("f.h5"),
                                  d.file("f.dump.crystal.toml")));
  EXPECT_EQ(tol.code, 1);
  EXPECT_NE(tol.err.find("--defect-tolerance"), std::string::npos) << tol.err;
  auto mult = run_mvis(fmt::format("prep {} --crystal {} --defect-multipliers 1,2", d.file("f.h5"),
                                   d.file("f.dump.crystal.toml")));
  EXPECT_EQ(mult.code, 1);
  EXPECT_NE(mult.err.find("--defect-multipliers"), std::string::npos) << mult.err;
  // a spec of a species the sample lacks
  test::write_file(d.file("nacl.toml"),
                   "name = \"NaCl\"\nprimitive = [[5.64, 0, 0], [0, 5.64, 0], [0, 0, 5.64]]\n"
                   "[[basis]]\nspecies = \"Na\"\nposition = [0, 0, 0]\n");
  auto wrong = run_mvis(fmt::format("prep {} --crystal {}", d.file("f.h5"), d.file("nacl.toml")));
  EXPECT_EQ(wrong.code, 2);
  EXPECT_NE(wrong.err.find("none of the crystal's species"), std::string::npos) << wrong.err;
  EXPECT_FALSE(read_defect_info(d.file("f.h5"), *std::make_unique<DefectInfo>()));
}

}  // namespace
}  // namespace mvis

namespace mvis {
namespace {

TEST(DefectStats, HistogramsAndPlotAgreeWithTheStore) {
  TempDir d;
  const std::string store = make(d, "cu-line-defect", 8000, 2000, "");
  const Defects x = read_defects(store);
  const size_t n = x.raw.size();
  const auto st = defect_stats(store, 16);
  ASSERT_EQ(st.size(), 4u);
  const std::vector<const std::vector<float>*> values = {&x.raw.positional, &x.raw.vacancy, &x.raw.extra, &x.scalar};
  for (size_t c = 0; c < st.size(); ++c) {
    const auto& s = st[c];
    const auto& v = *values[c];
    SCOPED_TRACE(s.name);
    EXPECT_EQ(s.atoms, n);
    const auto [lo, hi] = std::minmax_element(v.begin(), v.end());
    EXPECT_EQ(s.min, double(*lo));
    EXPECT_EQ(s.max, double(*hi));
    EXPECT_EQ(s.nonzero, size_t(std::count_if(v.begin(), v.end(), [](float f) { return f != 0; })));
    // an independent binning of the store's values
    std::vector<uint64_t> expect(s.counts.size(), 0);
    for (float f : v) {
      // bins of equal width, a value on an edge in the upper bin
      const size_t b = s.whole ? size_t(std::lround(f - *lo))
                               : size_t((double(f) - double(*lo)) * (double(s.counts.size()) / (double(*hi) - double(*lo))));
      ++expect[std::min(b, expect.size() - 1)];
    }
    EXPECT_EQ(s.counts, expect);
  }
  // vacancy and extra are counts: one bin per value; positional is not
  EXPECT_TRUE(st[1].whole);
  EXPECT_TRUE(st[2].whole);
  EXPECT_FALSE(st[0].whole);
  EXPECT_EQ(st[0].counts.size(), 16u);

  // the plot: one panel per channel, bar heights ordered as the counts
  const std::string png = d.file("h.png");
  auto r = run_mvis(fmt::format("stats {} --bins 16 --plot {}", store, png));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("vacancy histogram"), std::string::npos) << r.out;
  const RgbaImage img = read_png(png);
  ASSERT_EQ(img.width, 2 * 560);
  ASSERT_EQ(img.height, 2 * 340);
  auto is_bar = [&](int px, int py) {
    const uint8_t* p = img.pixel(px, py);
    return p[0] == 52 && p[1] == 101 && p[2] == 164;
  };
  for (size_t c = 0; c < 4; ++c) {
    SCOPED_TRACE(st[c].name);
    const int ox = int(c % 2) * 560, oy = int(c / 2) * 340, left = ox + 72, right = ox + 560 - 16;
    const size_t bins = st[c].counts.size();
    std::vector<int> height(bins, 0);
    for (size_t b = 0; b < bins; ++b) {
      const int cx = left + int((2 * b + 1) * size_t(right - left) / (2 * bins));
      for (int py = oy; py < oy + 340; ++py) height[b] += is_bar(cx, py);
    }
    for (size_t a = 0; a < bins; ++a) {
      EXPECT_EQ(height[a] == 0, st[c].counts[a] == 0) << "bin " << a;
      for (size_t b = 0; b < bins; ++b)
        if (st[c].counts[a] > 2 * st[c].counts[b]) {
          EXPECT_GT(height[a], height[b]) << a << " vs " << b;
        }
    }
  }

  // refusals: an existing plot, bad bins, a store without defects
  auto again = run_mvis(fmt::format("stats {} --plot {}", store, png));
  EXPECT_EQ(again.code, 1);
  EXPECT_NE(again.err.find("pass --force"), std::string::npos) << again.err;
  EXPECT_EQ(run_mvis(fmt::format("stats {} --plot {} --force", store, png)).code, 0);
  EXPECT_EQ(run_mvis(fmt::format("stats {} --bins 0", store)).code, 1);
  auto imp = run_mvis(fmt::format("import {} -o {}", d.file("cu-line-defect.dump"), d.file("plain.h5")));
  ASSERT_EQ(imp.code, 0) << imp.err;
  auto none = run_mvis(fmt::format("stats {}", d.file("plain.h5")));
  EXPECT_EQ(none.code, 2);
  EXPECT_NE(none.err.find("mvis prep"), std::string::npos) << none.err;
  EXPECT_EQ(test::count_lines(none.err), 1u);
}

}  // namespace
}  // namespace mvis

namespace mvis {
namespace {

TEST(DefectExport, EveryAtomExportCarriesEveryChannel) {
  TempDir d;
  const std::string store = make(d, "diamond-vacancy", 6000, 1500, "");
  const Defects x = read_defects(store);
  auto st = Store::open(store);
  AtomBatch b;
  st->read_atoms(0, st->meta().atoms, b);
  std::map<int64_t, size_t> row;
  for (size_t i = 0; i < b.size(); ++i) row[b.id[i]] = i;
  const std::vector<std::pair<std::string, const void*>> expect = {
      {"defect_positional", x.raw.positional.data()}, {"defect_vacancy", x.raw.vacancy.data()},
      {"defect_extra", x.raw.extra.data()},           {"defect_positional_norm", x.positional_norm.data()},
      {"defect_vacancy_norm", x.vacancy_norm.data()}, {"defect_extra_norm", x.extra_norm.data()},
      {"defect_scalar", x.scalar.data()}};
  for (const char* to : {"lammps-dump", "extxyz", "h5md"}) {
    SCOPED_TRACE(to);
    const std::string out = d.file(std::string("e.") + to), back = d.file(std::string("b-") + to + ".h5");
    ASSERT_EQ(run_mvis(fmt::format("export {} --to {} -o {}", store, to, out)).code, 0);
    ASSERT_EQ(run_mvis(fmt::format("import {} -o {}", out, back)).code, 0);
    auto bs = Store::open(back);
    AtomBatch bb;
    bs->read_atoms(0, bs->meta().atoms, bb);
    ASSERT_EQ(bb.size(), b.size());
    for (const auto& [name, data] : expect) {
      const auto k = size_t(std::find(bb.scalar_names.begin(), bb.scalar_names.end(), name) - bb.scalar_names.begin());
      ASSERT_LT(k, bb.scalar_names.size()) << name;
      const float* v = static_cast<const float*>(data);
      for (size_t i = 0; i < bb.size(); ++i) ASSERT_EQ(float(bb.scalars[k][i]), v[row.at(bb.id[i])]) << name;
    }
    const auto ks = size_t(std::find(bb.scalar_names.begin(), bb.scalar_names.end(), "defect_site") - bb.scalar_names.begin());
    ASSERT_LT(ks, bb.scalar_names.size());
    for (size_t i = 0; i < bb.size(); ++i) ASSERT_EQ(int32_t(bb.scalars[ks][i]), x.raw.site[row.at(bb.id[i])]);
  }
  // the defect columns are written in the float's shortest form (at most
  // 9 significant digits), not its binary expansion as a double
  std::istringstream dump(test::read_file(d.file("e.lammps-dump")));
  std::string line;
  while (std::getline(dump, line) && line.rfind("ITEM: ATOMS", 0) != 0) {
  }
  size_t lines = 0;
  while (std::getline(dump, line) && lines < 500) {
    std::istringstream words(line);
    std::vector<std::string> w{std::istream_iterator<std::string>(words), {}};
    ASSERT_GE(w.size(), 8u);
    for (size_t k = w.size() - 8; k < w.size(); ++k) EXPECT_LE(w[k].size(), 15u) << line;
    ++lines;
  }
  EXPECT_EQ(lines, 500u);
}

TEST(DefectChannel, NamesRoundTripInColumnOrderAndABadNameKeepsItsMessage) {
  const auto names = defect_column_names();
  ASSERT_EQ(names.size(), kDefectChannels.size());
  for (size_t i = 0; i < kDefectChannels.size(); ++i) {
    const DefectChannel c = kDefectChannels[i];
    EXPECT_EQ(size_t(c), i);
    EXPECT_EQ(names[i], defect_column_name(c));
    EXPECT_EQ(names[i], std::string("defect_") + defect_dataset_name(c));
    EXPECT_EQ(parse_defect_column(names[i], "x"), c) << names[i];
  }
  EXPECT_EQ(std::string(defect_dataset_name(DefectChannel::PositionalNorm)), "positional_norm");
  EXPECT_EQ(defect_column_name(DefectChannel::PositionalNorm), "defect_positional_norm");
  for (const std::string bad : {"defect_foo", "positional", "defect_neighbours"}) {
    try {
      parse_defect_column(bad, "volume.color_by");
      ADD_FAILURE() << bad;
    } catch (const InputError& e) {
      EXPECT_EQ(std::string(e.what()),
                "volume.color_by: no defect channel '" + bad +
                    "' (known: defect_site, defect_positional, defect_vacancy, defect_extra, defect_positional_norm, "
                    "defect_vacancy_norm, defect_extra_norm, defect_scalar)");
    }
  }
}

}  // namespace
}  // namespace mvis
