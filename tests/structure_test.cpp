// Adaptive CNA (issue 25): perfect fcc, hcp, bcc and icosahedral
// neighbourhoods at their usual lattice constants, under 5 % strain, and
// with thermal noise up to 0.1 A (>= 99 % of bulk atoms classified); the
// per-atom kernels see the neighbours as the stage gives them (sorted by
// distance, then id).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <tuple>
#include <vector>

#include "io/error.h"
#include "prep/neighbour_gather.h"
#include "prep/structure.h"
#include "stream/cell_grid.h"

namespace mvis {
namespace {

std::vector<Vec3> lattice(const std::string& kind, double a, int n) {
  std::vector<Vec3> basis;
  Vec3 cell{a, a, a};
  if (kind == "fcc") basis = {{0, 0, 0}, {0.5, 0.5, 0}, {0.5, 0, 0.5}, {0, 0.5, 0.5}};
  if (kind == "bcc") basis = {{0, 0, 0}, {0.5, 0.5, 0.5}};
  if (kind == "hcp" || kind == "hex-diamond") {
    basis = {{0, 0, 0}, {0.5, 0.5, 0}, {0.5, 5.0 / 6, 0.5}, {0, 1.0 / 3, 0.5}};
    cell = {a, a * std::sqrt(3.0), a * std::sqrt(8.0 / 3)};
  }
  // diamond: the fcc sites and the same moved by a/4 (1 1 1); lonsdaleite
  // (ideal, c/a = sqrt(8/3)): the hcp sites and the same moved by 3c/8
  if (kind == "diamond") basis = {{0, 0, 0}, {0.5, 0.5, 0}, {0.5, 0, 0.5}, {0, 0.5, 0.5}};
  if (kind == "diamond" || kind == "hex-diamond") {
    const Vec3 shift = kind == "diamond" ? Vec3{0.25, 0.25, 0.25} : Vec3{0, 0, 0.375};
    for (size_t k = 0, nb = basis.size(); k < nb; ++k) basis.push_back(basis[k] + shift);
  }
  std::vector<Vec3> p;
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j)
      for (int k = 0; k < n; ++k)
        for (const Vec3& b : basis) p.push_back({(i + b[0]) * cell[0], (j + b[1]) * cell[1], (k + b[2]) * cell[2]});
  return p;
}

/// acna's nearest_of over all of p: the 4 nearest of the neighbour
/// near[j], by (distance, index).
NearestOfNeighbour brute_nearest_of(const std::vector<Vec3>& p, const std::vector<std::tuple<double, size_t>>& near) {
  return [&p, &near](size_t j, std::array<Vec3, 4>& out) {
    const size_t q = std::get<1>(near[j]);
    std::vector<std::tuple<double, size_t>> all;
    for (size_t k = 0; k < p.size(); ++k) {
      const Vec3 e = p[q] - p[k];
      if (k != q) all.emplace_back(dot(e, e), k);
    }
    const size_t n = std::min<size_t>(4, all.size());
    std::partial_sort(all.begin(), all.begin() + static_cast<long>(n), all.end());
    for (size_t k = 0; k < n; ++k) out[k] = p[std::get<1>(all[k])];
    return static_cast<int>(n);
  };
}

/// Codes of the atoms farther than `margin` from the block's faces, with
/// neighbours sorted by (distance, index) as the stage sorts them.
std::vector<uint8_t> classify_bulk(const std::vector<Vec3>& p, double margin, bool adaptive, double cutoff = 0) {
  Vec3 lo = p[0], hi = p[0];
  for (const Vec3& x : p)
    for (int k = 0; k < 3; ++k) lo[k] = std::min(lo[k], x[k]), hi[k] = std::max(hi[k], x[k]);
  std::vector<uint8_t> out;
  for (size_t i = 0; i < p.size(); ++i) {
    bool bulk = true;
    for (int k = 0; k < 3; ++k) bulk = bulk && p[i][k] - lo[k] > margin && hi[k] - p[i][k] > margin;
    if (!bulk) continue;
    std::vector<std::tuple<double, size_t>> near;
    for (size_t j = 0; j < p.size(); ++j) {
      const Vec3 e = p[i] - p[j];
      const double d2 = dot(e, e);
      if (j != i && d2 < margin * margin) near.emplace_back(d2, j);
    }
    std::sort(near.begin(), near.end());
    std::vector<Vec3> pos;
    std::vector<double> d2;
    for (const auto& [d, j] : near) pos.push_back(p[j]), d2.push_back(d);
    const SortedNeighbours nb{p[i], pos.data(), d2.data(), pos.size()};
    if (!adaptive) {
      out.push_back(cna_atom(nb, cutoff));
      continue;
    }
    const auto a = acna_atom(nb, brute_nearest_of(p, near));
    EXPECT_TRUE(a.has_value());
    out.push_back(a.value_or(0));
  }
  return out;
}

double fraction(const std::vector<uint8_t>& c, StructureType t) {
  return double(std::count(c.begin(), c.end(), uint8_t(t))) / double(c.size());
}

struct Case {
  const char* kind;
  double a;
  StructureType type;
};
const Case kCases[] = {{"fcc", 3.615, StructureType::Fcc},
                       {"hcp", 2.95, StructureType::Hcp},
                       {"bcc", 2.8665, StructureType::Bcc},
                       {"diamond", 3.5668, StructureType::CubicDiamond},
                       {"hex-diamond", 2.52, StructureType::HexagonalDiamond}};

TEST(StructureAcna, PerfectCrystals) {
  for (const Case& c : kCases) {
    const auto codes = classify_bulk(lattice(c.kind, c.a, 8), 1.6 * c.a, true);
    ASSERT_GT(codes.size(), 100u) << c.kind;
    EXPECT_EQ(fraction(codes, c.type), 1.0) << c.kind;
  }
}

TEST(StructureAcna, StrainedFivePercent) {
  // uniaxial 5 % along x and a 5 % isotropic expansion: the cutoff adapts
  for (const Case& c : kCases)
    for (const Vec3 s : {Vec3{1.05, 1, 1}, Vec3{1.05, 1.05, 1.05}, Vec3{0.95, 1, 1}}) {
      auto p = lattice(c.kind, c.a, 8);
      for (Vec3& x : p) x = {x[0] * s[0], x[1] * s[1], x[2] * s[2]};
      const auto codes = classify_bulk(p, 1.6 * c.a, true);
      ASSERT_GT(codes.size(), 100u);
      EXPECT_EQ(fraction(codes, c.type), 1.0) << c.kind << " strain " << s[0] << "," << s[1] << "," << s[2];
    }
}

TEST(StructureAcna, ThermalNoise) {
  std::mt19937_64 rng(25);
  for (const Case& c : kCases)
    for (double sigma : {0.05, 0.1}) {
      auto p = lattice(c.kind, c.a, 8);
      // noise up to 0.1 A: each coordinate uniform in [-sigma, sigma]
      std::uniform_real_distribution<double> u(-sigma, sigma);
      for (Vec3& x : p) x = x + Vec3{u(rng), u(rng), u(rng)};
      const auto codes = classify_bulk(p, 1.6 * c.a, true);
      ASSERT_GT(codes.size(), 100u);
      EXPECT_GE(fraction(codes, c.type), 0.99) << c.kind << " sigma " << sigma;
    }
}

TEST(StructureAcna, IcosahedralCluster) {
  // a 13-atom icosahedron: its centre, at nearest-neighbour distance 2.55 A
  const double phi = (1 + std::sqrt(5.0)) / 2, r = 2.55 / std::sqrt(1 + phi * phi);
  std::vector<Vec3> p{{0, 0, 0}};
  for (double s1 : {-1.0, 1.0})
    for (double s2 : {-1.0, 1.0}) {
      p.push_back({0, s1 * r, s2 * phi * r});
      p.push_back({s1 * r, s2 * phi * r, 0});
      p.push_back({s2 * phi * r, 0, s1 * r});
    }
  std::vector<std::tuple<double, size_t>> near;
  for (size_t j = 1; j < p.size(); ++j) near.emplace_back(dot(p[j], p[j]), j);
  std::sort(near.begin(), near.end());
  std::vector<Vec3> pos;
  std::vector<double> d2;
  for (const auto& [d, j] : near) pos.push_back(p[j]), d2.push_back(d);
  const SortedNeighbours nb{p[0], pos.data(), d2.data(), pos.size()};
  const auto nearest_of = brute_nearest_of(p, near);
  EXPECT_EQ(acna_atom(nb, nearest_of), uint8_t(StructureType::Icosahedral));
  EXPECT_EQ(cna_atom(nb, 1.2 * 2.55 * 1.0515), uint8_t(StructureType::Icosahedral));
  // one vertex missing: other
  const SortedNeighbours eleven{p[0], pos.data(), d2.data(), 11};
  EXPECT_EQ(acna_atom(eleven, nearest_of), uint8_t(StructureType::Other));
}

TEST(StructureAcna, ConventionalCnaOnTheSameCrystals) {
  // the fixed-cutoff CNA agrees on perfect crystals (LAMMPS's cutoffs)
  const double cut[] = {0.854 * 3.615, 1.2454 * 2.95, 1.207 * 2.8665};
  for (size_t k = 0; k < 3; ++k) {
    const Case& c = kCases[k];
    EXPECT_EQ(fraction(classify_bulk(lattice(c.kind, c.a, 8), 1.6 * c.a, false, cut[k]), c.type), 1.0) << c.kind;
  }
}

TEST(StructureSpec, ParsesAndRejects) {
  const auto m = parse_structure_list("cna:3.0,acna,csp");
  EXPECT_EQ(m.cna_cutoff, 3.0);
  EXPECT_TRUE(m.acna);
  EXPECT_EQ(m.csp, 12);
  EXPECT_EQ(m.canonical(), "cna:3,acna,csp:12");
  EXPECT_EQ(parse_structure_list("csp:8").csp, 8);
  for (const char* bad : {"", "cna", "cna:0", "cna:nan", "csp:7", "csp:0", "csp:100", "acna:1", "x", "csp,csp"})
    EXPECT_THROW(parse_structure_list(bad), UsageError) << bad;
}

TEST(NeighbourGather, FourAtATimeEqualsTheScalarScanInSlotOrder) {
  // random points at several densities (runs of 0 to many slots, so every
  // tail length past a run's end), a cell grid at the radius, and every
  // point's gather against a plain scan of the same runs
  std::mt19937_64 rng(7);
  for (const double side : {6.0, 12.0, 25.0}) {
    std::uniform_real_distribution<double> u(0, side);
    std::vector<Vec3> pts(3000);
    for (auto& p : pts) p = {u(rng), u(rng), u(rng)};
    pts[5] = pts[4];  // an atom on top of another: d2 = 0, not itself
    const double r = 2.0, r2 = r * r;
    const CellGrid grid(pts, r);
    const double *gx = grid.x(), *gy = grid.y(), *gz = grid.z();
    std::vector<uint32_t> hits(grid.size() + 4), want;
    size_t total = 0;
    for (size_t c = 0; c < grid.cells(); ++c) {
      std::array<std::pair<uint32_t, uint32_t>, 9> runs;
      size_t n_runs = 0;
      grid.for_each_run_near_cell(c, [&](uint32_t a0, uint32_t a1) { runs[n_runs++] = {a0, a1}; });
      for (uint32_t k0 = grid.cell_begin(c); k0 < grid.cell_begin(c + 1); ++k0) {
        const Vec3 x = grid.position(k0);
        want.clear();
        for (size_t q = 0; q < n_runs; ++q)
          for (uint32_t t = runs[q].first; t < runs[q].second; ++t) {
            const double dx = x[0] - gx[t], dy = x[1] - gy[t], dz = x[2] - gz[t];
            if (t != k0 && (dx * dx + dy * dy) + dz * dz <= r2) want.push_back(t);
          }
        const size_t n = gather_within(runs.data(), n_runs, gx, gy, gz, x, r2, k0, hits.data());
        ASSERT_EQ(std::vector<uint32_t>(hits.begin(), hits.begin() + static_cast<std::ptrdiff_t>(n)), want)
            << "side " << side << " slot " << k0;
        total += n;
      }
    }
    EXPECT_GT(total, pts.size());  // the points do have neighbours
  }
}

}  // namespace
}  // namespace mvis
