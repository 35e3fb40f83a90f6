/// @file render_util.h
/// @brief Helpers of the renderer suites: stores whose mesh is the convex
/// hull of given atoms, and rendering a scene into memory.
#pragma once

#include <gtest/gtest.h>

#include <vector>

#include "io/png.h"
#include "render/scene.h"
#include "io/store.h"
#include "render/cpu_render.h"
#include "render/gl_render.h"
#include "tests/test_util.h"

namespace mvis::test {

/// The scalar hull_store gives every atom (a std::string: assigning the
/// literal trips a GCC 12 -Wrestrict false positive).
inline const std::string kScalarQ = "q";

/// Writes a LAMMPS dump of these atoms (one species, scalar q) and makes a
/// store with its convex hull (--alpha none) as the mesh.
inline std::string hull_store(const TempDir& d, const std::string& name, const std::vector<Vec3>& atoms, double q = 1,
                       int brick_atoms = 100000) {
  Vec3 lo{1e300, 1e300, 1e300}, hi{-1e300, -1e300, -1e300};
  for (const auto& p : atoms)
    for (int k = 0; k < 3; ++k) {
      lo[k] = std::min(lo[k], p[k]);
      hi[k] = std::max(hi[k], p[k]);
    }
  std::string s = fmt::format("ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n{}\nITEM: BOX BOUNDS ff ff ff\n", atoms.size());
  for (int k = 0; k < 3; ++k) s += fmt::format("{} {}\n", lo[k] - 1, hi[k] + 1);
  s += "ITEM: ATOMS id type x y z q\n";
  for (size_t i = 0; i < atoms.size(); ++i)
    s += fmt::format("{} 1 {} {} {} {}\n", i + 1, atoms[i][0], atoms[i][1], atoms[i][2], q);
  test::write_file(d.file(name + ".dump"), s);
  const std::string store = d.file(name + ".h5");
  auto imp = run_mvis(fmt::format("import {} -o {} --brick-atoms {} --force", d.file(name + ".dump"), store, brick_atoms));
  EXPECT_EQ(imp.code, 0) << imp.err;
  auto prep = run_mvis(fmt::format("prep {} --alpha none", store));
  EXPECT_EQ(prep.code, 0) << prep.err;
  return store;
}

inline RgbaImage render(const std::string& store_path, const Scene& s, uint64_t mem = 1ull << 30) {
  auto store = Store::open(store_path);
  RgbaImage img;
  img.width = s.width;
  img.height = s.height;
  const RowSink sink = [&](const uint8_t* rgba, int rows) {
    img.rgba.insert(img.rgba.end(), rgba, rgba + size_t(rows) * size_t(s.width) * 4);
  };
  if (is_gl_mode(s.mode))
    render_gl(*store, s, sink, mem);
  else
    render_cpu(*store, s, sink, mem);
  EXPECT_EQ(img.rgba.size(), size_t(s.width) * size_t(s.height) * 4);
  return img;
}


inline std::vector<Vec3> cube_atoms(int n, double a) {
  std::vector<Vec3> atoms;
  for (int i = 0; i <= n; ++i)
    for (int j = 0; j <= n; ++j)
      for (int k = 0; k <= n; ++k) atoms.push_back({i * a, j * a, k * a});
  return atoms;
}

/// The orthographic ray of pixel (x, y), from the shared camera's own frame.
struct Ray {
  Vec3 o, d;
};
inline Ray ortho_ray(const Camera& c, int x, int y, int w, int h) {
  const Vec3 f = c.forward(), s = normalized(cross(f, c.up)), u = cross(s, f);
  const double th = c.ortho_height / 2, tw = th * w / h;
  const double nx = 2 * (x + 0.5) / w - 1, ny = 1 - 2 * (y + 0.5) / h;
  return {c.eye + (tw * nx) * s + (th * ny) * u, f};
}

}  // namespace mvis::test
