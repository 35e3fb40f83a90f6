// The GL modes through OSMesa: the surface silhouette against the projected
// surface triangles (and against the CPU renderer's image of the same
// scene), the cut face, weighted blended transparency against its closed
// form, atoms at their projected positions in their species colours,
// tiles beyond the GL tile size, and thread-count independence.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "io/defects.h"
#include "io/mesh.h"
#include "io/png.h"
#include "render/scene.h"
#include "io/store.h"
#include "render/camera.h"
#include "render/cpu_render.h"
#include "tests/render_util.h"
#include "tests/test_util.h"

namespace mvis {
namespace {

using test::cube_atoms;
using test::hull_store;
using test::render;
using test::run_mvis;
using test::TempDir;

bool is_background(const uint8_t* p) { return p[0] == 255 && p[1] == 255 && p[2] == 255; }

/// Pixels whose centre lies inside the projection of some surface triangle.
std::vector<uint8_t> projected_mask(const std::string& store_path, const Camera& cam, int w, int h) {
  const Mesh mesh = read_mesh(store_path);
  auto st = Store::open(store_path);
  AtomBatch b;
  st->read_atoms(0, st->meta().atoms, b);
  std::vector<uint8_t> mask(size_t(w * h), 0);
  for (const auto& t : mesh.triangles) {
    Vec3 p[3];
    for (int k = 0; k < 3; ++k) p[k] = cam.project(b.pos(size_t(t[size_t(k)])), w, h);
    const double area = (p[1][0] - p[0][0]) * (p[2][1] - p[0][1]) - (p[2][0] - p[0][0]) * (p[1][1] - p[0][1]);
    if (area == 0) continue;
    const int x0 = std::max(0, int(std::floor(std::min({p[0][0], p[1][0], p[2][0]}))));
    const int x1 = std::min(w - 1, int(std::ceil(std::max({p[0][0], p[1][0], p[2][0]}))));
    const int y0 = std::max(0, int(std::floor(std::min({p[0][1], p[1][1], p[2][1]}))));
    const int y1 = std::min(h - 1, int(std::ceil(std::max({p[0][1], p[1][1], p[2][1]}))));
    for (int y = y0; y <= y1; ++y)
      for (int x = x0; x <= x1; ++x) {
        const double cx = x + 0.5, cy = y + 0.5;
        double e[3];
        for (int k = 0; k < 3; ++k) {
          const Vec3& a = p[k];
          const Vec3& c = p[(k + 1) % 3];
          e[k] = ((c[0] - a[0]) * (cy - a[1]) - (cx - a[0]) * (c[1] - a[1])) * (area > 0 ? 1 : -1);
        }
        if (e[0] >= 0 && e[1] >= 0 && e[2] >= 0) mask[size_t(y * w + x)] = 1;
      }
  }
  return mask;
}

/// Pixels of `img` that differ from `mask` and are not next to an edge of
/// `mask` (rasterisation rules may decide a pixel the edge passes through
/// either way).
size_t mismatches_off_edges(const RgbaImage& img, const std::vector<uint8_t>& mask, size_t& inside) {
  size_t bad = 0;
  inside = 0;
  const int w = img.width, h = img.height;
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      const bool m = mask[size_t(y * w + x)] != 0;
      bool edge = false;
      for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx) {
          const int xx = std::clamp(x + dx, 0, w - 1), yy = std::clamp(y + dy, 0, h - 1);
          edge = edge || (mask[size_t(yy * w + xx)] != 0) != m;
        }
      inside += m && !edge;
      if (!edge && m == is_background(img.pixel(x, y))) ++bad;
    }
  return bad;
}

Scene base_scene(RenderMode mode, int w, int h) {
  Scene s;
  s.mode = mode;
  s.width = w;
  s.height = h;
  s.legend = false;
  s.surface_opacity = 1;
  s.specular = 0;  // no highlight can saturate to the white background
  s.eye = Vec3{45, -28, 31};
  s.target = Vec3{5.2, 4.7, 5.1};
  s.up = Vec3{0, 0, 1};
  return s;
}

TEST(GlRender, SurfaceSilhouetteIsTheProjectedTrianglesAndMatchesTheCpuImage) {
  TempDir d;
  // a sphere of atoms: a silhouette with edges at every angle
  std::vector<Vec3> atoms;
  for (int i = 0; i < 1500; ++i) {
    const double z = 1 - (2 * i + 1.0) / 1500, rho = std::sqrt(1 - z * z), phi = i * 2.399963229728653;
    atoms.push_back({5 + 6 * rho * std::cos(phi), 5 + 6 * rho * std::sin(phi), 5 + 6 * z});
  }
  const std::string store = hull_store(d, "ball", atoms);
  auto st = Store::open(store);
  for (bool ortho : {false, true}) {
    SCOPED_TRACE(ortho ? "orthographic" : "perspective");
    Scene s = base_scene(RenderMode::Surface, 160, 120);
    s.orthographic = ortho;
    const Camera cam = scene_camera(s, st->meta().bounds.lo, st->meta().bounds.hi);
    const RgbaImage gl = render(store, s);
    const auto mask = projected_mask(store, cam, s.width, s.height);
    size_t inside = 0;
    EXPECT_EQ(mismatches_off_edges(gl, mask, inside), 0u);
    EXPECT_GT(inside, 1000u);
    // the CPU volume+surface image of the same scene covers the same pixels
    Scene cpu = s;
    cpu.mode = RenderMode::VolumeSurface;
    cpu.color_by = test::kScalarQ;
    cpu.colormap_entries = {{0, 0.2, 0.2, 0.2, 0.3}, {2, 0.2, 0.2, 0.2, 0.3}};
    const RgbaImage ci = render(store, cpu);
    size_t differ = 0, inside_cpu = 0;
    EXPECT_EQ(mismatches_off_edges(ci, mask, inside_cpu), 0u);
    for (int y = 0; y < s.height; ++y)
      for (int x = 0; x < s.width; ++x) differ += is_background(gl.pixel(x, y)) != is_background(ci.pixel(x, y));
    EXPECT_LE(differ, size_t(2 * (s.width + s.height))) << "GL and CPU silhouettes line up";
  }
}

TEST(GlRender, TilesBeyondTheGlTileSizeAndOneOrTwoThreads) {
  TempDir d;
  const std::string store = hull_store(d, "cube", cube_atoms(10, 1.0));
  auto st = Store::open(store);
  Scene s = base_scene(RenderMode::Surface, 4300, 90);  // two tiles across (4096 + 204)
  s.fov = 8;
  const Camera cam = scene_camera(s, st->meta().bounds.lo, st->meta().bounds.hi);
  const RgbaImage img = render(store, s);
  size_t inside = 0;
  EXPECT_EQ(mismatches_off_edges(img, projected_mask(store, cam, s.width, s.height), inside), 0u);
  EXPECT_GT(inside, 1000u);
  // the same image from 1 and 2 rasteriser threads, both GL modes
  for (const char* mode : {"surface", "atoms", "volume"}) {
    SCOPED_TRACE(mode);
    const std::string a = d.file(std::string(mode) + "1.png"), b = d.file(std::string(mode) + "2.png");
    const std::string colour = std::string(mode) == "volume" ? "--color-by q" : "";
    ASSERT_EQ(run_mvis(fmt::format("--threads 1 render {} -o {} --mode {} --size 200x150 {}", store, a, mode, colour)).code, 0);
    ASSERT_EQ(run_mvis(fmt::format("--threads 2 render {} -o {} --mode {} --size 200x150 {}", store, b, mode, colour)).code, 0);
    EXPECT_EQ(read_png(a).rgba, read_png(b).rgba);
  }
}

TEST(GlRender, TranslucentSurfaceFollowsItsClosedFormAndCutsShowTheirFace) {
  TempDir d;
  const std::string store = hull_store(d, "cube", cube_atoms(10, 1.0));
  auto st = Store::open(store);
  Scene s = base_scene(RenderMode::Surface, 120, 100);
  s.orthographic = true;
  const Camera cam = scene_camera(s, st->meta().bounds.lo, st->meta().bounds.hi);
  const auto mask = projected_mask(store, cam, s.width, s.height);
  {  // unlit (ambient 1): two layers of opacity a over white give c (1 - (1-a)^2) + (1-a)^2
    Scene t = s;
    t.surface_opacity = 0.3;
    t.ambient = 1;
    t.diffuse = 0;
    t.specular = 0;
    t.surface_color = {0.2f, 0.4f, 0.8f};
    const RgbaImage img = render(store, t);
    const double keep = (1 - 0.3) * (1 - 0.3);
    size_t checked = 0;
    for (int y = 1; y + 1 < t.height; ++y)
      for (int x = 1; x + 1 < t.width; ++x) {
        bool interior = true;
        for (int dy = -1; dy <= 1; ++dy)
          for (int dx = -1; dx <= 1; ++dx) interior = interior && mask[size_t((y + dy) * t.width + x + dx)];
        if (!interior) continue;
        ++checked;
        for (int k = 0; k < 3; ++k)
          ASSERT_NEAR(img.pixel(x, y)[k] / 255.0, t.surface_color[size_t(k)] * (1 - keep) + keep, 1.5 / 255) << x << "," << y;
      }
    EXPECT_GT(checked, 2000u);
  }
  {  // opaque, cut at x = 5 (keeping x <= 5): the cut face is lit with the plane's normal
    Scene c = s;
    c.specular = 0;
    c.lights = {{-0.4, 0.6, 1.0}, {0.7, -0.2, 0.5}};  // two lights: their diffuse terms add
    c.cuts = {{{5, 0, 0}, {1, 0, 0}}};
    c.eye = Vec3{40, 31, 23};
    c.target = Vec3{5.1, 4.9, 5.05};
    const Camera cc = scene_camera(c, st->meta().bounds.lo, st->meta().bounds.hi);
    const RgbaImage img = render(store, c);
    const Mat4 v = cc.view();
    const Vec3 n_eye{v[0], v[4], v[8]};  // the eye-space image of the world x axis
    double ndl = 0;
    for (const Vec3& l : c.lights) ndl += std::max(0.0, dot(n_eye, normalized(l)));
    size_t cap = 0;
    const Vec3 f = cc.forward(), side = normalized(cross(f, cc.up)), up = cross(side, f);
    for (int y = 0; y < c.height; ++y)
      for (int x = 0; x < c.width; ++x) {
        // the pixel's ray meets the plane x = 5 inside the cube's face
        const double th = cc.ortho_height / 2, tw = th * c.width / c.height;
        const Vec3 o = cc.eye + (tw * (2 * (x + 0.5) / c.width - 1)) * side + (th * (1 - 2 * (y + 0.5) / c.height)) * up;
        const Vec3 hit = o + ((5 - o[0]) / f[0]) * f;
        if (hit[1] < 0.6 || hit[1] > 9.4 || hit[2] < 0.6 || hit[2] > 9.4) continue;
        ++cap;
        for (int k = 0; k < 3; ++k)
          ASSERT_NEAR(img.pixel(x, y)[k], std::min(1.0, c.surface_color[size_t(k)] * (c.ambient + c.diffuse * ndl)) * 255, 2.0)
              << x << "," << y;
      }
    EXPECT_GT(cap, 500u);
  }
}

TEST(GlRender, SparseAtomsAppearAtTheirPositionsInTheirSpeciesColours) {
  TempDir d;
  // 40 atoms of three elements, far apart
  const char* names[3] = {"Cu", "O", "Si"};
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> u(0, 40);
  std::vector<std::pair<Vec3, int>> atoms;
  while (atoms.size() < 24) {
    const Vec3 p{u(rng), u(rng), u(rng)};
    bool far = true;
    for (const auto& a : atoms) far = far && norm(a.first - p) > 12;
    if (far) atoms.push_back({p, int(atoms.size() % 3)});
  }
  std::string s = fmt::format("ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n{}\nITEM: BOX BOUNDS ff ff ff\n-5 45\n-5 45\n-5 45\n"
                              "ITEM: ATOMS id element x y z\n",
                              atoms.size());
  for (size_t i = 0; i < atoms.size(); ++i)
    s += fmt::format("{} {} {} {} {}\n", i + 1, names[atoms[i].second], atoms[i].first[0], atoms[i].first[1], atoms[i].first[2]);
  test::write_file(d.file("a.dump"), s);
  ASSERT_EQ(run_mvis(fmt::format("import {} -o {}", d.file("a.dump"), d.file("a.h5"))).code, 0);  // no prep needed
  auto st = Store::open(d.file("a.h5"));
  Scene sc = base_scene(RenderMode::Atoms, 600, 600);
  sc.orthographic = true;
  sc.radius_scale = 2.5;
  sc.eye = Vec3{110, 70, 90};
  sc.target = Vec3{20, 20, 20};
  const Camera cam = scene_camera(sc, st->meta().bounds.lo, st->meta().bounds.hi);
  const RgbaImage img = render(d.file("a.h5"), sc);
  const double ndl = normalized(sc.lights[0])[2];  // the sphere's centre faces the eye: n = +z in eye space
  const double px_per_a = sc.height / cam.ortho_height;
  size_t checked = 0;
  for (const auto& [p, sp] : atoms) {
    const Vec3 q = cam.project(p, sc.width, sc.height);
    const int x = int(q[0]), y = int(q[1]);
    bool alone = true;  // no other atom near it on screen
    for (const auto& other : atoms) {
      const Vec3 o = cam.project(other.first, sc.width, sc.height);
      // the largest radius here is Cu's 1.32 A
      if (&other.first != &p && std::hypot(o[0] - q[0], o[1] - q[1]) < 2.5 * 1.32 * sc.radius_scale * px_per_a) alone = false;
    }
    if (!alone) continue;
    ++checked;
    const Species& species = st->meta().species[size_t(*st->meta().species.find(names[sp]))];
    SCOPED_TRACE(fmt::format("{} at pixel {},{}", names[sp], x, y));
    // the nearest atom to the eye wins where two overlap on screen; these are far apart
    for (int k = 0; k < 3; ++k)
      EXPECT_NEAR(img.pixel(x, y)[k], std::min(1.0, species.color[size_t(k)] * (sc.ambient + sc.diffuse * ndl)) * 255, 6);
    // its radius: inside at 0.8 r, background at 1.3 r (clear of the others)
    const double r = species.radius * sc.radius_scale * px_per_a;
    EXPECT_FALSE(is_background(img.pixel(std::min(sc.width - 1, int(q[0] + 0.8 * r)), y)));
    EXPECT_TRUE(is_background(img.pixel(std::min(sc.width - 1, int(q[0] + 1.3 * r + 1)), y)));
  }
  EXPECT_GE(checked, 8u);
  // the legend lists the species (it draws into the top-left corner)
  Scene with_legend = sc;
  with_legend.legend = true;
  EXPECT_NE(render(d.file("a.h5"), with_legend).rgba, img.rgba);
}

TEST(GlRender, CommandErrors) {
  TempDir d;
  const std::string store = d.file("raw.h5");
  ASSERT_EQ(run_mvis(fmt::format("gen fcc --atoms 500 -o {}", d.file("f.dump"))).code, 0);
  ASSERT_EQ(run_mvis(fmt::format("import {} -o {}", d.file("f.dump"), store)).code, 0);
  auto one_line = [](const test::RunResult& r, int code, const std::string& needle) {
    EXPECT_EQ(r.code, code) << r.err;
    EXPECT_EQ(test::count_lines(r.err), 1u) << r.err;
    EXPECT_NE(r.err.find(needle), std::string::npos) << r.err;
  };
  one_line(run_mvis(fmt::format("render {} -o {} --mode surface", store, d.file("x.png"))), 2, "mvis prep");
  one_line(run_mvis(fmt::format("render {} -o {} --mode volume", store, d.file("x.png"))), 2, "mvis prep");
  test::write_file(d.file("s.toml"), "[image]\nmode = \"atoms\"\n[atoms]\nclean_opacity = 0.2\n");
  one_line(run_mvis(fmt::format("render {} -o {} --scene {}", store, d.file("x.png"), d.file("s.toml"))), 2, "--crystal");
  test::write_file(d.file("t.toml"), "[atoms]\nradius_scale = -1\n");
  one_line(run_mvis(fmt::format("render {} -o {} --scene {}", store, d.file("x.png"), d.file("t.toml"))), 2,
           "atoms.radius_scale");
  // no GL library: one line, exit 3, no image; the CPU modes still work
  one_line(run_mvis(fmt::format("render {} -o {} --mode atoms", store, d.file("x.png")), "MVIS_OSMESA=/nonexistent/libOSMesa.so"),
           3, "no GL context");
  EXPECT_FALSE(std::filesystem::exists(d.file("x.png")));
  EXPECT_FALSE(std::filesystem::exists(d.file("x.png.tmp")));
  EXPECT_EQ(run_mvis(fmt::format("render {} -o {} --mode atoms --size 64x48", store, d.file("ok.png"))).code, 0);
}

}  // namespace
}  // namespace mvis

namespace mvis {
namespace {

TEST(GlRender, TranslucentCleanAtomsLetTheDefectiveOnesShow) {
  TempDir d;
  ASSERT_EQ(run_mvis(fmt::format("gen diamond-vacancy --atoms 4000 -o {}", d.file("s.dump"))).code, 0);
  ASSERT_EQ(run_mvis(fmt::format("import {0} -o {1} --crystal {0}.crystal.toml", d.file("s.dump"), d.file("s.h5"))).code, 0);
  ASSERT_EQ(run_mvis(fmt::format("prep {}", d.file("s.h5"))).code, 0);
  const Defects def = read_defects(d.file("s.h5"));
  Scene s = base_scene(RenderMode::Atoms, 240, 200);
  s.eye = Vec3{60, 45, 50};
  s.target = Vec3{7, 7, 7};
  auto count = [&](const RgbaImage& img) {
    size_t n = 0;
    for (int y = 0; y < img.height; ++y)
      for (int x = 0; x < img.width; ++x) n += !is_background(img.pixel(x, y));
    return n;
  };
  const size_t all = count(render(d.file("s.h5"), s));
  s.clean_opacity = 0;  // only the defective atoms remain
  const RgbaImage defective = render(d.file("s.h5"), s);
  s.clean_opacity = 0.25;
  const RgbaImage translucent = render(d.file("s.h5"), s);
  size_t flagged = 0;
  for (float v : def.scalar) flagged += v > s.defect_threshold;
  ASSERT_GT(flagged, 0u);
  ASSERT_LT(flagged, def.scalar.size());
  EXPECT_GT(count(defective), 0u);
  EXPECT_LT(count(defective), all);
  EXPECT_EQ(count(translucent), all);  // the translucent atoms still cover their pixels
  EXPECT_NE(translucent.rgba, defective.rgba);
  // every pixel a defective atom covers stays covered when the clean
  // atoms are translucent (drawn after it, depth-tested, not occluding it)
  size_t seen = 0;
  for (int y = 0; y < s.height; ++y)
    for (int x = 0; x < s.width; ++x)
      if (!is_background(defective.pixel(x, y))) {
        ++seen;
        EXPECT_FALSE(is_background(translucent.pixel(x, y)));
      }
  EXPECT_GT(seen, 50u);
}

}  // namespace
}  // namespace mvis

namespace mvis {
namespace {

double rgb_rmse(const RgbaImage& a, const RgbaImage& b) {
  double sq = 0;
  size_t n = 0;
  for (size_t i = 0; i < a.rgba.size(); ++i)
    if (i % 4 != 3) {
      const double d = (a.rgba[i] - b.rgba[i]) / 255.0;
      sq += d * d;
      ++n;
    }
  return std::sqrt(sq / double(n));
}

/// The GL volume tests' scene: 160x120, no legend, a translucent base
/// colour of opacity `base_opacity` and the positional colour.
Scene volume_scene(bool ortho, float base_opacity) {
  Scene s;
  s.mode = RenderMode::Volume;
  s.width = 160;
  s.height = 120;
  s.azimuth = 25;
  s.legend = false;
  s.orthographic = ortho;
  s.base_color = {0.2f, 0.25f, 0.35f, base_opacity};
  s.positional_color = {0.8f, 0.6f, 0.0f, 0.2f};
  return s;
}

TEST(GlRender, ProjectedTetrahedraAgreeWithTheCpuVolume) {
  TempDir d;
  ASSERT_EQ(run_mvis(fmt::format("gen cu-line-defect --atoms 6000 -o {}", d.file("c.dump"))).code, 0);
  ASSERT_EQ(run_mvis(fmt::format("import {0} -o {1} --crystal {0}.crystal.toml", d.file("c.dump"), d.file("c.h5"))).code, 0);
  ASSERT_EQ(run_mvis(fmt::format("prep {}", d.file("c.h5"))).code, 0);
  for (const char* colour : {"defects", "defect_scalar", "species"}) {
    SCOPED_TRACE(colour);
    for (bool ortho : {false, true}) {
      Scene s = volume_scene(ortho, 0.01f);
      s.color_by = colour;
      const RgbaImage gl = render(d.file("c.h5"), s);
      Scene cpu = s;
      cpu.mode = RenderMode::VolumeSurface;
      cpu.surface = false;
      const RgbaImage ci = render(d.file("c.h5"), cpu);
      const double e = rgb_rmse(gl, ci);
      std::printf("%s %s: RMSE GL volume vs CPU volume %.4f\n", colour, ortho ? "ortho" : "perspective", e);
      EXPECT_LE(e, 0.002);  // a float target: no 8-bit rounding after each tet
      EXPECT_GT(rgb_rmse(ci, RgbaImage{s.width, s.height, std::vector<uint8_t>(ci.rgba.size(), 255)}), 0.03);
    }
  }
}

// The GL volume streams brick boxes back to front, each clipping its tets'
// segments to the box: 7 bricks give the one-brick image (a tet drawn whole
// by each box it reaches would count twice), and a --mem too small to hold
// the tets (each box read again when drawn) gives the same bytes, or
// within 1/255 when boxes must be split to fit.
TEST(GlRender, VolumeDrawsBrickBoxesBackToFrontWithinMem) {
  TempDir d;
  ASSERT_EQ(run_mvis(fmt::format("gen cu-line-defect --atoms 6000 -o {}", d.file("c.dump"))).code, 0);
  for (const char* name : {"one", "seven"}) {
    const std::string bricks = std::string(name) == "one" ? "" : " --brick-atoms 900";
    ASSERT_EQ(run_mvis(fmt::format("import {0} -o {1} --crystal {0}.crystal.toml{2}", d.file("c.dump"),
                                   d.file(std::string(name) + ".h5"), bricks))
                  .code,
              0);
    ASSERT_EQ(run_mvis(fmt::format("prep {}", d.file(std::string(name) + ".h5"))).code, 0);
  }
  ASSERT_EQ(Store::open(d.file("one.h5"))->bricks().size(), 1u);
  ASSERT_GE(Store::open(d.file("seven.h5"))->bricks().size(), 5u);
  MeshInfo mi;
  ASSERT_TRUE(read_mesh_info(*Store::open(d.file("seven.h5")), mi));
  for (bool ortho : {false, true}) {
    SCOPED_TRACE(ortho ? "ortho" : "perspective");
    const Scene s = volume_scene(ortho, 0.05f);
    const RgbaImage one = render(d.file("one.h5"), s), seven = render(d.file("seven.h5"), s);
    // 16 MiB: 3/8 of it holds under the mesh's tets (512 bytes each), so
    // each box is read again when drawn, whole
    ASSERT_GT(mi.tets * 512, 6u << 20);
    const RgbaImage streamed = render(d.file("seven.h5"), s, 16u << 20);
    Scene cpu = s;
    cpu.mode = RenderMode::VolumeSurface;
    cpu.surface = false;
    const RgbaImage ci = render(d.file("seven.h5"), cpu);
    std::printf("RMSE GL 7 bricks vs 1 brick %.5f, vs CPU %.5f\n", rgb_rmse(seven, one), rgb_rmse(seven, ci));
    EXPECT_LE(rgb_rmse(seven, one), 0.002);
    EXPECT_LE(rgb_rmse(seven, ci), 0.002);
    EXPECT_TRUE(streamed.rgba == seven.rgba);
    // 1 MiB: boxes split in halves until their tets fit; a tet cut by a
    // split integrates in two pieces, which may round differently
    const RgbaImage split = render(d.file("seven.h5"), s, 1u << 20);
    int most = 0;
    for (size_t i = 0; i < split.rgba.size(); ++i) most = std::max(most, std::abs(int(split.rgba[i]) - int(seven.rgba[i])));
    EXPECT_LE(most, 1);
    EXPECT_LE(rgb_rmse(split, seven), 0.0005);
    EXPECT_GT(rgb_rmse(ci, RgbaImage{s.width, s.height, std::vector<uint8_t>(ci.rgba.size(), 255)}), 0.05);
  }
}

}  // namespace
}  // namespace mvis
