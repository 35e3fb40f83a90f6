#include "prep/simplify.h"

#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <fmt/format.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>
#include <optional>
#include <queue>
#include <unordered_map>
#include <tuple>

#include "io/defects.h"
#include "io/error.h"
#include "io/lattice.h"
#include "io/pattern_mesh.h"
#include "io/progress.h"
#include "io/store.h"
#include "io/structure.h"
#include "prep/work_files.h"
#include "stream/brick_cache.h"
#include "stream/brick_pipeline.h"

namespace mvis {

namespace {

using K = CGAL::Exact_predicates_inexact_constructions_kernel;
using Point = K::Point_3;

/// A mesh vertex: an atom row and its image shift (0 without periodic
/// images). Ordered as the tets' vertices are (row, then shift).
struct VKey {
  int64_t row;
  std::array<int8_t, 3> s;
  auto tie() const { return std::tie(row, s); }
  bool operator<(const VKey& o) const { return tie() < o.tie(); }
  bool operator==(const VKey& o) const { return tie() == o.tie(); }
};

using Tet = std::array<uint32_t, 4>;

constexpr size_t kMaxStar = 160;
/// Volume over the cube of the RMS edge length, regular tet = 1.
constexpr double kMinQuality = 1e-3;

/// Volume over the cube of the RMS edge length, scaled to 1 for a regular
/// tet (0 for a flat one).
double quality(const Vec3& a, const Vec3& b, const Vec3& c, const Vec3& d) {
  const double vol = std::abs(dot(b - a, cross(c - a, d - a))) / 6;
  double e2 = 0;
  const Vec3* p[4] = {&a, &b, &c, &d};
  for (int i = 0; i < 4; ++i)
    for (int j = i + 1; j < 4; ++j) {
      const Vec3 e = *p[i] - *p[j];
      e2 += dot(e, e);
    }
  const double rms = std::sqrt(e2 / 6);
  return rms > 0 ? vol / (rms * rms * rms) * 6 * std::sqrt(2.0) : 0;
}

class Collapser {
 public:
  explicit Collapser(const SimplifyInput& in) : in_(in) { build(); }
  void run();
  BrickSimplified result() const;

 private:
  /// Local vertex ids are numbered in key order (build), so (len2, u, v)
  /// orders as (len2, key u, key v) does; 16 bytes keep the heap, the
  /// stage's largest cost, in cache.
  struct Cand {
    double len2;
    uint32_t u, v;
    bool operator>(const Cand& o) const { return std::tie(len2, u, v) > std::tie(o.len2, o.u, o.v); }
  };
  void build();
  /// The move u -> v when it can pass and is not queued yet (then marked queued).
  std::optional<Cand> move(uint32_t u, uint32_t v);
  void push(uint32_t u, uint32_t v);
  void push_star(uint32_t v);
  bool try_collapse(uint32_t u, uint32_t v);
  int orient(const Tet& t) const {
    return static_cast<int>(CGAL::orientation(pt_[t[0]], pt_[t[1]], pt_[t[2]], pt_[t[3]]));
  }
  double tet_quality(const Tet& t) const { return quality(pos_[t[0]], pos_[t[1]], pos_[t[2]], pos_[t[3]]); }

  const SimplifyInput& in_;
  std::vector<VKey> key_;
  std::vector<Vec3> pos_;
  std::vector<Point> pt_;
  std::vector<float> value_;
  std::vector<char> frozen_, vert_alive_;
  std::vector<Tet> tets_;
  std::vector<int8_t> sign_;
  std::vector<char> alive_;
  std::vector<std::vector<uint32_t>> inc_;  ///< live tets of each vertex
  /// The moves shortest first: the first ones sorted once (build), the
  /// ones queued again after collapses in a heap, popped in one order.
  std::vector<Cand> first_moves_;
  size_t next_first_ = 0;
  std::priority_queue<Cand, std::vector<Cand>, std::greater<Cand>> queue_;
  /// The targets v of u's moves (u, v) waiting in queue_: a move is queued
  /// once. A second copy would pop right after the first (same key) and
  /// meet the same stars, so it could only fail: leaving it out changes
  /// nothing but the heap's size.
  std::vector<std::vector<uint32_t>> queued_;
  std::vector<double> quality_;  ///< of each live tet
  // scratch of try_collapse and push_star: vertex marks valid while they
  // equal stamp_ (no clearing between attempts), lk(uv)'s edges, and the
  // qualities of the stretched tets
  uint32_t stamp_ = 0;
  std::vector<uint32_t> in_link_v_, in_link_uv_;
  std::vector<std::pair<uint32_t, uint32_t>> euv_;
  std::vector<double> stretched_quality_;
  bool in_star_of_v(uint32_t v, uint32_t a, uint32_t b, uint32_t c) const;
};

void Collapser::build() {
  const auto& tets = *in_.tets;
  const bool images = in_.images && !in_.images->empty();
  // local vertex ids in key order (independent of the tets' order)
  std::vector<std::pair<VKey, uint32_t>> slots;
  slots.reserve(tets.size() * 4);
  for (size_t t = 0; t < tets.size(); ++t)
    for (size_t k = 0; k < 4; ++k) {
      VKey key{tets[t][k], {0, 0, 0}};
      if (images) key.s = {(*in_.images)[t][3 * k], (*in_.images)[t][3 * k + 1], (*in_.images)[t][3 * k + 2]};
      slots.push_back({key, static_cast<uint32_t>(4 * t + k)});
    }
  std::sort(slots.begin(), slots.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
  tets_.assign(tets.size(), Tet{});
  for (size_t i = 0; i < slots.size(); ++i) {
    if (i == 0 || !(slots[i].first == slots[i - 1].first)) key_.push_back(slots[i].first);
    tets_[slots[i].second / 4][slots[i].second % 4] = static_cast<uint32_t>(key_.size() - 1);
  }
  const size_t nv = key_.size();
  pos_.resize(nv);
  pt_.resize(nv);
  value_.resize(nv);
  for (size_t v = 0; v < nv; ++v) {
    pos_[v] = in_.position(key_[v].row, {key_[v].s[0], key_[v].s[1], key_[v].s[2]});
    pt_[v] = Point(pos_[v][0], pos_[v][1], pos_[v][2]);
    value_[v] = in_.value(key_[v].row);
  }
  inc_.assign(nv, {});
  in_link_v_.assign(nv, 0);
  in_link_uv_.assign(nv, 0);
  quality_.resize(tets_.size());
  sign_.resize(tets_.size());
  alive_.assign(tets_.size(), 1);
  for (uint32_t t = 0; t < tets_.size(); ++t) {
    sign_[t] = static_cast<int8_t>(orient(tets_[t]));
    quality_[t] = tet_quality(tets_[t]);
    for (uint32_t v : tets_[t]) inc_[v].push_back(t);
  }
  // boundary faces of the brick's tets (the surface and the faces towards
  // the other bricks' tets) appear once: their vertices are frozen
  std::vector<std::array<uint32_t, 3>> faces;
  faces.reserve(tets_.size() * 4);
  for (const Tet& t : tets_)
    for (int skip = 0; skip < 4; ++skip) {
      std::array<uint32_t, 3> f{};
      for (int k = 0, j = 0; k < 4; ++k)
        if (k != skip) f[static_cast<size_t>(j++)] = t[static_cast<size_t>(k)];
      std::sort(f.begin(), f.end());
      faces.push_back(f);
    }
  std::sort(faces.begin(), faces.end());
  frozen_.assign(nv, 0);
  for (size_t i = 0; i < faces.size();) {
    size_t j = i;
    while (j < faces.size() && faces[j] == faces[i]) ++j;
    if (j - i == 1)
      for (uint32_t v : faces[i]) frozen_[v] = 1;
    i = j;
  }
  vert_alive_.assign(nv, 1);
  queued_.assign(nv, {});
  // each edge once (it is in about five tets), both ways
  std::vector<std::pair<uint32_t, uint32_t>> edges;
  edges.reserve(tets_.size() * 6);
  for (const Tet& t : tets_)
    for (size_t a = 0; a < 4; ++a)
      for (size_t b = a + 1; b < 4; ++b) edges.push_back(std::minmax(t[a], t[b]));
  std::sort(edges.begin(), edges.end());
  edges.erase(std::unique(edges.begin(), edges.end()), edges.end());
  first_moves_.reserve(edges.size() * 2);
  for (const auto& [a, b] : edges)
    for (const auto& [x, y] : {std::pair{a, b}, std::pair{b, a}})
      if (const auto c = move(x, y)) first_moves_.push_back(*c);
  std::sort(first_moves_.begin(), first_moves_.end(), [](const Cand& a, const Cand& b) { return b > a; });
}

std::optional<Collapser::Cand> Collapser::move(uint32_t u, uint32_t v) {
  // only moves that can pass: u free, u's and v's values equal (NaN never)
  if (frozen_[u] || !(value_[u] == value_[v])) return std::nullopt;
  auto& q = queued_[u];
  if (std::find(q.begin(), q.end(), v) != q.end()) return std::nullopt;
  q.push_back(v);
  const Vec3 e = pos_[u] - pos_[v];
  return Cand{dot(e, e), u, v};
}

void Collapser::push(uint32_t u, uint32_t v) {
  if (const auto c = move(u, v)) queue_.push(*c);
}

void Collapser::push_star(uint32_t v) {
  // the edges at v: their stars changed (shortest first again)
  ++stamp_;
  for (uint32_t t : inc_[v])
    for (uint32_t w : tets_[t])
      if (w != v && in_link_v_[w] != stamp_) {
        in_link_v_[w] = stamp_;
        push(v, w), push(w, v);
      }
}

bool Collapser::in_star_of_v(uint32_t v, uint32_t a, uint32_t b, uint32_t c) const {
  // a tet of v's star holding a, b (and c, unless it is v itself)
  for (uint32_t t : inc_[v]) {
    const Tet& s = tets_[t];
    auto has = [&](uint32_t x) { return s[0] == x || s[1] == x || s[2] == x || s[3] == x; };
    if (has(a) && has(b) && has(c)) return true;
  }
  return false;
}


bool Collapser::try_collapse(uint32_t u, uint32_t v) {
  if (!vert_alive_[u] || !vert_alive_[v]) return false;
  // a star of more than kMaxStar tets is not grown: the checks below cost
  // the size of v's star, and shortest-first in a lattice (equal lengths,
  // ties by row) would pour whole regions onto one vertex. (Tested first:
  // a pattern block's cone apex has hundreds of tets, and its moves are
  // popped after every collapse next to it.)
  if (inc_[v].size() + inc_[u].size() > kMaxStar) return false;
  const float c = value_[u];
  bool adjacent = false;
  for (uint32_t t : inc_[u]) {
    for (uint32_t w : tets_[t]) {
      if (!(value_[w] == c)) return false;  // the lossless rule, over every atom of u's star
      adjacent = adjacent || w == v;
    }
  }
  if (!adjacent) return false;
  // the floor: with --simplify-quality the worst tet of u's star, else
  // kMinQuality (or that worst, when lower): no sliver so thin that a
  // double-precision consumer (the renderers, VTK) would see it flat
  double worst = std::numeric_limits<double>::infinity();
  for (uint32_t t : inc_[u]) worst = std::min(worst, quality_[t]);
  const double floor = in_.quality_floor ? worst : std::min(worst, kMinQuality);
  // stretched tets: orientation kept strictly, still owned by the brick
  stretched_quality_.clear();
  for (uint32_t t : inc_[u]) {
    Tet s = tets_[t];
    bool has_v = false;
    for (auto& w : s) {
      has_v = has_v || w == v;
      if (w == u) w = v;
    }
    if (has_v) continue;
    if (orient(s) != sign_[t]) return false;
    VKey low = key_[s[0]];
    for (uint32_t w : s) low = std::min(low, key_[w]);
    if (in_.owned_by_lowest_row &&
        (low.row < static_cast<int64_t>(in_.first) || low.row >= static_cast<int64_t>(in_.last) ||
         low.s != std::array<int8_t, 3>{0, 0, 0}))
      return false;
    stretched_quality_.push_back(tet_quality(s));
    if (stretched_quality_.back() < floor) return false;
  }
  // the link condition lk(u) ∩ lk(v) = lk(uv), for vertices, edges and
  // faces. lk(uv) is the edges opposite uv in the tets holding both; a tet
  // of u's star holding v adds to lk(u) only v and lk(uv)'s own simplices,
  // so only the faces opposite u in the other tets are checked against v's
  // star (u and v themselves are no common vertices).
  ++stamp_;
  for (uint32_t t : inc_[v])
    for (uint32_t w : tets_[t]) in_link_v_[w] = stamp_;
  euv_.clear();
  for (uint32_t t : inc_[u]) {
    const Tet& s = tets_[t];
    if (std::find(s.begin(), s.end(), v) == s.end()) continue;
    std::array<uint32_t, 2> e{};
    for (int k = 0, j = 0; k < 4; ++k)
      if (s[static_cast<size_t>(k)] != u && s[static_cast<size_t>(k)] != v) e[static_cast<size_t>(j++)] = s[static_cast<size_t>(k)];
    in_link_uv_[e[0]] = in_link_uv_[e[1]] = stamp_;
    euv_.push_back(std::minmax(e[0], e[1]));
  }
  for (uint32_t t : inc_[u]) {
    const Tet& s = tets_[t];
    if (std::find(s.begin(), s.end(), v) != s.end()) continue;
    std::array<uint32_t, 3> f{};
    for (int k = 0, j = 0; k < 4; ++k)
      if (s[static_cast<size_t>(k)] != u) f[static_cast<size_t>(j++)] = s[static_cast<size_t>(k)];
    int common = 0;
    for (uint32_t w : f) {
      if (in_link_v_[w] != stamp_) continue;
      if (in_link_uv_[w] != stamp_) return false;  // a common vertex outside lk(uv)
      ++common;
    }
    if (common < 2) continue;
    for (int a = 0; a < 3; ++a)
      for (int b = a + 1; b < 3; ++b) {
        const uint32_t x = f[static_cast<size_t>(a)], y = f[static_cast<size_t>(b)];
        if (in_link_v_[x] != stamp_ || in_link_v_[y] != stamp_) continue;
        if (std::find(euv_.begin(), euv_.end(), std::pair<uint32_t, uint32_t>(std::minmax(x, y))) != euv_.end()) continue;
        if (in_star_of_v(v, x, y, v)) return false;  // a common edge outside lk(uv)
      }
    if (common == 3 && in_star_of_v(v, f[0], f[1], f[2])) return false;  // a common face
  }

  // collapse: the tets of uv vanish, the rest of u's star moves to v
  size_t moved = 0;
  for (uint32_t t : inc_[u]) {
    Tet& s = tets_[t];
    if (std::find(s.begin(), s.end(), v) != s.end()) {
      alive_[t] = 0;
      for (uint32_t w : s)
        if (w != u) {
          auto& l = inc_[w];
          l.erase(std::find(l.begin(), l.end(), t));
        }
    } else {
      for (auto& w : s)
        if (w == u) w = v;
      quality_[t] = stretched_quality_[moved++];
      inc_[v].push_back(t);
    }
  }
  inc_[u].clear();
  vert_alive_[u] = 0;
  return true;
}

void Collapser::run() {
  while (next_first_ < first_moves_.size() || !queue_.empty()) {
    Cand c;
    if (queue_.empty() || (next_first_ < first_moves_.size() && queue_.top() > first_moves_[next_first_])) {
      c = first_moves_[next_first_++];
    } else {
      c = queue_.top();
      queue_.pop();
    }
    auto& q = queued_[c.u];
    q.erase(std::find(q.begin(), q.end(), c.v));
    if (try_collapse(c.u, c.v)) push_star(c.v);
  }
}

BrickSimplified Collapser::result() const {
  BrickSimplified out;
  out.full_tets = tets_.size();
  const bool images = in_.images && !in_.images->empty();
  for (uint32_t t = 0; t < tets_.size(); ++t) {
    if (!alive_[t]) continue;
    std::array<uint32_t, 4> s = tets_[t];
    std::sort(s.begin(), s.end(), [&](uint32_t a, uint32_t b) { return key_[a] < key_[b]; });
    if (in_.owned_by_lowest_row &&
        (key_[s[0]].s != std::array<int8_t, 3>{0, 0, 0} || key_[s[0]].row < static_cast<int64_t>(in_.first)))
      throw InternalError("simplify: a tet left its brick");
    out.tets.push_back({key_[s[0]].row, key_[s[1]].row, key_[s[2]].row, key_[s[3]].row});
    if (images) {
      TetImages im{};
      for (size_t k = 0; k < 4; ++k)
        for (size_t a = 0; a < 3; ++a) im[3 * k + a] = key_[s[k]].s[a];
      out.tet_images.push_back(im);
    }
    const Vec3 &a = pos_[s[0]], &b = pos_[s[1]], &c = pos_[s[2]], &d = pos_[s[3]];
    out.volume += std::abs(dot(b - a, cross(c - a, d - a))) / 6;
  }
  return out;
}

}  // namespace

BrickSimplified simplify_brick(const SimplifyInput& in) {
  Collapser c(in);
  c.run();
  return c.result();
}

namespace {

/// A block of k x k x k lattice cells, cells [0, k)^3 (a block at k B is
/// its shift by k B): the pattern tets anchored in it and what replaces
/// them. Made once per pattern and k, from the sites only.
struct BlockTemplate {
  int k = 0;
  std::vector<SiteKey> anchors;              ///< every (cell, basis site) of the block that anchors tets
  std::vector<std::array<SiteKey, 4>> tets;  ///< the block's pattern tets that the cones replace
  std::vector<std::array<SiteKey, 4>> kept;  ///< the others (peeled off): kept as they are
  std::vector<SiteKey> verts;                ///< the vertices of all the block's tets, sorted
  /// The faces of `tets` not shared by two of them, ordered so that their
  /// tet lies on the positive side (orientation(a, b, c, inner) > 0 at the
  /// ideal sites).
  std::vector<std::array<SiteKey, 3>> faces;
  SiteKey centre;  ///< the cones' apex: the vertex off the boundary nearest the block's middle
  bool usable = false;
};

int32_t floor_div(int32_t a, int32_t k) { return a >= 0 ? a / k : -((-a + k - 1) / k); }

BlockTemplate make_block_template(const PatternStorage& ps, int k) {
  BlockTemplate bt;
  bt.k = k;
  if (k < 2) return bt;
  const LatticeSites& lat = ps.lattice;
  const CellPattern& pat = ps.pattern;
  auto pt = [&](const SiteKey& s) {
    const Vec3 p = lat.position(s);
    return Point(p[0], p[1], p[2]);
  };
  for (int32_t x = 0; x < k; ++x)
    for (int32_t y = 0; y < k; ++y)
      for (int32_t z = 0; z < k; ++z)
        for (int32_t s = 0; s < static_cast<int32_t>(lat.basis()); ++s) {
          if (pat.anchored(s) == 0) continue;
          bt.anchors.push_back({{x, y, z}, s});
          for (uint32_t t = pat.site_begin[static_cast<size_t>(s)]; t < pat.site_begin[static_cast<size_t>(s) + 1]; ++t) {
            std::array<SiteKey, 4> q{};
            for (size_t v = 0; v < 4; ++v) q[v] = pat.tets[t][v].shifted({x, y, z});
            bt.tets.push_back(q);
          }
        }
  for (const auto& t : bt.tets) bt.verts.insert(bt.verts.end(), t.begin(), t.end());
  std::sort(bt.verts.begin(), bt.verts.end());
  bt.verts.erase(std::unique(bt.verts.begin(), bt.verts.end()), bt.verts.end());
  // the boundary of the tets in `alive`: faces met once, ordered so that
  // their tet lies on the positive side
  struct F {
    std::array<SiteKey, 3> f;
    uint32_t tet;
  };
  std::vector<char> alive(bt.tets.size(), 1);
  auto boundary = [&](std::vector<F>& out) {
    std::vector<F> all;
    for (uint32_t t = 0; t < bt.tets.size(); ++t)
      if (alive[t])
        for (size_t skip = 0; skip < 4; ++skip) {
          F f{{}, t};
          for (size_t v = 0, j = 0; v < 4; ++v)
            if (v != skip) f.f[j++] = bt.tets[t][v];
          std::sort(f.f.begin(), f.f.end());
          if (CGAL::orientation(pt(f.f[0]), pt(f.f[1]), pt(f.f[2]), pt(bt.tets[t][skip])) == CGAL::NEGATIVE)
            std::swap(f.f[1], f.f[2]);
          all.push_back(f);
        }
    std::sort(all.begin(), all.end(), [](const F& a, const F& b) {
      auto sa = a.f, sb = b.f;
      std::sort(sa.begin(), sa.end());
      std::sort(sb.begin(), sb.end());
      return std::tie(sa, a.tet) < std::tie(sb, b.tet);
    });
    out.clear();
    auto same = [](const F& a, const F& b) {
      auto sa = a.f, sb = b.f;
      std::sort(sa.begin(), sa.end());
      std::sort(sb.begin(), sb.end());
      return sa == sb;
    };
    for (size_t i = 0; i < all.size();) {
      size_t j = i;
      while (j < all.size() && same(all[j], all[i])) ++j;
      if (j - i == 1) out.push_back(all[i]);
      i = j;
    }
  };
  std::vector<F> faces;
  boundary(faces);
  // the apex: the vertex off the boundary nearest the block's middle
  std::vector<SiteKey> on_boundary;
  for (const auto& f : faces) on_boundary.insert(on_boundary.end(), f.f.begin(), f.f.end());
  std::sort(on_boundary.begin(), on_boundary.end());
  const Mat3& A = lat.vectors();
  const Vec3 middle = lat.origin() + 0.5 * double(k) * (A[0] + A[1] + A[2]);
  double best = std::numeric_limits<double>::infinity();
  for (const SiteKey& v : bt.verts) {
    if (std::binary_search(on_boundary.begin(), on_boundary.end(), v)) continue;
    const double d = norm(lat.position(v) - middle);
    if (d < best) best = d, bt.centre = v;  // ties: the lowest site (verts are sorted)
  }
  if (!std::isfinite(best)) return bt;
  // the apex sees a face when it lies on its inner side by a quarter of
  // its shortest edge at the ideal sites: not by a rounding of the grid
  // (sites coplanar with the apex), so that atoms near their sites keep it
  const Vec3 apex = lat.position(bt.centre);
  auto sees = [&](const std::array<SiteKey, 3>& f) {
    const Vec3 a = lat.position(f[0]), b = lat.position(f[1]), c = lat.position(f[2]);
    const Vec3 n = cross(b - a, c - a);
    const double shortest = std::min({norm(b - a), norm(c - b), norm(a - c)});
    return dot(n, apex - a) > 0.25 * shortest * norm(n);
  };
  // Peel: the union of a block's pattern tets is a staircase, neither
  // star-shaped from the apex nor always a manifold. Tets on a boundary face
  // that the apex does not see, or on a boundary edge met by
  // other than two boundary faces, leave the cone region (they are kept as
  // they are) until none is left.
  for (;;) {
    std::vector<std::pair<std::pair<SiteKey, SiteKey>, uint32_t>> edges;
    bool removed = false;
    for (const auto& f : faces) {
      if (!sees(f.f)) {
        alive[f.tet] = 0;
        removed = true;
      }
      for (size_t a = 0; a < 3; ++a) edges.push_back({std::minmax(f.f[a], f.f[(a + 1) % 3]), f.tet});
    }
    std::sort(edges.begin(), edges.end());
    for (size_t i = 0; i < edges.size();) {
      size_t j = i;
      while (j < edges.size() && edges[j].first == edges[i].first) ++j;
      if (j - i != 2) {
        for (size_t x = i; x < j; ++x) alive[edges[x].second] = 0;
        removed = true;
      }
      i = j;
    }
    if (!removed) break;
    boundary(faces);
    if (faces.empty()) return bt;
  }
  for (const auto& f : faces) bt.faces.push_back(f.f);
  std::vector<std::array<SiteKey, 4>> cone_tets;
  for (uint32_t t = 0; t < bt.tets.size(); ++t) (alive[t] ? cone_tets : bt.kept).push_back(bt.tets[t]);
  bt.tets = std::move(cone_tets);
  // the apex stayed inside, and the cones fill the peeled region's volume
  for (const auto& f : bt.faces)
    if (std::find(f.begin(), f.end(), bt.centre) != f.end()) return bt;
  auto vol = [&](const SiteKey& a, const SiteKey& b, const SiteKey& c, const SiteKey& d) {
    const Vec3 p = lat.position(a);
    return dot(lat.position(b) - p, cross(lat.position(c) - p, lat.position(d) - p)) / 6;
  };
  double v_tets = 0, v_cones = 0;
  for (const auto& t : bt.tets) v_tets += std::abs(vol(t[0], t[1], t[2], t[3]));
  for (const auto& f : bt.faces) v_cones += vol(f[0], f[1], f[2], bt.centre);
  bt.usable = std::abs(v_cones - v_tets) <= 1e-9 * v_tets && bt.faces.size() + bt.kept.size() < bt.tets.size() + bt.kept.size();
  return bt;
}

/// What the pattern part of a brick becomes before the collapses.
struct PatternPart {
  std::vector<std::array<int64_t, 4>> tets;  ///< cones, then the expanded pattern tets of the other anchors
  uint64_t blocks = 0, tried = 0;
};

/// The pattern tets of one brick (anchors: its anchor rows and their
/// sites; at: the rows at the sites within reach): each block whose anchors
/// are all the brick's becomes the cone from its centre over its boundary
/// faces when
///  - every atom of the block's tets has the same value, not NaN (the
///    lossless rule of the collapses: bitwise-equal, 0 for the defect
///    channels);
///  - every cone is positive at the atoms' actual positions (CGAL's exact
///    orientation): the block's pattern tets fill a region whose boundary
///    is those faces, outward, so positive cones from one apex cover each
///    of its points exactly once (the winding number of the boundary) and
///    nothing outside it; their faces pair up as the boundary's edges do;
///  - no cone is worse than the floor of the collapses (min(worst of the
///    block's tets, 1e-3), or that worst with the quality floor).
/// The block's boundary faces are kept, so its neighbours still meet it
/// face to face. Every other anchor's pattern tets are expanded.
PatternPart pattern_part(const BlockTemplate& bt, const CellPattern& pat,
                         const std::vector<std::pair<int64_t, SiteKey>>& anchors,
                         const std::unordered_map<SiteKey, int64_t, SiteKeyHash>& at, const SimplifyInput& in) {
  PatternPart out;
  auto row_at = [&](const SiteKey& s) {
    auto it = at.find(s);
    if (it == at.end())
      throw IoError(fmt::format("simplify: no atom at a site of a pattern tet (cell {},{},{} site {}); the atoms "
                                "changed after prep (run mvis prep again)",
                                s.cell[0], s.cell[1], s.cell[2], s.site));
    return it->second;
  };
  std::unordered_map<SiteKey, size_t, SiteKeyHash> anchor_of;
  anchor_of.reserve(anchors.size());
  for (size_t i = 0; i < anchors.size(); ++i) anchor_of.emplace(anchors[i].second, i);
  std::vector<char> covered(anchors.size(), 0);
  if (bt.usable) {
    const int32_t k = bt.k;
    std::vector<std::array<int32_t, 3>> blocks;
    for (const auto& a : anchors)
      blocks.push_back({floor_div(a.second.cell[0], k), floor_div(a.second.cell[1], k), floor_div(a.second.cell[2], k)});
    std::sort(blocks.begin(), blocks.end());
    blocks.erase(std::unique(blocks.begin(), blocks.end()), blocks.end());
    std::vector<size_t> idx;
    std::vector<int64_t> vrow;
    std::unordered_map<SiteKey, int64_t, SiteKeyHash> local;
    for (const auto& B : blocks) {
      const std::array<int32_t, 3> base{k * B[0], k * B[1], k * B[2]};
      idx.clear();
      bool ok = true;
      for (const SiteKey& a : bt.anchors) {
        auto it = anchor_of.find(a.shifted(base));
        if (it == anchor_of.end()) {
          ok = false;
          break;
        }
        idx.push_back(it->second);
      }
      if (!ok) continue;
      ++out.tried;
      // the lossless rule over every atom of the block's tets
      local.clear();
      float c = 0;
      for (size_t i = 0; i < bt.verts.size() && ok; ++i) {
        const int64_t r = row_at(bt.verts[i].shifted(base));
        local.emplace(bt.verts[i], r);
        const float v = in.value(r);
        if (i == 0) c = v;
        ok = v == c;  // NaN never equal
      }
      if (!ok) continue;
      auto p = [&](const SiteKey& s) { return in.position(local.at(s), ImageShift{0, 0, 0}); };
      const Vec3 apex = p(bt.centre);
      const Point apex_pt(apex[0], apex[1], apex[2]);
      double worst_cone = std::numeric_limits<double>::infinity();
      for (const auto& f : bt.faces) {
        const Vec3 a = p(f[0]), b = p(f[1]), d = p(f[2]);
        if (CGAL::orientation(Point(a[0], a[1], a[2]), Point(b[0], b[1], b[2]), Point(d[0], d[1], d[2]), apex_pt) !=
            CGAL::POSITIVE) {
          ok = false;
          break;
        }
        worst_cone = std::min(worst_cone, quality(a, b, d, apex));
      }
      if (!ok) continue;
      if (in.quality_floor || worst_cone < kMinQuality) {
        double worst = std::numeric_limits<double>::infinity();
        for (const auto& t : bt.tets) worst = std::min(worst, quality(p(t[0]), p(t[1]), p(t[2]), p(t[3])));
        const double floor = in.quality_floor ? worst : std::min(worst, kMinQuality);
        if (worst_cone < floor) continue;
      }
      for (const auto& f : bt.faces) {
        std::array<int64_t, 4> q{local.at(f[0]), local.at(f[1]), local.at(f[2]), local.at(bt.centre)};
        std::sort(q.begin(), q.end());
        out.tets.push_back(q);
      }
      for (const auto& t : bt.kept) {
        std::array<int64_t, 4> q{local.at(t[0]), local.at(t[1]), local.at(t[2]), local.at(t[3])};
        std::sort(q.begin(), q.end());
        out.tets.push_back(q);
      }
      for (size_t i : idx) covered[i] = 1;
      ++out.blocks;
    }
  }
  for (size_t i = 0; i < anchors.size(); ++i) {
    if (covered[i]) continue;
    const SiteKey& a = anchors[i].second;
    for (uint32_t t = pat.site_begin[static_cast<size_t>(a.site)]; t < pat.site_begin[static_cast<size_t>(a.site) + 1];
         ++t) {
      std::array<int64_t, 4> q{};
      for (size_t v = 0; v < 4; ++v) q[v] = row_at(pat.tets[t][v].shifted(a.cell));
      std::sort(q.begin(), q.end());
      out.tets.push_back(q);
    }
  }
  return out;
}

}  // namespace

namespace {

/// Each atom's value of `channel`, a brick at a time: what the renderer
/// interpolates, as a float; NaN where a defect channel is not 0. With a
/// flat interval [lo, hi], every atom whose value lies in it (the defect
/// formula: all three of its channels) gets one value, `flat_value_`: the
/// least float in [lo, hi]. No atom outside the interval can hold that
/// float (it is in the interval), so the bitwise rule of the collapses
/// never mixes the two.
class ChannelValues {
 public:
  ChannelValues(const Store& store, BrickCache& atoms, const std::string& channel,
                const std::optional<std::pair<double, double>>& flat)
      : store_(store), atoms_(atoms), channel_(channel), flat_(flat), cache_(64u << 20) {
    for (const auto& b : store.bricks()) offsets_.push_back(b.offset);
    const auto& names = store.meta().scalar_names;
    scalar_ = int(std::find(names.begin(), names.end(), channel) - names.begin());
    if (flat_) {
      flat_value_ = static_cast<float>(flat_->first);
      if (double(flat_value_) < flat_->first) flat_value_ = std::nextafter(flat_value_, HUGE_VALF);
    }
  }
  std::shared_ptr<const std::vector<float>> get(size_t brick) {
    return cache_.get(brick, [&] { return load(brick); },
                      [](const std::vector<float>& v) { return uint64_t(v.size() * 4 + 64); });
  }
  size_t brick_of(uint64_t row) const {
    return size_t(std::upper_bound(offsets_.begin(), offsets_.end(), row) - offsets_.begin()) - 1;
  }

 private:
  std::shared_ptr<std::vector<float>> load(size_t brick) const {
    const BrickInfo& bi = store_.bricks()[brick];
    auto v = std::make_shared<std::vector<float>>(bi.count, 0.f);
    const float nan = std::numeric_limits<float>::quiet_NaN();
    if (channel_ == "defects" || channel_.rfind("defect_", 0) == 0) {
      // the paper's rule: only atoms with zero defect values (all the
      // channels the defect colour formula reads) are collapsed around
      const std::vector<DefectChannel> which =
          channel_ == "defects"
              ? std::vector<DefectChannel>{DefectChannel::PositionalNorm, DefectChannel::ExtraNorm,
                                           DefectChannel::VacancyNorm}
              : std::vector<DefectChannel>{parse_defect_column(channel_, "--simplify-for")};
      const auto cols = read_defect_rows(store_, bi.offset, bi.count, which);
      for (const auto& col : cols)
        for (size_t i = 0; i < bi.count; ++i)
          if (col[i] != 0) (*v)[i] = nan;
      if (flat_)
        for (size_t i = 0; i < bi.count; ++i)
          if (std::all_of(cols.begin(), cols.end(), [&](const std::vector<float>& c) { return in_flat(c[i]); }))
            (*v)[i] = flat_value_;
      return v;
    }
    if (is_structure_channel(channel_)) {
      *v = read_structure_rows(store_, bi.offset, bi.count, {channel_}).front();
    } else {
      const auto atoms = atoms_.get(brick);
      for (size_t i = 0; i < bi.count; ++i)
        (*v)[i] = channel_ == "species" ? float(atoms->species[i]) : float(atoms->scalars[size_t(scalar_)][i]);
    }
    if (flat_)
      for (float& x : *v)
        if (in_flat(x)) x = flat_value_;
    return v;
  }
  bool in_flat(float x) const { return double(x) >= flat_->first && double(x) <= flat_->second; }  // NaN: no
  const Store& store_;
  BrickCache& atoms_;
  std::string channel_;
  std::optional<std::pair<double, double>> flat_;
  float flat_value_ = 0;
  int scalar_ = 0;
  LruCache<size_t, std::vector<float>> cache_;
  std::vector<uint64_t> offsets_;
};

}  // namespace

std::pair<double, double> parse_simplify_flat(const std::string& text) {
  const auto bad = [&] {
    return UsageError(fmt::format("--simplify-flat: '{}' is not LO:HI (two finite numbers, LO <= HI, e.g. 0:0.2)", text));
  };
  const size_t colon = text.find(':');
  if (colon == std::string::npos) throw bad();
  auto number = [&](const std::string& t) {
    size_t used = 0;
    double x = 0;
    try {
      x = std::stod(t, &used);
    } catch (const std::exception&) {
      throw bad();
    }
    if (used != t.size() || !std::isfinite(x)) throw bad();
    return x;
  };
  const double lo = number(text.substr(0, colon)), hi = number(text.substr(colon + 1));
  if (!(lo <= hi)) throw bad();
  return {lo, hi};
}

SimplifyReport run_simplify(const SimplifyOptions& opt) {
  Stopwatch total;
  auto store = Store::open(opt.store);
  const StoreMeta& meta = store->meta();
  const auto& bricks = store->bricks();
  SimplifyReport rep;
  rep.bricks = bricks.size();
  MeshReader mesh(*store);
  if (opt.block_cells < 0 || opt.block_cells > 64)
    throw UsageError(fmt::format("--simplify-block: {} is not a block edge of 0 to 64 cells", opt.block_cells));
  // a pattern mesh files its implied tets under their anchor's brick, not
  // the brick of their lowest row: its bricks' tets are simplified as filed
  // (the frozen faces are still those between the bricks' tet sets), and
  // its blocks of perfect cells become cones without expanding their tets
  const PatternStorage* pattern = mesh.pattern();
  const BlockTemplate blocks = pattern ? make_block_template(*pattern, opt.block_cells) : BlockTemplate{};
  SimplifiedInfo& info = rep.info;
  info.channel = simplify_channel(*store, opt.channel);
  info.mesh_params = mesh.info().params;
  info.values = channel_values_signature(*store, info.channel);
  if (opt.flat && !(opt.flat->first <= opt.flat->second))
    throw UsageError(fmt::format("--simplify-flat: {} is not an interval LO <= HI", flat_text(*opt.flat)));
  info.flat = opt.flat;
  info.params = fmt::format("simplify v3 max_star={} min_quality={} channel={} quality={} values=[{}] mesh=[{}] tets={} bricks={} store={}",
                            kMaxStar, kMinQuality, info.channel, opt.quality_floor, info.values, info.mesh_params, mesh.info().tets,
                            bricks.size(), store->id());
  if (opt.flat) info.params += " flat=" + flat_text(*opt.flat);
  if (pattern)
    info.params += fmt::format(" pattern={:016x} block={} usable={}", pattern->pattern.id(), blocks.k, blocks.usable);
  else if (opt.group_atoms > 0)
    info.params += fmt::format(" group_atoms={}", opt.group_atoms);
  {
    SimplifiedInfo have;
    if (read_simplified_info(*store, have) && have.params == info.params &&
        store->stages()["simplify"] == StageStatus::Done) {
      rep.already_done = true;
      rep.info = have;
      rep.total_s = total.seconds();
      return rep;
    }
  }
  const std::vector<std::string> files = stage_work_files(opt.store, "simplify", bricks.size());
  const bool scalars = std::find(meta.scalar_names.begin(), meta.scalar_names.end(), info.channel) !=
                       meta.scalar_names.end();
  BrickCache cache(*store, opt.mem_bytes / 4, scalars);
  ChannelValues values(*store, cache, info.channel, info.flat);
  // Groups of consecutive bricks simplified as one (--simplify-group-atoms;
  // a Delaunay mesh only): their rows are consecutive, so a tet owned by a
  // brick of the group is owned by the group, and only the faces to other
  // groups are frozen. The groups come from the brick table alone.
  std::vector<std::array<size_t, 2>> groups;
  for (size_t b = 0; b < bricks.size(); ++b) {
    if (!groups.empty() && !pattern && opt.group_atoms > 0) {
      uint64_t n = 0;
      for (size_t x = groups.back()[0]; x <= b; ++x) n += bricks[x].count;
      if (n <= opt.group_atoms) {
        groups.back()[1] = b + 1;
        continue;
      }
    }
    groups.push_back({b, b + 1});
  }
  std::vector<double> costs(groups.size(), 0);
  const std::vector<double> brick_costs = brick_atom_costs(bricks);
  for (size_t g = 0; g < groups.size(); ++g)
    for (size_t b = groups[g][0]; b < groups[g][1]; ++b) costs[g] += brick_costs[b];
  struct Job {
    size_t b = 0, end = 0;  ///< bricks [b, end)
    bool reused = false;
    std::vector<std::array<int64_t, 4>> tets;
    std::vector<TetImages> images;
    BrickSimplified s;
    std::vector<BrickSimplified> parts;  ///< per brick of the group
  };
  std::atomic<size_t> reused{0};
  std::atomic<uint64_t> block_count{0}, blocks_tried{0};
  // a brick in flight: its tets (about 6.5 per atom), their images, and the
  // collapser's vertices, incidences, faces and queue: about 1.5 kB per atom
  uint64_t per_brick = 1, most_atoms = 0;
  for (const auto& g : groups) {
    uint64_t n = 0;
    for (size_t b = g[0]; b < g[1]; ++b) n += bricks[b].count;
    most_atoms = std::max(most_atoms, n);
    per_brick = std::max<uint64_t>(per_brick, n * 1500);
  }
  // one brick (or group) always runs; say so when it alone is over the plan
  if (per_brick > opt.mem_bytes / 2)
    warn(fmt::format("prep: simplify: a brick{} of {} atoms needs about {} (1.5 kB an atom), over half of --mem "
                     "({}); it runs alone and may pass --mem (import with a smaller --brick-atoms{}, or raise --mem)",
                     opt.group_atoms > 0 ? " group" : "", most_atoms, format_bytes(double(per_brick)),
                     format_bytes(double(opt.mem_bytes / 2)),
                     opt.group_atoms > 0 ? ", a smaller --simplify-group-atoms" : ""));
  const bool images = mesh.has_images();
  Stopwatch clock;
  // over the ranks of an mpirun job by atoms, as the defects stage
  run_bricks_on_ranks<Job>(
      costs, {"prep: simplify", bricks_in_flight(opt.mem_bytes / 2, per_brick)},
      [&](size_t g, Job& j) {
        const size_t b = groups[g][0];
        j.b = b;
        j.end = groups[g][1];
        j.parts.resize(j.end - j.b);
        j.reused = true;
        for (size_t x = b; x < j.end && j.reused; ++x)
          j.reused = read_brick_simplified(files[x], info.params, j.parts[x - b]);
        if (j.reused) {
          reused += j.end - j.b;
          return;
        }
        // a pattern mesh: the explicit tets only (the pattern ones come from the anchors)
        uint64_t n = 0;
        for (size_t x = b; x < j.end; ++x)
          n += pattern ? mesh.explicit_tet_brick_count()[x] : mesh.tet_brick_count()[x];
        const uint64_t off = mesh.tet_brick_offset()[b];
        mesh.tets(off, n, j.tets);
        if (images) mesh.tet_images(off, n, j.images);
      },
      [&](Job& j) {
        if (j.reused) return;
        const BrickInfo& bi = bricks[j.b];
        SimplifyInput in;
        in.tets = &j.tets;
        in.images = &j.images;
        in.first = bi.offset;
        in.last = bricks[j.end - 1].offset + bricks[j.end - 1].count;
        in.quality_floor = opt.quality_floor;
        // the atoms and values of the rows the tets use, one brick held at a time
        size_t at = SIZE_MAX;
        std::shared_ptr<const AtomBatch> atoms;
        std::shared_ptr<const std::vector<float>> vals;
        uint64_t first = 0;
        auto brick_for = [&](int64_t row) {
          const size_t b = values.brick_of(static_cast<uint64_t>(row));
          if (b != at) {
            at = b;
            atoms = cache.get(b);
            vals = values.get(b);
            first = bricks[b].offset;
          }
          return static_cast<size_t>(static_cast<uint64_t>(row) - first);
        };
        in.position = [&](int64_t row, const ImageShift& n) {
          const size_t i = brick_for(row);
          return atoms->pos(i) + image_offset(meta.box, n);
        };
        in.value = [&](int64_t row) {
          const size_t i = brick_for(row);  // first: it may load another brick's values
          return (*vals)[i];
        };
        if (pattern) {
          // the rows at the sites within the pattern's reach of the brick
          // (as the mesh view expands them, io/pattern_mesh.h) and its anchors
          const PatternSites sites = pattern_sites(*store, *pattern, j.b, [&](size_t o) { return cache.get(o); });
          PatternPart part = pattern_part(blocks, pattern->pattern, sites.anchors, sites.row_of, in);
          block_count += part.blocks;
          blocks_tried += part.tried;
          j.tets.insert(j.tets.end(), part.tets.begin(), part.tets.end());
          in.owned_by_lowest_row = false;
        }
        j.s = simplify_brick(in);
        if (pattern) j.s.full_tets = mesh.explicit_tet_brick_count()[j.b] + pattern->tets[j.b];
        j.tets.clear();
        j.tets.shrink_to_fit();
        if (j.end - j.b == 1) {
          j.parts[0] = std::move(j.s);
          return;
        }
        // a group: each tet to the brick of its lowest row (its first vertex)
        for (size_t x = j.b; x < j.end; ++x) j.parts[x - j.b].full_tets = mesh.tet_brick_count()[x];
        for (size_t t = 0; t < j.s.tets.size(); ++t) {
          const auto& q = j.s.tets[t];
          const size_t x = values.brick_of(static_cast<uint64_t>(q[0]));
          if (x < j.b || x >= j.end) throw InternalError("simplify: a tet left its group");
          BrickSimplified& part = j.parts[x - j.b];
          part.tets.push_back(q);
          std::array<Vec3, 4> p;
          for (size_t k = 0; k < 4; ++k)
            p[k] = in.position(q[k], j.s.tet_images.empty() ? ImageShift{0, 0, 0} : image_of(j.s.tet_images[t], k));
          part.volume += std::abs(dot(p[1] - p[0], cross(p[2] - p[0], p[3] - p[0]))) / 6;
          if (!j.s.tet_images.empty()) part.tet_images.push_back(j.s.tet_images[t]);
        }
      },
      [&](Job& j) {
        if (!j.reused)
          for (size_t x = j.b; x < j.end; ++x) write_brick_simplified(files[x], info.params, j.parts[x - j.b]);
      });
  rep.bricks_s = clock.lap();
  // rank 0 merges every rank's brick files
  on_root(world(), [&] {
    commit_simplified(*store, files, info);
    drop_stage_work(files, opt.keep_work);
  });
  rep.merge_s = clock.lap();
  rep.reused = sum(world(), reused);
  rep.blocks = sum(world(), block_count.load());
  rep.blocks_tried = sum(world(), blocks_tried.load());
  rep.total_s = total.seconds();
  return rep;
}

}  // namespace mvis
