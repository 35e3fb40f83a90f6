// The CPU renderer (volume+surface cell projection, XRAY) against closed
// forms and an independent dense ray marcher, and its invariance to the
// brick layout, the band height and the thread count.
#include <gtest/gtest.h>
#include <OpenEXR/ImfChannelList.h>
#include <OpenEXR/ImfFrameBuffer.h>
#include <OpenEXR/ImfHeader.h>
#include <OpenEXR/ImfInputFile.h>
#include <tbb/global_control.h>

#include <cmath>
#include <map>
#include <random>

#include <sys/resource.h>

#include "io/defects.h"
#include "io/mesh.h"
#include "io/png.h"
#include "render/scene.h"
#include "io/store.h"
#include "render/cpu_render.h"
#include "render/legend.h"
#include "render/transfer.h"
#include "render/vertex_source.h"
#include "tests/render_util.h"
#include "tests/test_util.h"

namespace mvis {
namespace {

using test::cube_atoms;
using test::hull_store;
using test::kScalarQ;
using test::render;
using test::run_mvis;
using test::TempDir;

using test::ortho_ray;
using test::Ray;

/// Exact chord of a ray through the box [lo, hi] (slab method).
double chord_box(const Ray& r, const Vec3& lo, const Vec3& hi) {
  double t0 = -1e300, t1 = 1e300;
  for (int k = 0; k < 3; ++k) {
    if (r.d[k] == 0) {
      if (r.o[k] < lo[k] || r.o[k] > hi[k]) return 0;
      continue;
    }
    double a = (lo[k] - r.o[k]) / r.d[k], b = (hi[k] - r.o[k]) / r.d[k];
    if (a > b) std::swap(a, b);
    t0 = std::max(t0, a);
    t1 = std::min(t1, b);
  }
  return std::max(0.0, t1 - t0);
}

double chord_sphere(const Ray& r, const Vec3& c, double radius) {
  const Vec3 oc = r.o - c;
  const double b = dot(oc, r.d), q = dot(oc, oc) - radius * radius;
  const double disc = b * b - q;
  return disc > 0 ? 2 * std::sqrt(disc) : 0;
}

Scene ortho_scene(int w, int h) {
  Scene s;
  s.width = w;
  s.height = h;
  s.orthographic = true;
  s.legend = false;
  s.background = {1, 1, 1};
  s.xray_color = {0, 0, 0};
  return s;
}


TEST(CpuRender, XrayPathLengthThroughACubeIsExact) {
  TempDir d;
  const double side = 10;
  const std::string store = hull_store(d, "cube", cube_atoms(10, 1.0));
  Scene s = ortho_scene(96, 80);
  s.mode = RenderMode::Xray;
  // a view along no symmetry axis, so no ray runs along a face or an edge
  s.eye = Vec3{40, 31, 23};
  s.target = Vec3{5.1, 4.9, 5.05};
  s.up = Vec3{0, 0, 1};
  s.xray_max = 20;
  auto st = Store::open(store);
  const Camera cam = scene_camera(s, st->meta().bounds.lo, st->meta().bounds.hi);
  const RgbaImage img = render(store, s);
  size_t inside = 0;
  double worst = 0;
  for (int y = 0; y < s.height; ++y)
    for (int x = 0; x < s.width; ++x) {
      const Ray r = ortho_ray(cam, x, y, s.width, s.height);
      if (x == 7 && y == 9) {  // the test's ray is the renderer's: the camera projects it to the pixel centre
        const Vec3 p = cam.project(r.o + 20.0 * r.d, s.width, s.height);
        ASSERT_NEAR(p[0], x + 0.5, 1e-9);
        ASSERT_NEAR(p[1], y + 0.5, 1e-9);
      }
      const double exact = chord_box(r, {0, 0, 0}, {side, side, side});
      const double got = (255 - img.pixel(x, y)[0]) / 255.0 * s.xray_max;  // white -> black, linear
      worst = std::max(worst, std::fabs(got - exact));
      inside += exact > 0;
    }
  EXPECT_GT(inside, size_t(s.width * s.height / 5));
  EXPECT_LE(worst, 0.5 / 255 * s.xray_max + 1e-9) << "8-bit quantisation is the only error";
}

TEST(CpuRender, XrayPathLengthThroughASphereAndBeerLambert) {
  TempDir d;
  // atoms on a sphere of radius 10 (Fibonacci points) and inside it: the
  // hull's facets lie within 0.01 A of the sphere
  const double radius = 10;
  std::vector<Vec3> atoms;
  const int n = 3000;
  for (int i = 0; i < n; ++i) {
    const double z = 1 - (2 * i + 1.0) / n, rho = std::sqrt(1 - z * z), phi = i * 2.399963229728653;
    atoms.push_back({radius * rho * std::cos(phi), radius * rho * std::sin(phi), radius * z});
  }
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> u(-5, 5);  // inside: |p| <= 8.7
  for (int i = 0; i < 500; ++i) atoms.push_back({u(rng), u(rng), u(rng)});
  const std::string store = hull_store(d, "sphere", atoms);
  for (const XrayMap map : {XrayMap::Linear, XrayMap::BeerLambert}) {
    SCOPED_TRACE(to_string(map));
    Scene s = ortho_scene(64, 64);
    s.mode = RenderMode::Xray;
    s.xray_map = map;
    s.xray_mu = 0.08;
    s.xray_max = 20;
    s.eye = Vec3{30, 20, 10};
    s.target = Vec3{0, 0, 0};
    s.up = Vec3{0, 0, 1};
    auto st = Store::open(store);
    const Camera cam = scene_camera(s, st->meta().bounds.lo, st->meta().bounds.hi);
    const RgbaImage img = render(store, s);
    double sq = 0, worst = 0;
    size_t count = 0;
    for (int y = 0; y < s.height; ++y)
      for (int x = 0; x < s.width; ++x) {
        const Ray r = ortho_ray(cam, x, y, s.width, s.height);
        const double exact = chord_sphere(r, {0, 0, 0}, radius);
        const double expect = map == XrayMap::Linear ? exact / s.xray_max : 1 - std::exp(-s.xray_mu * exact);
        const double got = (255 - img.pixel(x, y)[0]) / 255.0;
        if (exact < 2) continue;  // the silhouette: facets cut the sphere's rim
        sq += (got - expect) * (got - expect);
        worst = std::max(worst, std::fabs(got - expect));
        ++count;
      }
    ASSERT_GT(count, 900u);
    EXPECT_LE(std::sqrt(sq / double(count)), 0.004);
    EXPECT_LE(worst, 0.012);
  }
}

TEST(CpuRender, HomogeneousVolumeFollowsBeerLambert) {
  TempDir d;
  const std::string store = hull_store(d, "cube", cube_atoms(8, 1.25), 1.0);
  // one colour and opacity per A whatever the scalar: emission-absorption
  // gives colour * (1 - exp(-tau L)) over a black background
  Scene s = ortho_scene(80, 64);
  s.surface = false;
  s.background = {0, 0, 0};
  s.color_by = kScalarQ;
  const double a = 0.05;
  s.colormap_entries = {{0, 0.9, 0.6, 0.3, a}, {2, 0.9, 0.6, 0.3, a}};
  s.eye = Vec3{-25, 33, 19};
  s.target = Vec3{5, 5, 5};
  s.up = Vec3{0, 0, 1};
  auto st = Store::open(store);
  const Camera cam = scene_camera(s, st->meta().bounds.lo, st->meta().bounds.hi);
  const RgbaImage img = render(store, s);
  const double tau = -std::log(1 - a);
  double worst = 0;
  size_t inside = 0;
  for (int y = 0; y < s.height; ++y)
    for (int x = 0; x < s.width; ++x) {
      const double len = chord_box(ortho_ray(cam, x, y, s.width, s.height), {0, 0, 0}, {10, 10, 10});
      inside += len > 0;
      const double opacity = 1 - std::exp(-tau * len);
      for (int k = 0; k < 3; ++k) {
        const double expect = s.colormap_entries[0][size_t(k) + 1] * opacity;
        worst = std::max(worst, std::fabs(img.pixel(x, y)[k] / 255.0 - expect));
      }
    }
  EXPECT_GT(inside, 1000u);
  EXPECT_LE(worst, 0.5 / 255 + 1e-6);
}

TEST(CpuRender, CutPlanesClipTheVolumeAndShowTheCutFace) {
  TempDir d;
  const std::string store = hull_store(d, "cube", cube_atoms(8, 1.25), 1.0);
  auto st = Store::open(store);
  Scene s = ortho_scene(80, 64);
  s.eye = Vec3{40, 31, 23};
  s.target = Vec3{5.1, 4.9, 5.05};
  s.up = Vec3{0, 0, 1};
  s.cuts = {{{5, 0, 0}, {1, 0, 0}}};  // keeps x <= 5, the half facing away from the camera
  const Camera cam = scene_camera(s, st->meta().bounds.lo, st->meta().bounds.hi);
  const Vec3 kept_hi{5, 10, 10};
  {  // XRAY: the path inside the kept half only
    Scene x = s;
    x.mode = RenderMode::Xray;
    x.xray_max = 20;
    const RgbaImage img = render(store, x);
    double worst = 0;
    for (int y = 0; y < x.height; ++y)
      for (int px = 0; px < x.width; ++px) {
        const double exact = chord_box(ortho_ray(cam, px, y, x.width, x.height), {0, 0, 0}, kept_hi);
        worst = std::max(worst, std::fabs((255 - img.pixel(px, y)[0]) / 255.0 * x.xray_max - exact));
      }
    EXPECT_LE(worst, 0.5 / 255 * x.xray_max + 1e-9);
  }
  {  // a homogeneous volume: Beer-Lambert over the kept half
    Scene v = s;
    v.surface = false;
    v.background = {0, 0, 0};
    v.color_by = kScalarQ;
    v.colormap_entries = {{0, 0.9, 0.6, 0.3, 0.05}, {2, 0.9, 0.6, 0.3, 0.05}};
    const RgbaImage img = render(store, v);
    double worst = 0;
    for (int y = 0; y < v.height; ++y)
      for (int px = 0; px < v.width; ++px) {
        const double len = chord_box(ortho_ray(cam, px, y, v.width, v.height), {0, 0, 0}, kept_hi);
        worst = std::max(worst, std::fabs(img.pixel(px, y)[0] / 255.0 - 0.9 * (1 - std::exp(std::log(0.95) * len))));
      }
    EXPECT_LE(worst, 0.5 / 255 + 1e-6);
  }
  {  // an opaque, unlit-specular surface: the cut face x = 5 shows with its own normal
    Scene o = s;
    o.surface_opacity = 1;
    o.specular = 0;
    o.color_by = kScalarQ;
    o.lights = {{-0.4, 0.6, 1.0}, {0.7, -0.2, 0.5}};  // two lights: their diffuse terms add
    const RgbaImage img = render(store, o);
    const Vec3 f = cam.forward(), side = normalized(cross(f, cam.up)), up = cross(side, f);
    double shade = o.ambient;
    for (const Vec3& l : o.lights) {
      const Vec3 light = normalized(l[0] * side + l[1] * up - l[2] * f);
      shade += o.diffuse * std::max(0.0, light[0]);
    }
    size_t cap = 0;
    for (int y = 0; y < o.height; ++y)
      for (int px = 0; px < o.width; ++px) {
        const Ray r = ortho_ray(cam, px, y, o.width, o.height);
        const double t = (5 - r.o[0]) / r.d[0];
        const Vec3 hit = r.o + t * r.d;
        if (hit[1] < 0.5 || hit[1] > 9.5 || hit[2] < 0.5 || hit[2] > 9.5) continue;
        ++cap;
        for (int k = 0; k < 3; ++k)
          ASSERT_NEAR(img.pixel(px, y)[k], std::lround(std::min(1.0, o.surface_color[size_t(k)] * shade) * 255), 1)
              << px << "," << y;
      }
    EXPECT_GT(cap, 400u);
  }
}

TEST(CpuRender, ExrHoldsFloatColourAlphaAndDepth) {
  TempDir d;
  const std::string store = hull_store(d, "cube", cube_atoms(8, 1.25), 1.0);
  auto st = Store::open(store);
  Scene s = ortho_scene(64, 48);
  s.surface = false;
  s.color_by = kScalarQ;
  s.colormap_entries = {{0, 0.9, 0.6, 0.3, 0.05}, {2, 0.9, 0.6, 0.3, 0.05}};
  s.eye = Vec3{-25, 33, 19};
  s.target = Vec3{5, 5, 5};
  s.up = Vec3{0, 0, 1};
  test::write_file(d.file("s.toml"), s.to_toml());
  const std::string exr = d.file("a.exr");
  auto r = run_mvis(fmt::format("render {} -o {} --scene {} --exr {}", store, d.file("a.png"), d.file("s.toml"), exr));
  ASSERT_EQ(r.code, 0) << r.err;
  Imf::InputFile in(exr.c_str());
  const auto win = in.header().dataWindow();
  const int w = win.max.x - win.min.x + 1, h = win.max.y - win.min.y + 1;
  ASSERT_EQ(w, s.width);
  ASSERT_EQ(h, s.height);
  std::vector<float> ch[5];
  Imf::FrameBuffer fb;
  const char* names[5] = {"R", "G", "B", "A", "Z"};
  for (int k = 0; k < 5; ++k) {
    ch[k].resize(size_t(w * h));
    fb.insert(names[k], Imf::Slice(Imf::FLOAT, reinterpret_cast<char*>(ch[k].data()), sizeof(float), size_t(w) * sizeof(float)));
  }
  in.setFrameBuffer(fb);
  in.readPixels(win.min.y, win.max.y);
  const Camera cam = scene_camera(s, st->meta().bounds.lo, st->meta().bounds.hi);
  const double tau = -std::log(1 - 0.05);
  size_t inside = 0;
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      const Ray ray = ortho_ray(cam, x, y, w, h);
      const double len = chord_box(ray, {0, 0, 0}, {10, 10, 10});
      const size_t i = size_t(y * w + x);
      const double a = 1 - std::exp(-tau * len);
      ASSERT_NEAR(ch[3][i], a, 1e-5) << x << "," << y;
      ASSERT_NEAR(ch[0][i], 0.9 * a, 1e-5);
      ASSERT_NEAR(ch[2][i], 0.3 * a, 1e-5);
      if (len > 1e-6) {
        ++inside;
        // the entry point: the slab method's t0 along the unit ray
        double t0 = -1e300;
        for (int k = 0; k < 3; ++k)
          if (ray.d[k] != 0) t0 = std::max(t0, std::min((0 - ray.o[k]) / ray.d[k], (10 - ray.o[k]) / ray.d[k]));
        ASSERT_NEAR(ch[4][i], t0, 1e-3 * t0);
      } else {
        ASSERT_TRUE(std::isinf(ch[4][i]));
      }
    }
  EXPECT_GT(inside, 500u);
  // GL modes make no EXR; an existing EXR is kept
  EXPECT_EQ(run_mvis(fmt::format("render {} -o {} --mode surface --exr {}", store, d.file("b.png"), d.file("b.exr"))).code, 1);
  EXPECT_EQ(run_mvis(fmt::format("render {} -o {} --scene {} --exr {}", store, d.file("c.png"), d.file("s.toml"), exr)).code, 1);
}

/// An independent reference: march each ray in steps of `step` A through
/// the tets (found with a uniform grid), interpolating the vertex colours
/// of the defect formula, compositing front to back with each step's
/// opacity corrected for its length. Volume only.
RgbaImage reference_march(const std::string& store_path, const Scene& s, const Camera& cam, double step) {
  const Mesh mesh = read_mesh(store_path);
  const Defects def = read_defects(store_path);
  auto st = Store::open(store_path);
  AtomBatch b;
  st->read_atoms(0, st->meta().atoms, b);
  std::vector<Rgba> colour(b.size());
  for (size_t i = 0; i < b.size(); ++i) {
    const double p = def.positional_norm[i] * s.multipliers[0], e = def.extra_norm[i] * s.multipliers[1],
                 v = def.vacancy_norm[i] * s.multipliers[2];
    for (size_t k = 0; k < 4; ++k)
      colour[i][k] = float(std::clamp(s.base_color[k] + p * s.positional_color[k] + e * s.extra_color[k] + v * s.vacancy_color[k],
                                      0.0, k == 3 ? 0.999 : 1.0));
    colour[i][3] = float(-std::log(1 - colour[i][3]) * s.density);  // extinction, interpolated linearly (README)
  }
  const Vec3 lo = st->meta().bounds.lo, hi = st->meta().bounds.hi;
  const double cell = 2.0;
  int n[3];
  for (int k = 0; k < 3; ++k) n[k] = std::max(1, int(std::ceil((hi[k] - lo[k]) / cell)));
  std::vector<std::vector<uint32_t>> grid(size_t(n[0] * n[1] * n[2]));
  auto cell_of = [&](const Vec3& p, int k) { return std::clamp(int((p[k] - lo[k]) / cell), 0, n[k] - 1); };
  for (size_t t = 0; t < mesh.tets.size(); ++t) {
    int c0[3], c1[3];
    for (int k = 0; k < 3; ++k) {
      c0[k] = n[k];
      c1[k] = -1;
      for (int v = 0; v < 4; ++v) {
        const int c = cell_of(b.pos(size_t(mesh.tets[t][size_t(v)])), k);
        c0[k] = std::min(c0[k], c);
        c1[k] = std::max(c1[k], c);
      }
    }
    for (int i = c0[0]; i <= c1[0]; ++i)
      for (int j = c0[1]; j <= c1[1]; ++j)
        for (int k = c0[2]; k <= c1[2]; ++k) grid[size_t((i * n[1] + j) * n[2] + k)].push_back(uint32_t(t));
  }
  auto locate = [&](const Vec3& p, Rgba& out) {
    if (p[0] < lo[0] || p[1] < lo[1] || p[2] < lo[2] || p[0] > hi[0] || p[1] > hi[1] || p[2] > hi[2]) return false;
    for (uint32_t t : grid[size_t((cell_of(p, 0) * n[1] + cell_of(p, 1)) * n[2] + cell_of(p, 2))]) {
      const auto& tet = mesh.tets[t];
      const Vec3 p0 = b.pos(size_t(tet[0])), e1 = b.pos(size_t(tet[1])) - p0, e2 = b.pos(size_t(tet[2])) - p0,
                 e3 = b.pos(size_t(tet[3])) - p0;
      const double det = dot(e1, cross(e2, e3));
      const Vec3 q = p - p0;
      const double l1 = dot(q, cross(e2, e3)) / det, l2 = dot(e1, cross(q, e3)) / det, l3 = dot(e1, cross(e2, q)) / det;
      const double l0 = 1 - l1 - l2 - l3;
      if (l0 < -1e-12 || l1 < -1e-12 || l2 < -1e-12 || l3 < -1e-12) continue;
      const double w[4] = {l0, l1, l2, l3};
      out = {0, 0, 0, 0};
      for (int v = 0; v < 4; ++v)
        for (size_t k = 0; k < 4; ++k) out[k] += float(w[v] * colour[size_t(tet[size_t(v)])][k]);
      return true;
    }
    return false;
  };
  RgbaImage img;
  img.width = s.width;
  img.height = s.height;
  img.rgba.assign(size_t(s.width * s.height) * 4, 255);
  const double span = norm(hi - lo);
  for (int y = 0; y < s.height; ++y)
    for (int x = 0; x < s.width; ++x) {
      const Ray r = ortho_ray(cam, x, y, s.width, s.height);
      double acc[3] = {0, 0, 0}, trans = 1;
      const double t_mid = dot(0.5 * (lo + hi) - r.o, r.d);
      for (double t = t_mid - span / 2 + step / 2; t < t_mid + span / 2; t += step) {
        Rgba c;
        if (!locate(r.o + t * r.d, c)) continue;
        const double alpha = 1 - std::exp(-double(c[3]) * step);
        for (int k = 0; k < 3; ++k) acc[k] += trans * alpha * c[size_t(k)];
        trans *= 1 - alpha;
      }
      for (int k = 0; k < 3; ++k)
        img.pixel(x, y)[k] = uint8_t(std::lround(std::clamp(acc[k] + trans * s.background[size_t(k)], 0.0, 1.0) * 255));
    }
  return img;
}

double rmse(const RgbaImage& a, const RgbaImage& b) {
  double sq = 0;
  size_t n = 0;
  for (size_t i = 0; i < a.rgba.size(); ++i) {
    if (i % 4 == 3) continue;
    const double dd = (a.rgba[i] - b.rgba[i]) / 255.0;
    sq += dd * dd;
    ++n;
  }
  return std::sqrt(sq / double(n));
}

std::string defect_store(const TempDir& d, const std::string& sample, int atoms, int brick_atoms) {
  const std::string base = d.file(sample);
  if (!std::filesystem::exists(base + ".dump")) {
    auto g = run_mvis(fmt::format("gen {} --atoms {} -o {}.dump", sample, atoms, base));
    EXPECT_EQ(g.code, 0) << g.err;
  }
  const std::string store = fmt::format("{}-{}.h5", base, brick_atoms);
  auto i = run_mvis(fmt::format("import {0}.dump -o {1} --crystal {0}.dump.crystal.toml --brick-atoms {2} --force", base,
                                store, brick_atoms));
  EXPECT_EQ(i.code, 0) << i.err;
  auto p = run_mvis(fmt::format("prep {}", store));
  EXPECT_EQ(p.code, 0) << p.err;
  return store;
}

TEST(CpuRender, CellProjectionAgreesWithADenseRayMarcher) {
  TempDir d;
  for (const char* sample : {"diamond-vacancy", "cu-line-defect"}) {
    SCOPED_TRACE(sample);
    const std::string store = defect_store(d, sample, 5000, 100000);
    Scene s = ortho_scene(72, 56);
    s.surface = false;
    s.view = "iso";
    s.azimuth = 17;
    s.elevation = 9;
    // opaque enough that the defects matter: the paper's formula with
    // stronger colours
    s.base_color = {0.2f, 0.25f, 0.35f, 0.01f};
    s.positional_color = {0.8f, 0.6f, 0.0f, 0.2f};
    s.vacancy_color = {0.0f, 0.3f, 0.7f, 0.4f};
    auto st = Store::open(store);
    const Camera cam = scene_camera(s, st->meta().bounds.lo, st->meta().bounds.hi);
    const RgbaImage got = render(store, s);
    const RgbaImage ref = reference_march(store, s, cam, 0.01);
    const double e = rmse(got, ref);
    std::printf("%s: RMSE against the dense ray marcher %.5f\n", sample, e);
    // and the images are not trivially equal: the volume shows
    EXPECT_GT(rmse(got, RgbaImage{s.width, s.height, std::vector<uint8_t>(got.rgba.size(), 255)}), 0.05);
    EXPECT_LE(e, 0.01) << "RMSE against the dense ray marcher";
  }
}

TEST(CpuRender, BrickedTiledAndThreadedImagesAreIdentical) {
  TempDir d;
  const std::string one = defect_store(d, "cu-line-defect", 6000, 100000);
  const std::string many = defect_store(d, "cu-line-defect", 6000, 700);
  ASSERT_GT(Store::open(many)->bricks().size(), 4u);
  for (const RenderMode mode : {RenderMode::VolumeSurface, RenderMode::Xray}) {
    SCOPED_TRACE(to_string(mode));
    Scene s;
    s.mode = mode;
    s.width = 150;
    s.height = 110;
    s.azimuth = 23;
    s.tile = 256;
    const RgbaImage ref = render(one, s);
    auto diff = [&](const RgbaImage& o) {
      size_t n = 0;
      int worst = 0;
      for (size_t i = 0; i < o.rgba.size(); ++i)
        if (o.rgba[i] != ref.rgba[i]) {
          ++n;
          worst = std::max(worst, std::abs(int(o.rgba[i]) - int(ref.rgba[i])));
        }
      return fmt::format("{} bytes differ, by up to {}", n, worst);
    };
    Scene tiled = s;
    tiled.tile = 32;
    const RgbaImage bricked = render(many, s), banded = render(one, tiled), small = render(many, s, 24u << 20);
    EXPECT_TRUE(bricked.rgba == ref.rgba) << "bricked: " << diff(bricked);
    EXPECT_TRUE(banded.rgba == ref.rgba) << "tiled: " << diff(banded);
    EXPECT_TRUE(small.rgba == ref.rgba) << "a small budget (several bands, evictions): " << diff(small);
    // a budget below one work-tile row's set-up: set up in column parts
    {
      RgbaImage tiny;
      tiny.width = s.width;
      tiny.height = s.height;
      const RenderReport r = render_cpu(*Store::open(many), s, [&](const uint8_t* rgba, int rows) {
        tiny.rgba.insert(tiny.rgba.end(), rgba, rgba + size_t(rows) * size_t(s.width) * 4);
      }, 1u << 20);
      EXPECT_TRUE(tiny.rgba == ref.rgba) << "column parts: " << diff(tiny);
      if (mode == RenderMode::VolumeSurface) {
        EXPECT_GT(r.bands, (s.height + 31) / 32) << "no column parts";
      }
    }
    {
      tbb::global_control one_thread(tbb::global_control::max_allowed_parallelism, 1);
      const RgbaImage serial = render(many, tiled);
      EXPECT_TRUE(serial.rgba == ref.rgba) << "one thread: " << diff(serial);
    }
    // not a blank image
    size_t differ = 0;
    for (size_t i = 0; i < ref.rgba.size(); i += 4) differ += ref.rgba[i] != 255;
    EXPECT_GT(differ, ref.rgba.size() / 4 / 5);
  }
}

/// Byte differences of two images, for messages.
std::string byte_diff(const RgbaImage& a, const RgbaImage& b) {
  size_t n = 0;
  int worst = 0;
  for (size_t i = 0; i < a.rgba.size() && i < b.rgba.size(); ++i)
    if (a.rgba[i] != b.rgba[i]) {
      ++n;
      worst = std::max(worst, std::abs(int(a.rgba[i]) - int(b.rgba[i])));
    }
  return fmt::format("{} bytes differ, by up to {}", n, worst);
}

size_t non_background(const RgbaImage& img, const Rgb& bg) {
  size_t n = 0;
  for (size_t i = 0; i < img.rgba.size(); i += 4)
    n += std::abs(img.rgba[i] - std::lround(bg[0] * 255)) > 2 || std::abs(img.rgba[i + 2] - std::lround(bg[2] * 255)) > 2;
  return n;
}

// Sort-last: one brick (the whole mesh sorted per pixel) is the judge of
// 7 and 64 bricks composited in visibility order, with cut planes, in both
// CPU modes, on 1 and 2 threads, from outside and from a perspective eye
// inside one brick's k-d box.
TEST(CpuRender, SortLastMatchesOneBrickForSevenAndSixtyFourBricks) {
  TempDir d;
  const std::string one = defect_store(d, "cu-line-defect", 6000, 100000);
  const std::string seven = defect_store(d, "cu-line-defect", 6000, 1150);
  const std::string many = defect_store(d, "cu-line-defect", 6000, 130);
  ASSERT_EQ(Store::open(one)->bricks().size(), 1u);
  ASSERT_EQ(Store::open(seven)->bricks().size(), 7u);
  ASSERT_EQ(Store::open(many)->bricks().size(), 64u);
  auto st = Store::open(many);
  const Vec3 lo = st->meta().bounds.lo, hi = st->meta().bounds.hi, mid = 0.5 * (lo + hi);
  Scene base;
  base.width = 120;
  base.height = 96;
  base.legend = false;
  base.azimuth = 31;
  base.elevation = 12;
  base.cuts = {{mid, {0.3, -0.5, 0.8}}, {{mid[0] - 6, mid[1], mid[2]}, {-1, 0.1, 0}}};
  Scene close = base;  // a close-up: the eye just outside the atoms, inside a brick's box
  close.eye = Vec3{hi[0] + 0.6, mid[1] + 3, mid[2] - 5};
  close.target = Vec3{lo[0], mid[1] - 2, mid[2] + 1};
  close.up = Vec3{0, 0, 1};
  close.fov = 100;
  close.cuts = {base.cuts[0]};
  size_t inside = 0;
  for (const BrickInfo& b : st->bricks()) inside += b.region.owns(*close.eye);
  ASSERT_EQ(inside, 1u) << "the close-up eye lies in one brick's k-d box";
  for (const RenderMode mode : {RenderMode::VolumeSurface, RenderMode::Xray})
    for (const Scene* sc : {&base, &close}) {
      Scene s = *sc;
      s.mode = mode;
      SCOPED_TRACE(fmt::format("{} {}", to_string(mode), sc == &base ? "outside" : "close-up"));
      RgbaImage ref;
      {
        tbb::global_control two(tbb::global_control::max_allowed_parallelism, 2);
        ref = render(one, s);
        const RgbaImage b7 = render(seven, s), b64 = render(many, s);
        EXPECT_TRUE(b7.rgba == ref.rgba) << "7 bricks: " << byte_diff(b7, ref);
        EXPECT_TRUE(b64.rgba == ref.rgba) << "64 bricks: " << byte_diff(b64, ref);
      }
      {
        tbb::global_control serial(tbb::global_control::max_allowed_parallelism, 1);
        const RgbaImage b64 = render(many, s);
        EXPECT_TRUE(b64.rgba == ref.rgba) << "64 bricks, one thread: " << byte_diff(b64, ref);
      }
      EXPECT_GT(non_background(ref, s.background), ref.rgba.size() / 4 / 20) << "the sample shows";
    }
}

// Bricks with nothing to draw: two blocks of atoms with a gap the alpha
// filter leaves empty, a cut plane that removes every tet of the bricks
// on one side, and a zoom that puts some bricks out of view; rays cross
// the empty bricks' space and must come out as the one-brick image.
TEST(CpuRender, BricksWithNoTetsInViewComposite) {
  TempDir d;
  std::vector<Vec3> atoms;
  for (int i = 0; i <= 6; ++i)
    for (int j = 0; j <= 6; ++j)
      for (int k = 0; k <= 6; ++k) {
        atoms.push_back({i * 1.25, j * 1.25, k * 1.25});
        atoms.push_back({i * 1.25 + 17.5, j * 1.25, k * 1.25});
      }
  std::string dump = fmt::format("ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n{}\nITEM: BOX BOUNDS ff ff ff\n-1 26.5\n-1 8.5\n-1 8.5\n"
                                 "ITEM: ATOMS id type x y z q\n",
                                 atoms.size());
  for (size_t i = 0; i < atoms.size(); ++i)
    dump += fmt::format("{} 1 {} {} {} {}\n", i + 1, atoms[i][0], atoms[i][1], atoms[i][2], 0.5 + 0.1 * double(i % 7));
  test::write_file(d.file("two.dump"), dump);
  std::vector<std::string> stores;
  for (int brick_atoms : {100000, 40}) {
    const std::string store = d.file(fmt::format("two-{}.h5", brick_atoms));
    auto imp = run_mvis(fmt::format("import {} -o {} --brick-atoms {} --force", d.file("two.dump"), store, brick_atoms));
    ASSERT_EQ(imp.code, 0) << imp.err;
    auto prep = run_mvis(fmt::format("prep {} --alpha 1.5", store));
    ASSERT_EQ(prep.code, 0) << prep.err;
    stores.push_back(store);
  }
  {  // the gap holds bricks without tets
    auto st = Store::open(stores[1]);
    MeshReader mesh(*st);
    size_t empty = 0;
    for (size_t b = 0; b < st->bricks().size(); ++b)
      empty += mesh.tet_brick_count()[b] == 0 && st->bricks()[b].region.lo[0] > 8 && st->bricks()[b].region.hi[0] < 17;
    ASSERT_GT(st->bricks().size(), 20u);
    ASSERT_GT(empty, 0u) << "a brick in the gap with no tets";
  }
  Scene s;
  s.width = 128;
  s.height = 64;
  s.legend = false;
  s.view = "-y";
  s.azimuth = 35;
  s.elevation = 20;
  s.zoom = 1.6;
  s.color_by = kScalarQ;
  s.cuts = {{{20, 0, 0}, {1, 0, 0}}};  // every tet right of x = 20 is cut away
  for (const RenderMode mode : {RenderMode::VolumeSurface, RenderMode::Xray}) {
    s.mode = mode;
    SCOPED_TRACE(to_string(mode));
    const RgbaImage one = render(stores[0], s), many = render(stores[1], s);
    EXPECT_TRUE(many.rgba == one.rgba) << byte_diff(many, one);
    EXPECT_GT(non_background(one, s.background), one.rgba.size() / 4 / 10);
  }
}

// --color-by species in the volume: each species in its own colour (as
// the atom balls), so a block of Cu atoms next to a block of Fe atoms shows
// the two colours at Beer-Lambert strength, and the legend names them; a
// range asks for the colour map of the species index instead.
// Empty-space skip: tets the transfer function makes fully transparent
// (a colour map clear below a threshold, the defect formula with a clear
// base colour) are left out of the set-up; the image is the one with
// every tet set up, byte for byte, for one brick and many, and the skip
// stands aside where transparent tets still count (a cut face).
TEST(CpuRender, ClearTetsAreSkippedAndTheImageStaysTheSame) {
  TempDir d;
  struct Case {
    const char* sample;
    bool colormap;
  };
  for (const Case& c : {Case{"cu-line-defect", true}, Case{"diamond-vacancy", false}}) {
    SCOPED_TRACE(c.sample);
    const std::string one = defect_store(d, c.sample, 4000, 100000);
    const std::string many = defect_store(d, c.sample, 4000, 500);
    ASSERT_GT(Store::open(many)->bricks().size(), 4u);
    Scene s;
    s.width = 140;
    s.height = 100;
    s.azimuth = 17;
    s.legend = false;
    if (c.colormap) {
      s.color_by = "defect_scalar";
      s.colormap_entries = {{0.0, 0.2, 0.3, 0.5, 0.0}, {0.25, 0.2, 0.3, 0.5, 0.0}, {0.35, 1.0, 0.6, 0.0, 0.05},
                            {1.0, 1.0, 0.0, 0.0, 0.2}};
    } else {
      s.base_color[3] = 0;
    }
    auto draw = [&](const std::string& store, const Scene& sc, RenderReport& rep) {
      RgbaImage img;
      const RowSink sink = [&](const uint8_t* rgba, int rows) {
        img.rgba.insert(img.rgba.end(), rgba, rgba + size_t(rows) * size_t(sc.width) * 4);
      };
      rep = render_cpu(*Store::open(store), sc, sink, 1ull << 30);
      return img;
    };
    Scene all = s;
    all.skip_clear = false;
    RenderReport r_skip, r_all, r_many;
    const RgbaImage skipped = draw(one, s, r_skip), every = draw(one, all, r_all), bricked = draw(many, s, r_many);
    EXPECT_GT(r_skip.clear_tets, r_skip.tets / 10) << "a good share of the tets is clear";
    EXPECT_EQ(r_all.clear_tets, 0u);
    EXPECT_EQ(r_skip.tets + r_skip.clear_tets, r_all.tets);
    EXPECT_LT(r_skip.fragments, r_all.fragments);
    EXPECT_TRUE(skipped.rgba == every.rgba) << byte_diff(skipped, every);
    EXPECT_TRUE(bricked.rgba == every.rgba) << "bricked: " << byte_diff(bricked, every);
    EXPECT_GT(non_background(every, s.background), every.rgba.size() / 4 / 20) << "the sample shows";
    // a cut plane: the cut face is drawn where the material (clear or not) meets it
    auto st = Store::open(one);
    const Vec3 mid = 0.5 * (st->meta().bounds.lo + st->meta().bounds.hi);
    Scene cut = s, cut_all = all;
    cut.cuts = cut_all.cuts = {{mid, {0.3, -0.5, 0.8}}};
    RenderReport r_cut, r_cut_all;
    const RgbaImage a = draw(one, cut, r_cut), b = draw(one, cut_all, r_cut_all);
    EXPECT_EQ(r_cut.clear_tets, 0u);
    EXPECT_TRUE(a.rgba == b.rgba) << byte_diff(a, b);
  }
  // the default colourings have no clear values: nothing is skipped
  const std::string one = defect_store(d, "cu-line-defect", 4000, 100000);
  Scene s;
  s.width = 64;
  s.height = 48;
  RgbaImage img;
  const RowSink sink = [&](const uint8_t* rgba, int rows) {
    img.rgba.insert(img.rgba.end(), rgba, rgba + size_t(rows) * size_t(s.width) * 4);
  };
  EXPECT_EQ(render_cpu(*Store::open(one), s, sink, 1ull << 30).clear_tets, 0u);
}

TEST(CpuRender, SpeciesInTheirOwnColoursWithASwatchLegend) {
  TempDir d;
  std::string xyz;
  size_t n = 0;
  for (int block = 0; block < 2; ++block)
    for (int i = 0; i <= 5; ++i)
      for (int j = 0; j <= 5; ++j)
        for (int k = 0; k <= 5; ++k) {
          xyz += fmt::format("{} {} {} {}\n", block ? "Fe" : "Cu", 1 + i * 1.25 + block * 12, 1 + j * 1.25, 1 + k * 1.25);
          ++n;
        }
  test::write_file(d.file("two.xyz"), fmt::format("{}\nLattice=\"22 0 0 0 9 0 0 0 9\" Properties=species:S:1:pos:R:3 "
                                                  "pbc=\"F F F\"\n{}",
                                                  n, xyz));
  const std::string store = d.file("two.h5");
  auto imp = run_mvis(fmt::format("import {} -o {} --force", d.file("two.xyz"), store));
  ASSERT_EQ(imp.code, 0) << imp.err;
  auto prep = run_mvis(fmt::format("prep {} --alpha 1.5", store));
  ASSERT_EQ(prep.code, 0) << prep.err;
  auto st = Store::open(store);
  Scene s = ortho_scene(96, 48);
  s.view = "+z";
  s.surface = false;
  s.background = {0, 0, 0};
  s.color_by = "species";
  const RgbaImage img = render(store, s);
  const Camera cam = scene_camera(s, st->meta().bounds.lo, st->meta().bounds.hi);
  const double a = 1 - std::exp(-extinction(0.03, s.density) * 6.25);  // 6.25 A of one species
  size_t checked[2] = {0, 0};
  for (int y = 0; y < s.height; ++y)
    for (int x = 0; x < s.width; ++x) {
      const Ray r = ortho_ray(cam, x, y, s.width, s.height);
      ASSERT_GT(std::fabs(r.d[2]), 0.999);
      const Vec3 p = r.o + ((4 - r.o[2]) / r.d[2]) * r.d;
      for (int block = 0; block < 2; ++block) {
        const double bx = p[0] - 1 - block * 12, by = p[1] - 1;
        if (bx < 0.3 || bx > 5.95 || by < 0.3 || by > 5.95) continue;
        const Species& sp = st->meta().species[*st->meta().species.find(block ? "Fe" : "Cu")];
        for (int k = 0; k < 3; ++k)
          ASSERT_NEAR(img.pixel(x, y)[k] / 255.0, sp.color[size_t(k)] * a, 1.0 / 255) << x << "," << y << " " << sp.name;
        ++checked[block];
      }
    }
  EXPECT_GT(checked[0], 50u);
  EXPECT_GT(checked[1], 50u);
  // the legend: swatches naming the elements, in their colours
  const Channel ch = resolve_channel(*st, "species", false);
  ASSERT_TRUE(species_colours(s, ch));
  VertexSource verts(*st, nullptr, s, ch, 16u << 20);
  const LegendSpec l = channel_legend(*st, s, ch, channel_colormap(s, verts, st->bricks().size(), ch));
  ASSERT_EQ(l.swatches.size(), 2u);
  std::map<std::string, Rgb> sw(l.swatches.begin(), l.swatches.end());
  for (const char* name : {"Cu", "Fe"}) {
    ASSERT_TRUE(sw.count(name)) << name;
    EXPECT_EQ(sw[name], st->meta().species[*st->meta().species.find(name)].color);
  }
  EXPECT_TRUE(l.bar.empty());
  Scene ranged = s;  // a range: the continuous map of the species index, with its bar
  ranged.range_lo = 0;
  ranged.range_hi = 1;
  EXPECT_FALSE(species_colours(ranged, ch));
  EXPECT_FALSE(channel_legend(*st, ranged, ch, channel_colormap(ranged, verts, st->bricks().size(), ch)).bar.empty());
}

// Many frames through one session (colouring and brick set-up kept, a
// budget small enough to evict) give the bytes of separate renders; the
// command renders a views file in one pass and reports frames/s.
TEST(CpuRender, SessionFramesEqualSeparateRendersAndViewsFileMakesOneImageEach) {
  TempDir d;
  const std::string store = defect_store(d, "cu-line-defect", 6000, 700);
  auto st = Store::open(store);
  ASSERT_GT(st->bricks().size(), 4u);
  std::vector<Scene> frames;
  for (int f = 0; f < 3; ++f) {
    Scene s;
    s.mode = f == 2 ? RenderMode::Xray : RenderMode::VolumeSurface;
    s.width = 96 + 16 * f;
    s.height = 72;
    s.azimuth = 40.0 * f;
    s.zoom = 1 + 0.3 * f;
    frames.push_back(s);
  }
  for (const uint64_t mem : {uint64_t(1) << 30, uint64_t(24) << 20}) {
    SCOPED_TRACE(mem);
    for (const RenderMode mode : {RenderMode::VolumeSurface, RenderMode::Xray}) {
      Scene first = frames[0];
      first.mode = mode;
      CpuRenderSession session(*st, first, mem);
      for (int round = 0; round < 2; ++round)  // the second round finds the set-up kept
        for (Scene f : frames) {
          f.mode = mode;
          RgbaImage got;
          got.width = f.width;
          got.height = f.height;
          session.render(f, [&](const uint8_t* rgba, int rows) {
            got.rgba.insert(got.rgba.end(), rgba, rgba + size_t(rows) * size_t(f.width) * 4);
          });
          const RgbaImage ref = render(store, f, mem);
          EXPECT_TRUE(got.rgba == ref.rgba) << to_string(mode) << " round " << round << " azimuth " << f.azimuth << ": "
                                            << byte_diff(got, ref);
        }
    }
  }
  test::write_file(d.file("views.toml"), "[[view]]\nazimuth = 30\n\n[[view]]\nview = \"+x\"\nzoom = 1.5\n");
  auto r = run_mvis(fmt::format("render {} -o {} --size 64x48 --views {}", store, d.file("v.png"), d.file("views.toml")));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("2 frames in"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("frames/s"), std::string::npos) << r.out;
  Scene v;
  v.width = 64;
  v.height = 48;
  v.azimuth = 30;
  EXPECT_TRUE(read_png(d.file("v-0000.png")).rgba == render(store, v).rgba);
  v.azimuth = 0;
  v.view = "+x";
  v.zoom = 1.5;
  EXPECT_TRUE(read_png(d.file("v-0001.png")).rgba == render(store, v).rgba);
  EXPECT_FALSE(std::filesystem::exists(d.file("v-0002.png")));
  auto bad = [&](const std::string& text, const std::string& needle) {
    test::write_file(d.file("bad.toml"), text);
    auto b = run_mvis(fmt::format("render {} -o {} --size 64x48 --views {} --force", store, d.file("b.png"), d.file("bad.toml")));
    EXPECT_EQ(b.code, 2) << b.err;
    EXPECT_EQ(test::count_lines(b.err), 1u) << b.err;
    EXPECT_NE(b.err.find(needle), std::string::npos) << b.err;
    EXPECT_FALSE(std::filesystem::exists(d.file("b-0000.png")));
  };
  bad("[[view]]\nazimut = 3\n", "view 1: unknown key 'camera.azimut'");
  bad("[[view]]\nzoom = 1\n[[view]]\nzoom = -2\n", "view 2: camera.zoom must be positive");
  bad("[camera]\nzoom = 2\n", "unknown key 'camera'");
  bad("", "no [[view]] tables");
  EXPECT_EQ(run_mvis(fmt::format("render {} -o {} --views {} --orbit 3 --force", store, d.file("b.png"), d.file("views.toml"))).code, 1);
}

TEST(CpuRender, CommandWritesImageAndSceneAndRefusesBadInput) {
  TempDir d;
  const std::string store = defect_store(d, "diamond-vacancy", 3000, 100000);
  const std::string png = d.file("a.png");
  auto r = run_mvis(fmt::format("render {} -o {} --size 120x90 --azimuth 30", store, png));
  ASSERT_EQ(r.code, 0) << r.err;
  const RgbaImage img = read_png(png);
  EXPECT_EQ(img.width, 120);
  EXPECT_EQ(img.height, 90);
  // the saved scene renders the same image again
  const std::string again = d.file("b.png");
  ASSERT_EQ(run_mvis(fmt::format("render {} -o {} --scene {}", store, again, d.file("a.scene.toml"))).code, 0);
  EXPECT_EQ(read_png(again).rgba, img.rgba);
  // the legend is drawn (and --no-legend leaves it out)
  ASSERT_EQ(run_mvis(fmt::format("render {} -o {} --size 120x90 --azimuth 30 --no-legend", store, d.file("c.png"))).code, 0);
  EXPECT_NE(read_png(d.file("c.png")).rgba, img.rgba);
  // orbit frames
  ASSERT_EQ(run_mvis(fmt::format("render {} -o {} --size 40x30 --orbit 3", store, d.file("o.png"))).code, 0);
  for (int f = 0; f < 3; ++f) EXPECT_TRUE(std::filesystem::exists(d.file(fmt::format("o-{:04d}.png", f))));
  EXPECT_NE(read_png(d.file("o-0000.png")).rgba, read_png(d.file("o-0001.png")).rgba);

  auto one_line = [](const test::RunResult& res, int code, const std::string& needle) {
    EXPECT_EQ(res.code, code) << res.err;
    EXPECT_EQ(test::count_lines(res.err), 1u) << res.err;
    EXPECT_NE(res.err.find(needle), std::string::npos) << res.err;
  };
  one_line(run_mvis(fmt::format("render {} -o {}", store, png)), 1, "pass --force");
  one_line(run_mvis(fmt::format("render {} -o {} --mode sideways", store, d.file("x.png"))), 1, "image.mode");
  one_line(run_mvis(fmt::format("render {} -o {} --mode hologram", store, d.file("x.png"))), 1, "not a mode");
  one_line(run_mvis(fmt::format("render {} -o {} --size 0x10", store, d.file("x.png"))), 1, "out of range");
  one_line(run_mvis(fmt::format("render {} -o {} --color-by nothing", store, d.file("x.png"))), 2, "nothing");
  one_line(run_mvis(fmt::format("render {} -o {} --zoom 50", store, d.file("x.png"))), 2, "inside the sample");
  one_line(run_mvis(fmt::format("render {} -o {} --eye 1000,1000,1000 --target 2000,2000,2000 --up 0,0,1", store,
                                d.file("x.png"))),
           2, "outside the view");
  test::write_file(d.file("bad.toml"), "[surface]\nopacity = 3\n");
  one_line(run_mvis(fmt::format("render {} -o {} --scene {}", store, d.file("x.png"), d.file("bad.toml"))), 2,
           "surface.opacity");
  test::write_file(d.file("bad2.toml"), "[camera]\nfocus = 3\n");
  one_line(run_mvis(fmt::format("render {} -o {} --scene {}", store, d.file("x.png"), d.file("bad2.toml"))), 2,
           "camera.focus");
  EXPECT_FALSE(std::filesystem::exists(d.file("x.png")));
  EXPECT_FALSE(std::filesystem::exists(d.file("x.png.tmp")));
  // a store without a mesh, and one without defects when the defect colours are asked for
  ASSERT_EQ(run_mvis(fmt::format("import {} -o {}", d.file("diamond-vacancy.dump"), d.file("raw.h5"))).code, 0);
  one_line(run_mvis(fmt::format("render {} -o {}", d.file("raw.h5"), d.file("x.png"))), 2, "mvis prep");
  ASSERT_EQ(run_mvis(fmt::format("prep {}", d.file("raw.h5"))).code, 0);
  one_line(run_mvis(fmt::format("render {} -o {} --color-by defects", d.file("raw.h5"), d.file("x.png"))), 2,
           "--crystal");
  // the default (auto) colours a store without defect values by species, and says so
  auto def = run_mvis(fmt::format("render {} -o {} --size 64x48", d.file("raw.h5"), d.file("x.png")));
  EXPECT_EQ(def.code, 0) << def.err;
  EXPECT_NE(def.out.find("colour: species"), std::string::npos) << def.out;
  std::filesystem::remove(d.file("x.png"));
  std::filesystem::remove(d.file("x.scene.toml"));
  EXPECT_EQ(run_mvis(fmt::format("render {} -o {} --mode xray --size 50x40", d.file("raw.h5"), d.file("x.png"))).code, 0);
}

// A band's pixels (and its floats for EXR), its set-up and its work-tile
// lists are bounded by --mem, not by the image: the peak RSS of an
// 8192x2048 image (with EXR floats; 64 MiB as RGBA8 alone, 320 MiB as
// floats) stays within 32 MiB of a 512x256 one's. A 256-row band of
// floats at this width alone would be 40 MiB.
TEST(CpuRender, PeakMemoryDoesNotGrowWithTheImageSize) {
  TempDir d;
  const std::string store = hull_store(d, "mem", cube_atoms(5, 2.0));
  auto st = Store::open(store);
  auto peak = [] {
    rusage u{};
    getrusage(RUSAGE_SELF, &u);
    return uint64_t(u.ru_maxrss) * 1024;  // (kB on Linux)
  };
  Scene s = ortho_scene(512, 256);
  s.surface = true;
  s.tile = 256;
  s.zoom = 0.125;  // most pixels empty: the test is of the image's memory, not of the cube's

  uint64_t rows = 0, float_rows = 0;
  double sum = 0;  // (the bands' content is read, so no band is skipped)
  const RowSink sink = [&](const uint8_t* rgba, int n) {
    rows += uint64_t(n);
    sum += rgba[0];
  };
  const FloatRowSink floats = [&](const float* rgba, const float*, int n) {
    float_rows += uint64_t(n);
    sum += rgba[3];
  };
  const uint64_t mem = 64u << 20;
  render_cpu(*st, s, sink, mem, &floats);
  const uint64_t small = peak();
  s.width = 8192;
  s.height = 2048;
  render_cpu(*st, s, sink, mem, &floats);
  const uint64_t big = peak();
  EXPECT_EQ(rows, 256u + 2048u);
  EXPECT_EQ(float_rows, rows);
  EXPECT_GT(sum, 0);
  EXPECT_LT(big, small + (32u << 20)) << "peak RSS " << (small >> 20) << " MiB at 512x256, " << (big >> 20)
                                      << " MiB at 8192x2048";
}

}  // namespace
}  // namespace mvis
