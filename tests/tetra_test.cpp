// mvis prep: the stitched mesh against one global CGAL Delaunay
// triangulation, mesh validity on lattices with vacancies and a cavity,
// independence of brick size and threads, resume after kill -9, and
// degenerate input.
#include <gtest/gtest.h>
#include <signal.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <functional>
#include <map>
#include <random>
#include <set>
#include <sstream>
#include <thread>

#include "io/error.h"
#include "io/h5.h"
#include "io/lattice.h"
#include "io/png.h"
#include "io/mesh.h"
#include "io/store.h"
#include "prep/delaunay.h"
#include "tests/test_util.h"

namespace mvis {
namespace {

using test::run_mvis;
using test::TempDir;

struct Loaded {
  std::vector<int64_t> id;  ///< per row
  std::vector<Vec3> pos;    ///< per row
  Mesh mesh;
};

Loaded load(const std::string& store) {
  Loaded l;
  auto st = Store::open(store);
  AtomBatch b;
  st->read_atoms(0, st->meta().atoms, b, false);
  l.id = b.id;
  for (size_t i = 0; i < b.size(); ++i) l.pos.push_back(b.pos(i));
  l.mesh = read_mesh(store);
  return l;
}

/// Tets as sorted atom-id quadruples (rows depend on the brick layout).
std::set<std::array<int64_t, 4>> tets_by_id(const Loaded& l) {
  std::set<std::array<int64_t, 4>> s;
  for (const auto& t : l.mesh.tets) {
    std::array<int64_t, 4> q{l.id[static_cast<size_t>(t[0])], l.id[static_cast<size_t>(t[1])],
                             l.id[static_cast<size_t>(t[2])], l.id[static_cast<size_t>(t[3])]};
    std::sort(q.begin(), q.end());
    s.insert(q);
  }
  return s;
}

/// Surface vertex normals by atom id.
std::map<int64_t, std::array<float, 3>> normals_by_id(const Loaded& l) {
  std::map<int64_t, std::array<float, 3>> m;
  for (size_t r = 0; r < l.id.size(); ++r) m[l.id[r]] = l.mesh.vertex_normals[r];
  return m;
}

/// Oriented triangles by id, rotated to start at the smallest id.
std::set<std::array<int64_t, 3>> tris_by_id(const Loaded& l) {
  std::set<std::array<int64_t, 3>> s;
  for (const auto& t : l.mesh.triangles) {
    std::array<int64_t, 3> q{l.id[static_cast<size_t>(t[0])], l.id[static_cast<size_t>(t[1])],
                             l.id[static_cast<size_t>(t[2])]};
    std::rotate(q.begin(), std::min_element(q.begin(), q.end()), q.end());
    s.insert(q);
  }
  return s;
}

/// The oracle: one CGAL triangulation of every atom, as sorted id quadruples.
std::set<std::array<int64_t, 4>> global_by_id(const Loaded& l) {
  std::set<std::array<int64_t, 4>> s;
  for (const auto& t : global_delaunay(l.pos)) {
    std::array<int64_t, 4> q;
    for (int i = 0; i < 4; ++i) q[static_cast<size_t>(i)] = l.id[static_cast<size_t>(t[static_cast<size_t>(i)])];
    std::sort(q.begin(), q.end());
    s.insert(q);
  }
  return s;
}

void make_store(const TempDir& d, const std::string& gen_args, const std::string& name, int brick_atoms) {
  const std::string dump = d.file(name + ".dump");
  if (!std::filesystem::exists(dump)) {
    ASSERT_EQ(run_mvis(fmt::format("gen {} -o {} --force", gen_args, dump)).code, 0);
  }
  auto r = run_mvis(fmt::format("import {} -o {} --brick-atoms {} --force", dump, d.file(name + ".h5"), brick_atoms));
  ASSERT_EQ(r.code, 0) << r.err;
}

std::string prep(const TempDir& d, const std::string& name, const std::string& args, const std::string& pre = "") {
  auto r = run_mvis(fmt::format("{} prep {} {}", pre, d.file(name + ".h5"), args));
  EXPECT_EQ(r.code, 0) << r.err;
  return r.err;
}

/// Every face of a tet is shared by exactly two tets or is a surface
/// triangle (exactly one tet, listed once with the tet on its inner side);
/// no tet is flat; the surface is closed and consistently oriented (each
/// directed edge once, its reverse once).
void check_mesh(const Loaded& l) {
  std::map<std::array<int64_t, 3>, int> faces;
  for (const auto& t : l.mesh.tets) {
    const Vec3 a = l.pos[static_cast<size_t>(t[0])];
    const double v = dot(l.pos[static_cast<size_t>(t[1])] - a,
                         cross(l.pos[static_cast<size_t>(t[2])] - a, l.pos[static_cast<size_t>(t[3])] - a));
    ASSERT_GT(std::abs(v), 1e-9) << "flat tet";
    for (int i = 0; i < 4; ++i) {
      std::array<int64_t, 3> f;
      for (int j = 0, m = 0; j < 4; ++j)
        if (j != i) f[static_cast<size_t>(m++)] = t[static_cast<size_t>(j)];
      ++faces[f];
    }
  }
  std::set<std::array<int64_t, 3>> boundary;
  for (const auto& [f, n] : faces) {
    ASSERT_LE(n, 2) << "a face shared by " << n << " tets";
    if (n == 1) boundary.insert(f);
  }
  std::set<std::array<int64_t, 3>> surf;
  std::map<std::pair<int64_t, int64_t>, int> edges;
  for (const auto& t : l.mesh.triangles) {
    std::array<int64_t, 3> s = t;
    std::sort(s.begin(), s.end());
    ASSERT_TRUE(surf.insert(s).second) << "surface triangle listed twice";
    for (int e = 0; e < 3; ++e) ++edges[{t[static_cast<size_t>(e)], t[static_cast<size_t>((e + 1) % 3)]}];
  }
  ASSERT_EQ(surf, boundary) << "surface != faces with one tet";
  // closed: every edge shared by an even number of triangles, as many
  // running one way as the other (an alpha surface may pinch at an edge)
  for (const auto& [e, n] : edges) {
    auto back = edges.find({e.second, e.first});
    ASSERT_TRUE(back != edges.end() && back->second == n) << "open or inconsistently oriented surface";
  }
}

TEST(Tetra, RandomPointsEqualOneGlobalDelaunay) {
  TempDir d;
  make_store(d, "random --atoms 6000 --seed 5", "r", 6000);
  prep(d, "r", "--alpha none");
  const Loaded one = load(d.file("r.h5"));
  const auto oracle = global_by_id(one);  // CGAL on every point at once
  EXPECT_EQ(tets_by_id(one), oracle);
  check_mesh(one);
  for (int bricks : {600, 1500}) {
    for (const char* threads : {"--threads 1", "--threads 2"}) {
      make_store(d, "", "r", bricks);
      prep(d, "r", "--alpha none", threads);
      const Loaded l = load(d.file("r.h5"));
      EXPECT_GT(l.mesh.tet_brick_count.size(), 2u);
      EXPECT_EQ(tets_by_id(l), oracle) << bricks << " atoms per brick, " << threads;
      EXPECT_EQ(tris_by_id(l), tris_by_id(one)) << bricks;
    }
  }
}

/// The generator's dump `name`.dump with its periodic flags turned free.
void make_free(const TempDir& d, const std::string& name) {
  std::string dump = test::read_file(d.file(name + ".dump"));
  const size_t at = dump.find("ITEM: BOX BOUNDS");
  ASSERT_NE(at, std::string::npos);
  const size_t eol = dump.find('\n', at);
  std::string line = dump.substr(at, eol - at);
  for (size_t p = line.find("pp"); p != std::string::npos; p = line.find("pp")) line.replace(p, 2, "ff");
  dump.replace(at, eol - at, line);
  test::write_file(d.file(name + ".dump"), dump);
}

TEST(Tetra, LatticeConvexHullEqualsOneGlobalDelaunay) {
  // Cospherical and (up to rounding) coplanar atoms everywhere; the faces of
  // the crystal (free: the generator's cell is periodic) make slivers whose
  // spheres reach across the whole sample.
  TempDir d;
  ASSERT_EQ(run_mvis(fmt::format("gen fcc --atoms 4000 -o {}", d.file("f.dump"))).code, 0);
  make_free(d, "f");
  make_store(d, "", "f", 4000);
  prep(d, "f", "--alpha none");
  const Loaded one = load(d.file("f.h5"));
  const auto oracle = global_by_id(one);
  EXPECT_EQ(tets_by_id(one), oracle);
  for (int bricks : {500, 1400}) {
    make_store(d, "", "f", bricks);
    prep(d, "f", "--alpha none");
    const Loaded l = load(d.file("f.h5"));
    EXPECT_GT(l.mesh.tet_brick_count.size(), 2u);
    EXPECT_EQ(tets_by_id(l), oracle) << bricks << " atoms per brick";
  }
}

/// A periodic store's tets as (atom id, image shift) classes: vertices
/// sorted by (id, shift), shifts relative to the first.
std::vector<std::pair<Tet, std::array<ImageShift, 4>>> periodic_tets_by_id(const Loaded& l) {
  std::vector<std::pair<Tet, std::array<ImageShift, 4>>> out;
  EXPECT_EQ(l.mesh.tet_images.size(), l.mesh.tets.size());
  for (size_t t = 0; t < l.mesh.tets.size() && t < l.mesh.tet_images.size(); ++t) {
    std::array<std::pair<int64_t, ImageShift>, 4> v;
    for (size_t k = 0; k < 4; ++k)
      v[k] = {l.id[static_cast<size_t>(l.mesh.tets[t][k])], image_of(l.mesh.tet_images[t], k)};
    std::sort(v.begin(), v.end());
    std::pair<Tet, std::array<ImageShift, 4>> c;
    for (size_t k = 0; k < 4; ++k) {
      c.first[k] = v[k].first;
      for (size_t a = 0; a < 3; ++a) c.second[k][a] = v[k].second[a] - v[0].second[a];
    }
    out.push_back(c);
  }
  std::sort(out.begin(), out.end());
  return out;
}

TEST(Tetra, PeriodicCubeEqualsCgalPeriodicDelaunay) {
  // Random points in a periodic cube: the stitched mesh is CGAL's
  // Periodic_3_Delaunay_triangulation_3, tet for tet as (id, image)
  // classes, for 1 and 8 bricks and 1 and 2 threads; it fills the cell.
  TempDir d;
  std::mt19937_64 rng(12);
  std::uniform_real_distribution<double> u(0, 1);
  const int n = 2000;
  const double L = 25;
  std::vector<Vec3> pts(n);
  std::string s = fmt::format("ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n{}\nITEM: BOX BOUNDS pp pp pp\n0 {}\n0 {}\n0 {}\n"
                              "ITEM: ATOMS id type x y z\n", n, L, L, L);
  for (int i = 0; i < n; ++i) {
    for (size_t a = 0; a < 3; ++a) pts[i][a] = std::stod(fmt::format("{:.6f}", L * u(rng)));
    s += fmt::format("{} 1 {:.6f} {:.6f} {:.6f}\n", i + 1, pts[i][0], pts[i][1], pts[i][2]);
  }
  test::write_file(d.file("p.dump"), s);
  const auto cgal = periodic_global_delaunay(pts, L);
  ASSERT_GT(cgal.size(), 5u * n);
  std::vector<std::pair<Tet, std::array<ImageShift, 4>>> oracle;  // by id = index + 1
  for (const auto& [v, im] : cgal) {
    Tet t;
    for (size_t k = 0; k < 4; ++k) t[k] = v[k] + 1;
    oracle.push_back({t, im});
  }
  size_t crossing = 0;
  for (const auto& [v, im] : oracle)
    for (const auto& x : im) crossing += x != ImageShift{0, 0, 0};
  ASSERT_GT(crossing, 100u);
  for (const auto& [bricks, threads] : std::vector<std::pair<int, int>>{{2000, 1}, {250, 2}, {250, 1}}) {
    SCOPED_TRACE(bricks);
    make_store(d, "", "p", bricks);
    prep(d, "p", "--alpha none", fmt::format("--threads {}", threads));
    const Loaded l = load(d.file("p.h5"));
    if (bricks == 250) {
      EXPECT_GE(l.mesh.tet_brick_count.size(), 8u);
    }
    EXPECT_EQ(l.mesh.tets.size(), oracle.size());
    EXPECT_EQ(periodic_tets_by_id(l), oracle);
    EXPECT_NEAR(l.mesh.info.volume, L * L * L, 1e-9 * L * L * L);
    EXPECT_EQ(l.mesh.triangles.size(), 0u);
  }
}

TEST(Tetra, TriclinicPeriodicCellEqualsTheCentralCopyOfAReplicatedDelaunay) {
  // Random points in a tilted periodic cell, and a perfect primitive fcc
  // cell (60 degree angles, cospherical atoms everywhere): the stitched mesh
  // is the central copy of the Delaunay triangulation of 3 x 3 x 3 copies,
  // for 1 and several bricks; it fills the cell (volume = cell volume) and
  // has no surface.
  TempDir d;
  const int n = 900;
  const double lx = 14, ly = 12, lz = 11, xy = 4, xz = -3, yz = 2.5;
  test::write_file(d.file("t.dump"), test::random_triclinic_dump(n, {lx, ly, lz, xy, xz, yz}, 3, false));
  for (int bricks : {900, 120}) {
    SCOPED_TRACE(bricks);
    make_store(d, "", "t", bricks);
    prep(d, "t", "--alpha none");
    const Loaded l = load(d.file("t.h5"));
    const Box box = Store::open(d.file("t.h5"))->meta().box;
    // the replicated oracle, on the stored (wrapped) positions
    std::vector<Vec3> rep;
    std::vector<std::pair<int64_t, ImageShift>> who;
    for (int i = -1; i <= 1; ++i)
      for (int j = -1; j <= 1; ++j)
        for (int k = -1; k <= 1; ++k)
          for (size_t r = 0; r < l.pos.size(); ++r) {
            rep.push_back(l.pos[r] + image_offset(box, {i, j, k}));
            who.push_back({l.id[r], {i, j, k}});
          }
    std::set<std::pair<Tet, std::array<ImageShift, 4>>> central;
    for (const Tet& t : global_delaunay(rep)) {
      std::array<std::pair<int64_t, ImageShift>, 4> v;
      for (size_t q = 0; q < 4; ++q) v[q] = who[static_cast<size_t>(t[q])];
      std::sort(v.begin(), v.end());
      if (v[0].second != ImageShift{0, 0, 0}) continue;  // not the central copy
      std::pair<Tet, std::array<ImageShift, 4>> c;
      for (size_t q = 0; q < 4; ++q) {
        c.first[q] = v[q].first;
        c.second[q] = v[q].second;
      }
      central.insert(c);
    }
    const auto got = periodic_tets_by_id(l);
    const std::set<std::pair<Tet, std::array<ImageShift, 4>>> got_set(got.begin(), got.end());
    EXPECT_EQ(got_set, central);
    EXPECT_EQ(got.size(), central.size());
    EXPECT_NEAR(l.mesh.info.volume, box.volume(), 1e-9 * box.volume());
    EXPECT_EQ(l.mesh.triangles.size(), 0u);
  }
}

TEST(Tetra, PerfectPeriodicPrimitiveFccFillsItsCellForAnyBrickSize) {
  TempDir d;
  const double h = 3.615 / 2;
  const int cells = 6;
  std::string body;
  for (int i = 0; i < cells; ++i)
    for (int j = 0; j < cells; ++j)
      for (int k = 0; k < cells; ++k)
        body += fmt::format("Cu {:.12f} {:.12f} {:.12f}\n", (j + k) * h, (i + k) * h, (i + j) * h);
  const double L = cells * h;
  test::write_file(d.file("p.xyz"), fmt::format("{}\nLattice=\"0 {} {} {} 0 {} {} {} 0\" Properties=species:S:1:pos:R:3 "
                                                "pbc=\"T T T\"\n{}",
                                                cells * cells * cells, L, L, L, L, L, L, body));
  std::vector<std::vector<std::pair<Tet, std::array<ImageShift, 4>>>> runs;
  for (const char* alpha : {"none", "auto"})
    for (int bricks : {216, 40}) {
      SCOPED_TRACE(bricks);
      ASSERT_EQ(run_mvis(fmt::format("import {} -o {} --brick-atoms {} --force", d.file("p.xyz"), d.file("p.h5"), bricks))
                    .code,
                0);
      std::filesystem::remove_all(d.file("p.h5.d"));
      prep(d, "p", fmt::format("--alpha {}", alpha));
      const Loaded l = load(d.file("p.h5"));
      const double v = Store::open(d.file("p.h5"))->meta().box.volume();
      EXPECT_NEAR(l.mesh.info.volume, v, 1e-9 * v);
      EXPECT_EQ(l.mesh.triangles.size(), 0u) << "a dense periodic crystal has no surface";
      runs.push_back(periodic_tets_by_id(l));
    }
  for (size_t r = 1; r < runs.size(); ++r) EXPECT_EQ(runs[r], runs[0]) << "run " << r;
}

TEST(Tetra, APeriodicSlabHasItsTwoFreeSurfacesOnlyAndAlphaNoneIsAClearError) {
  // Random points periodic in x and y, free in z: the surface lies at the
  // bottom and the top, none at the periodic faces.
  TempDir d;
  std::mt19937_64 rng(8);
  std::uniform_real_distribution<double> u(0, 1);
  const int n = 3000;
  const double L = 24, H = 12;
  std::string s = fmt::format("ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n{}\nITEM: BOX BOUNDS pp pp ff\n0 {}\n0 {}\n0 {}\n"
                              "ITEM: ATOMS id type x y z\n", n, L, L, H);
  for (int i = 0; i < n; ++i) s += fmt::format("{} 1 {:.6f} {:.6f} {:.6f}\n", i + 1, L * u(rng), L * u(rng), H * u(rng));
  test::write_file(d.file("slab.dump"), s);
  make_store(d, "", "slab", 400);
  auto none = run_mvis(fmt::format("prep {} --alpha none", d.file("slab.h5")));
  EXPECT_NE(none.code, 0);
  EXPECT_NE(none.err.find("periodic along some axes only"), std::string::npos) << none.err;
  prep(d, "slab", "--alpha 2.5");
  const Loaded l = load(d.file("slab.h5"));
  ASSERT_GT(l.mesh.triangles.size(), 100u);
  size_t bottom = 0, top = 0;
  for (size_t t = 0; t < l.mesh.triangles.size(); ++t) {
    double z = 0;
    for (size_t k = 0; k < 3; ++k) z += l.pos[static_cast<size_t>(l.mesh.triangles[t][k])][2] / 3;
    // inner pores of a random set may open too; none may touch x or y faces
    bottom += z < 3;
    top += z > H - 3;
  }
  EXPECT_GT(bottom, 50u);
  EXPECT_GT(top, 50u);
  // the surface closes across the periodic faces: each edge of the surface
  // is used by exactly two triangles once the image shifts are counted
  std::map<std::pair<std::pair<int64_t, ImageShift>, std::pair<int64_t, ImageShift>>, int> edges;
  for (size_t t = 0; t < l.mesh.triangles.size(); ++t)
    for (size_t k = 0; k < 3; ++k) {
      auto a = std::make_pair(l.mesh.triangles[t][k], image_of(l.mesh.triangle_images[t], k));
      auto b = std::make_pair(l.mesh.triangles[t][(k + 1) % 3], image_of(l.mesh.triangle_images[t], (k + 1) % 3));
      // an edge as a class: shift both ends so the first has shift 0
      if (b < a) std::swap(a, b);
      for (size_t q = 0; q < 3; ++q) b.second[q] -= a.second[q];
      a.second = {0, 0, 0};
      ++edges[{a, b}];
    }
  for (const auto& [e, c] : edges) ASSERT_EQ(c, 2) << "edge " << e.first.first << "-" << e.second.first;
  // VTU and XDMF write image copies of the vertices across the faces
  // (oracle.vtk_mesh_export checks them with VTK and h5py)
  auto vtu = run_mvis(fmt::format("export {} --to vtu -o {}", d.file("slab.h5"), d.file("slab.vtu")));
  EXPECT_EQ(vtu.code, 0) << vtu.err;
  auto xmf = run_mvis(fmt::format("export {} --to xdmf -o {}", d.file("slab.h5"), d.file("slab.xmf")));
  EXPECT_EQ(xmf.code, 0) << xmf.err;
}

TEST(Tetra, LatticesWithVacanciesAndACavity) {
  TempDir d;
  for (const char* sample : {"diamond-vacancy --atoms 12000", "cacuo2-spiral --atoms 30000"}) {
    SCOPED_TRACE(sample);
    make_store(d, sample, "s", 100000);
    prep(d, "s", "");
    const Loaded whole = load(d.file("s.h5"));
    check_mesh(whole);
    EXPECT_GT(whole.mesh.tets.size(), 4 * whole.pos.size());
    for (int bricks : {1500, 4000}) {
      make_store(d, "", "s", bricks);
      prep(d, "s", "", "--threads 2");
      const Loaded l = load(d.file("s.h5"));
      check_mesh(l);
      EXPECT_EQ(tets_by_id(l), tets_by_id(whole)) << bricks;
      EXPECT_EQ(tris_by_id(l), tris_by_id(whole)) << bricks;
      EXPECT_EQ(normals_by_id(l), normals_by_id(whole)) << bricks;
      EXPECT_NEAR(l.mesh.info.volume, whole.mesh.info.volume, 1e-9 * whole.mesh.info.volume);
      EXPECT_NEAR(l.mesh.info.area, whole.mesh.info.area, 1e-9 * whole.mesh.info.area);
    }
    std::filesystem::remove(d.file("s.dump"));
  }
}

TEST(Tetra, AutoAlphaDoesNotDependOnTheBrickLayout) {
  // A noisy crystal larger than one sample cube (40000 atoms): --alpha auto
  // samples fixed regions of space, so every layout gets the same alpha and
  // the same mesh (it once sampled the first atoms of every k-th brick).
  TempDir d;
  make_store(d, "cu-line-defect --atoms 60000", "s", 100000);
  prep(d, "s", "");
  const Loaded whole = load(d.file("s.h5"));
  make_store(d, "", "s", 3000);
  prep(d, "s", "");
  const Loaded bricked = load(d.file("s.h5"));
  EXPECT_EQ(bricked.mesh.info.alpha, whole.mesh.info.alpha);
  EXPECT_EQ(tets_by_id(bricked), tets_by_id(whole));
  EXPECT_EQ(tris_by_id(bricked), tris_by_id(whole));
}

TEST(Tetra, NarrowStartingHaloWidensToTheSameMesh) {
  // --halo 2 alpha (the least allowed) leaves surface faces near every brick
  // face undecided: those bricks are redone with the sure halo, and the mesh
  // is the one the default halo gives, bit for bit.
  TempDir d;
  make_store(d, "cacuo2-spiral --atoms 30000", "a", 3000);
  std::filesystem::copy_file(d.file("a.h5"), d.file("b.h5"));
  auto def = run_mvis(fmt::format("prep {}", d.file("a.h5")));
  ASSERT_EQ(def.code, 0) << def.err;
  auto narrow = run_mvis(fmt::format("prep {} --halo 0.001", d.file("b.h5")));
  ASSERT_EQ(narrow.code, 0) << narrow.err;
  EXPECT_NE(narrow.out.find(" widened halos"), std::string::npos) << narrow.out;
  EXPECT_EQ(narrow.out.find(" 0 widened halos"), std::string::npos) << narrow.out;
  const Loaded a = load(d.file("a.h5")), b = load(d.file("b.h5"));
  EXPECT_EQ(a.mesh.tets, b.mesh.tets);
  EXPECT_EQ(a.mesh.triangles, b.mesh.triangles);
  EXPECT_EQ(a.mesh.vertex_normals, b.mesh.vertex_normals);
  check_mesh(b);
}

TEST(Tetra, PeriodicNarrowHaloGrowsIntoTheSameMesh) {
  // --alpha none from a halo far too thin: every brick widens, several
  // times, inserting each wider halo's extra points into the triangulation
  // it has; the mesh is the one the default halo gives (and CGAL's
  // periodic one), for random points and for a perfect crystal (cospherical
  // atoms everywhere, where the insertion order must not matter).
  TempDir d;
  for (const char* gen : {"random --periodic --atoms 3000 --seed 3", "fcc --periodic --atoms 2000"}) {
    SCOPED_TRACE(gen);
    std::filesystem::remove(d.file("p.dump"));
    make_store(d, gen, "p", 400);
    std::filesystem::copy_file(d.file("p.h5"), d.file("q.h5"), std::filesystem::copy_options::overwrite_existing);
    std::filesystem::remove_all(d.file("q.h5.d"));
    prep(d, "p", "--alpha none --no-defects");
    auto narrow = run_mvis(fmt::format("--threads 2 prep {} --alpha none --no-defects --halo 0.2", d.file("q.h5")));
    ASSERT_EQ(narrow.code, 0) << narrow.err;
    EXPECT_NE(narrow.out.find(" widened halos"), std::string::npos) << narrow.out;
    EXPECT_EQ(narrow.out.find(" 0 widened halos"), std::string::npos) << narrow.out;
    const Loaded a = load(d.file("p.h5")), b = load(d.file("q.h5"));
    EXPECT_GE(a.mesh.tet_brick_count.size(), 4u);
    EXPECT_EQ(a.mesh.tets, b.mesh.tets);
    EXPECT_EQ(a.mesh.tet_images, b.mesh.tet_images);
    EXPECT_EQ(a.mesh.vertex_normals, b.mesh.vertex_normals);
    EXPECT_EQ(b.mesh.triangles.size(), 0u);
    const double v = Store::open(d.file("q.h5"))->meta().box.volume();
    EXPECT_NEAR(b.mesh.info.volume, v, 1e-9 * v);
  }
}

TEST(Tetra, AWiderHaloInsertedIntoTheTriangulationEqualsAFreshOne) {
  // LocalTriangulation::triangulate with the narrow input's points kept in
  // front inserts only the new ones; the result equals a fresh
  // triangulation of the wider input. A new point coincident with a kept
  // atom, and lower in id, replaces it: then it is built afresh, and still
  // equals the fresh one.
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> u(-8, 18);
  std::vector<Vec3> pts(21000);
  for (Vec3& p : pts) p = {u(rng), u(rng), u(rng)};
  LocalInput in;
  in.region = Bounds3({0, 0, 0}, {10, 10, 10});
  in.all = Bounds3({-8, -8, -8}, {18, 18, 18});
  in.alpha = 1.0;  // a quarter of the cells: a surface inside too
  in.merge_duplicates = true;
  in.duplicate_tolerance = 1e-9;
  auto add = [&](const Vec3& p, int64_t row) {
    in.pos.push_back(p);
    in.row.push_back(row);
    in.id.push_back(row + 1);
  };
  for (size_t i = 0; i < pts.size(); ++i)
    if (in.region.contains(pts[i])) add(pts[i], int64_t(i));
  in.owned = in.pos.size();
  // the points of the region grown by hi (a box halo) outside the one grown by lo
  auto halo = [&](double lo, double hi) {
    for (size_t i = 0; i < pts.size(); ++i)
      if (in.region.grown(hi).contains(pts[i]) && !in.region.grown(lo).contains(pts[i])) add(pts[i], int64_t(i));
  };
  auto same = [](const LocalResult& x, const LocalResult& y) {
    EXPECT_EQ(x.uncertified > 0, y.uncertified > 0);
    EXPECT_EQ(x.mesh.tets, y.mesh.tets);
    EXPECT_EQ(x.mesh.faces, y.mesh.faces);
    EXPECT_EQ(x.mesh.face_normals, y.mesh.face_normals);
    EXPECT_EQ(x.mesh.vertex_normals, y.mesh.vertex_normals);
    EXPECT_EQ(x.mesh.volume, y.mesh.volume);
    EXPECT_EQ(x.mesh.area, y.mesh.area);
    EXPECT_EQ(x.duplicates, y.duplicates);
  };
  halo(0, 0.5);
  in.halo = 0.5;
  LocalTriangulation tri;
  const LocalResult thin = tri.triangulate(in);
  EXPECT_GT(thin.uncertified, 0u);
  same(thin, triangulate_local(in));
  size_t before = in.pos.size();
  halo(0.5, 4.6);
  in.halo = 4.6;  // >= 4.5 alpha: certifies everything (and sees not all)
  const LocalResult wide = tri.triangulate(in, before);
  EXPECT_EQ(wide.uncertified, 0u);
  EXPECT_GT(wide.mesh.tets.size(), 4 * in.owned);
  EXPECT_GT(wide.mesh.faces.size(), 100u);
  same(wide, triangulate_local(in));
  // an atom near the middle gets a coincident twin with a lower id
  before = in.pos.size();
  size_t mid = 0;
  for (size_t i = 0; i < in.owned; ++i)
    if (norm(in.pos[i] - Vec3{5, 5, 5}) < norm(in.pos[mid] - Vec3{5, 5, 5})) mid = i;
  in.pos.push_back(in.pos[mid]);
  in.row.push_back(100000);
  in.id.push_back(0);
  const LocalResult twin = tri.triangulate(in, before);
  ASSERT_EQ(twin.duplicates.size(), 1u);
  EXPECT_EQ(twin.duplicates[0], std::make_pair(int64_t(0), in.id[mid]));
  size_t with_twin = 0;
  for (const Tet& t : twin.mesh.tets) with_twin += std::count(t.begin(), t.end(), 100000);
  EXPECT_GT(with_twin, 0u) << "the twin replaces the atom in its tets";
  same(twin, triangulate_local(in));
}

TEST(Tetra, CavityHasItsOwnClosedSurface) {
  // The spiral's surface has two components: the outside and the cavity.
  TempDir d;
  make_store(d, "cacuo2-spiral --atoms 30000", "s", 5000);
  prep(d, "s", "");
  const Loaded l = load(d.file("s.h5"));
  std::map<int64_t, int64_t> parent;
  std::function<int64_t(int64_t)> find = [&](int64_t x) {
    auto it = parent.find(x);
    if (it == parent.end() || it->second == x) return parent[x] = x;
    return parent[x] = find(it->second);
  };
  for (const auto& t : l.mesh.triangles)
    for (int e = 1; e < 3; ++e) parent[find(t[static_cast<size_t>(e)])] = find(t[0]);
  std::set<int64_t> roots;
  for (const auto& t : l.mesh.triangles) roots.insert(find(t[0]));
  EXPECT_EQ(roots.size(), 2u);
  // a solid of revolution minus a tube: less than the cylinder
  auto st = Store::open(d.file("s.h5"));
  const Box& b = st->meta().box;
  const double R = 0.48 * b.edges[0][0];
  EXPECT_LT(l.mesh.info.volume, 3.1416 * R * R * b.edges[2][2]);
  EXPECT_GT(l.mesh.info.volume, 0.7 * 3.1416 * R * R * b.edges[2][2]);
}

TEST(Tetra, SameBytesForOneAndTwoThreads) {
  TempDir d;
  make_store(d, "nacl-cracked --atoms 8000", "a", 1000);
  std::filesystem::copy_file(d.file("a.h5"), d.file("b.h5"));
  prep(d, "a", "", "--threads 1");
  prep(d, "b", "", "--threads 2");
  EXPECT_EQ(test::read_file(d.file("a.h5")), test::read_file(d.file("b.h5")));
  // the mesh is in the stage file
  EXPECT_EQ(test::read_file(d.file("a.h5.d/mesh.h5")), test::read_file(d.file("b.h5.d/mesh.h5")));
  EXPECT_GT(test::read_file(d.file("a.h5.d/mesh.h5")).size(), 20000u);
  // a rerun is a no-op
  EXPECT_NE(run_mvis(fmt::format("prep {}", d.file("a.h5"))).out.find("already done"), std::string::npos);
}

/// The number after "key": in a JSON text, after position `from`.
double json_number(const std::string& j, const std::string& key, size_t from = 0) {
  const size_t k = j.find("\"" + key + "\": ", from);
  if (k == std::string::npos) {
    ADD_FAILURE() << "no " << key << " in " << j;
    return -1;
  }
  return std::stod(j.substr(k + key.size() + 4));
}

TEST(Tetra, JsonReportGivesTheMeshAndThePhaseTimes) {
  TempDir d;
  make_store(d, "nacl-cracked --atoms 8000", "a", 1000);
  auto r = run_mvis(fmt::format("prep {} --json --crystal {}", d.file("a.h5"), d.file("a.dump.crystal.toml")));
  ASSERT_EQ(r.code, 0) << r.err;
  const std::string& j = r.out;
  ASSERT_EQ(j.front(), '{') << j;  // JSON only, no text lines
  const Mesh m = read_mesh(d.file("a.h5"));
  EXPECT_EQ(json_number(j, "tets"), static_cast<double>(m.info.tets));
  EXPECT_EQ(json_number(j, "surface_triangles"), static_cast<double>(m.info.triangles));
  const size_t t = j.find("\"tetra_surface\"");
  const double total = json_number(j, "total", t), sample = json_number(j, "sample", t),
               bricks = json_number(j, "bricks", j.find("\"seconds\"", t)), merge = json_number(j, "merge", t);
  EXPECT_GT(sample, 0);
  EXPECT_GT(bricks, 0);
  EXPECT_GT(merge, 0);
  EXPECT_LE(sample + bricks + merge, total);
  EXPECT_GT(json_number(j, "delaunay", t), 0);
  EXPECT_GT(json_number(j, "cells_surface", t), 0);
  const size_t dpos = j.find("\"defects\"");
  ASSERT_NE(dpos, std::string::npos) << j;
  EXPECT_GT(json_number(j, "flagged", dpos), 0);
  const double dtotal = json_number(j, "total", dpos), dbricks = json_number(j, "bricks", dpos);
  EXPECT_GT(dbricks, 0);
  EXPECT_LE(dbricks + json_number(j, "merge", dpos) + json_number(j, "setup", dpos), dtotal * 1.000001);
  // a rerun does nothing and says so
  r = run_mvis(fmt::format("prep {} --json", d.file("a.h5")));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("\"already_done\": true"), std::string::npos) << r.out;
  EXPECT_EQ(r.out.find("\"already_done\": false"), std::string::npos) << r.out;
}

TEST(Tetra, ResumesAfterKill9) {
  TempDir d;
  make_store(d, "random --atoms 150000 --seed 2", "r", 5000);
  std::filesystem::copy_file(d.file("r.h5"), d.file("ref.h5"));
  prep(d, "ref", "--alpha 3", "--threads 2");
  const std::string work = d.file("r.h5") + ".prep";
  const std::string cmd = fmt::format("exec {} --threads 1 -q prep {} --alpha 3", MVIS_BIN, d.file("r.h5"));
  const pid_t pid = fork();
  if (pid == 0) {
    execl("/bin/sh", "sh", "-c", cmd.c_str(), static_cast<char*>(nullptr));
    _exit(127);
  }
  // kill once a few bricks are on disk
  for (int i = 0; i < 600; ++i) {
    size_t n = 0;
    if (std::filesystem::exists(work))
      for (const auto& e : std::filesystem::directory_iterator(work)) n += e.path().extension() == ".bin";
    if (n >= 3) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  kill(pid, SIGKILL);
  int status = 0;
  waitpid(pid, &status, 0);
  ASSERT_TRUE(WIFSIGNALED(status)) << "prep finished before it could be killed";
  auto r = run_mvis(fmt::format("prep {} --alpha 3", d.file("r.h5")));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(r.out.find(" 0 reused"), std::string::npos) << r.out;
  const Loaded a = load(d.file("r.h5")), b = load(d.file("ref.h5"));
  EXPECT_EQ(tets_by_id(a), tets_by_id(b));
  EXPECT_EQ(tris_by_id(a), tris_by_id(b));
  EXPECT_FALSE(std::filesystem::exists(work));
}

TEST(Tetra, TwoBadBricksGiveTheSameErrorEveryRun) {
  // coincident atoms planted at two far corners of a jittered lattice: two
  // bricks fail; the error is the lower brick's, whatever the threads
  TempDir d;
  int n = 0;
  std::string rows;
  for (int x = 0; x < 16; ++x)
    for (int y = 0; y < 16; ++y)
      for (int z = 0; z < 16; ++z) {
        const double j = 0.05 * std::sin(1.3 * x + 2.1 * y + 0.7 * z);
        rows += fmt::format("Cu {} {} {}\n", 2.0 * x + j, 2.0 * y - j, 2.0 * z + 0.5 * j);
        ++n;
      }
  for (int c : {0, 15}) {  // the atoms at lattice corners (c, c, c) again
    const double j = 0.05 * std::sin(1.3 * c + 2.1 * c + 0.7 * c);
    rows += fmt::format("Cu {} {} {}\n", 2.0 * c + j, 2.0 * c - j, 2.0 * c + 0.5 * j);
  }
  n += 2;
  test::write_file(d.file("dup.xyz"), fmt::format("{}\nProperties=species:S:1:pos:R:3\n{}", n, rows));
  auto r = run_mvis(fmt::format("import {} -o {} --brick-atoms 300", d.file("dup.xyz"), d.file("dup.h5")));
  ASSERT_EQ(r.code, 0) << r.err;
  ASSERT_GT(Store::open(d.file("dup.h5"))->bricks().size(), 8u);
  std::set<std::string> errors;
  for (const char* threads : {"1", "2", "2", "2"}) {
    r = run_mvis(fmt::format("--threads {} prep {} --alpha 3", threads, d.file("dup.h5")));
    EXPECT_EQ(r.code, 2) << r.err;
    errors.insert(r.err);
  }
  ASSERT_EQ(errors.size(), 1u) << *errors.begin() << " / " << *errors.rbegin();
  EXPECT_NE(errors.begin()->find("coincident atoms (ids"), std::string::npos) << *errors.begin();
}

TEST(Tetra, NearlyCoincidentAtomsMergeWithinTheToleranceAndTheSurfaceStaysManifold) {
  // A symmetry-expanded partial-occupancy CIF repeats atoms 1e-14 A apart:
  // 25 copies of lattice atoms, 1e-14 to 1e-7 A off, in a jittered block.
  TempDir d;
  int n = 0;
  std::string rows;
  std::vector<Vec3> site;
  for (int x = 0; x < 12; ++x)
    for (int y = 0; y < 12; ++y)
      for (int z = 0; z < 12; ++z) {
        const double j = 0.05 * std::sin(1.3 * x + 2.1 * y + 0.7 * z);
        site.push_back({2.0 * x + j, 2.0 * y - j, 2.0 * z + 0.5 * j});
        rows += fmt::format("Cu {:.17g} {:.17g} {:.17g}\n", site.back()[0], site.back()[1], site.back()[2]);
        ++n;
      }
  for (int k = 0; k < 25; ++k) {
    const Vec3& p = site[static_cast<size_t>(k * 67 % 1728)];
    const double off = std::pow(10.0, -14 + 7.0 * k / 24);
    rows += fmt::format("Cu {:.17g} {:.17g} {:.17g}\n", p[0] + off, p[1], p[2] - off);
    ++n;
  }
  test::write_file(d.file("near.xyz"), fmt::format("{}\nProperties=species:S:1:pos:R:3\n{}", n, rows));
  ASSERT_EQ(run_mvis(fmt::format("import {} -o {} --brick-atoms 300", d.file("near.xyz"), d.file("near.h5"))).code, 0);
  auto r = run_mvis(fmt::format("prep {} --alpha 3", d.file("near.h5")));
  EXPECT_EQ(r.code, 2) << r.err;
  // the lowest failing brick's, which holds the copy of atom 1 (1e-14 A off)
  EXPECT_NE(r.err.find("coincident atoms (ids 1 = 1729"), std::string::npos) << r.err;
  r = run_mvis(fmt::format("prep {} --alpha 3 --merge-duplicates", d.file("near.h5")));
  ASSERT_EQ(r.code, 0) << r.err;
  const Loaded l = load(d.file("near.h5"));
  EXPECT_EQ(l.mesh.info.dropped, 25u);
  check_mesh(l);  // every face shared by two tets or on the surface, the surface closed and oriented
  // tolerance 0: only equal coordinates are coincident, and none are
  r = run_mvis(fmt::format("prep {} --alpha 3 --merge-duplicates --duplicate-tolerance 0", d.file("near.h5")));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(load(d.file("near.h5")).mesh.info.dropped, 0u);
}

TEST(Tetra, APeriodicSheetOfCoplanarAtomsIsAClearErrorNotAnEndlessWidening) {
  // graphene-like: every atom at z = 5 in a cell periodic along x and y
  TempDir d;
  std::string s = "ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n400\nITEM: BOX BOUNDS pp pp ff\n0 20\n0 20\n0 10\n"
                  "ITEM: ATOMS id type x y z\n";
  for (int i = 0; i < 400; ++i) s += fmt::format("{} 1 {} {} 5\n", i + 1, (i % 20) + 0.3 * ((i / 20) % 2), i / 20);
  test::write_file(d.file("sheet.dump"), s);
  make_store(d, "", "sheet", 100);
  for (const char* alpha : {"auto", "3"}) {
    auto r = run_mvis(fmt::format("prep {} --alpha {}", d.file("sheet.h5"), alpha));
    EXPECT_EQ(r.code, 2) << r.err;
    EXPECT_NE(r.err.find("coplanar"), std::string::npos) << r.err;
  }
}

TEST(Tetra, DegenerateInputIsAClearError) {
  TempDir d;
  // coincident atoms
  test::write_file(d.file("dup.xyz"),
                   "6\nProperties=species:S:1:pos:R:3\nCu 0 0 0\nCu 1 0 0\nCu 0 1 0\nCu 0 0 1\nCu 1 1 1\nCu 1 0 0\n");
  ASSERT_EQ(run_mvis(fmt::format("import {} -o {}", d.file("dup.xyz"), d.file("dup.h5"))).code, 0);
  auto r = run_mvis(fmt::format("prep {} --alpha none", d.file("dup.h5")));
  EXPECT_EQ(r.code, 2) << r.err;
  EXPECT_NE(r.err.find("coincident atoms (ids 2 = 6)"), std::string::npos) << r.err;
  r = run_mvis(fmt::format("prep {} --alpha none --merge-duplicates", d.file("dup.h5")));
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("dropped 1 coincident atoms"), std::string::npos) << r.out;
  // too few, coplanar
  test::write_file(d.file("few.xyz"), "3\nProperties=species:S:1:pos:R:3\nCu 0 0 0\nCu 1 0 0\nCu 0 1 0\n");
  ASSERT_EQ(run_mvis(fmt::format("import {} -o {}", d.file("few.xyz"), d.file("few.h5"))).code, 0);
  r = run_mvis(fmt::format("prep {}", d.file("few.h5")));
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.err.find("at least 4"), std::string::npos) << r.err;
  test::write_file(d.file("flat.xyz"),
                   "5\nProperties=species:S:1:pos:R:3\nCu 0 0 0\nCu 1 0 0\nCu 0 1 0\nCu 1 1 0\nCu 2 3 0\n");
  ASSERT_EQ(run_mvis(fmt::format("import {} -o {}", d.file("flat.xyz"), d.file("flat.h5"))).code, 0);
  r = run_mvis(fmt::format("prep {} --alpha none", d.file("flat.h5")));
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.err.find("coplanar"), std::string::npos) << r.err;
  r = run_mvis(fmt::format("prep {} --alpha -1", d.file("flat.h5")));
  EXPECT_EQ(r.code, 1);
  // a missing mesh is named with the command to run
  EXPECT_THROW(read_mesh(d.file("few.h5")), InputError);
}


// ---- prep --tetra pattern (issue 19) ----

/// Every interior face's two tets lie on opposite sides of it at the atoms'
/// positions (no overlap, no fold), and the tets' volumes add up to the
/// reported volume.
void check_conforming(const Loaded& l) {
  std::map<std::array<int64_t, 3>, std::vector<int64_t>> opposite;  // face -> the tets' fourth vertices
  double volume = 0;
  for (const auto& t : l.mesh.tets) {
    const Vec3 a = l.pos[static_cast<size_t>(t[0])];
    volume += std::abs(dot(l.pos[static_cast<size_t>(t[1])] - a,
                           cross(l.pos[static_cast<size_t>(t[2])] - a, l.pos[static_cast<size_t>(t[3])] - a))) / 6;
    for (size_t i = 0; i < 4; ++i) {
      std::array<int64_t, 3> f;
      for (size_t j = 0, m = 0; j < 4; ++j)
        if (j != i) f[m++] = t[j];
      opposite[f].push_back(t[i]);
    }
  }
  size_t folded = 0;
  for (const auto& [f, o] : opposite) {
    if (o.size() != 2) continue;
    const Vec3 a = l.pos[static_cast<size_t>(f[0])];
    const Vec3 n = cross(l.pos[static_cast<size_t>(f[1])] - a, l.pos[static_cast<size_t>(f[2])] - a);
    const double s0 = dot(n, l.pos[static_cast<size_t>(o[0])] - a), s1 = dot(n, l.pos[static_cast<size_t>(o[1])] - a);
    folded += !(s0 * s1 < 0);
  }
  EXPECT_EQ(folded, 0u) << "interior faces with both tets on one side";
  EXPECT_NEAR(volume, l.mesh.info.volume, 1e-9 * volume);
}

/// The tets stored explicitly in a store's mesh (the rest are pattern tets).
std::vector<std::array<int64_t, 4>> explicit_tets(const std::string& store) {
  auto st = Store::open(store);
  h5::Lock lock;
  auto flat = h5::read_all<int64_t>(st->stage_file("mesh"), "/tetra/cells", H5T_NATIVE_INT64);
  std::vector<std::array<int64_t, 4>> out(flat.size() / 4);
  for (size_t i = 0; i < out.size(); ++i)
    for (size_t k = 0; k < 4; ++k) out[i][k] = flat[4 * i + k];
  return out;
}

/// A free lattice store with its crystal spec.
void make_crystal_store(const TempDir& d, const std::string& gen_args, const std::string& name, int brick_atoms) {
  if (!std::filesystem::exists(d.file(name + ".dump"))) {
    ASSERT_EQ(run_mvis(fmt::format("gen {} -o {} --force", gen_args, d.file(name + ".dump"))).code, 0);
    make_free(d, name);
  }
  std::filesystem::remove_all(d.file(name + ".h5.d"));
  auto r = run_mvis(fmt::format("import {} -o {} --crystal {} --brick-atoms {} --force", d.file(name + ".dump"),
                                d.file(name + ".h5"), d.file(name + ".dump.crystal.toml"), brick_atoms));
  ASSERT_EQ(r.code, 0) << r.err;
}

/// The dump NAME.dump (its crystal spec beside it) as one brick, prepared
/// by the pattern and, in a copy, by Delaunay: the pattern mesh is valid
/// and conforming, takes over a tenth of its tets from the pattern, its
/// volume within 1 % of the Delaunay mesh's. Returns the pattern mesh.
Loaded check_pattern_against_delaunay(const TempDir& d, const std::string& name) {
  make_crystal_store(d, "", name, 100000);
  std::filesystem::copy_file(d.file(name + ".h5"), d.file(name + "-del.h5"));
  prep(d, name, "--tetra pattern --no-defects");
  prep(d, name + "-del", "--tetra delaunay --no-defects");
  const Loaded p = load(d.file(name + ".h5")), q = load(d.file(name + "-del.h5"));
  EXPECT_EQ(p.mesh.info.method, "pattern");
  EXPECT_GT(p.mesh.info.pattern_tets, p.mesh.info.tets / 10);
  check_mesh(p);
  check_conforming(p);
  EXPECT_NEAR(p.mesh.info.volume, q.mesh.info.volume, 0.01 * q.mesh.info.volume);
  return p;
}

/// NAME.dump again in bricks of `brick_atoms`, prepared by the pattern at
/// 2 threads: the same tets and surface as `one`, the one-brick mesh.
void check_bricked_pattern_equals(const TempDir& d, const std::string& name, int brick_atoms, const Loaded& one) {
  make_crystal_store(d, "", name, brick_atoms);
  prep(d, name, "--tetra pattern --no-defects", "--threads 2");
  const Loaded b = load(d.file(name + ".h5"));
  EXPECT_GT(b.mesh.tet_brick_count.size(), 2u);
  EXPECT_EQ(tets_by_id(b), tets_by_id(one));
  EXPECT_EQ(tris_by_id(b), tris_by_id(one));
}

TEST(Tetra, PatternPerfectLatticesAreValidWithAnImplicitInterior) {
  TempDir d;
  for (const char* lattice : {"fcc", "bcc", "diamond", "rocksalt"}) {
    SCOPED_TRACE(lattice);
    make_crystal_store(d, fmt::format("{} --atoms 4000", lattice), lattice, 1500);
    std::filesystem::copy_file(d.file(std::string(lattice) + ".h5"), d.file("del.h5"),
                               std::filesystem::copy_options::overwrite_existing);
    std::filesystem::remove_all(d.file("del.h5.d"));
    prep(d, lattice, "--tetra pattern --no-defects");
    prep(d, "del", "--tetra delaunay --no-defects");
    const Loaded p = load(d.file(std::string(lattice) + ".h5")), q = load(d.file("del.h5"));
    EXPECT_EQ(p.mesh.info.method, "pattern");
    EXPECT_EQ(q.mesh.info.method, "delaunay");
    EXPECT_EQ(p.mesh.tets.size(), p.mesh.info.tets);
    check_mesh(p);
    check_conforming(p);
    EXPECT_NEAR(p.mesh.info.volume, q.mesh.info.volume, 0.01 * q.mesh.info.volume);
    // the interior is the pattern's: every stored tet has an atom within
    // two cells of the sample's faces
    const auto ex = explicit_tets(d.file(std::string(lattice) + ".h5"));
    EXPECT_EQ(ex.size() + p.mesh.info.pattern_tets, p.mesh.info.tets);
    EXPECT_GT(p.mesh.info.pattern_tets, p.mesh.info.tets / 2);
    auto st = Store::open(d.file(std::string(lattice) + ".h5"));
    const Bounds3 b = st->meta().bounds;
    const double cell = norm(st->meta().crystal->primitive[0]);
    for (const auto& t : ex) {
      double near = 1e300;
      for (int64_t v : t)
        for (size_t k = 0; k < 3; ++k) {
          const Vec3& x = p.pos[static_cast<size_t>(v)];
          near = std::min({near, x[k] - b.lo[k], b.hi[k] - x[k]});
        }
      ASSERT_LE(near, 2 * cell) << "an explicit tet inside the perfect crystal";
    }
  }
}

TEST(Tetra, PatternToleratesSmallThermalDisplacements) {
  // Every atom of a free fcc block moved by up to 0.05 A along each axis
  // (deterministically): the atoms still match their sites, the perfect
  // interior comes from the pattern, and the mesh is a valid
  // tetrahedralization at the atoms' own positions, its volume within 1 %
  // of the Delaunay mesh's, the same in bricks and in one. (At 0.08 A, a
  // tenth of the site tolerance, tets at the free faces that mix moved and
  // unmoved atoms fold: "too deformed"; see README.)
  TempDir d;
  ASSERT_EQ(run_mvis(fmt::format("gen fcc --atoms 4000 -o {} --force", d.file("j.dump"))).code, 0);
  make_free(d, "j");
  std::istringstream in(test::read_file(d.file("j.dump")));
  std::string out, line;
  bool atoms = false;
  int box = 0;  // the box grown by 1 A on every side, so no atom leaves it
  while (std::getline(in, line)) {
    if (box > 0) {
      std::istringstream f(line);
      double lo, hi;
      f >> lo >> hi;
      line = fmt::format("{:.9f} {:.9f}", lo - 1, hi + 1);
      --box;
    } else if (atoms) {
      std::istringstream f(line);
      std::string id, type, el;
      double x, y, z;
      f >> id >> type >> el >> x >> y >> z;
      const double n = std::stod(id);
      x += 0.05 * std::sin(1.7 * n);
      y += 0.05 * std::sin(2.3 * n + 1);
      z += 0.05 * std::sin(3.1 * n + 2);
      line = fmt::format("{} {} {} {:.9f} {:.9f} {:.9f}", id, type, el, x, y, z);
    }
    atoms |= line.rfind("ITEM: ATOMS", 0) == 0;
    if (line.rfind("ITEM: BOX BOUNDS", 0) == 0) box = 3;
    out += line + "\n";
  }
  test::write_file(d.file("j.dump"), out);
  // (a displaced atom next to an empty site stays where it is, and so do
  // its neighbours within an edge: on a 4000-atom block that shell under
  // the faces takes most of the atoms; 13 % of the tets are the pattern's,
  // over the tenth the check asks for)
  const Loaded p = check_pattern_against_delaunay(d, "j");
  check_bricked_pattern_equals(d, "j", 1200, p);
}

TEST(Tetra, PatternPerfectBlockEqualsCgalDelaunayOfTheIdealLattice) {
  TempDir d;
  make_crystal_store(d, "fcc --atoms 4000", "f", 1200);
  prep(d, "f", "--tetra pattern --no-defects");
  const Loaded l = load(d.file("f.h5"));
  auto st = Store::open(d.file("f.h5"));
  const CrystalSpec spec = *st->meta().crystal;
  double extent = 1;
  for (size_t k = 0; k < 3; ++k)
    extent = std::max({extent, std::abs(st->meta().bounds.lo[k]), std::abs(st->meta().bounds.hi[k])});
  const LatticeSites lat(spec, default_site_tolerance(spec), extent);
  std::vector<Vec3> ideal;
  for (const Vec3& p : l.pos) {
    const auto s = lat.match(p);
    ASSERT_TRUE(s.has_value());
    ideal.push_back(lat.position(*s));
  }
  // CGAL on every ideal site at once, with prep's alpha rule
  std::set<std::array<int64_t, 4>> oracle;
  for (const auto& t : global_delaunay(ideal)) {
    const auto sp = circumsphere(ideal[static_cast<size_t>(t[0])], ideal[static_cast<size_t>(t[1])],
                                 ideal[static_cast<size_t>(t[2])], ideal[static_cast<size_t>(t[3])]);
    if (!sp || sp->radius > l.mesh.info.alpha) continue;
    std::array<int64_t, 4> q;
    for (size_t i = 0; i < 4; ++i) q[i] = l.id[static_cast<size_t>(t[i])];
    std::sort(q.begin(), q.end());
    oracle.insert(q);
  }
  EXPECT_EQ(tets_by_id(l), oracle);
  EXPECT_GT(l.mesh.info.pattern_tets, 0u);
}

TEST(Tetra, PatternMeshIsTheSameForAnyBrickLayoutAndThreadCount) {
  TempDir d;
  for (const char* sample : {"diamond-vacancy --atoms 5000", "cacuo2-spiral --atoms 6000"}) {
    SCOPED_TRACE(sample);
    std::filesystem::remove(d.file("s.dump"));
    make_crystal_store(d, sample, "s", 100000);
    prep(d, "s", "--tetra pattern --no-defects");
    const Loaded whole = load(d.file("s.h5"));
    check_mesh(whole);
    check_conforming(whole);
    EXPECT_GT(whole.mesh.info.pattern_tets, 0u);
    for (int bricks : {1000, 2500}) {
      make_crystal_store(d, "", "s", bricks);
      std::filesystem::copy_file(d.file("s.h5"), d.file("t.h5"), std::filesystem::copy_options::overwrite_existing);
      std::filesystem::remove_all(d.file("t.h5.d"));
      prep(d, "s", "--tetra pattern --no-defects", "--threads 1");
      prep(d, "t", "--tetra pattern --no-defects", "--threads 2");
      const Loaded l = load(d.file("s.h5"));
      EXPECT_GT(l.mesh.tet_brick_count.size(), 2u);
      EXPECT_EQ(tets_by_id(l), tets_by_id(whole)) << bricks;
      EXPECT_EQ(tris_by_id(l), tris_by_id(whole)) << bricks;
      EXPECT_EQ(normals_by_id(l), normals_by_id(whole)) << bricks;
      EXPECT_NEAR(l.mesh.info.volume, whole.mesh.info.volume, 1e-9 * whole.mesh.info.volume);
      EXPECT_EQ(l.mesh.info.pattern_tets + explicit_tets(d.file("s.h5")).size(), l.mesh.info.tets);
      // 1 and 2 threads: the same bytes, the expanded tets too
      EXPECT_EQ(test::read_file(d.file("s.h5.d/mesh.h5")), test::read_file(d.file("t.h5.d/mesh.h5")));
      EXPECT_EQ(load(d.file("t.h5")).mesh.tets, l.mesh.tets);
    }
  }
}

TEST(Tetra, PatternWithARotatedGrainIsValid) {
  // A free fcc block whose atoms within a ball in its middle are turned by
  // 20 degrees about z (a rotated grain; the atoms that would come closer
  // than 1.5 A to one outside are dropped): the grain's atoms match no
  // site and stay where they are, the crystal around it keeps its pattern.
  // The mesh is valid (orientation, face pairing, the boundary faces are
  // the surface), its volume within 1 % of the Delaunay mesh's, the same
  // in bricks and at 2 threads.
  TempDir d;
  ASSERT_EQ(run_mvis(fmt::format("gen fcc --atoms 8000 -o {} --force", d.file("g.dump"))).code, 0);
  make_free(d, "g");
  std::istringstream in(test::read_file(d.file("g.dump")));
  std::string head, line;
  std::vector<std::string> ids;
  std::vector<Vec3> pos;
  bool atoms = false;
  while (std::getline(in, line)) {
    if (!atoms) {
      head += line + "\n";
      atoms = line.rfind("ITEM: ATOMS", 0) == 0;
      continue;
    }
    std::istringstream f(line);
    std::string id, type, el;
    double x, y, z;
    f >> id >> type >> el >> x >> y >> z;
    ids.push_back(id + " " + type + " " + el);
    pos.push_back({x, y, z});
  }
  Vec3 lo = pos[0], hi = pos[0];
  for (const Vec3& p : pos)
    for (size_t k = 0; k < 3; ++k) {
      lo[k] = std::min(lo[k], p[k]);
      hi[k] = std::max(hi[k], p[k]);
    }
  const Vec3 c = 0.5 * (lo + hi);
  const double r = 0.3 * (hi[0] - lo[0]), ang = 20 * M_PI / 180;
  std::vector<Vec3> out;
  std::vector<bool> grain;
  for (const Vec3& p : pos) {
    const Vec3 e = p - c;
    if (norm(e) > r) {
      out.push_back(p);
      grain.push_back(false);
      continue;
    }
    out.push_back(c + Vec3{std::cos(ang) * e[0] - std::sin(ang) * e[1], std::sin(ang) * e[0] + std::cos(ang) * e[1], e[2]});
    grain.push_back(true);
  }
  std::string body;
  size_t kept = 0, inside = 0;
  for (size_t i = 0; i < out.size(); ++i) {
    bool ok = true;
    if (grain[i])
      for (size_t j = 0; j < out.size() && ok; ++j)
        if (!grain[j] && norm(out[j] - out[i]) < 1.5) ok = false;
    if (!ok) continue;
    ++kept;
    inside += grain[i];
    body += fmt::format("{} {:.9f} {:.9f} {:.9f}\n", ids[i], out[i][0], out[i][1], out[i][2]);
  }
  ASSERT_GT(inside, 500u);
  const size_t at = head.find("ITEM: NUMBER OF ATOMS\n");
  ASSERT_NE(at, std::string::npos);
  const size_t eol = head.find('\n', at + 22);
  head.replace(at + 22, eol - at - 22, std::to_string(kept));
  test::write_file(d.file("g.dump"), head + body);
  const Loaded p = check_pattern_against_delaunay(d, "g");
  EXPECT_GT(explicit_tets(d.file("g.h5")).size(), 3 * inside);  // the grain's tets are CGAL's
  check_bricked_pattern_equals(d, "g", 2000, p);
}

TEST(Tetra, PatternCachedStarsGiveTheSameMeshAsCgalOnTheirPoints) {
  // The points of S whose star comes from the cache of stars (prep/pattern.h)
  // instead of the brick's CGAL run: the same stored mesh bytes as with the
  // cache off (MVIS_PATTERN_STARS=0), on perfect lattices and with
  // vacancies, in bricks; and the cache is used (star_points > 0).
  TempDir d;
  for (const char* sample : {"fcc --atoms 8000", "bcc --atoms 6000", "rocksalt --atoms 6000", "diamond-vacancy --atoms 6000"}) {
    SCOPED_TRACE(sample);
    std::filesystem::remove(d.file("s.dump"));
    make_crystal_store(d, sample, "s", 2000);
    std::filesystem::copy_file(d.file("s.h5"), d.file("t.h5"), std::filesystem::copy_options::overwrite_existing);
    std::filesystem::remove_all(d.file("t.h5.d"));
    auto on = run_mvis(fmt::format("--threads 2 prep {} --tetra pattern --no-defects --json", d.file("s.h5")));
    auto off = run_mvis(fmt::format("--threads 2 prep {} --tetra pattern --no-defects --json", d.file("t.h5")),
                        "MVIS_PATTERN_STARS=0");
    ASSERT_EQ(on.code, 0) << on.err;
    ASSERT_EQ(off.code, 0) << off.err;
    const auto used = [](const std::string& json) {
      const auto at = json.find("\"star_points\": ");
      return at == std::string::npos ? -1 : std::stoll(json.substr(at + 15));
    };
    EXPECT_GT(used(on.out), 0) << on.out;
    EXPECT_EQ(used(off.out), 0) << off.out;
    EXPECT_EQ(test::read_file(d.file("s.h5.d/mesh.h5")), test::read_file(d.file("t.h5.d/mesh.h5")));
    const Loaded l = load(d.file("s.h5"));
    check_mesh(l);
    check_conforming(l);
  }
}

TEST(Tetra, PatternMeshReadsTheSameInPiecesAsWhole) {
  // MeshReader ranges that start and end inside a brick's explicit or
  // pattern part, as the renderers and exports ask for them
  TempDir d;
  make_crystal_store(d, "bcc --atoms 6000", "b", 1000);
  prep(d, "b", "--tetra pattern --no-defects");
  auto st = Store::open(d.file("b.h5"));
  const Mesh whole = read_mesh(*st);
  MeshReader r(*st);
  ASSERT_EQ(r.info().tets, whole.tets.size());
  ASSERT_EQ(r.info().method, "pattern");
  std::vector<std::array<int64_t, 4>> all, piece;
  for (uint64_t at = 0; at < r.info().tets; at += 997) {
    r.tets(at, std::min<uint64_t>(997, r.info().tets - at), piece);
    all.insert(all.end(), piece.begin(), piece.end());
  }
  EXPECT_EQ(all, whole.tets);
  uint64_t sum = 0;
  for (size_t b = 0; b < r.tet_brick_count().size(); ++b) {
    EXPECT_EQ(r.tet_brick_offset()[b], sum);
    sum += r.tet_brick_count()[b];
  }
  EXPECT_EQ(sum, whole.tets.size());
  // info reports the method and the pattern's share
  auto info = run_mvis(fmt::format("info {} --json", d.file("b.h5")));
  ASSERT_EQ(info.code, 0) << info.err;
  EXPECT_NE(info.out.find("\"method\": \"pattern\""), std::string::npos) << info.out;
  EXPECT_EQ(json_number(info.out, "pattern_tets"), static_cast<double>(r.info().pattern_tets));
}

TEST(Tetra, PatternOnADeformedSampleIsAClearErrorAndAutoFallsBackToDelaunay) {
  TempDir d;
  make_crystal_store(d, "pd-hydrogen --atoms 8000", "h", 3000);
  std::filesystem::copy_file(d.file("h.h5"), d.file("g.h5"));
  auto r = run_mvis(fmt::format("prep {} --tetra pattern --no-defects", d.file("h.h5")));
  EXPECT_EQ(r.code, 2) << r.err;
  EXPECT_NE(r.err.find("too deformed for --tetra pattern"), std::string::npos) << r.err;
  prep(d, "h", "--no-defects");  // auto
  prep(d, "g", "--tetra delaunay --no-defects");
  const Loaded a = load(d.file("h.h5")), b = load(d.file("g.h5"));
  EXPECT_EQ(a.mesh.info.method, "delaunay");
  EXPECT_EQ(a.mesh.tets, b.mesh.tets);
  check_mesh(a);
  // auto again: nothing to do
  EXPECT_NE(run_mvis(fmt::format("prep {} --no-defects", d.file("h.h5"))).out.find("already done"),
            std::string::npos);
}

TEST(Tetra, PatternNeedsACrystalSpecAndAFreeCell) {
  TempDir d;
  ASSERT_EQ(run_mvis(fmt::format("gen fcc --atoms 2000 -o {}", d.file("p.dump"))).code, 0);
  auto r = run_mvis(fmt::format("import {} -o {}", d.file("p.dump"), d.file("p.h5")));
  ASSERT_EQ(r.code, 0) << r.err;
  r = run_mvis(fmt::format("prep {} --tetra pattern", d.file("p.h5")));
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.err.find("needs a crystal spec"), std::string::npos) << r.err;
  r = run_mvis(fmt::format("prep {} --tetra pattern --crystal {}", d.file("p.h5"), d.file("p.dump.crystal.toml")));
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("periodic cells"), std::string::npos) << r.err;
  r = run_mvis(fmt::format("prep {} --tetra voronoi", d.file("p.h5")));
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("--tetra: 'voronoi' is not auto, delaunay or pattern"), std::string::npos) << r.err;
  // auto on a periodic cell with a spec: Delaunay
  r = run_mvis(fmt::format("prep {} --crystal {} --json --no-defects", d.file("p.h5"), d.file("p.dump.crystal.toml")));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("\"method\": \"delaunay\""), std::string::npos) << r.out;
}

TEST(Tetra, PatternMeshRendersAsTheDelaunayMeshOfAPerfectCrystal) {
  // The renderer reads the pattern mesh through MeshReader. The volume of
  // a homogeneous crystal looks the same within 2/255; with the surface,
  // the few pixels at the block's edges may differ more (the two meshes
  // split the cospherical corner cells differently, which moves the
  // area-weighted vertex normals there): under 1 % of them.
  TempDir d;
  make_crystal_store(d, "fcc --atoms 4000", "p", 1500);
  std::filesystem::copy_file(d.file("p.h5"), d.file("q.h5"));
  prep(d, "p", "--tetra pattern --no-defects");
  prep(d, "q", "--tetra delaunay --no-defects");
  for (const char* mode : {"volume", "volume-surface"}) {
    SCOPED_TRACE(mode);
    for (const char* s : {"p", "q"}) {
      auto r = run_mvis(fmt::format("render {} -o {} --size 96x72 --azimuth 30 --mode {}",
                                    d.file(std::string(s) + ".h5"), d.file(fmt::format("{}-{}.png", s, mode)), mode));
      ASSERT_EQ(r.code, 0) << r.err;
    }
    const RgbaImage a = read_png(d.file(fmt::format("p-{}.png", mode))), b = read_png(d.file(fmt::format("q-{}.png", mode)));
    ASSERT_EQ(a.rgba.size(), b.rgba.size());
    int worst = 0;
    size_t lit = 0, off = 0;
    for (size_t i = 0; i < a.rgba.size(); i += 4) {
      int px = 0;
      for (size_t c = 0; c < 4; ++c) px = std::max(px, std::abs(int(a.rgba[i + c]) - int(b.rgba[i + c])));
      worst = std::max(worst, px);
      off += px > 2;
      lit += a.rgba[i + 3] > 0;
    }
    EXPECT_GT(lit, 1000u);  // the crystal is in the picture
    if (std::string(mode) == "volume")
      EXPECT_LE(worst, 2);
    else
      EXPECT_LT(off, a.rgba.size() / 4 / 100);
  }
}

}  // namespace
}  // namespace mvis
