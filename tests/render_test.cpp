#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <string>
#include <utility>
#include <vector>

#include "io/error.h"
#include "render/scene.h"
#include "render/camera.h"
#include "render/composite.h"
#include "io/store.h"
#include "render/raster.h"

namespace mvis {
namespace {

TEST(Camera, PresetsLookAlongTheirAxis) {
  EXPECT_NEAR(Camera::preset("+x").forward()[0], -1, 1e-12);
  EXPECT_NEAR(Camera::preset("-y").forward()[1], 1, 1e-12);
  EXPECT_NEAR(Camera::preset("+z").forward()[2], -1, 1e-12);
  const Vec3 iso = Camera::preset("iso").forward();
  EXPECT_NEAR(iso[0], -1 / std::sqrt(3.0), 1e-12);
  EXPECT_THROW(Camera::preset("sideways"), UsageError);
}

TEST(Camera, FitKeepsTheWholeBoxInViewAndCentred) {
  const Vec3 lo{-3, 10, 2}, hi{17, 14, 40};
  for (const auto& name : Camera::preset_names()) {
    for (bool ortho : {false, true}) {
      for (auto [w, h] : {std::pair{1024, 768}, std::pair{300, 900}}) {
        Camera c = Camera::preset(name);
        c.orthographic = ortho;
        c.fit(lo, hi, double(w) / h);
        const Vec3 mid = c.project(0.5 * (lo + hi), w, h);
        EXPECT_NEAR(mid[0], w / 2.0, 1e-6) << name;
        EXPECT_NEAR(mid[1], h / 2.0, 1e-6) << name;
        for (int k = 0; k < 8; ++k) {
          const Vec3 p{k & 1 ? hi[0] : lo[0], k & 2 ? hi[1] : lo[1], k & 4 ? hi[2] : lo[2]};
          const Vec3 q = c.project(p, w, h);
          EXPECT_GE(q[0], 0) << name;
          EXPECT_LE(q[0], w) << name;
          EXPECT_GE(q[1], 0) << name;
          EXPECT_LE(q[1], h) << name;
          EXPECT_GT(q[2], c.near_plane * 0.999) << name;
          EXPECT_LT(q[2], c.far_plane * 1.001) << name;
        }
      }
    }
  }
}

TEST(Camera, ImageAxesAndOrbit) {
  Camera c = Camera::preset("+z");  // looking down -z with y up
  c.fit({-1, -1, -1}, {1, 1, 1}, 1.0);
  const Vec3 right = c.project({1, 0, 0}, 100, 100), top = c.project({0, 1, 0}, 100, 100);
  EXPECT_GT(right[0], 50);  // +x to the right
  EXPECT_LT(top[1], 50);    // +y up (pixel rows grow downwards)
  Camera o = Camera::preset("+x");
  const Vec3 eye0 = o.eye;
  for (int i = 0; i < 8; ++i) o.orbit(45, 0);
  for (int a = 0; a < 3; ++a) EXPECT_NEAR(o.eye[a], eye0[a], 1e-9);
  o.orbit(90, 0);  // +x -> +y around z
  EXPECT_NEAR(o.eye[1], norm(eye0), 1e-9);
  o.orbit(0, 30);
  EXPECT_NEAR(std::asin(o.eye[2] / norm(o.eye)) * 180 / M_PI, 30, 1e-9);
  o.orbit(0, 80);  // clamped short of the pole
  EXPECT_NEAR(std::asin(o.eye[2] / norm(o.eye)) * 180 / M_PI, 89, 1e-9);
}

TEST(Raster, TextDrawsInsideItsBoxAndGlyphsDiffer) {
  auto blank = [](int w, int h) {
    RgbaImage img;
    img.width = w;
    img.height = h;
    img.rgba.assign(size_t(w) * size_t(h) * 4, 0);
    return img;
  };
  auto ink = [](const RgbaImage& img) {
    std::vector<bool> on;
    for (size_t i = 3; i < img.rgba.size(); i += 4) on.push_back(img.rgba[i] != 0);
    return on;
  };
  RgbaImage a = blank(64, 40);
  const int w = draw_text(a, 5, 3, "Ab", {255, 0, 0, 255}, 2);
  EXPECT_EQ(w, text_width("Ab", 2));
  EXPECT_EQ(text_width("Ab", 2), 32);
  EXPECT_EQ(text_height(2), 32);
  size_t lit = 0;
  for (int y = 0; y < a.height; ++y)
    for (int x = 0; x < a.width; ++x)
      if (a.pixel(x, y)[3]) {
        ++lit;
        EXPECT_TRUE(x >= 5 && x < 5 + w && y >= 3 && y < 3 + text_height(2)) << x << "," << y;
        EXPECT_EQ(a.pixel(x, y)[0], 255);
      }
  EXPECT_GT(lit, 40u);
  // every printable character is drawn, and differently from its neighbours
  std::vector<std::vector<bool>> glyphs;
  for (char c = 33; c < 127; ++c) {
    RgbaImage g = blank(8, 16);
    draw_text(g, 0, 0, std::string(1, c), {0, 0, 0, 255});
    glyphs.push_back(ink(g));
    EXPECT_NE(std::count(glyphs.back().begin(), glyphs.back().end(), true), 0) << c;
  }
  for (size_t i = 1; i < glyphs.size(); ++i) EXPECT_NE(glyphs[i], glyphs[i - 1]) << char(33 + i);
  // clipped at the image edge, half-transparent ink blends
  RgbaImage c = blank(10, 10);
  fill_rect(c, -5, -5, 100, 100, {255, 255, 255, 255});
  fill_rect(c, 2, 2, 4, 4, {0, 0, 0, 128});
  EXPECT_EQ(c.pixel(3, 3)[0], 127);
  EXPECT_EQ(c.pixel(3, 3)[3], 255);
  EXPECT_EQ(c.pixel(5, 5)[0], 255);
  draw_line(c, -3, 0, 20, 0, {0, 0, 0, 255});
  for (int x = 0; x < 10; ++x) EXPECT_EQ(c.pixel(x, 0)[0], 0);
}

TEST(Scene, TomlRoundTripAndErrors) {
  Scene s;
  s.mode = RenderMode::Xray;
  s.width = 321;
  s.eye = Vec3{1, 2, 3};
  s.target = Vec3{0, 0, 0};
  s.up = Vec3{0, 0, 1};
  s.lights = {{1, 0, 0}, {0, 1, 0.5}};
  s.cuts = {{{1, 2, 3}, {0, 0, 1}}};
  s.colormap_entries = {{0, 0.1, 0.2, 0.3, 0.01}, {1, 0.4, 0.5, 0.6, 0.02}};
  s.radius_scale = 0.8;
  const Scene b = Scene::from_toml(s.to_toml(), "x.toml");
  EXPECT_EQ(b.mode, RenderMode::Xray);
  EXPECT_EQ(b.width, 321);
  EXPECT_EQ(b.lights.size(), 2u);
  EXPECT_EQ(b.lights[1][2], 0.5);
  ASSERT_EQ(b.cuts.size(), 1u);
  EXPECT_EQ(b.cuts[0].point[2], 3);
  EXPECT_EQ(b.colormap_entries, s.colormap_entries);
  EXPECT_EQ(b.radius_scale, 0.8);
  EXPECT_EQ(*b.eye, *s.eye);
  EXPECT_EQ(b.to_toml(), s.to_toml());
  auto fails = [](const std::string& text, const std::string& needle) {
    try {
      Scene::from_toml(text, "bad.toml");
      ADD_FAILURE() << text;
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  };
  fails("[light]\ndirections = [[1,0,0],[0,1,0],[0,0,1],[1,1,0],[1,0,1]]\n", "1 to 4 lights");
  fails("[light]\ndirection = [0,0,0]\n", "light.direction");
  fails("[camera]\nzoom = -1\n", "camera.zoom");
  fails("[volume]\ncolormap_entries = [[1,0,0,0,0.1],[0,1,1,1,0.1]]\n", "values must increase");
  fails("[[cut]]\npoint = [0,0,0]\n", "normal");
  fails("[image]\nwidth = 'wide'\n", "image.width");
  fails("[nonsense]\n", "unknown table");
  fails("[image\n", "line 1");
}

TEST(Scene, ModeAndXrayMapNamesRoundTripAndBadNamesKeepTheirMessages) {
  for (const RenderMode m : {RenderMode::VolumeSurface, RenderMode::Xray, RenderMode::Surface, RenderMode::Atoms,
                             RenderMode::Volume})
    EXPECT_EQ(parse_render_mode(to_string(m), "x"), m) << to_string(m);
  for (const XrayMap m : {XrayMap::Linear, XrayMap::BeerLambert}) EXPECT_EQ(parse_xray_map(to_string(m), "x"), m);
  EXPECT_EQ(std::string(to_string(RenderMode::VolumeSurface)), "volume-surface");
  EXPECT_EQ(std::string(to_string(XrayMap::BeerLambert)), "beer-lambert");
  EXPECT_TRUE(is_gl_mode(RenderMode::Surface) && is_gl_mode(RenderMode::Atoms) && is_gl_mode(RenderMode::Volume));
  EXPECT_FALSE(is_gl_mode(RenderMode::VolumeSurface) || is_gl_mode(RenderMode::Xray));
  auto message = [](auto parse, const std::string& text) {
    try {
      parse(text, "bad.toml");
    } catch (const InputError& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_EQ(message(parse_render_mode, "hologram"),
            "bad.toml: image.mode 'hologram' is not a mode (volume-surface, xray, surface, atoms, volume)");
  EXPECT_EQ(message(parse_xray_map, "Linear"), "bad.toml: xray.map must be linear or beer-lambert");
  // read from a scene file, with the same messages
  EXPECT_EQ(Scene::from_toml("[image]\nmode = \"atoms\"\n[xray]\nmap = \"beer-lambert\"\n", "s.toml").xray_map,
            XrayMap::BeerLambert);
  for (const auto& [text, expect] : std::vector<std::pair<std::string, std::string>>{
           {"[image]\nmode = \"hologram\"\n",
            "s.toml: image.mode 'hologram' is not a mode (volume-surface, xray, surface, atoms, volume)"},
           {"[xray]\nmap = \"log\"\n", "s.toml: xray.map must be linear or beer-lambert"},
           {"[image]\nmode = 3\n", "s.toml: image.mode must be a string"}}) {
    try {
      Scene::from_toml(text, "s.toml");
      ADD_FAILURE() << text;
    } catch (const InputError& e) {
      EXPECT_EQ(std::string(e.what()), expect);
    }
  }
}

}  // namespace
// Two homogeneous slabs, each a partial image on its own, composited with
// "over" give the one slab of their summed length (Beer-Lambert), in
// either grouping.
TEST(Composite, OverOfSlabsIsTheSlabOfTheSummedLength) {
  const double tau = 0.7, c[3] = {0.9, 0.4, 0.2};
  auto slab = [&](double len, double depth) {
    PartialPixel p;
    const double a = 1 - std::exp(-tau * len);
    for (int k = 0; k < 3; ++k) p.rgb[k] = c[k] * a;
    p.trans = 1 - a;
    p.depth = depth;
    return p;
  };
  PartialPixel front = slab(0.5, 2), mid = slab(1.25, 2.5), back = slab(2, 3.75);
  PartialPixel left = front, right = mid;
  over(left, mid);
  over(left, back);  // (front over mid) over back
  over(right, back);
  PartialPixel grouped = front;
  over(grouped, right);  // front over (mid over back)
  const PartialPixel whole = slab(3.75, 2);
  for (const PartialPixel* p : {&left, &grouped}) {
    for (int k = 0; k < 3; ++k) EXPECT_NEAR(p->rgb[k], whole.rgb[k], 1e-12);
    EXPECT_NEAR(p->trans, whole.trans, 1e-12);
    EXPECT_EQ(p->depth, 2);  // the front's material comes first
  }
  PartialPixel empty;  // nothing in front: the back shows, with its depth
  over(empty, back);
  EXPECT_EQ(empty.depth, 3.75);
  EXPECT_EQ(empty.trans, back.trans);
  PartialImage a, b;
  a.reset(2, 1);
  b.reset(2, 1);
  b.px[1] = back;
  over(a, b);
  EXPECT_EQ(a.px[0].trans, 1);
  EXPECT_EQ(a.px[1].rgb[0], back.rgb[0]);
}

// The owned space of a k-d split covers all of space, and a point along a
// ray is owned by the one brick whose box holds it (half-open faces).
TEST(Composite, OwnedSpaceCoversSpaceAndOwnersFollowTheRay) {
  std::vector<BrickInfo> bricks(3);
  bricks[0].region = Bounds3({0, 0, 0}, {1, 2, 2});
  bricks[1].region = Bounds3({1, 0, 0}, {2, 1, 2});
  bricks[2].region = Bounds3({1, 1, 0}, {2, 2, 2});
  const auto space = owned_space(bricks);
  EXPECT_EQ(space[0].lo[0], -Bounds3::kInf);
  EXPECT_EQ(space[0].hi[0], 1);  // an inner face stays
  EXPECT_EQ(space[1].hi[1], 1);
  EXPECT_EQ(space[2].hi[1], Bounds3::kInf);
  for (const Vec3& p : {Vec3{-5, 0.5, 1}, Vec3{1.5, 0.5, 9}, Vec3{3, 7, -2}, Vec3{1, 1, 1}}) {
    int n = 0;
    for (const Bounds3& s : space) n += s.owns(p);
    EXPECT_EQ(n, 1) << p[0] << "," << p[1] << "," << p[2];
  }
  // a ray along +x at y = 0.5 crosses brick 0 then brick 1; brick 2 never
  const Vec3 o{-1, 0.5, 1}, d{1, 0, 0};
  const RaySpan s0 = ray_span(o, d, space[0]), s1 = ray_span(o, d, space[1]), s2 = ray_span(o, d, space[2]);
  EXPECT_EQ(s0.exit, 2);
  EXPECT_EQ(s1.enter, 2);
  EXPECT_FALSE(s2.enter < s2.exit);
  const uint32_t all[3] = {0, 1, 2};
  EXPECT_EQ(span_owner(o, d, space, all, 3, 1.5), 0u);
  EXPECT_EQ(span_owner(o, d, space, all, 3, 2.0), 1u);  // the face belongs to the far brick
  EXPECT_EQ(span_owner(o, d, space, all, 3, 7.0), 1u);
  const uint32_t near_only[2] = {0, 2};  // rounding left t outside the candidates: the nearest span
  EXPECT_EQ(span_owner(o, d, space, near_only, 2, 2.0 + 1e-12), 0u);
}

}  // namespace mvis
