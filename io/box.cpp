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
