#include "prep/pattern.h"

#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <mutex>
#include <string>
#include <unordered_map>
#include <unordered_set>

#include "io/crystal.h"
#include "io/store.h"
#include "stream/brick_cache.h"

namespace mvis {

/// A star from local_star (prep/delaunay.h) as indices into the star's
/// sites (PatternPrep::star_sites of its basis site).
struct CachedStar {
  bool valid = false;
  struct Cell {
    std::array<uint16_t, 4> v{};
    int32_t tet = -1;    ///< the pattern tet it is a translate of, or -1
    uint8_t anchor = 0;  ///< which of v is that tet's anchor
  };
  std::vector<Cell> kept;
  /// three vertices, the kept cell's fourth, that cell's index in kept
  std::vector<std::array<uint16_t, 5>> faces;
};
struct StarCache {
  std::mutex mu;
  std::unordered_map<std::string, std::shared_ptr<const CachedStar>> map;
};

namespace {

using K = CGAL::Exact_predicates_inexact_constructions_kernel;

CGAL::Orientation orient(const Vec3& a, const Vec3& b, const Vec3& c, const Vec3& d) {
  return CGAL::orientation(K::Point_3(a[0], a[1], a[2]), K::Point_3(b[0], b[1], b[2]), K::Point_3(c[0], c[1], c[2]),
                           K::Point_3(d[0], d[1], d[2]));
}

struct BucketHash {
  size_t operator()(const std::array<int64_t, 3>& b) const {
    return static_cast<size_t>((b[0] * 73856093) ^ (b[1] * 19349663) ^ (b[2] * 83492791));
  }
};

/// An atom this close to its site (times the tolerance) sits still.
constexpr double kStill = 1e-3;

/// A closed ball's margin: sites and atoms this close to its sphere count
/// as inside (conservative: the anchor then goes explicit).
double ball_margin(double r) { return r * 1e-7 + 1e-9; }

}  // namespace

void SiteIndex::build(std::vector<std::optional<SiteKey>>& sites, size_t basis, bool alone) {
  std::array<int64_t, 3> lo{INT64_MAX, INT64_MAX, INT64_MAX}, hi{INT64_MIN, INT64_MIN, INT64_MIN};
  size_t count = 0;
  for (const auto& k : sites)
    if (k) {
      ++count;
      for (size_t a = 0; a < 3; ++a) {
        lo[a] = std::min<int64_t>(lo[a], k->cell[a]);
        hi[a] = std::max<int64_t>(hi[a], k->cell[a]);
      }
    }
  basis_ = static_cast<int64_t>(basis);
  double cells = count ? 1 : 0;
  for (size_t a = 0; a < 3 && count; ++a) {
    lo_[a] = lo[a];
    n_[a] = hi[a] - lo[a] + 1;
    cells *= double(n_[a]);
  }
  slot_.clear();
  sparse_.clear();
  dense_ = cells * double(basis) <= 8.0 * double(count) + 4096;
  if (dense_) {
    slot_.assign(static_cast<size_t>(cells) * basis, kNone);
    if (!count) n_ = {0, 0, 0};
  } else {
    sparse_.reserve(count);
  }
  constexpr uint32_t kShared = kNone - 1;
  bool shared = false;
  for (uint32_t i = 0; i < sites.size(); ++i) {
    if (!sites[i]) continue;
    const SiteKey& k = *sites[i];
    uint32_t* slot = nullptr;
    if (dense_)
      slot = &slot_[static_cast<size_t>(((int64_t(k.cell[0]) - lo_[0]) * n_[1] + (int64_t(k.cell[1]) - lo_[1])) *
                                            n_[2] +
                                        (int64_t(k.cell[2]) - lo_[2])) * basis + static_cast<size_t>(k.site)];
    else
      slot = &sparse_.emplace(k, kNone).first->second;
    if (*slot == kNone) {
      *slot = i;
    } else if (alone) {
      // two atoms at one site: neither occupies it alone
      if (*slot != kShared) sites[*slot].reset();
      sites[i].reset();
      *slot = kShared;
      shared = true;
    }
  }
  if (shared) {
    for (uint32_t& x : slot_)
      if (x == kShared) x = kNone;
    std::erase_if(sparse_, [](const auto& e) { return e.second == kShared; });
  }
}

PatternPrep make_pattern_prep(const CrystalSpec& spec, double tolerance, double extent, double alpha) {
  PatternPrep pp{LatticeSites(spec, tolerance, extent), {}, {}, {}, {}, {}, 0, 0, 0, 0, {}, {}, nullptr};
  const LatticeSites& lat = pp.lattice;
  double longest = 0;
  for (const Vec3& v : lat.vectors()) longest = std::max(longest, norm(v));
  // a block of cells around cell 0 wide enough that every tet of cell 0 has
  // its circumball (checked below) among the block's sites
  const auto n = cell_reach(lat.vectors(), 3 * longest);
  std::vector<SiteKey> keys;
  std::vector<Vec3> pts;
  for (int32_t i = -n[0]; i <= n[0]; ++i)
    for (int32_t j = -n[1]; j <= n[1]; ++j)
      for (int32_t k = -n[2]; k <= n[2]; ++k)
        for (int32_t s = 0; s < static_cast<int32_t>(lat.basis()); ++s) {
          keys.push_back({{i, j, k}, s});
          pts.push_back(lat.position(keys.back()));
        }
  struct Found {
    std::array<SiteKey, 4> v;
    PatternBall ball;
  };
  std::vector<Found> found;
  double volume = 0;
  for (const Tet& t : global_delaunay(pts)) {
    std::array<size_t, 4> v{};
    for (size_t k = 0; k < 4; ++k) v[k] = static_cast<size_t>(t[k]);
    // the anchor: the lexicographically lowest vertex
    std::sort(v.begin(), v.end(), [&](size_t a, size_t b) { return pts[a] < pts[b]; });
    if (keys[v[0]].cell != std::array<int32_t, 3>{0, 0, 0}) continue;
    if (orient(pts[v[0]], pts[v[1]], pts[v[2]], pts[v[3]]) == CGAL::NEGATIVE) std::swap(v[2], v[3]);
    const auto sphere = circumsphere(pts[v[0]], pts[v[1]], pts[v[2]], pts[v[3]]);
    if (!sphere) throw InputError(fmt::format("crystal spec '{}': its lattice has a flat Delaunay tet", spec.name));
    Found f;
    for (size_t k = 0; k < 4; ++k) f.v[k] = keys[v[k]];
    f.ball.center = sphere->center - pts[v[0]];
    f.ball.radius = sphere->radius;
    const double r = sphere->radius + ball_margin(sphere->radius);
    for (size_t p = 0; p < pts.size(); ++p) {
      const Vec3 e = pts[p] - sphere->center;
      if (dot(e, e) <= r * r) f.ball.sites.push_back(keys[p]);
    }
    // the ball must lie inside the block, two cells from its faces
    const Mat3& A = lat.vectors();
    const double vol = std::abs(dot(A[0], cross(A[1], A[2])));
    for (size_t x = 0; x < 3; ++x) {
      const Vec3 nrm = cross(A[(x + 1) % 3], A[(x + 2) % 3]);
      const double frac = std::abs(dot(sphere->center - pts[v[0]], nrm)) / vol, height = vol / norm(nrm);
      if (frac + r / height > n[x] - 2)
        throw InternalError(fmt::format("crystal spec '{}': the pattern block is too small", spec.name));
    }
    const Vec3 a = pts[v[0]];
    volume += dot(pts[v[1]] - a, cross(pts[v[2]] - a, pts[v[3]] - a)) / 6;
    for (size_t x = 0; x < 4; ++x)
      for (size_t y = x + 1; y < 4; ++y) pp.max_edge = std::max(pp.max_edge, norm(pts[v[x]] - pts[v[y]]));
    pp.max_radius = std::max(pp.max_radius, sphere->radius);
    for (size_t k = 1; k < 4; ++k) pp.pattern.reach = std::max(pp.pattern.reach, norm(pts[v[k]] - a));
    found.push_back(std::move(f));
  }
  const Mat3& A = lat.vectors();
  const double cell = std::abs(dot(A[0], cross(A[1], A[2])));
  if (!(std::abs(volume - cell) <= 1e-9 * cell))
    throw InputError(fmt::format("crystal spec '{}': the pattern's tets fill {:.6g} A^3 of a {:.6g} A^3 cell",
                                 spec.name, volume, cell));
  if (pp.max_radius > alpha)
    throw InputError(fmt::format("crystal spec '{}': pattern tets of circumradius {:.4g} A exceed alpha {:.4g} A; "
                                 "use --tetra delaunay or a larger --alpha",
                                 spec.name, pp.max_radius, alpha));
  std::sort(found.begin(), found.end(), [](const Found& x, const Found& y) { return x.v < y.v; });
  pp.pattern.site_begin.assign(lat.basis() + 1, 0);
  pp.incident.resize(lat.basis());
  for (const Found& f : found) {
    const uint32_t t = static_cast<uint32_t>(pp.pattern.tets.size());
    pp.pattern.tets.push_back(f.v);
    pp.balls.push_back(f.ball);
    ++pp.pattern.site_begin[static_cast<size_t>(f.v[0].site) + 1];
    for (uint32_t k = 0; k < 4; ++k) pp.incident[static_cast<size_t>(f.v[k].site)].push_back({t, k});
  }
  for (size_t s = 0; s < lat.basis(); ++s) pp.pattern.site_begin[s + 1] += pp.pattern.site_begin[s];
  pp.ball_sites.resize(lat.basis());
  for (size_t s = 0; s < lat.basis(); ++s) {
    auto& u = pp.ball_sites[s];
    for (uint32_t t = pp.pattern.site_begin[s]; t < pp.pattern.site_begin[s + 1]; ++t)
      u.insert(u.end(), pp.balls[t].sites.begin(), pp.balls[t].sites.end());
    std::sort(u.begin(), u.end());
    u.erase(std::unique(u.begin(), u.end()), u.end());
  }
  pp.near_sites.resize(lat.basis());
  for (size_t s = 0; s < lat.basis(); ++s) {
    const Vec3 o = lat.position({{0, 0, 0}, static_cast<int32_t>(s)});
    for (size_t p = 0; p < pts.size(); ++p)
      if (norm(pts[p] - o) <= pp.max_edge * (1 + 1e-9)) pp.near_sites[s].push_back(keys[p]);
  }
  // an atom's match reads the atoms within an edge (the incident tets) plus
  // their tolerances, then those within the buffer; an anchor's decision
  // the sites of its tets' balls
  // (an edge of reach, plus the buffer's: another edge and a tolerance);
  // whether a point is inside the pattern region, the anchors within an
  // edge of it
  pp.margin = 3 * pp.max_edge + 2 * pp.max_radius + 6 * tolerance;
  // the sites a cached star looks at
  if (std::isfinite(alpha)) {
    pp.star_radius = 2 * alpha * (1 + 1e-6) + 1e-6;
    const auto reach = cell_reach(A, pp.star_radius);
    pp.star_sites.resize(lat.basis());
    pp.star_self.resize(lat.basis());
    for (size_t s = 0; s < lat.basis(); ++s) {
      const Vec3 o = lat.position({{0, 0, 0}, static_cast<int32_t>(s)});
      auto& list = pp.star_sites[s];
      for (int32_t i = -reach[0]; i <= reach[0]; ++i)
        for (int32_t j = -reach[1]; j <= reach[1]; ++j)
          for (int32_t k = -reach[2]; k <= reach[2]; ++k)
            for (int32_t b = 0; b < static_cast<int32_t>(lat.basis()); ++b) {
              const SiteKey key{{i, j, k}, b};
              if (norm(lat.position(key) - o) <= pp.star_radius) list.push_back(key);
            }
      std::sort(list.begin(), list.end());
      pp.star_self[s] = static_cast<uint32_t>(
          std::lower_bound(list.begin(), list.end(), SiteKey{{0, 0, 0}, static_cast<int32_t>(s)}) - list.begin());
    }
    bool small = true;
    for (const auto& list : pp.star_sites) small &= list.size() <= 65535;
    const char* env = std::getenv("MVIS_PATTERN_STARS");
    if (small && !(env && std::string(env) == "0"))
      pp.stars = std::make_shared<StarCache>();
    else
      pp.star_sites.clear();  // (no cached stars)
  }
  return pp;
}

void snap_to_sites(const PatternPrep& pp, LocalInput& in, PatternLocal& pl) {
  const LatticeSites& lat = pp.lattice;
  pl.actual = in.pos;
  // match_sites' matches (an atom alone within tolerance of a site)
  std::vector<std::optional<SiteKey>> first(in.pos.size());
  for (size_t i = 0; i < in.pos.size(); ++i) first[i] = lat.match(in.pos[i]);
  SiteIndex at;
  at.build(first, lat.basis(), true);
  // An atom stays matched when every pattern tet at its site whose four
  // sites are matched keeps a positive orientation at the actual positions.
  // Each such tet is looked at once, from its anchor (the site of its
  // vertex 0, matched too).
  pl.site.assign(in.pos.size(), std::nullopt);
  std::vector<uint8_t> folds(in.pos.size(), 0);
  const auto& sb = pp.pattern.site_begin;
  for (uint32_t i = 0; i < in.pos.size(); ++i) {
    if (!first[i]) continue;
    const SiteKey& k = *first[i];
    for (uint32_t t = sb[static_cast<size_t>(k.site)]; t < sb[static_cast<size_t>(k.site) + 1]; ++t) {
      const auto& tet = pp.pattern.tets[t];
      std::array<uint32_t, 4> q{i, 0, 0, 0};
      bool all = true;
      for (size_t x = 1; x < 4 && all; ++x) {
        q[x] = at.find(tet[x].shifted(k.cell));
        all = q[x] != SiteIndex::kNone;
      }
      if (all && orient(pl.actual[q[0]], pl.actual[q[1]], pl.actual[q[2]], pl.actual[q[3]]) != CGAL::POSITIVE)
        for (uint32_t x : q) folds[x] = 1;
    }
  }
  for (uint32_t i = 0; i < in.pos.size(); ++i) {
    if (!first[i]) continue;
    const SiteKey& k = *first[i];
    bool ok = !folds[i];
    // and, unless it sits still on its site, every site within an edge
    // holds an atom alone: near a free surface, a vacancy or a crack a
    // displaced atom stays where it is, so the tets there are those of its
    // neighbours' actual positions. (An atom that sits still must move:
    // left off the grid by a rounding, four coplanar atoms of a perfect
    // surface, two moved and two not, would make a kept sliver.)
    const bool still = norm(pl.actual[i] - lat.position(k)) <= kStill * lat.tolerance();
    for (const SiteKey& n : pp.near_sites[static_cast<size_t>(k.site)])
      if (ok && !still && !at.has(n.shifted(k.cell))) ok = false;
    if (ok) pl.site[i] = k;
  }
  // A buffer: atoms within one pattern edge of an unmatched atom stay where
  // they are too (unless they sit still on their site, as above), so tets that mix moved and unmoved atoms lie where the
  // crystal is close to ideal (next to a dislocation core or an
  // interstitial they would otherwise fold over).
  const double buf = pp.max_edge, buf2 = buf * buf;
  auto bucket = [&](const Vec3& p) {
    return std::array<int64_t, 3>{static_cast<int64_t>(std::floor(p[0] / buf)),
                                  static_cast<int64_t>(std::floor(p[1] / buf)),
                                  static_cast<int64_t>(std::floor(p[2] / buf))};
  };
  std::unordered_map<std::array<int64_t, 3>, std::vector<uint32_t>, BucketHash> loose;
  for (uint32_t i = 0; i < in.pos.size(); ++i)
    if (!pl.site[i]) loose[bucket(pl.actual[i])].push_back(i);
  for (uint32_t i = 0; i < in.pos.size(); ++i) {
    if (!pl.site[i] || norm(pl.actual[i] - lat.position(*pl.site[i])) <= kStill * lat.tolerance()) continue;
    const auto c = bucket(pl.actual[i]);
    bool near = false;
    for (int64_t x = c[0] - 1; x <= c[0] + 1 && !near; ++x)
      for (int64_t y = c[1] - 1; y <= c[1] + 1 && !near; ++y)
        for (int64_t z = c[2] - 1; z <= c[2] + 1 && !near; ++z) {
          auto it = loose.find({x, y, z});
          if (it == loose.end()) continue;
          for (uint32_t j : it->second) {
            const Vec3 e = pl.actual[j] - pl.actual[i];
            if (dot(e, e) <= buf2) near = true;
          }
        }
    if (near) pl.site[i].reset();
  }
  for (uint32_t i = 0; i < in.pos.size(); ++i)
    if (pl.site[i]) in.pos[i] = lat.position(*pl.site[i]);
  in.actual = pl.actual;
  in.halo -= pp.margin;
}

void pattern_region(const PatternPrep& pp, LocalInput& in, PatternLocal& pl) {
  const LatticeSites& lat = pp.lattice;
  const size_t n = in.pos.size();
  auto& at = pl.at;
  at.build(pl.site, lat.basis());
  // the unmatched atoms (at their actual positions) on a grid of cells as
  // wide as the widest ball
  const double g = std::max(2 * pp.max_radius, 1e-9);
  auto bucket = [&](const Vec3& p) {
    return std::array<int64_t, 3>{static_cast<int64_t>(std::floor(p[0] / g)), static_cast<int64_t>(std::floor(p[1] / g)),
                                  static_cast<int64_t>(std::floor(p[2] / g))};
  };
  std::unordered_map<std::array<int64_t, 3>, std::vector<uint32_t>, BucketHash> loose;
  for (uint32_t i = 0; i < n; ++i)
    if (!pl.site[i]) loose[bucket(in.pos[i])].push_back(i);
  // A pattern tet is a tet of the modified triangulation when every site
  // in its closed ball holds an atom alone and no other atom lies in it
  // (the perturbed decisions depend only on the points on its sphere,
  // exact translates of the ideal ones). Decided per tet, from its anchor
  // (the vertex it is stored at): pl.tet_ok[i * per + t - site_begin] for
  // the tets anchored at atom i. An anchor (pl.anchor 1, stored as a run)
  // has all of them; one with only some (next to a free surface, a vacancy)
  // keeps those as explicit tets, emitted here instead of by CGAL.
  const auto& sb = pp.pattern.site_begin;
  uint32_t per = 0;
  for (size_t s = 0; s < lat.basis(); ++s) per = std::max(per, sb[s + 1] - sb[s]);
  pl.per = per;
  pl.anchor.assign(n, -1);
  pl.tet_ok.assign(static_cast<size_t>(n) * per, 0);
  auto decide = [&](uint32_t i) {
    int8_t& good = pl.anchor[i];
    if (good >= 0) return;
    good = 0;
    if (!pl.site[i]) return;
    const SiteKey& k = *pl.site[i];
    const Vec3 o = lat.position(k);
    uint8_t* ok = &pl.tet_ok[static_cast<size_t>(i) * per];
    const uint32_t t0 = sb[static_cast<size_t>(k.site)], t1 = sb[static_cast<size_t>(k.site) + 1];
    // all the balls' sites at once (the common case), else ball by ball
    bool all = true;
    for (const SiteKey& s : pp.ball_sites[static_cast<size_t>(k.site)])
      if (!at.has(s.shifted(k.cell))) {
        all = false;
        break;
      }
    bool every = true;
    for (uint32_t t = t0; t < t1; ++t) {
      const PatternBall& b = pp.balls[t];
      bool fine = true;
      if (!all)
        for (const SiteKey& s : b.sites)
          if (!at.has(s.shifted(k.cell))) {
            fine = false;
            break;
          }
      if (fine && !loose.empty()) {
        const Vec3 c = o + b.center;
        const double r = b.radius + ball_margin(b.radius);
        const auto lo = bucket(c - Vec3{r, r, r}), hi = bucket(c + Vec3{r, r, r});
        for (int64_t x = lo[0]; fine && x <= hi[0]; ++x)
          for (int64_t y = lo[1]; fine && y <= hi[1]; ++y)
            for (int64_t z = lo[2]; fine && z <= hi[2]; ++z) {
              auto it = loose.find({x, y, z});
              if (it == loose.end()) continue;
              for (uint32_t j : it->second) {
                const Vec3 e = in.pos[j] - c;
                if (dot(e, e) <= r * r) fine = false;
              }
            }
      }
      ok[t - t0] = fine;
      every &= fine;
    }
    good = every ? 1 : 0;
  };
  // The anchor of the pattern tet (t, v) seen from the point at site k,
  // when the tet is a tet of the triangulation.
  auto anchor_of = [&](const SiteKey& k, uint32_t t, uint32_t v) -> int64_t {
    const auto& tet = pp.pattern.tets[t];
    const std::array<int32_t, 3> shift{k.cell[0] - tet[v].cell[0], k.cell[1] - tet[v].cell[1],
                                       k.cell[2] - tet[v].cell[2]};
    const uint32_t a = at.find(tet[0].shifted(shift));
    if (a == SiteIndex::kNone) return -1;
    decide(a);
    return pl.tet_ok[static_cast<size_t>(a) * per + t - sb[static_cast<size_t>(tet[0].site)]] ? int64_t(a) : -1;
  };
  // Inside the pattern region: every tet of the point's ideal star is a
  // pattern tet (those fill a neighbourhood of it, so they are all its
  // tets in the whole triangulation).
  PatternRegion& pr = pl.region;
  pr.out.assign(n, 0);
  pr.tets.clear();
  pr.stored.clear();
  // Points beyond the certified halo are left out altogether: a certified
  // tet's sphere holds none of them, so neither do its vertices.
  const Bounds3 seen = in.region.grown(in.halo);
  for (uint32_t i = 0; i < n; ++i) {
    if (!seen.contains(in.pos[i])) {
      pr.out[i] = 2;
      continue;
    }
    if (!pl.site[i]) continue;
    const SiteKey& k = *pl.site[i];
    bool inside = true;
    for (const auto& [t, v] : pp.incident[static_cast<size_t>(k.site)])
      if (anchor_of(k, t, v) < 0) {
        inside = false;
        break;
      }
    pr.out[i] = inside;
  }
  // Cached stars. A point of S whose ball of star_radius lies in the
  // certified halo and holds no loose atom has the star of the ideal sites
  // held in that ball: the same, translated, at every point with the same
  // basis site and the same sites held (CGAL's perturbation is translation
  // invariant). Where at least kShared points of the brick share one, it is
  // computed once for the run (local_star) and those points are left out
  // of S (out = 1, so they block the cells of S's triangulation that hold
  // them): their kept tets that are not the pattern's become explicit
  // tets and their surface faces come from the star. (At a perfect free
  // face nearly all of S: the layers under it repeat along it.)
  constexpr size_t kShared = 8;
  std::vector<const CachedStar*> star(n, nullptr);
  pl.starred = 0;
  if (pp.stars) {
    // (a tolerance more: an atom at a site in the ball lies in the halo)
    const double R = pp.star_radius;
    Bounds3 core = seen;
    for (size_t k = 0; k < 3; ++k) {
      core.lo[k] += R + lat.tolerance();
      core.hi[k] -= R + lat.tolerance();
    }
    // the cells within R (and a cell's span) of a loose atom
    std::unordered_set<std::array<int64_t, 3>, BucketHash> near_loose;
    if (!loose.empty()) {
      const Mat3& A = lat.vectors();
      double span = 0;
      for (const Vec3& v : A) span += norm(v);
      const auto reach = cell_reach(A, R + span);
      for (const auto& [b, list] : loose)
        for (uint32_t j : list) {
          if (!core.grown(R + span).contains(in.pos[j])) continue;
          // the cell of the nearest site's frame: any cell index near it does
          const auto m = lat.match(in.pos[j]);
          std::array<int64_t, 3> c0{};
          if (m) {
            c0 = {m->cell[0], m->cell[1], m->cell[2]};
          } else {
            // the cell whose corner is nearest, by solving in the cell frame
            const Vec3 d = in.pos[j] - lat.origin();
            const double vol = dot(A[0], cross(A[1], A[2]));
            Vec3 x;
            for (size_t v = 0; v < 3; ++v) x[v] = dot(cross(A[(v + 1) % 3], A[(v + 2) % 3]), d) / vol;
            c0 = {static_cast<int64_t>(std::floor(x[0])), static_cast<int64_t>(std::floor(x[1])),
                  static_cast<int64_t>(std::floor(x[2]))};
          }
          for (int64_t x = -reach[0] - 1; x <= reach[0] + 1; ++x)
            for (int64_t y = -reach[1] - 1; y <= reach[1] + 1; ++y)
              for (int64_t z = -reach[2] - 1; z <= reach[2] + 1; ++z)
                near_loose.insert({c0[0] + x, c0[1] + y, c0[2] + z});
        }
    }
    std::unordered_map<std::string, std::vector<uint32_t>> groups;
    std::string key;
    for (uint32_t i = 0; i < n; ++i) {
      if (pr.out[i] != 0 || !pl.site[i] || !core.contains(in.pos[i])) continue;
      const SiteKey& k = *pl.site[i];
      if (!near_loose.empty() && near_loose.count({k.cell[0], k.cell[1], k.cell[2]})) continue;
      const auto& sites = pp.star_sites[static_cast<size_t>(k.site)];
      key.assign(4 + (sites.size() + 7) / 8, '\0');
      std::memcpy(key.data(), &k.site, 4);
      for (size_t x = 0; x < sites.size(); ++x)
        if (at.has(sites[x].shifted(k.cell))) key[4 + x / 8] = static_cast<char>(key[4 + x / 8] | (1 << (x % 8)));
      groups[key].push_back(i);
    }
    for (auto& [sig, members] : groups) {
      if (members.size() < kShared) continue;
      std::shared_ptr<const CachedStar> cs;
      {
        std::lock_guard<std::mutex> lock(pp.stars->mu);
        auto it = pp.stars->map.find(sig);
        if (it != pp.stars->map.end()) cs = it->second;
      }
      if (!cs) {
        // the star of the first member's sites (any member's: translates)
        const SiteKey& k = *pl.site[members[0]];
        const auto& sites = pp.star_sites[static_cast<size_t>(k.site)];
        std::vector<Vec3> pts;
        std::vector<uint16_t> which;
        uint32_t center = UINT32_MAX;
        for (size_t x = 0; x < sites.size(); ++x)
          if (at.has(sites[x].shifted(k.cell))) {
            if (x == pp.star_self[static_cast<size_t>(k.site)]) center = static_cast<uint32_t>(pts.size());
            pts.push_back(lat.position(sites[x].shifted(k.cell)));
            which.push_back(static_cast<uint16_t>(x));
          }
        auto made = std::make_shared<CachedStar>();
        const LocalStar ls = center == UINT32_MAX ? LocalStar{} : local_star(pts, center, in.alpha);
        made->valid = ls.valid;
        for (const auto& c : ls.kept) {
          CachedStar::Cell cell;
          for (size_t x = 0; x < 4; ++x) cell.v[x] = which[c[x]];
          // a pattern tet: anchored at its lexicographically lowest vertex
          size_t lo = 0;
          for (size_t x = 1; x < 4; ++x)
            if (pts[c[x]] < pts[c[lo]]) lo = x;
          const SiteKey a = sites[cell.v[lo]];
          std::array<SiteKey, 4> rel;
          for (size_t x = 0; x < 4; ++x) {
            const SiteKey& v = sites[cell.v[x]];
            rel[x] = {{v.cell[0] - a.cell[0], v.cell[1] - a.cell[1], v.cell[2] - a.cell[2]}, v.site};
          }
          std::sort(rel.begin(), rel.end());
          const auto& sb2 = pp.pattern.site_begin;
          for (uint32_t t = sb2[static_cast<size_t>(a.site)]; t < sb2[static_cast<size_t>(a.site) + 1]; ++t) {
            auto pt = pp.pattern.tets[t];
            std::sort(pt.begin(), pt.end());
            if (pt == rel) {
              cell.tet = static_cast<int32_t>(t);
              cell.anchor = static_cast<uint8_t>(lo);
              break;
            }
          }
          made->kept.push_back(cell);
        }
        for (const auto& f : ls.faces)
          made->faces.push_back({which[f[0]], which[f[1]], which[f[2]], which[f[3]], static_cast<uint16_t>(f[4])});
        std::lock_guard<std::mutex> lock(pp.stars->mu);
        cs = pp.stars->map.emplace(sig, std::move(made)).first->second;
      }
      if (!cs->valid) continue;
      for (uint32_t i : members) {
        star[i] = cs.get();
        pr.out[i] = 1;
      }
      pl.starred += members.size();
    }
  }
  // the pattern tets at the points of S, those with a face on S
  auto lowest_row_owned = [&](const std::array<uint32_t, 4>& q) {
    uint32_t lo = q[0];
    for (size_t x = 1; x < 4; ++x)
      if (in.row[q[x]] < in.row[lo]) lo = q[x];
    return lo < in.owned;
  };
  std::vector<std::pair<uint32_t, uint32_t>> found;  // (anchor, pattern tet)
  for (uint32_t i = 0; i < n; ++i) {
    if (pr.out[i] || !pl.site[i]) continue;
    for (const auto& [t, v] : pp.incident[static_cast<size_t>(pl.site[i]->site)]) {
      const int64_t a = anchor_of(*pl.site[i], t, v);
      if (a >= 0) found.push_back({static_cast<uint32_t>(a), t});
    }
  }
  std::sort(found.begin(), found.end());
  found.erase(std::unique(found.begin(), found.end()), found.end());
  for (const auto& [a, t] : found) {
    std::array<uint32_t, 4> q{};
    size_t in_s = 0;
    for (size_t x = 0; x < 4; ++x) {
      q[x] = at.find(pp.pattern.tets[t][x].shifted(pl.site[a]->cell));
      in_s += pr.out[q[x]] == 0;
    }
    if (in_s < 3) continue;  // (a point beyond the halo counts as left out)
    pr.tets.push_back(q);
    // an anchor's tets are stored with it; the others as explicit tets, by
    // the brick that owns their lowest-row vertex (as CGAL's would be)
    pr.stored.push_back(pl.anchor[a] == 1 ? a < in.owned : lowest_row_owned(q));
  }
  // The explicit pattern tets this brick stores: those of the partial
  // anchors (some of their tets are the triangulation's, not all) whose
  // lowest-row vertex is owned. Every vertex lies within the pattern's
  // reach of the brick; one beyond the certified halo asks for a wider one.
  pr.emit.clear();
  pr.unseen = 0;
  const Bounds3 near = in.region.grown(pp.pattern.reach * (1 + 1e-9) + 1e-9);
  for (uint32_t i = 0; i < n; ++i) {
    if (!pl.site[i] || !near.contains(in.pos[i])) continue;
    decide(i);
    if (pl.anchor[i] != 0) continue;
    const SiteKey& k = *pl.site[i];
    const uint8_t* ok = &pl.tet_ok[static_cast<size_t>(i) * per];
    for (uint32_t t = sb[static_cast<size_t>(k.site)]; t < sb[static_cast<size_t>(k.site) + 1]; ++t) {
      if (!ok[t - sb[static_cast<size_t>(k.site)]]) continue;
      std::array<uint32_t, 4> q{};
      bool unseen = false;
      for (size_t x = 0; x < 4; ++x) {
        q[x] = at.find(pp.pattern.tets[t][x].shifted(k.cell));
        unseen |= pr.out[q[x]] == 2;
      }
      if (!lowest_row_owned(q)) continue;
      if (unseen)
        ++pr.unseen;
      else
        pr.emit.push_back(q);
    }
  }
  // The cached stars' tets and faces, each from its lowest-row vertex
  // among those with a cached star. A kept cell that is a pattern tet of
  // the triangulation is the pattern's (an anchor's or in emit above);
  // the others are explicit, and those with a face on S also settle, like
  // the pattern tets, which faces of S's cells are surface.
  auto first_starred = [&](uint32_t i, const uint32_t* q, size_t m) {
    for (size_t x = 0; x < m; ++x)
      if (star[q[x]] && in.row[q[x]] < in.row[i]) return false;
    return true;
  };
  pr.star_faces.clear();
  for (uint32_t i = 0; i < n; ++i) {
    const CachedStar* cs = star[i];
    if (!cs) continue;
    const SiteKey& k = *pl.site[i];
    const auto& sites = pp.star_sites[static_cast<size_t>(k.site)];
    auto local = [&](uint16_t x) { return at.find(sites[x].shifted(k.cell)); };
    // a kept cell that is a pattern tet of the triangulation: its anchor
    // (then it is stored with the anchor's, or in emit), else none
    auto pattern_anchor = [&](const CachedStar::Cell& c) -> int64_t {
      if (c.tet < 0) return -1;
      const uint32_t a = local(c.v[c.anchor]);
      decide(a);
      const auto& tet = pp.pattern.tets[static_cast<size_t>(c.tet)];
      return pl.tet_ok[static_cast<size_t>(a) * per + static_cast<uint32_t>(c.tet) -
                       sb[static_cast<size_t>(tet[0].site)]]
                 ? int64_t(a)
                 : -1;
    };
    for (const auto& c : cs->kept) {
      std::array<uint32_t, 4> q;
      for (size_t x = 0; x < 4; ++x) q[x] = local(c.v[x]);
      if (!first_starred(i, q.data(), 4)) continue;
      if (pattern_anchor(c) >= 0) continue;
      size_t in_s = 0;
      for (uint32_t v : q) in_s += pr.out[v] == 0;
      if (in_s >= 3) {
        pr.tets.push_back(q);
        pr.stored.push_back(lowest_row_owned(q));
      }
      if (lowest_row_owned(q)) pr.emit.push_back(q);
    }
    for (const auto& f : cs->faces) {
      std::array<uint32_t, 4> q;
      for (size_t x = 0; x < 4; ++x) q[x] = local(f[x]);
      if (!first_starred(i, q.data(), 3)) continue;
      // stored as the pattern pass and CGAL's cells would store it: an
      // anchor's tet's faces by the anchor's brick, the others' by the one
      // owning the cell's lowest-row vertex
      const int64_t a = pattern_anchor(cs->kept[f[4]]);
      pr.star_faces.push_back({q, a >= 0 && pl.anchor[static_cast<size_t>(a)] == 1 ? uint32_t(a) < in.owned
                                                                                   : lowest_row_owned(q)});
    }
  }
  pr.alone = in.duplicate_tolerance < lat.tolerance();
  in.pattern = &pr;
}

void finish_pattern(const PatternPrep& pp, const LocalInput& in, const PatternLocal& pl, LocalResult& r) {
  if (r.inverted)
    throw PatternInverted(fmt::format("{} tets of the pattern mesh are flat or inverted at the atoms' actual "
                                      "positions (e.g. at row {}); the sample is too deformed for --tetra pattern, "
                                      "use --tetra delaunay",
                                      r.inverted, r.inverted_row));
  BrickMesh& m = r.mesh;
  std::vector<int64_t> rows;
  m.pattern_tets = 0;
  // the owned anchors' tets, in row order and pattern order
  double volume = 0;
  const auto& sb = pp.pattern.site_begin;
  for (uint32_t i = 0; i < in.owned; ++i) {
    if (pl.anchor[i] != 1) continue;
    rows.push_back(in.row[i]);
    const SiteKey& k = *pl.site[i];
    m.pattern_tets += pp.pattern.anchored(k.site);
    for (uint32_t t = sb[static_cast<size_t>(k.site)]; t < sb[static_cast<size_t>(k.site) + 1]; ++t) {
      std::array<Vec3, 4> p;
      for (size_t x = 0; x < 4; ++x) p[x] = pl.actual[pl.at.find(pp.pattern.tets[t][x].shifted(k.cell))];
      volume += std::abs(dot(p[1] - p[0], cross(p[2] - p[0], p[3] - p[0]))) / 6;
    }
  }
  m.volume += volume;
  m.anchor_runs = anchor_runs(rows);
}

std::optional<PatternPrep> choose_pattern(const Store& store, const PrepOptions& opt, double alpha) {
  if (opt.tetra != "auto" && opt.tetra != "delaunay" && opt.tetra != "pattern" && opt.tetra != "auto-delaunay")
    throw UsageError(fmt::format("--tetra: '{}' is not auto, delaunay or pattern", opt.tetra));
  // auto-delaunay: auto's second run after the pattern failed (prep.cpp)
  if (opt.tetra == "delaunay" || opt.tetra == "auto-delaunay") return std::nullopt;
  const bool must = opt.tetra == "pattern";
  const StoreMeta& meta = store.meta();
  std::optional<CrystalSpec> spec;
  if (!opt.crystal.empty())
    spec = read_crystal(opt.crystal);
  else
    spec = meta.crystal;
  if (!spec) {
    if (must)
      throw InputError(fmt::format("{}: --tetra pattern needs a crystal spec; pass --crystal SPEC or import with "
                                   "--crystal",
                                   opt.store));
    return std::nullopt;
  }
  if (has_periodic_axes(meta)) {
    if (must)
      throw UsageError(fmt::format("{}: --tetra pattern does not handle periodic cells yet; use --tetra delaunay",
                                   opt.store));
    return std::nullopt;
  }
  if (!std::isfinite(alpha)) {
    // the hull faces are certified against the atoms' own extreme points,
    // which the moved atoms no longer are
    if (must)
      throw UsageError(fmt::format("{}: --tetra pattern needs an alpha filter; --alpha none keeps the convex hull, "
                                   "use --tetra delaunay for it",
                                   opt.store));
    return std::nullopt;
  }
  double extent = 1;
  for (size_t k = 0; k < 3; ++k) extent = std::max({extent, std::abs(meta.bounds.lo[k]), std::abs(meta.bounds.hi[k])});
  std::optional<PatternPrep> pp;
  try {
    pp = make_pattern_prep(*spec, default_site_tolerance(*spec), extent, alpha);
  } catch (const InputError&) {
    if (must) throw;
    return std::nullopt;
  }
  if (must) return pp;
  // auto: the atoms of a cube in the middle of the sample
  constexpr double kTarget = 20000;
  const Vec3 ext = meta.bounds.hi - meta.bounds.lo;
  double volume = 1;
  for (size_t k = 0; k < 3; ++k) volume *= std::max(ext[k], 1e-9);
  const double side = std::cbrt(kTarget * volume / std::max<double>(1, double(meta.atoms)));
  Bounds3 cube;
  for (size_t k = 0; k < 3; ++k) {
    const double c = meta.bounds.lo[k] + ext[k] / 2, h = std::min(side, ext[k]) / 2;
    cube.lo[k] = c - h;
    cube.hi[k] = c + h;
  }
  std::vector<Vec3> pos;
  std::vector<int64_t> rows;
  atoms_in_box(store, cube, pos, rows);
  size_t matched = 0;
  for (const auto& s : match_sites(pp->lattice, pos)) matched += s.has_value();
  if (2 * matched < pos.size() || pos.empty()) return std::nullopt;
  return pp;
}

}  // namespace mvis
