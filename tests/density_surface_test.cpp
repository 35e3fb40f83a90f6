// Issue 23: `mvis prep --surface density` (the Gaussian density's isosurface)
// and the surface measures of `mvis info`: a dense block encloses about the
// alpha mesh's volume, a ball of atoms gives a sphere, a periodic slab's
// surface wraps, the stored datasets do not depend on the brick layout or
// the thread count, the renders draw it, and bad options are refused
// before any work.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>

#include "io/density_surface.h"
#include "io/mesh.h"
#include "io/png.h"
#include "io/store.h"
#include "prep/density_surface.h"
#include "prep/surface_measures.h"
#include "test_util.h"

namespace mvis {
namespace {

using test::run_mvis;
using test::TempDir;

constexpr double kCuA = 3.615;

/// fcc Cu atoms (a = 3.615 A) of n x n x n unit cells whose centres pass
/// `keep`, as a LAMMPS dump with the given boundary flags.
template <class Keep>
std::string fcc_dump(int n, const char* flags, Keep keep) {
  const double f[4][3] = {{0, 0, 0}, {0.5, 0.5, 0}, {0.5, 0, 0.5}, {0, 0.5, 0.5}};
  std::string atoms;
  int count = 0;
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j)
      for (int k = 0; k < n; ++k)
        for (const auto& b : f) {
          const double x = (i + b[0]) * kCuA, y = (j + b[1]) * kCuA, z = (k + b[2]) * kCuA;
          if (!keep(x, y, z)) continue;
          atoms += fmt::format("{} 1 {:.10f} {:.10f} {:.10f}\n", ++count, x, y, z);
        }
  const double L = n * kCuA;
  return fmt::format("ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n{}\nITEM: BOX BOUNDS {}\n0 {}\n0 {}\n0 {}\n"
                     "ITEM: ATOMS id type x y z\n{}",
                     count, flags, L, L, L, atoms);
}

std::string fcc_dump(int n, const char* flags) {
  return fcc_dump(n, flags, [](double, double, double) { return true; });
}

/// Imports `dump` into `store` and runs prep with `args`; expects success.
void make(const TempDir& d, const std::string& dump, const std::string& store, const std::string& import_args,
          const std::string& prep_args) {
  test::write_file(d.file(store + ".dump"), dump);
  auto r = run_mvis(fmt::format("import {} -o {} --force {}", d.file(store + ".dump"), d.file(store), import_args));
  ASSERT_EQ(r.code, 0) << r.err;
  r = run_mvis(fmt::format("-q prep {} --no-defects {}", d.file(store), prep_args));
  ASSERT_EQ(r.code, 0) << r.err;
}

TEST(DensitySurface, DenseBlockEnclosesTheAlphaVolume) {
  TempDir d;
  make(d, fcc_dump(10, "ff ff ff"), "b.h5", "", "--surface density");
  auto store = Store::open(d.file("b.h5"));
  MeshInfo mi;
  ASSERT_TRUE(read_mesh_info(*store, mi));
  const SurfaceMeasures s = measure_surface(*store);
  EXPECT_EQ(s.surface, "density");
  ASSERT_GT(s.triangles, 1000u);
  EXPECT_NEAR(s.volume / mi.volume, 1.0, 0.05) << s.volume << " vs the alpha mesh's " << mi.volume;
  EXPECT_NEAR(s.area / mi.area, 1.0, 0.1);
  // closed and outward: every vertex normal points away from the block's centre
  const DensitySurface ds = read_density_surface(*store);
  const double c = 4.5 * kCuA;
  size_t outward = 0;
  for (size_t i = 0; i < ds.vertices.size(); ++i) {
    double dot = 0;
    for (size_t k = 0; k < 3; ++k) dot += (ds.vertices[i][k] - c) * ds.normals[i][k];
    outward += dot > 0;
  }
  EXPECT_EQ(outward, ds.vertices.size());
  // the alpha surface's divergence-theorem volume is its tets' volume
  make(d, fcc_dump(10, "ff ff ff"), "b.h5", "", "--surface alpha");
  auto again = Store::open(d.file("b.h5"));
  const SurfaceMeasures a = measure_surface(*again);
  EXPECT_EQ(a.surface, "alpha");
  EXPECT_NEAR(a.volume, mi.volume, 1e-9 * mi.volume);
  EXPECT_NEAR(a.area, mi.area, 1e-9 * mi.area);
  // and --surface alpha dropped the density surface
  DensitySurfaceInfo di;
  EXPECT_FALSE(read_density_surface_info(*again, di));
}

TEST(DensitySurface, BallOfAtomsGivesASphereWithinHalfAVoxel) {
  TempDir d;
  const double c = 6 * kCuA, r = 14;
  const std::string dump = fcc_dump(12, "ff ff ff", [&](double x, double y, double z) {
    return std::hypot(x - c, y - c, z - c) <= r;
  });
  const double n = 4 / (kCuA * kCuA * kCuA);  // fcc's bulk density
  // sigma and voxel half the nearest-neighbour distance: half a voxel is 0.64 A
  make(d, dump, "s.h5", "", fmt::format("--surface density --density-iso {:.10g} --density-radius-scale 1", 0.5 * n));
  auto store = Store::open(d.file("s.h5"));
  const DensitySurface s = read_density_surface(*store);
  ASSERT_GT(s.vertices.size(), 500u);
  // a uniform ball of the bulk density holding the atoms, of radius R,
  // blurred by the Gaussian: half its density lies sigma^2 / R inside R
  const double R = std::cbrt(3 * double(store->meta().atoms) / (4 * M_PI * n));
  const double expect = R - s.info.sigma * s.info.sigma / R;
  double worst = 0;
  for (const auto& v : s.vertices)
    worst = std::max(worst, std::abs(std::hypot(v[0] - c, v[1] - c, v[2] - c) - expect));
  EXPECT_LE(worst, 0.5 * s.info.voxel[0]) << "radius " << expect << ", voxel " << s.info.voxel[0];
  // its volume is the sphere's
  EXPECT_NEAR(measure_surface(*store).volume / (4 * M_PI / 3 * expect * expect * expect), 1.0, 0.03);
}

TEST(DensitySurface, PeriodicSlabWrapsAndADenseCrystalHasNone) {
  TempDir d;
  const int n = 8;
  make(d, fcc_dump(n, "pp pp ff"), "p.h5", "", "--surface density");
  auto store = Store::open(d.file("p.h5"));
  MeshInfo mi;
  ASSERT_TRUE(read_mesh_info(*store, mi));
  const SurfaceMeasures s = measure_surface(*store);
  // two faces of the cell's cross-section, no side walls: the level set runs on across x and y
  const double L = n * kCuA;
  EXPECT_NEAR(s.area, 2 * L * L, 0.01 * L * L);
  // per cell about the alpha mesh's (the surface lies up to half a layer
  // out on each of the two faces of this 8-cell slab)
  EXPECT_NEAR(s.volume / mi.volume, 1.0, 0.08);
  make(d, fcc_dump(n, "pp pp pp"), "q.h5", "", "--surface density");
  auto dense = Store::open(d.file("q.h5"));
  const SurfaceMeasures q = measure_surface(*dense);
  EXPECT_EQ(q.triangles, 0u);
  EXPECT_TRUE(q.volume_defined);
  EXPECT_NEAR(q.volume, L * L * L, 1e-9 * L * L * L);
}

template <class T>
bool same_bytes(const std::vector<T>& a, const std::vector<T>& b) {
  return a.size() == b.size() && (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(T)) == 0);
}

TEST(DensitySurface, DatasetsDoNotDependOnBricksOrThreads) {
  TempDir d;
  const std::string dump = fcc_dump(8, "ff ff ff");
  // the isovalue given, so the alpha mesh's volume (summed brick by brick) plays no part
  make(d, dump, "one.h5", "", "--surface density --density-iso 0.05");
  make(d, dump, "many.h5", "--brick-atoms 300", "--surface density --density-iso 0.05");
  test::write_file(d.file("t.dump"), dump);
  ASSERT_EQ(run_mvis(fmt::format("import {} -o {} --brick-atoms 300", d.file("t.dump"), d.file("t.h5"))).code, 0);
  ASSERT_EQ(run_mvis(fmt::format("-q --threads 1 prep {} --no-defects --surface density --density-iso 0.05",
                                 d.file("t.h5")))
                .code,
            0);
  auto one = Store::open(d.file("one.h5")), many = Store::open(d.file("many.h5")), t1 = Store::open(d.file("t.h5"));
  ASSERT_GT(many->bricks().size(), 4u);
  const DensitySurface a = read_density_surface(*one), b = read_density_surface(*many), c = read_density_surface(*t1);
  ASSERT_GT(a.triangles.size(), 100u);
  for (const DensitySurface* x : {&b, &c}) {
    EXPECT_TRUE(same_bytes(a.vertices, x->vertices));
    EXPECT_TRUE(same_bytes(a.normals, x->normals));
    EXPECT_TRUE(same_bytes(a.triangles, x->triangles));
  }
  // every triangle is filed under one brick, once
  std::vector<int> seen(b.triangles.size(), 0);
  for (const uint32_t i : b.brick_triangles) ++seen[i];
  EXPECT_EQ(std::count(seen.begin(), seen.end(), 1), long(seen.size()));
  // and the brick-by-brick renders draw the same image
  for (const char* mode : {"volume-surface", "surface"}) {
    for (const char* s : {"one", "many"})
      ASSERT_EQ(run_mvis(fmt::format("-q render {} -o {} --size 96x96 --mode {}", d.file(std::string(s) + ".h5"),
                                     d.file(fmt::format("{}-{}.png", s, mode)), mode))
                    .code,
                0);
    EXPECT_TRUE(read_png(d.file(fmt::format("one-{}.png", mode))).rgba ==
                read_png(d.file(fmt::format("many-{}.png", mode))).rgba)
        << mode;
  }
}

TEST(DensitySurface, RendersDrawItInsteadOfTheAlphaSurface) {
  TempDir d;
  const std::string dump = fcc_dump(6, "ff ff ff");
  make(d, dump, "r.h5", "", "--surface alpha");
  for (const char* mode : {"volume-surface", "surface"})
    ASSERT_EQ(run_mvis(fmt::format("-q render {} -o {} --size 96x96 --mode {}", d.file("r.h5"),
                                   d.file(fmt::format("alpha-{}.png", mode)), mode))
                  .code,
              0);
  make(d, dump, "r.h5", "", "--surface density");
  auto bg = run_mvis(fmt::format("-q render {} -o {} --size 96x96 --no-surface", d.file("r.h5"), d.file("none.png")));
  ASSERT_EQ(bg.code, 0) << bg.err;
  for (const char* mode : {"volume-surface", "surface"}) {
    const std::string out = d.file(fmt::format("density-{}.png", mode));
    auto r = run_mvis(fmt::format("-q render {} -o {} --size 96x96 --mode {}", d.file("r.h5"), out, mode));
    ASSERT_EQ(r.code, 0) << r.err;
    const RgbaImage img = read_png(out);
    EXPECT_FALSE(img.rgba == read_png(d.file(fmt::format("alpha-{}.png", mode))).rgba) << mode;
    EXPECT_FALSE(img.rgba == read_png(d.file("none.png")).rgba) << mode << ": the surface is drawn";
  }
  // the JSON of info names the surface and its measures
  auto info = run_mvis(fmt::format("info {} --json", d.file("r.h5")));
  ASSERT_EQ(info.code, 0);
  EXPECT_NE(info.out.find("\"surface\": \"density\""), std::string::npos) << info.out;
  EXPECT_NE(info.out.find("\"surface_volume\": "), std::string::npos);
}

TEST(DensitySurface, BadOptionsAreRefusedBeforeWork) {
  TempDir d;
  test::write_file(d.file("b.dump"), fcc_dump(4, "ff ff ff"));
  ASSERT_EQ(run_mvis(fmt::format("import {} -o {}", d.file("b.dump"), d.file("b.h5"))).code, 0);
  auto r = run_mvis(fmt::format("-q prep {} --surface foo", d.file("b.h5")));
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("--surface: 'foo' is not alpha or density"), std::string::npos) << r.err;
  r = run_mvis(fmt::format("-q --mem 64M prep {} --surface density --density-voxel 0.01", d.file("b.h5")));
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("--density-voxel 0.01"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("or larger fits"), std::string::npos) << r.err;
  MeshInfo mi;
  EXPECT_FALSE(read_mesh_info(*Store::open(d.file("b.h5")), mi)) << "refused before the tetra stage";
}

}  // namespace
}  // namespace mvis
