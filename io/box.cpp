#include "io/box.h"

#include <algorithm>

#include <cmath>

#include "io/error.h"

namespace mvis {

double det(const Mat3& m) { return dot(m[0], cross(m[1], m[2])); }

Box Box::orthogonal(const Vec3& lo, const Vec3& hi, std::array<bool, 3> periodic) {
  Box b;
  b.origin = lo;
  b.edges = {{{hi[0] - lo[0], 0, 0}, {0, hi[1] - lo[1], 0}, {0, 0, hi[2] - lo[2]}}};
  b.periodic = periodic;
  b.defined = true;
  return b;
}

Box Box::lammps_triclinic(const Vec3& lo, const Vec3& hi, double xy, double xz, double yz,
                          std::array<bool, 3> periodic) {
  Box b;
  b.origin = lo;
  b.edges = {{{hi[0] - lo[0], 0, 0}, {xy, hi[1] - lo[1], 0}, {xz, yz, hi[2] - lo[2]}}};
  b.periodic = periodic;
  b.defined = true;
  return b;
}

bool Box::is_orthogonal() const {
  return edges[0][1] == 0 && edges[0][2] == 0 && edges[1][0] == 0 && edges[1][2] == 0 &&
         edges[2][0] == 0 && edges[2][1] == 0;
}

double Box::volume() const { return std::abs(det(edges)); }

Vec3 Box::to_fractional(const Vec3& r) const {
  const Vec3 d = r - origin;
  const double v = det(edges);
  if (v == 0) throw InputError("the simulation cell has zero volume");
  // Cramer's rule: f_i = det(edges with row i replaced by d) / det(edges).
  Vec3 f;
  f[0] = dot(d, cross(edges[1], edges[2])) / v;
  f[1] = dot(edges[0], cross(d, edges[2])) / v;
  f[2] = dot(edges[0], cross(edges[1], d)) / v;
  return f;
}

Vec3 Box::to_cartesian(const Vec3& f) const {
  return origin + f[0] * edges[0] + f[1] * edges[1] + f[2] * edges[2];
}

bool Box::wrap(Vec3& r) const {
  if (!defined || !(periodic[0] || periodic[1] || periodic[2])) return false;
  if (is_orthogonal()) {
    // per axis in Cartesian coordinates: the test for "inside" is the one a
    // reader of the stored positions makes, origin <= x < origin + edge
    bool moved = false;
    for (size_t a = 0; a < 3; ++a) {
      if (!periodic[a]) continue;
      const double lo = origin[a], len = edges[a][a], hi = lo + len;
      double x = r[a];
      if (x >= lo && x < hi) continue;
      x -= std::floor((x - lo) / len) * len;
      // rounding may leave x a period short or over, or on the far face
      if (x >= hi) x -= len;
      if (x < lo) x += len;
      if (!(x >= lo && x < hi)) x = lo;
      r[a] = x;
      moved = true;
    }
    return moved;
  }
  Vec3 f = to_fractional(r);
  auto outside = [&](const Vec3& g) {
    for (size_t a = 0; a < 3; ++a)
      if (periodic[a] && !(g[a] >= 0 && g[a] < 1)) return true;
    return false;
  };
  if (!outside(f)) return false;
  Vec3 x = r;
  for (size_t a = 0; a < 3; ++a)
    if (periodic[a]) x = x - std::floor(f[a]) * edges[a];
  f = to_fractional(x);
  for (size_t a = 0; a < 3; ++a) {
    if (!periodic[a]) continue;
    if (f[a] >= 1) x = x - edges[a];
    else if (f[a] < 0) x = x + edges[a];
  }
  f = to_fractional(x);
  if (outside(f)) {
    // within rounding of a face: put it on the near face
    for (size_t a = 0; a < 3; ++a)
      if (periodic[a] && !(f[a] >= 0 && f[a] < 1)) f[a] = 0;
    x = to_cartesian(f);
  }
  r = x;
  return true;
}

std::optional<Sphere> circumsphere(const Vec3& a, const Vec3& b, const Vec3& c, const Vec3& d) {
  // Solve 2 [b-a; c-a; d-a] x = [|b-a|^2; |c-a|^2; |d-a|^2] relative to a.
  const Vec3 u = b - a, v = c - a, w = d - a;
  const double det = dot(u, cross(v, w));
  const double scale = std::max({dot(u, u), dot(v, v), dot(w, w)});
  if (!(std::abs(det) > 1e-12 * scale * std::sqrt(scale))) return std::nullopt;
  const Vec3 num = dot(u, u) * cross(v, w) + dot(v, v) * cross(w, u) + dot(w, w) * cross(u, v);
  const Vec3 x = (0.5 / det) * num;
  return Sphere{a + x, norm(x)};
}

}  // namespace mvis
