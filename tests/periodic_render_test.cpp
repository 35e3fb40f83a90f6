// Rendering a periodic cell (issue 17 item 6): the tets and surface
// triangles that cross a face are drawn at every translate that meets the
// cell and clipped to it, so a dense periodic crystal renders as the full
// cell, an orthogonal box or a tilted parallelepiped, with flat faces: XRAY
// equals the exact chord through the cell at every pixel, a homogeneous
// volume equals Beer-Lambert over that chord (no hole, no double layer, no
// copy outside the cell), in the CPU modes and in GL's volume mode; a slab
// periodic in x and y shows its two surfaces over the whole cell; atom balls
// are drawn once, wrapped, unless --wrap asks for the images cut at the
// faces.
#include <gtest/gtest.h>
#include <tbb/global_control.h>

#include <cmath>
#include <random>

#include "io/png.h"
#include "io/store.h"
#include "render/camera.h"
#include "render/cell_clip.h"
#include "render/cpu_render.h"
#include "render/gl_render.h"
#include "render/scene.h"
#include "tests/render_util.h"
#include "tests/test_util.h"

namespace mvis {
namespace {

using test::render;
using test::run_mvis;
using test::TempDir;

using test::ortho_ray;
using test::Ray;

/// Chord of a ray (unit d) through the parallelepiped origin + [0,1]^3 of
/// the edges: slabs between the opposite faces, each face plane's normal
/// the cross product of the other two edges.
double chord_cell(const Ray& r, const Box& box) {
  double t0 = -1e300, t1 = 1e300;
  for (int k = 0; k < 3; ++k) {
    const Vec3 n = cross(box.edges[size_t((k + 1) % 3)], box.edges[size_t((k + 2) % 3)]);
    const double lo = dot(n, box.origin), hi = dot(n, box.origin + box.edges[size_t(k)]);
    const double o = dot(n, r.o), d = dot(n, r.d);
    if (d == 0) {
      if (o < std::min(lo, hi) || o > std::max(lo, hi)) return 0;
      continue;
    }
    double a = (lo - o) / d, b = (hi - o) / d;
    if (a > b) std::swap(a, b);
    t0 = std::max(t0, a);
    t1 = std::min(t1, b);
  }
  return std::max(0.0, t1 - t0);
}

/// A dense periodic crystal: 4 x 4 x 4 fcc cells, every atom with the
/// scalar q = 1 (the colour map's channel).
std::string fcc_store(const TempDir& d, int bricks) {
  const double a = 3.615;
  const int n = 4;
  const Vec3 basis[4] = {{0, 0, 0}, {0.5, 0.5, 0}, {0.5, 0, 0.5}, {0, 0.5, 0.5}};
  std::string s = fmt::format("ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n{}\nITEM: BOX BOUNDS pp pp pp\n", 4 * n * n * n);
  for (int k = 0; k < 3; ++k) s += fmt::format("0 {}\n", n * a);
  s += "ITEM: ATOMS id type x y z q\n";
  int id = 0;
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j)
      for (int k = 0; k < n; ++k)
        for (const Vec3& b : basis)
          s += fmt::format("{} 1 {} {} {} 1\n", ++id, (i + b[0]) * a, (j + b[1]) * a, (k + b[2]) * a);
  const std::string dump = d.file("fcc.dump"), store = d.file(fmt::format("fcc{}.h5", bricks));
  test::write_file(dump, s);
  EXPECT_EQ(run_mvis(fmt::format("import {} -o {} --brick-atoms {} --force", dump, store, bricks)).code, 0);
  auto p = run_mvis(fmt::format("prep {} --alpha none", store));
  EXPECT_EQ(p.code, 0) << p.err;
  return store;
}

/// Random points in a tilted periodic cell (LAMMPS' restricted triclinic
/// box), meshed with --alpha none: they fill the cell.
std::string triclinic_store(const TempDir& d) {
  test::write_file(d.file("tri.dump"), test::random_triclinic_dump(400, {12, 10, 9, 3.5, -2.5, 2}, 11, true));
  const std::string store = d.file("tri.h5");
  EXPECT_EQ(run_mvis(fmt::format("import {} -o {} --brick-atoms 100 --force", d.file("tri.dump"), store)).code, 0);
  auto p = run_mvis(fmt::format("prep {} --alpha none", store));
  EXPECT_EQ(p.code, 0) << p.err;
  return store;
}

Scene ortho_scene(int w, int h, const Vec3& eye, const Vec3& target) {
  Scene s;
  s.width = w;
  s.height = h;
  s.orthographic = true;
  s.legend = false;
  s.background = {1, 1, 1};
  s.eye = eye;
  s.target = target;
  s.up = Vec3{0, 0, 1};
  return s;
}

/// The float output of a CPU render: premultiplied alpha per pixel.
std::vector<float> cpu_alpha(const std::string& store_path, const Scene& s) {
  auto st = Store::open(store_path);
  std::vector<float> alpha;
  const RowSink sink = [](const uint8_t*, int) {};
  const FloatRowSink floats = [&](const float* rgba, const float*, int rows) {
    for (size_t i = 0; i < size_t(rows) * size_t(s.width); ++i) alpha.push_back(rgba[4 * i + 3]);
  };
  render_cpu(*st, s, sink, 1ull << 30, &floats);
  EXPECT_EQ(alpha.size(), size_t(s.width) * size_t(s.height));
  return alpha;
}

struct Case {
  std::string name, store;
  Scene scene;
};

std::vector<Case> cases(const TempDir& d) {
  std::vector<Case> c;
  // views along no symmetry axis, so no ray runs inside a face
  c.push_back({"fcc, 1 brick", fcc_store(d, 100000), ortho_scene(90, 70, {52, -31, 37}, {9.1, 8.9, 9.05})});
  c.push_back({"fcc, bricks", fcc_store(d, 40), ortho_scene(90, 70, {-33, 47, -29}, {9.0, 9.1, 8.95})});
  c.push_back({"triclinic", triclinic_store(d), ortho_scene(96, 80, {41, -27, 33}, {7.2, 5.9, 4.4})});
  return c;
}

TEST(PeriodicRender, XrayOfADenseCrystalIsTheChordThroughTheCell) {
  TempDir d;
  for (Case& c : cases(d)) {
    SCOPED_TRACE(c.name);
    auto st = Store::open(c.store);
    const Box box = st->meta().box;
    Scene s = c.scene;
    s.mode = RenderMode::Xray;
    s.xray_max = 100;  // above every chord: alpha = L / max
    const Bounds3 drawn = render_bounds(st->meta());
    const Camera cam = scene_camera(s, drawn.lo, drawn.hi);
    const std::vector<float> alpha = cpu_alpha(c.store, s);
    size_t inside = 0;
    double worst = 0;
    for (int y = 0; y < s.height; ++y)
      for (int x = 0; x < s.width; ++x) {
        const double exact = chord_cell(ortho_ray(cam, x, y, s.width, s.height), box);
        const double got = alpha[size_t(y * s.width + x)] * s.xray_max;
        worst = std::max(worst, std::fabs(got - exact));
        inside += exact > 0;
      }
    EXPECT_GT(inside, size_t(s.width * s.height / 5));
    EXPECT_LT(inside, size_t(s.width * s.height)) << "the cell must not fill the image";
    EXPECT_LE(worst, 5e-5) << "only float rounding of the tets' segments";
  }
}

/// Alpha of a homogeneous volume (opacity `op` per A): 1 - (1 - op)^L.
Scene homogeneous(Scene s, RenderMode mode) {
  s.mode = mode;
  s.surface = false;
  s.color_by = "q";
  s.colormap_entries = {{-1, 0.9, 0.6, 0.3, 0.04}, {9, 0.9, 0.6, 0.3, 0.04}};
  return s;
}

TEST(PeriodicRender, VolumeOfADenseCrystalCoversTheCellOnceAndNothingElse) {
  TempDir d;
  const double tau = -std::log(1 - 0.04);
  for (Case& c : cases(d)) {
    SCOPED_TRACE(c.name);
    auto st = Store::open(c.store);
    const Box box = st->meta().box;
    const Bounds3 drawn = render_bounds(st->meta());
    for (bool surface : {false, true}) {  // the crystal has no surface: volume+surface is the volume
      Scene s = homogeneous(c.scene, RenderMode::VolumeSurface);
      s.surface = surface;
      const Camera cam = scene_camera(s, drawn.lo, drawn.hi);
      const std::vector<float> alpha = cpu_alpha(c.store, s);
      size_t covered = 0, holes = 0, outside = 0;
      double worst = 0;
      for (int y = 0; y < s.height; ++y)
        for (int x = 0; x < s.width; ++x) {
          const double len = chord_cell(ortho_ray(cam, x, y, s.width, s.height), box);
          const double a = alpha[size_t(y * s.width + x)];
          worst = std::max(worst, std::fabs(a - (1 - std::exp(-tau * len))));
          if (len > 0.05) {
            covered += a > 0;
            holes += !(a > 0);
          } else if (len == 0) {
            outside += a != 0;
          }
        }
      EXPECT_GT(covered, size_t(s.width * s.height / 5));
      EXPECT_EQ(holes, 0u);
      EXPECT_EQ(outside, 0u) << "a copy drawn outside the cell";
      EXPECT_LE(worst, 2e-6) << "a double layer or a gap inside the cell";
    }
  }
}

TEST(PeriodicRender, GlVolumeOfADenseCrystalCoversTheCellOnce) {
  // GL blends each tet into an 8-bit framebuffer, so its rounding grows
  // with the tets along a ray (~ 1/255 each): the test takes a denser
  // volume, where one tet more or less along a ray (a double layer or a
  // gap) moves alpha by more than that rounding.
  TempDir d;
  const double op = 0.15, tau = -std::log(1 - op);
  for (Case& c : cases(d)) {
    SCOPED_TRACE(c.name);
    auto st = Store::open(c.store);
    const Box box = st->meta().box;
    const Bounds3 drawn = render_bounds(st->meta());
    Scene s = homogeneous(c.scene, RenderMode::Volume);
    for (auto& e : s.colormap_entries) e[4] = op;
    const Camera cam = scene_camera(s, drawn.lo, drawn.hi);
    const RgbaImage img = render(c.store, s);
    std::vector<double> len(size_t(s.width * s.height));
    for (int y = 0; y < s.height; ++y)
      for (int x = 0; x < s.width; ++x)
        len[size_t(y * s.width + x)] = chord_cell(ortho_ray(cam, x, y, s.width, s.height), box);
    size_t covered = 0, holes = 0, outside = 0;
    double worst = 0, sum = 0;
    for (int y = 0; y < s.height; ++y)
      for (int x = 0; x < s.width; ++x) {
        const double l = len[size_t(y * s.width + x)];
        // over white: blue = 1 - a + 0.3 a
        const double a = (255 - img.pixel(x, y)[2]) / 255.0 / 0.7;
        if (l > 0.05) {
          covered += a > 0;
          holes += !(a > 0);
          const double err = std::fabs(a - (1 - std::exp(-tau * l)));
          worst = std::max(worst, err);
          sum += err;
        } else {
          bool near = false;  // the rasteriser may take a pixel the silhouette passes through
          for (int dy = -1; dy <= 1; ++dy)
            for (int dx = -1; dx <= 1; ++dx)
              near = near || len[size_t(std::clamp(y + dy, 0, s.height - 1) * s.width + std::clamp(x + dx, 0, s.width - 1))] > 0;
          outside += !near && a != 0;
        }
      }
    EXPECT_GT(covered, size_t(s.width * s.height / 5));
    EXPECT_EQ(holes, 0u);
    EXPECT_EQ(outside, 0u) << "a copy drawn outside the cell";
    EXPECT_LE(worst, 0.04) << "8-bit blending and float maths only";
    EXPECT_LE(sum / double(covered), 0.009);
  }
}

/// A slab of whole fcc cells, periodic along x and y, free along z: its
/// surface is the bottom and the top layer, each a full rectangle of the
/// cell (no surface at the periodic faces).
TEST(PeriodicRender, SlabSurfacesCoverTheCellInEveryMode) {
  TempDir d;
  const std::string dump = d.file("slab.dump"), store = d.file("slab.h5");
  ASSERT_EQ(run_mvis(fmt::format("gen fcc --periodic xy --atoms 400 -o {} --force", dump)).code, 0);
  ASSERT_EQ(run_mvis(fmt::format("import {} -o {} --brick-atoms 60 --force", dump, store)).code, 0);
  auto p = run_mvis(fmt::format("prep {}", store));
  ASSERT_EQ(p.code, 0) << p.err;
  auto st = Store::open(store);
  const Box box = st->meta().box;
  const double z0 = st->meta().bounds.lo[2], z1 = st->meta().bounds.hi[2];
  ASSERT_GT(z1 - z0, 3.0);
  for (RenderMode mode : {RenderMode::VolumeSurface, RenderMode::Surface}) {
    SCOPED_TRACE(to_string(mode));
    Scene s = ortho_scene(90, 70, {41, -26, 47}, {7.1, 6.9, 3.6});
    s.mode = mode;
    s.surface_opacity = 1;
    s.density = 0;  // the surface only
    const Bounds3 drawn = render_bounds(st->meta());
    const Camera cam = scene_camera(s, drawn.lo, drawn.hi);
    const RgbaImage img = render(store, s);
    size_t covered = 0, holes = 0, outside = 0;
    for (int y = 0; y < s.height; ++y)
      for (int x = 0; x < s.width; ++x) {
        const Ray r = ortho_ray(cam, x, y, s.width, s.height);
        // does the ray cross the top or the bottom plane inside the cell's
        // x-y extent (off its edges by a margin for the rasteriser)?
        bool in = false, near_edge = false;
        for (double z : {z0, z1}) {
          const Vec3 q = r.o + ((z - r.o[2]) / r.d[2]) * r.d;
          const Vec3 f = box.to_fractional(q);
          const double m = 0.06;
          in = in || (f[0] > 0 && f[0] < 1 && f[1] > 0 && f[1] < 1);
          near_edge = near_edge || (std::fabs(f[0]) < m || std::fabs(f[0] - 1) < m || std::fabs(f[1]) < m ||
                                    std::fabs(f[1] - 1) < m);
        }
        if (near_edge) continue;
        const uint8_t* px = img.pixel(x, y);
        const bool bg = px[0] == 255 && px[1] == 255 && px[2] == 255;
        if (in) {
          covered += !bg;
          holes += bg;
        } else {
          outside += !bg;
        }
      }
    EXPECT_GT(covered, size_t(s.width * s.height / 8));
    EXPECT_EQ(holes, 0u);
    EXPECT_EQ(outside, 0u) << "a surface copy outside the cell";
  }
}

/// A GL atoms render of `s` against a box: `inside` pixels whose ray runs
/// more than 1 A through `kept`, `covered` those of them drawn, `outside`
/// pixels drawn off the cell `box` by more than a pixel's half diagonal.
struct Coverage {
  size_t inside = 0, covered = 0, outside = 0;
  uint64_t atoms = 0;  ///< balls drawn
};
Coverage atom_coverage(const Store& st, const Scene& s, const Box& kept) {
  const Box box = st.meta().box;
  const Bounds3 drawn = render_bounds(st.meta());
  const Camera cam = scene_camera(s, drawn.lo, drawn.hi);
  RgbaImage img;
  img.width = s.width;
  img.height = s.height;
  const RenderReport rep = render_gl(st, s, [&](const uint8_t* rgba, int rows) {
    img.rgba.insert(img.rgba.end(), rgba, rgba + size_t(rows) * size_t(s.width) * 4);
  }, 1ull << 30);
  Coverage c;
  c.atoms = rep.atoms;
  // the cell grown by a pixel's half diagonal
  Box grown = box;
  const double m = cam.ortho_height / s.height;
  for (int k = 0; k < 3; ++k) {
    const Vec3 u = normalized(cross(box.edges[size_t((k + 1) % 3)], box.edges[size_t((k + 2) % 3)]));
    const double h = m / std::fabs(dot(u, normalized(box.edges[size_t(k)])));
    grown.origin = grown.origin - (h / norm(box.edges[size_t(k)])) * box.edges[size_t(k)];
    grown.edges[size_t(k)] = (1 + 2 * h / norm(box.edges[size_t(k)])) * box.edges[size_t(k)];
  }
  for (int y = 0; y < s.height; ++y)
    for (int x = 0; x < s.width; ++x) {
      const Ray r = ortho_ray(cam, x, y, s.width, s.height);
      const uint8_t* px = img.pixel(x, y);
      const bool bg = px[0] == 255 && px[1] == 255 && px[2] == 255;
      if (chord_cell(r, kept) > 1.0) {
        ++c.inside;
        c.covered += !bg;
      }
      c.outside += chord_cell(r, grown) == 0 && !bg;
    }
  return c;
}

/// Atom balls: each atom once by default (its ball may stick out of the
/// cell); --wrap adds the images whose balls reach into the cell and cuts
/// every ball at the faces, so the picture is the cell's box.
TEST(PeriodicRender, AtomBallsOnceByDefaultAndCutAtTheFacesWithWrap) {
  TempDir d;
  for (Case& c : cases(d)) {
    SCOPED_TRACE(c.name);
    auto st = Store::open(c.store);
    for (bool wrap : {false, true}) {
      SCOPED_TRACE(wrap ? "--wrap" : "default");
      Scene s = c.scene;
      s.mode = RenderMode::Atoms;
      s.radius_scale = 1.2;  // overlapping balls: a ray through the cell meets one
      s.atoms_wrap = wrap;
      const Coverage cov = atom_coverage(*st, s, st->meta().box);
      if (wrap)
        EXPECT_GT(cov.atoms, st->meta().atoms);
      else
        EXPECT_EQ(cov.atoms, st->meta().atoms);
      if (wrap) {
        EXPECT_GE(cov.covered, cov.inside * 98 / 100) << "a hole at a face";
        EXPECT_EQ(cov.outside, 0u) << "a ball sticks out of the cell";
      } else {
        EXPECT_GT(cov.outside, 20u) << "the default draws whole balls at the atoms";
      }
    }
  }
}

/// A cut plane through a periodic crystal (halfway along c, keeping the
/// lower half): without --wrap the atom balls fill the kept half up to the
/// cell's faces, images included and cut flat there, as the other modes
/// fill the cut cell.
TEST(PeriodicRender, ACutThroughAPeriodicCellFillsTheKeptHalfWithAtomBalls) {
  TempDir d;
  for (Case& c : cases(d)) {
    SCOPED_TRACE(c.name);
    auto st = Store::open(c.store);
    const Box box = st->meta().box;
    Scene s = c.scene;
    s.mode = RenderMode::Atoms;
    s.radius_scale = 1.2;
    CutPlane cut;
    cut.point = box.origin + 0.5 * box.edges[2];
    cut.normal = normalized(cross(box.edges[0], box.edges[1]));
    if (dot(cut.normal, box.edges[2]) < 0) cut.normal = -1.0 * cut.normal;
    s.cuts.push_back(cut);
    Box half = box;
    half.edges[2] = 0.5 * box.edges[2];
    const Coverage cov = atom_coverage(*st, s, half);
    EXPECT_GT(cov.inside, size_t(s.width * s.height / 8));
    EXPECT_GE(cov.covered, cov.inside * 98 / 100) << "a hole at a face of the cut cell";
    EXPECT_EQ(cov.outside, 0u) << "a ball sticks out of the cell";
    EXPECT_GT(cov.atoms, st->meta().atoms / 2) << "the kept half's atoms and their images";
  }
}

TEST(PeriodicRender, ImagesDoNotDependOnBricksOrThreads) {
  TempDir d;
  const std::string one = fcc_store(d, 100000), many = fcc_store(d, 40);
  for (RenderMode mode : {RenderMode::VolumeSurface, RenderMode::Xray}) {
    SCOPED_TRACE(to_string(mode));
    Scene s = homogeneous(ortho_scene(80, 64, {47, -29, 35}, {9.1, 8.9, 9.05}), mode);
    s.orthographic = false;
    s.tile = 32;
    std::vector<RgbaImage> imgs;
    for (int threads : {1, 2}) {
      tbb::global_control gc(tbb::global_control::max_allowed_parallelism, size_t(threads));
      imgs.push_back(render(one, s));
      imgs.push_back(render(many, s));
    }
    for (size_t i = 1; i < imgs.size(); ++i) EXPECT_EQ(imgs[i].rgba, imgs[0].rgba) << "image " << i;
    size_t ink = 0;
    for (size_t i = 0; i < imgs[0].rgba.size(); i += 4) ink += imgs[0].rgba[i + 2] != 255;
    EXPECT_GT(ink, imgs[0].rgba.size() / 4 / 5);
  }
}

// The sort-last renderer keeps each brick's tet set-up across frames: a
// periodic brick's kept set-up holds its tets' copies, so frames through
// one session (the second round finds them kept) equal separate renders.
TEST(PeriodicRender, SessionFramesEqualSeparateRenders) {
  TempDir d;
  const std::string store = fcc_store(d, 40);
  auto st = Store::open(store);
  ASSERT_GT(st->bricks().size(), 2u);
  std::vector<Scene> frames;
  frames.push_back(ortho_scene(80, 64, {47, -29, 35}, {9.1, 8.9, 9.05}));
  frames.push_back(ortho_scene(72, 60, {-33, 47, -29}, {9.0, 9.1, 8.95}));
  frames[1].orthographic = false;
  for (RenderMode mode : {RenderMode::VolumeSurface, RenderMode::Xray}) {
    SCOPED_TRACE(to_string(mode));
    const Scene first = homogeneous(frames[0], mode);
    CpuRenderSession session(*st, first, 1ull << 30);
    for (int round = 0; round < 2; ++round)
      for (size_t i = 0; i < frames.size(); ++i) {
        const Scene f = homogeneous(frames[i], mode);
        RgbaImage got;
        got.width = f.width;
        got.height = f.height;
        session.render(f, [&](const uint8_t* rgba, int rows) {
          got.rgba.insert(got.rgba.end(), rgba, rgba + size_t(rows) * size_t(f.width) * 4);
        });
        EXPECT_TRUE(got.rgba == render(store, f).rgba) << "round " << round << " frame " << i;
      }
  }
}

}  // namespace
}  // namespace mvis
