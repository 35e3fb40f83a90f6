#include "io/crystal.h"

#include <fmt/format.h>

#include <cmath>

#include "io/error.h"
#include "io/text_numbers.h"

namespace mvis {

namespace {
CrystalSpec cubic(const std::string& name, double a, std::vector<BasisSite> basis) {
  if (!(a > 0) || !std::isfinite(a))
    throw UsageError(fmt::format("lattice constant must be a positive number, got {}", a));
  CrystalSpec c;
  c.name = name;
  c.primitive = {{{a, 0, 0}, {0, a, 0}, {0, 0, a}}};
  c.basis = std::move(basis);
  return c;
}
}  // namespace

CrystalSpec CrystalSpec::fcc(const std::string& s, double a) {
  return cubic("fcc " + s, a,
               {{s, {0, 0, 0}}, {s, {0.5, 0.5, 0}}, {s, {0.5, 0, 0.5}}, {s, {0, 0.5, 0.5}}});
}

CrystalSpec CrystalSpec::bcc(const std::string& s, double a) {
  return cubic("bcc " + s, a, {{s, {0, 0, 0}}, {s, {0.5, 0.5, 0.5}}});
}

CrystalSpec CrystalSpec::diamond(const std::string& s, double a) {
  std::vector<BasisSite> b;
  for (Vec3 f : {Vec3{0, 0, 0}, Vec3{0.5, 0.5, 0}, Vec3{0.5, 0, 0.5}, Vec3{0, 0.5, 0.5}}) {
    b.push_back({s, f});
    b.push_back({s, {f[0] + 0.25, f[1] + 0.25, f[2] + 0.25}});
  }
  return cubic("diamond " + s, a, std::move(b));
}

CrystalSpec CrystalSpec::rocksalt(const std::string& cation, const std::string& anion, double a) {
  std::vector<BasisSite> b;
  for (Vec3 f : {Vec3{0, 0, 0}, Vec3{0.5, 0.5, 0}, Vec3{0.5, 0, 0.5}, Vec3{0, 0.5, 0.5}}) {
    b.push_back({cation, f});
    b.push_back({anion, {std::fmod(f[0] + 0.5, 1.0), f[1], f[2]}});  // keep fractions in [0, 1)
  }
  return cubic("rocksalt " + cation + anion, a, std::move(b));
}

Vec3 CrystalSpec::site_position(int i, int j, int k, size_t s) const {
  const Vec3& f = basis[s].fractional;
  const double u = i + f[0], v = j + f[1], w = k + f[2];
  Vec3 lattice = u * primitive[0] + v * primitive[1] + w * primitive[2];
  return origin + orientation * lattice;
}

Vec3 parse_vec3(const std::string& text, const std::string& what) {
  const auto parts = split_commas(text);
  Vec3 v{};
  if (parts.size() != 3) throw UsageError(fmt::format("{}: '{}' is not x,y,z", what, text));
  for (int i = 0; i < 3; ++i)
    if (!parse_double(trim(parts[i]), v[i]) || !std::isfinite(v[i]))
      throw UsageError(fmt::format("{}: '{}' is not a number", what, parts[i]));
  return v;
}

Mat3 parse_orientation(const std::string& text, const std::string& what) {
  Mat3 m{};
  size_t b = 0;
  for (int r = 0; r < 3; ++r) {
    size_t e = text.find(';', b);
    if ((e == std::string::npos) != (r == 2))
      throw UsageError(fmt::format("{}: '{}' is not three rows a,b,c;d,e,f;g,h,i", what, text));
    m[r] = parse_vec3(text.substr(b, e == std::string::npos ? std::string::npos : e - b), what);
    b = e + 1;
  }
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      if (std::abs(dot(m[i], m[j]) - (i == j ? 1.0 : 0.0)) > 1e-6)
        throw UsageError(fmt::format("{}: the rows of '{}' are not orthonormal (a rotation is needed)", what, text));
  if (det(m) < 0) throw UsageError(fmt::format("{}: '{}' is a reflection, not a rotation", what, text));
  return m;
}

}  // namespace mvis
