/// @file box.h
/// @brief The simulation cell: origin, three edge vectors (orthogonal or
/// triclinic) and per-axis periodicity.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <optional>
#include <string>

namespace mvis {

using Vec3 = std::array<double, 3>;
using Mat3 = std::array<Vec3, 3>;  ///< rows are vectors

/// An image shift: a periodic copy of an atom sits at its stored position
/// plus n[0] a + n[1] b + n[2] c (the cell vectors); all zero for the atom
/// itself and on non-periodic axes.
using ImageShift = std::array<int32_t, 3>;

struct Box {
  Vec3 origin{0, 0, 0};
  /// edges[i] is the i-th cell vector a, b, c.
  Mat3 edges{{{1, 0, 0}, {0, 1, 0}, {0, 0, 1}}};
  std::array<bool, 3> periodic{false, false, false};
  /// False when the input had no cell at all (then edges span the atoms).
  bool defined = false;

  static Box orthogonal(const Vec3& lo, const Vec3& hi, std::array<bool, 3> periodic);
  /// The LAMMPS restricted triclinic cell: a along x, b in the xy plane.
  static Box lammps_triclinic(const Vec3& lo, const Vec3& hi, double xy, double xz, double yz,
                              std::array<bool, 3> periodic);

  bool is_orthogonal() const;
  double volume() const;
  /// Fractional coordinates of a Cartesian point (solves r = origin + f·edges).
  Vec3 to_fractional(const Vec3& r) const;
  Vec3 to_cartesian(const Vec3& f) const;
  /// Moves r into the cell along the periodic axes, as LAMMPS remaps atoms:
  /// fractional f becomes f - floor(f), done as r minus whole edge vectors
  /// so a coordinate inside stays bit for bit and one a period out comes
  /// back exactly. A point that rounds onto the far face lands on the near
  /// one (fractional 1 -> 0), so the result lies in [0, 1) along each
  /// periodic axis (for an orthogonal cell: origin <= x < origin + edge).
  /// Non-periodic axes are left alone. Returns whether r moved.
  /// @note needs a cell of nonzero volume.
  bool wrap(Vec3& r) const;
};

// Inline: the mesh code calls these per cell and per face.
inline Vec3 operator+(const Vec3& a, const Vec3& b) { return {a[0] + b[0], a[1] + b[1], a[2] + b[2]}; }
inline Vec3 operator-(const Vec3& a, const Vec3& b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
inline Vec3 operator*(double s, const Vec3& a) { return {s * a[0], s * a[1], s * a[2]}; }
inline double dot(const Vec3& a, const Vec3& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
inline Vec3 cross(const Vec3& a, const Vec3& b) {
  return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}
inline double norm(const Vec3& a) { return std::sqrt(dot(a, a)); }
/// a / |a|, or a itself when it is zero.
inline Vec3 normalized(const Vec3& a) {
  const double n = norm(a);
  return n > 0 ? (1.0 / n) * a : a;
}
double det(const Mat3& m);

/// m v: each row of m dotted with v.
inline Vec3 operator*(const Mat3& m, const Vec3& v) { return {dot(m[0], v), dot(m[1], v), dot(m[2], v)}; }
/// a b, each element summed over k = 0, 1, 2 in that order (so callers that
/// wrote the sum out keep their bits).
inline Mat3 operator*(const Mat3& a, const Mat3& b) {
  Mat3 r{};
  for (size_t i = 0; i < 3; ++i)
    for (size_t j = 0; j < 3; ++j) r[i][j] = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
  return r;
}
inline Mat3 transpose(const Mat3& m) {
  return {{{m[0][0], m[1][0], m[2][0]}, {m[0][1], m[1][1], m[2][1]}, {m[0][2], m[1][2], m[2][2]}}};
}

/// An axis-aligned box [lo, hi]. Default-constructed it is empty (lo = +inf,
/// hi = -inf), so extending it by points gives their tight bounds. Whether
/// hi is inclusive is the user's convention: brick regions are half-open
/// (owns), atom bounds are closed (contains).
struct Bounds3 {
  static constexpr double kInf = std::numeric_limits<double>::infinity();
  Vec3 lo{kInf, kInf, kInf};
  Vec3 hi{-kInf, -kInf, -kInf};

  Bounds3() = default;
  Bounds3(const Vec3& l, const Vec3& h) : lo(l), hi(h) {}
  /// No point at all (lo > hi on some axis).
  bool empty() const { return lo[0] > hi[0] || lo[1] > hi[1] || lo[2] > hi[2]; }
  void extend(const Vec3& p) {
    for (size_t a = 0; a < 3; ++a) {
      lo[a] = std::min(lo[a], p[a]);
      hi[a] = std::max(hi[a], p[a]);
    }
  }
  void extend(const Bounds3& b) {
    for (size_t a = 0; a < 3; ++a) {
      lo[a] = std::min(lo[a], b.lo[a]);
      hi[a] = std::max(hi[a], b.hi[a]);
    }
  }
  /// lo <= p <= hi.
  bool contains(const Vec3& p) const {
    return p[0] >= lo[0] && p[0] <= hi[0] && p[1] >= lo[1] && p[1] <= hi[1] && p[2] >= lo[2] && p[2] <= hi[2];
  }
  /// lo <= p < hi: the half-open region a brick owns.
  bool owns(const Vec3& p) const {
    return p[0] >= lo[0] && p[0] < hi[0] && p[1] >= lo[1] && p[1] < hi[1] && p[2] >= lo[2] && p[2] < hi[2];
  }
  /// This box grown by h on every side.
  Bounds3 grown(double h) const { return {{lo[0] - h, lo[1] - h, lo[2] - h}, {hi[0] + h, hi[1] + h, hi[2] + h}}; }
  /// Squared distance from p to the closed box (0 inside).
  double distance2(const Vec3& p) const {
    double d2 = 0;
    for (size_t a = 0; a < 3; ++a) {
      const double d = std::max({lo[a] - p[a], 0.0, p[a] - hi[a]});
      d2 += d * d;
    }
    return d2;
  }
  Vec3 extent() const { return hi - lo; }
  Vec3 center() const { return 0.5 * (lo + hi); }
  bool operator==(const Bounds3&) const = default;
};

/// The translation of image shift n.
inline Vec3 image_offset(const Box& box, const ImageShift& n) {
  return double(n[0]) * box.edges[0] + double(n[1]) * box.edges[1] + double(n[2]) * box.edges[2];
}

struct Sphere {
  Vec3 center;
  double radius;
};

/// Circumsphere of a tetrahedron; nullopt when it is flat (volume ~ 0
/// relative to its edge lengths), where no finite sphere exists.
std::optional<Sphere> circumsphere(const Vec3& a, const Vec3& b, const Vec3& c, const Vec3& d);

}  // namespace mvis
