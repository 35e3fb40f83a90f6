#include "io/lattice.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <unordered_map>

#include "io/error.h"

namespace mvis {

std::array<int, 3> cell_reach(const Mat3& a, double r) {
  const double vol = std::abs(dot(a[0], cross(a[1], a[2])));
  std::array<int, 3> n{};
  for (int k = 0; k < 3; ++k) {
    const double height = vol / norm(cross(a[(k + 1) % 3], a[(k + 2) % 3]));
    n[static_cast<size_t>(k)] = static_cast<int>(std::ceil(r / height)) + 1;
  }
  return n;
}

double nearest_site_distance(const CrystalSpec& spec) {
  double best = std::numeric_limits<double>::infinity();
  Mat3 a = spec.primitive;
  double longest = 0;
  for (const auto& v : a) longest = std::max(longest, norm(v));
  const auto n = cell_reach(a, longest);
  for (size_t s = 0; s < spec.basis.size(); ++s)
    for (int i = -n[0]; i <= n[0]; ++i)
      for (int j = -n[1]; j <= n[1]; ++j)
        for (int k = -n[2]; k <= n[2]; ++k)
          for (size_t t = 0; t < spec.basis.size(); ++t) {
            const double r = norm(spec.site_position(i, j, k, t) - spec.site_position(0, 0, 0, s));
            if (r > 1e-9) best = std::min(best, r);
          }
  return best;
}

double default_site_tolerance(const CrystalSpec& spec) { return 0.3 * nearest_site_distance(spec); }

double LatticeSites::snap(double x) const { return std::nearbyint(x * scale_) / scale_; }

LatticeSites::LatticeSites(const CrystalSpec& spec, double tolerance, double extent) : tol_(tolerance) {
  if (spec.basis.empty()) throw InputError(fmt::format("crystal spec '{}': no basis sites", spec.name));
  double m = std::max(1.0, extent);
  for (const Vec3& v : spec.primitive) m = std::max(m, norm(v));
  m = std::max({m, std::abs(spec.origin[0]), std::abs(spec.origin[1]), std::abs(spec.origin[2])});
  // |coordinate| * 2^k below 2^45 (as prep's periodic grid): a site's sum
  // of grid multiples of the cell vectors stays exact
  scale_ = std::ldexp(1.0, 45 - static_cast<int>(std::ceil(std::log2(m))));
  auto snap3 = [&](const Vec3& v) { return Vec3{snap(v[0]), snap(v[1]), snap(v[2])}; };
  for (size_t v = 0; v < 3; ++v) a_[v] = snap3(spec.orientation * spec.primitive[v]);
  origin_ = snap3(spec.origin);
  for (const auto& b : spec.basis) {
    const Vec3& f = b.fractional;
    basis_.push_back(snap3(spec.orientation * (f[0] * spec.primitive[0] + f[1] * spec.primitive[1] +
                                               f[2] * spec.primitive[2])));
  }
  finish(spec.name);
}

LatticeSites::LatticeSites(const Mat3& vectors, const Vec3& origin, const std::vector<Vec3>& offsets,
                           double tolerance, double scale)
    : tol_(tolerance), scale_(scale), a_(vectors), origin_(origin), basis_(offsets) {
  if (basis_.empty()) throw InputError("stored lattice: no basis sites");
  finish("stored lattice");
}

void LatticeSites::finish(const std::string& name) {
  const double vol = dot(a_[0], cross(a_[1], a_[2]));
  if (!(std::abs(vol) > 0) || !std::isfinite(vol))
    throw InputError(fmt::format("crystal spec '{}': the cell vectors span no volume", name));
  for (size_t v = 0; v < 3; ++v) recip_[v] = (1 / vol) * cross(a_[(v + 1) % 3], a_[(v + 2) % 3]);
  orthogonal_ = dot(a_[0], a_[1]) == 0 && dot(a_[1], a_[2]) == 0 && dot(a_[0], a_[2]) == 0;
}

std::optional<SiteKey> LatticeSites::match(const Vec3& p) const {
  const double tol2 = tol_ * tol_;
  const Vec3 q = p - origin_;
  // rounding the fractional coordinates finds the nearest translate in an
  // orthogonal cell; a skewed one also tries the neighbouring cells
  const int reach = orthogonal_ ? 0 : 1;
  for (size_t s = 0; s < basis_.size(); ++s) {
    const Vec3 d = q - basis_[s];
    std::array<double, 3> c{};
    for (size_t v = 0; v < 3; ++v) c[v] = std::nearbyint(dot(recip_[v], d));
    if (!(std::abs(c[0]) < 2e9 && std::abs(c[1]) < 2e9 && std::abs(c[2]) < 2e9)) continue;
    for (int i = -reach; i <= reach; ++i)
      for (int j = -reach; j <= reach; ++j)
        for (int k = -reach; k <= reach; ++k) {
          const SiteKey key{{static_cast<int32_t>(c[0]) + i, static_cast<int32_t>(c[1]) + j,
                             static_cast<int32_t>(c[2]) + k},
                            static_cast<int32_t>(s)};
          const Vec3 e = p - position(key);
          if (dot(e, e) <= tol2) return key;
        }
  }
  return std::nullopt;
}

std::vector<std::optional<SiteKey>> match_sites(const LatticeSites& lat, const std::vector<Vec3>& pos) {
  std::vector<std::optional<SiteKey>> out(pos.size());
  std::unordered_map<SiteKey, size_t, SiteKeyHash> first;
  first.reserve(pos.size());
  for (size_t i = 0; i < pos.size(); ++i) {
    out[i] = lat.match(pos[i]);
    if (!out[i]) continue;
    auto [it, fresh] = first.emplace(*out[i], i);
    if (!fresh) {
      out[i].reset();
      out[it->second].reset();  // both atoms at one site: neither occupies it alone
    }
  }
  return out;
}

}  // namespace mvis
