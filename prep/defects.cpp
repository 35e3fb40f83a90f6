#include "prep/defects.h"

#include <fmt/format.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <optional>
#include <atomic>
#include <cmath>
#include <cstring>
#include <exception>
#include <filesystem>
#include <limits>
#include <mutex>
#include <tuple>

#include "io/error.h"
#include "io/progress.h"
#include "io/store.h"
#include "io/structure.h"
#include "prep/neighbour_gather.h"
#include "prep/work_files.h"
#include "stream/brick_cache.h"
#include "stream/brick_pipeline.h"
#include "stream/cell_grid.h"

namespace mvis {

NormalisedDefects normalise_defects(const BrickDefects& d, size_t i, const DefectInfo& info) {
  NormalisedDefects r{};
  if (info.from_columns) {
    auto range = [&](float v, int k) {
      const double span = static_cast<double>(info.hi[k]) - info.lo[k];
      return span > 0 ? static_cast<float>((v - info.lo[k]) / span) : 0.f;
    };
    r.positional = range(d.positional[i], 0);
    r.extra = range(d.extra[i], 1);
    r.vacancy = range(d.vacancy[i], 2);
  } else {
    const double n = std::max(1, d.neighbours[i]);
    r.positional = static_cast<float>(std::min(1.0, d.positional[i] / info.tolerance));
    r.vacancy = static_cast<float>(std::min(1.0, d.vacancy[i] / n));
    r.extra = static_cast<float>(std::min(1.0, d.extra[i] / n));
  }
  const double w = (info.channels[0] ? info.mult_positional : 0) + (info.channels[1] ? info.mult_extra : 0) +
                   (info.channels[2] ? info.mult_vacancy : 0);
  r.scalar = static_cast<float>(
      w > 0 ? (info.mult_positional * r.positional + info.mult_extra * r.extra + info.mult_vacancy * r.vacancy) / w
            : 0.0);
  return r;
}


std::vector<std::vector<FeatureSite>> feature_vectors(const CrystalSpec& spec, const SpeciesTable& species,
                                                      double lnr) {
  const auto n = cell_reach(spec.primitive, lnr);
  std::vector<std::vector<FeatureSite>> fv(spec.basis.size());
  for (size_t s = 0; s < spec.basis.size(); ++s) {
    const Vec3 o = spec.site_position(0, 0, 0, s);
    for (int i = -n[0]; i <= n[0]; ++i)
      for (int j = -n[1]; j <= n[1]; ++j)
        for (int k = -n[2]; k <= n[2]; ++k)
          for (size_t t = 0; t < spec.basis.size(); ++t) {
            const Vec3 d = spec.site_position(i, j, k, t) - o;
            const double r = norm(d);
            if (r < 1e-9 || r > lnr * (1 + 1e-9)) continue;
            const auto sp = species.find(spec.basis[t].species);
            fv[s].push_back({d, sp ? *sp : -1, r});
          }
    std::sort(fv[s].begin(), fv[s].end(), [](const FeatureSite& a, const FeatureSite& b) {
      return std::tie(a.distance, a.offset) < std::tie(b.distance, b.offset);
    });
  }
  return fv;
}

FeatureSet feature_set(const CrystalSpec& spec, const SpeciesTable& species, double radius) {
  FeatureSet fs;
  fs.fv = feature_vectors(spec, species, radius);
  for (const auto& b : spec.basis) {
    const auto f = species.find(b.species);
    fs.site_species.push_back(f ? *f : -1);
  }
  auto same = [](const std::vector<FeatureSite>& a, const std::vector<FeatureSite>& b) {
    if (a.size() != b.size()) return false;
    for (size_t k = 0; k < a.size(); ++k)
      if (a[k].species != b[k].species || norm(a[k].offset - b[k].offset) > 1e-9) return false;
    return true;
  };
  for (size_t s = 0; s < fs.fv.size(); ++s) {
    size_t r = s;
    for (size_t t = 0; t < s && r == s; ++t)
      if (fs.site_species[t] == fs.site_species[s] && same(fs.fv[t], fs.fv[s])) r = t;
    fs.representative.push_back(r);
  }
  return fs;
}


namespace {

struct MatchResult {
  int32_t site = -1;
  int matched = -1;
  double sum2 = 0, max2 = 0;
  int vacancy = 0, extra = 0, neighbours = 0;
  std::vector<std::pair<Vec3, Vec3>> pairs;  ///< (site offset, neighbour offset) of the matches
};

/// Matches the neighbours to the sites of one feature vector, its offsets
/// turned by `rot` (null: as they are). With tolerance < half the nearest
/// site distance a neighbour is within tolerance of at most one site, so
/// the nearest neighbour of each site (ties: lower id) is the optimal
/// assignment as well as the greedy one. `candidates(j, visit)` calls
/// visit(k) for (at least) every site k that can be within tolerance of
/// neighbour j; each is tested here as the plain scan tests it, so every
/// candidate source gives the same result.
template <bool kTurned, class Candidates>
MatchResult match_with(const std::vector<FeatureSite>& f, const Mat3& rot, const DefectParams& p,
                       const NeighbourView& nb, bool want_pairs, Candidates&& candidates) {
  const double counted = p.lnr * (1 + 1e-9), tol2 = p.tolerance * p.tolerance;
  thread_local std::vector<int32_t> owner;  // per site: neighbour index or -1
  thread_local std::vector<double> owner_d2;
  thread_local std::vector<char> used;
  owner.assign(f.size(), -1);
  owner_d2.assign(f.size(), 0);
  used.assign(nb.size, 0);
  auto site = [&](size_t k) {
    const Vec3& d = f[k].offset;
    if constexpr (kTurned) return rot * d;
    else return d;
  };
  for (size_t j = 0; j < nb.size; ++j) {
    // only sites whose distance is within tolerance of the neighbour's can
    // be within tolerance of it (a rotation keeps the distances)
    const double lo = nb.len[j] - p.tolerance, hi = nb.len[j] + p.tolerance;
    candidates(j, [&](size_t k) {
      if (f[k].distance < lo || !(f[k].distance <= hi) || f[k].species != nb.species[j]) return;
      const Vec3 e = nb.offset[j] - site(k);
      const double d2 = dot(e, e);
      if (d2 > tol2) return;
      const int32_t o = owner[k];
      if (o < 0 || d2 < owner_d2[k] || (d2 == owner_d2[k] && nb.id[j] < nb.id[static_cast<size_t>(o)])) {
        owner[k] = static_cast<int32_t>(j);
        owner_d2[k] = d2;
      }
    });
  }
  // in locals, not in r: the compiler keeps them in registers
  int matched = 0, vacancy = 0, neighbours = 0;
  double sum2 = 0, max2 = 0;
  MatchResult r;
  for (size_t k = 0; k < f.size(); ++k) {
    const bool in_lnr = f[k].distance <= counted;
    neighbours += in_lnr;
    const int32_t o = owner[k];
    if (o >= 0) {
      ++matched;
      sum2 += owner_d2[k];
      if (in_lnr) max2 = std::max(max2, owner_d2[k]);
      used[static_cast<size_t>(o)] = 1;
      if (want_pairs) r.pairs.emplace_back(f[k].offset, nb.offset[static_cast<size_t>(o)]);
    } else {
      vacancy += in_lnr;
    }
  }
  int extra = 0;
  for (size_t j = 0; j < nb.size; ++j) extra += !used[j] && nb.len[j] <= counted;
  r.matched = matched;
  r.sum2 = sum2;
  r.max2 = max2;
  r.vacancy = vacancy;
  r.extra = extra;
  r.neighbours = neighbours;
  return r;
}

/// match_with, the candidates of a neighbour being the sites at about its
/// distance (f is sorted by distance).
MatchResult match_site(const std::vector<FeatureSite>& f, const Mat3* rot, const DefectParams& p,
                       const NeighbourView& nb, bool want_pairs) {
  auto window = [&](size_t j, auto&& visit) {
    const auto first = std::lower_bound(f.begin(), f.end(), nb.len[j] - p.tolerance,
                                        [](const FeatureSite& x, double d) { return x.distance < d; });
    for (size_t k = static_cast<size_t>(first - f.begin()); k < f.size() && f[k].distance <= nb.len[j] + p.tolerance;
         ++k)
      visit(k);
  };
  return rot ? match_with<true>(f, *rot, p, nb, want_pairs, window)
             : match_with<false>(f, Mat3{}, p, nb, want_pairs, window);
}

/// quantify_atom on a neighbour view; `lookup` (null: the distance scan)
/// gives the candidate sites of the first match.
AtomDefects quantify(const FeatureSet& fs, const SiteLookup* lookup, const DefectParams& p, int32_t species,
                     const NeighbourView& nb) {
  MatchResult best;
  for (size_t s = 0; s < fs.fv.size(); ++s) {
    if (fs.site_species[s] != species || fs.representative[s] != s) continue;
    MatchResult r = lookup ? match_with<false>(fs.fv[s], Mat3{}, p, nb, p.fit_orientation,
                                        [&](size_t j, auto&& visit) {
                                          for (const uint32_t k : lookup->near(s, nb.offset[j])) visit(k);
                                        })
                           : match_site(fs.fv[s], nullptr, p, nb, p.fit_orientation);
    r.site = static_cast<int32_t>(s);
    // the site this atom occupies: most matches, then the smallest offsets
    if (r.matched > best.matched || (r.matched == best.matched && r.sum2 < best.sum2)) best = std::move(r);
  }
  // no site of this species: the atom itself is the extra atom
  if (best.site < 0) return {-1, 0.f, 0.f, 1.f, 1};
  if (p.fit_orientation && best.pairs.size() >= 3) {
    // the local lattice rotation (Kabsch/Horn on the matched neighbours),
    // then the match again with the sites turned by it: a rotated grain or
    // a bent crystal reads as perfect, a displaced or missing atom does not
    const Mat3 rot = best_rotation(best.pairs);
    MatchResult again = match_site(fs.fv[static_cast<size_t>(best.site)], &rot, p, nb, false);
    again.site = best.site;
    if (again.matched >= best.matched) best = std::move(again);
  }
  // the largest offset of a neighbour within LNR from its site; below a
  // millionth of the tolerance it is the rounding of the coordinates
  const double worst = std::sqrt(best.max2);
  return {best.site, worst < 1e-6 * p.tolerance ? 0.f : static_cast<float>(worst), static_cast<float>(best.vacancy),
          static_cast<float>(best.extra), best.neighbours};
}

}  // namespace

Mat3 best_rotation(const std::vector<std::pair<Vec3, Vec3>>& pairs) {
  // Horn (1987): the unit quaternion maximising sum b . (R a) is the
  // eigenvector of the largest eigenvalue of N, built from M = sum a b^T.
  double m[3][3] = {};
  for (const auto& [a, b] : pairs)
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) m[i][j] += a[i] * b[j];
  const double sxx = m[0][0], sxy = m[0][1], sxz = m[0][2], syx = m[1][0], syy = m[1][1], syz = m[1][2],
               szx = m[2][0], szy = m[2][1], szz = m[2][2];
  double n[4][4] = {{sxx + syy + szz, syz - szy, szx - sxz, sxy - syx},
                    {syz - szy, sxx - syy - szz, sxy + syx, szx + sxz},
                    {szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy},
                    {sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz}};
  // cyclic Jacobi on the symmetric 4x4
  double v[4][4] = {{1, 0, 0, 0}, {0, 1, 0, 0}, {0, 0, 1, 0}, {0, 0, 0, 1}};
  for (int sweep = 0; sweep < 50; ++sweep) {
    double off = 0;
    for (int i = 0; i < 4; ++i)
      for (int j = i + 1; j < 4; ++j) off += n[i][j] * n[i][j];
    if (off < 1e-30) break;
    for (int pi = 0; pi < 4; ++pi)
      for (int q = pi + 1; q < 4; ++q) {
        if (std::abs(n[pi][q]) < 1e-300) continue;
        const double theta = (n[q][q] - n[pi][pi]) / (2 * n[pi][q]);
        const double t = (theta >= 0 ? 1 : -1) / (std::abs(theta) + std::sqrt(theta * theta + 1));
        const double c = 1 / std::sqrt(t * t + 1), sn = t * c;
        for (int k = 0; k < 4; ++k) {  // columns pi, q
          const double a = n[k][pi], b = n[k][q];
          n[k][pi] = c * a - sn * b;
          n[k][q] = sn * a + c * b;
        }
        for (int k = 0; k < 4; ++k) {  // rows pi, q
          const double a = n[pi][k], b = n[q][k];
          n[pi][k] = c * a - sn * b;
          n[q][k] = sn * a + c * b;
        }
        for (int k = 0; k < 4; ++k) {
          const double a = v[k][pi], b = v[k][q];
          v[k][pi] = c * a - sn * b;
          v[k][q] = sn * a + c * b;
        }
      }
  }
  int top = 0;
  for (int i = 1; i < 4; ++i)
    if (n[i][i] > n[top][top]) top = i;
  double w = v[0][top], x = v[1][top], y = v[2][top], z = v[3][top];
  const double l = std::sqrt(w * w + x * x + y * y + z * z);
  w /= l, x /= l, y /= l, z /= l;
  return {{{w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)},
           {2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)},
           {2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z}}};
}

AtomDefects quantify_atom(const FeatureSet& fs, const DefectParams& p, int32_t species,
                          const std::vector<Vec3>& offsets, const std::vector<int32_t>& nb_species,
                          const std::vector<int64_t>& nb_id) {
  thread_local std::vector<double> len;
  len.resize(offsets.size());
  for (size_t j = 0; j < offsets.size(); ++j) len[j] = norm(offsets[j]);
  return quantify(fs, nullptr, p, species, {offsets.data(), len.data(), nb_species.data(), nb_id.data(), offsets.size()});
}

AtomDefects quantify_atom(const FeatureSet& fs, const SiteLookup& lookup, const DefectParams& p, int32_t species,
                          const NeighbourView& nb) {
  return quantify(fs, &lookup, p, species, nb);
}

SiteLookup::SiteLookup(const FeatureSet& fs, const DefectParams& p) {
  // cells of about the tolerance, at most 48 a side; the grid reaches one
  // cell past lnr + tolerance, the farthest a neighbour can be
  const double reach = p.lnr + p.tolerance;
  double cell = p.tolerance;
  constexpr int64_t max_dim = 48;
  if (2 * (reach + cell) / cell > max_dim - 1) cell = 2 * reach / static_cast<double>(max_dim - 3);
  half_ = reach + cell;
  dim_ = static_cast<int64_t>(std::ceil(2 * half_ / cell)) + 1;
  inv_cell_ = 1 / cell;
  // a neighbour whose d2 passes the scan's test lies within tolerance of
  // the site up to a rounding, and within its cell up to one too
  const double reach_site = p.tolerance * (1 + 1e-6) + 1e-9 * half_;
  grid_.resize(fs.fv.size());
  for (size_t s = 0; s < fs.fv.size(); ++s) {
    if (fs.representative[s] != s) continue;
    const auto& f = fs.fv[s];
    Grid& g = grid_[s];
    g.all.resize(f.size());
    for (size_t k = 0; k < f.size(); ++k) g.all[k] = static_cast<uint32_t>(k);
    std::vector<std::pair<size_t, uint32_t>> hits;  // (cell, site), sites ascending
    for (size_t k = 0; k < f.size(); ++k) {
      const Vec3& o = f[k].offset;
      int64_t lo[3], hi[3];
      for (size_t a = 0; a < 3; ++a) {
        lo[a] = std::clamp<int64_t>(static_cast<int64_t>(std::floor((o[a] - reach_site + half_) * inv_cell_)), 0,
                                    dim_ - 1);
        hi[a] = std::clamp<int64_t>(static_cast<int64_t>(std::floor((o[a] + reach_site + half_) * inv_cell_)), 0,
                                    dim_ - 1);
      }
      for (int64_t x = lo[0]; x <= hi[0]; ++x)
        for (int64_t y = lo[1]; y <= hi[1]; ++y)
          for (int64_t z = lo[2]; z <= hi[2]; ++z) {
            const int64_t c[3] = {x, y, z};
            double d2 = 0;
            for (size_t a = 0; a < 3; ++a) {
              const double b0 = -half_ + static_cast<double>(c[a]) * cell, b1 = b0 + cell;
              const double e = std::max({0.0, b0 - o[a], o[a] - b1});
              d2 += e * e;
            }
            if (d2 <= reach_site * reach_site)
              hits.emplace_back(static_cast<size_t>((x * dim_ + y) * dim_ + z), static_cast<uint32_t>(k));
          }
    }
    g.start.assign(static_cast<size_t>(dim_ * dim_ * dim_) + 1, 0);
    for (const auto& h : hits) ++g.start[h.first + 1];
    for (size_t c = 1; c < g.start.size(); ++c) g.start[c] += g.start[c - 1];
    std::vector<uint32_t> fill(g.start.begin(), g.start.end() - 1);
    g.site.resize(hits.size());
    for (const auto& h : hits) g.site[fill[h.first]++] = h.second;
  }
}

namespace {

/// Rows e1, e2, e3: the orthonormal frame of a and b (a first).
Mat3 frame_of(const Vec3& a, const Vec3& b) {
  const Vec3 e1 = (1 / norm(a)) * a;
  Vec3 e2 = b - dot(b, e1) * e1;
  e2 = (1 / norm(e2)) * e2;
  return {e1, e2, cross(e1, e2)};
}
double angle(const Vec3& a, const Vec3& b) {
  return std::acos(std::clamp(dot(a, b) / (norm(a) * norm(b)), -1.0, 1.0));
}

/// Neighbour sites (within LNR) of the best site of `species` that R puts
/// within tolerance of one of the offsets, and how many there were.
std::pair<size_t, size_t> rotation_score(const FeatureSet& fs, const DefectParams& p, int32_t species,
                                         const std::vector<Vec3>& off, const std::vector<int32_t>& sp,
                                         const Mat3& r) {
  std::pair<size_t, size_t> best{0, 0};
  const double tol2 = p.tolerance * p.tolerance;
  for (size_t s = 0; s < fs.fv.size(); ++s) {
    if (fs.site_species[s] != species || fs.representative[s] != s) continue;
    size_t hit = 0, all = 0;
    for (const auto& f : fs.fv[s]) {
      if (f.distance > p.lnr * (1 + 1e-9)) break;
      ++all;
      const Vec3 d = r * f.offset;
      for (size_t j = 0; j < off.size(); ++j) {
        const Vec3 e = off[j] - d;
        if (sp[j] == f.species && dot(e, e) <= tol2) {
          ++hit;
          break;
        }
      }
    }
    if (hit > best.first || (hit == best.first && all < best.second)) best = {hit, all};
  }
  return best;
}

}  // namespace

OrientationFit fit_orientation(const FeatureSet& fs, const DefectParams& p, const std::vector<int32_t>& species,
                               const std::vector<std::vector<Vec3>>& offsets,
                               const std::vector<std::vector<int32_t>>& nb_species) {
  // Candidates: for each sampled atom, two of its nearest neighbours (not
  // collinear) against every pair of its site's first-shell sites with the
  // same lengths and angle; the rotation between the two frames.
  const double ang_tol = 10 * 3.14159265358979 / 180;
  std::vector<Mat3> candidates;
  for (size_t a = 0; a < species.size(); ++a) {
    const auto& off = offsets[a];
    if (off.size() < 2) continue;
    std::vector<size_t> idx(off.size());
    for (size_t j = 0; j < idx.size(); ++j) idx[j] = j;
    std::sort(idx.begin(), idx.end(), [&](size_t x, size_t y) {
      return std::make_pair(norm(off[x]), off[x]) < std::make_pair(norm(off[y]), off[y]);
    });
    const size_t i1 = idx[0];
    size_t i2 = idx.size();
    for (size_t k = 1; k < idx.size() && i2 == idx.size(); ++k) {
      const double an = angle(off[i1], off[idx[k]]);
      if (an > 0.35 && an < 2.8) i2 = idx[k];
    }
    if (i2 == idx.size()) continue;
    const Vec3 v1 = off[i1], v2 = off[i2];
    const Mat3 vf = frame_of(v1, v2);
    const double av = angle(v1, v2);
    for (size_t s = 0; s < fs.fv.size(); ++s) {
      if (fs.site_species[s] != species[a] || fs.representative[s] != s) continue;
      for (const auto& t1 : fs.fv[s]) {
        if (t1.species != nb_species[a][i1] || std::abs(t1.distance - norm(v1)) > p.tolerance) continue;
        for (const auto& t2 : fs.fv[s]) {
          if (t2.species != nb_species[a][i2] || std::abs(t2.distance - norm(v2)) > p.tolerance) continue;
          if (std::abs(angle(t1.offset, t2.offset) - av) > ang_tol) continue;
          const Mat3 tf = frame_of(t1.offset, t2.offset);
          candidates.push_back(transpose(vf) * tf);
        }
      }
    }
  }
  // The candidate that explains most neighbour sites over all sampled
  // atoms (a defective atom's own candidates lose); ties: the first.
  OrientationFit best;
  best.atoms = species.size();
  size_t best_hit = 0, total = 0;
  for (const Mat3& r : candidates) {
    size_t hit = 0, all = 0;
    for (size_t a = 0; a < species.size(); ++a) {
      const auto sc = rotation_score(fs, p, species[a], offsets[a], nb_species[a], r);
      hit += sc.first;
      all += sc.second;
    }
    if (hit > best_hit) {
      best_hit = hit;
      total = all;
      best.rotation = r;
    }
  }
  best.score = total ? static_cast<double>(best_hit) / static_cast<double>(total) : 0;
  return best;
}

namespace {

/// One grid of quantify_brick: the points of a brick and of its halo, their
/// species and ids in the grid's (cell) order, so a cell's neighbours are
/// read from contiguous memory.
struct AtomGrid {
  CellGrid grid;
  std::vector<int32_t> species;
  std::vector<int64_t> id;
  std::vector<uint32_t> atom;  ///< per slot: the brick's atom, or kNone
};
constexpr uint32_t kNone = std::numeric_limits<uint32_t>::max();

/// quantify_brick's working memory, kept per thread from brick to brick:
/// fresh pages are costly (a fault each), and a brick's grid alone is tens
/// of megabytes.
struct BrickScratch {
  AtomGrid all;
  std::vector<uint32_t> hit;
  std::vector<Vec3> off;
  std::vector<double> len;
  std::vector<int32_t> sp;
  std::vector<int64_t> ids;
};

/// Quantifies the atoms of `g` whose slot names one (atom[slot] != kNone),
/// writing row atom[slot] of `out`. Cell by cell: the runs of slots of the
/// 27 cells around it (for_each_near's, in its order) are found once, then
/// each atom of the cell tests them four slots at a time without a branch
/// per candidate (gather_within). The arithmetic is for_each_near's (e = y
/// - x, d2 = (ex ex + ey ey) + ez ez), so the offsets and the cut are bit
/// for bit the same.
void quantify_cells(const AtomGrid& g, const AtomBatch& own, const FeatureSet& fs, const SiteLookup& lookup,
                    const DefectParams& p, BrickScratch& s, BrickDefects& out) {
  const double reach = p.lnr + p.tolerance, reach2 = reach * reach;
  const CellGrid& grid = g.grid;
  const double *gx = grid.x(), *gy = grid.y(), *gz = grid.z();
  std::array<std::pair<uint32_t, uint32_t>, 9> runs;
  for (size_t c = 0; c < grid.cells(); ++c) {
    const uint32_t c0 = grid.cell_begin(c), c1 = grid.cell_begin(c + 1);
    bool any = false;
    for (uint32_t k = c0; k < c1 && !any; ++k) any = g.atom[k] != kNone;
    if (!any) continue;
    size_t n_runs = 0, m = 0;
    grid.for_each_run_near_cell(c, [&](uint32_t r0, uint32_t r1) {
      runs[n_runs++] = {r0, r1};
      m += r1 - r0;
    });
    s.hit.resize(m + 4);
    for (uint32_t k0 = c0; k0 < c1; ++k0) {
      const uint32_t i = g.atom[k0];
      if (i == kNone) continue;
      const double x[3] = {gx[k0], gy[k0], gz[k0]};
      // the slots within reach but the atom's own, in slot order (its
      // arithmetic: (x - y)^2 has the bits of (y - x)^2)
      uint32_t* hit = s.hit.data();
      const size_t n = gather_within(runs.data(), n_runs, gx, gy, gz, Vec3{x[0], x[1], x[2]}, reach2, k0, hit);
      s.off.resize(n);
      s.len.resize(n);
      s.sp.resize(n);
      s.ids.resize(n);
      size_t q = 0;
      for (size_t h = 0; h < n; ++h) {
        const uint32_t k = hit[h];
        const Vec3 e{gx[k] - x[0], gy[k] - x[1], gz[k] - x[2]};
        s.off[q] = e;
        s.len[q] = norm(e);
        s.sp[q] = g.species[k];
        s.ids[q] = g.id[k];
        ++q;
      }
      const AtomDefects a =
          quantify_atom(fs, lookup, p, own.species[i], {s.off.data(), s.len.data(), s.sp.data(), s.ids.data(), q});
      out.site[i] = a.site;
      out.positional[i] = a.positional;
      out.vacancy[i] = a.vacancy;
      out.extra[i] = a.extra;
      out.neighbours[i] = a.neighbours;
    }
  }
}

/// The `count` atoms nearest `mid` (ties: lower id), with their neighbours
/// within `reach` (periodic images included), each atom's neighbours
/// sorted: the same input to the orientation fit for any brick layout.
struct Neighbourhoods {
  std::vector<int32_t> species;
  std::vector<std::vector<Vec3>> offsets;
  std::vector<std::vector<int32_t>> neighbour_species;
};

Neighbourhoods central_neighbourhoods(const Store& store, BrickCache& cache, const Vec3& mid, double reach,
                                      size_t count) {
  const auto& bricks = store.bricks();
  // the brick whose region holds the middle (or the nearest one)
  size_t home = 0;
  double best_d = std::numeric_limits<double>::infinity();
  for (size_t b = 0; b < bricks.size(); ++b) {
    const double d = bricks[b].region.distance2(mid);
    if (d < best_d) {
      best_d = d;
      home = b;
    }
  }
  // A halo of width w around the home brick holds every atom within
  // w - sqrt(best_d) of the middle, so the nearest atoms and their
  // neighbours are all seen once w covers the farthest candidate plus the
  // reach; widen until it does (or the halo holds every atom).
  auto own = cache.get(home);
  for (double w = 2 * reach;; w *= 2) {
    const Halo halo = halo_query(store, cache, home, w, HaloShape::Ball, HaloImages::Periodic);
    struct Atom {
      Vec3 pos;
      int64_t id;
      int32_t species;
    };
    std::vector<Atom> all;
    for (size_t i = 0; i < own->size(); ++i) all.push_back({own->pos(i), own->id[i], own->species[i]});
    for (size_t i = 0; i < halo.atoms.size(); ++i) all.push_back({halo.atoms.pos(i), halo.atoms.id[i], halo.atoms.species[i]});
    std::vector<size_t> idx(all.size());
    for (size_t i = 0; i < idx.size(); ++i) idx[i] = i;
    auto key = [&](size_t i) {
      const Vec3 e = all[i].pos - mid;
      return std::make_tuple(dot(e, e), all[i].id, all[i].pos);
    };
    std::sort(idx.begin(), idx.end(), [&](size_t x, size_t y) { return key(x) < key(y); });
    idx.resize(std::min(idx.size(), count));
    const double far = idx.empty() ? 0 : std::sqrt(std::get<0>(key(idx.back())));
    const bool everything = halo.atoms.size() + own->size() >= store.meta().atoms && !has_periodic_axes(store.meta());
    if (!everything && far + reach > w - std::sqrt(best_d) && w < 1e6 * reach) continue;
    Neighbourhoods out;
    for (size_t i : idx) {
      const Vec3 x = all[i].pos;
      std::vector<std::pair<Vec3, int32_t>> nb;
      for (const Atom& a : all) {
        const Vec3 e = a.pos - x;
        if (dot(e, e) > reach * reach || dot(e, e) == 0) continue;
        nb.push_back({e, a.species});
      }
      std::sort(nb.begin(), nb.end());
      out.species.push_back(all[i].species);
      out.offsets.emplace_back();
      out.neighbour_species.emplace_back();
      for (const auto& [e, s] : nb) {
        out.offsets.back().push_back(e);
        out.neighbour_species.back().push_back(s);
      }
    }
    return out;
  }
}

/// The channels of every atom of brick b.
BrickDefects quantify_brick(const Store& store, BrickCache& cache, size_t b, const FeatureSet& fs,
                            const DefectParams& p) {
  auto own = cache.get(b);
  const double reach = p.lnr + p.tolerance;
  const Halo halo = halo_query(store, cache, b, reach, HaloShape::Ball, HaloImages::Periodic);
  const size_t n_own = own->size(), n_all = n_own + halo.atoms.size();
  thread_local BrickScratch scratch;
  // the brick's atoms, then its halo, in a grid of cells of edge `reach`
  AtomGrid& g = scratch.all;
  g.grid.build(own->position.data(), n_own, halo.atoms.position.data(), halo.atoms.size(), reach);
  g.species.resize(n_all);
  g.id.resize(n_all);
  g.atom.resize(n_all);
  for (size_t k = 0; k < n_all; ++k) {
    const size_t i = g.grid.original(k);
    g.species[k] = i < n_own ? own->species[i] : halo.atoms.species[i - n_own];
    g.id[k] = i < n_own ? own->id[i] : halo.atoms.id[i - n_own];
    g.atom[k] = i < n_own ? static_cast<uint32_t>(i) : kNone;
  }
  BrickDefects out;
  out.site.resize(n_own);
  out.positional.resize(n_own);
  out.vacancy.resize(n_own);
  out.extra.resize(n_own);
  out.neighbours.resize(n_own);
  quantify_cells(g, *own, fs, SiteLookup(fs, p), p, scratch, out);
  return out;
}

}  // namespace

namespace {

/// True (and rep filled from the store) when the store's defect values were
/// made with the settings in `want`: a rerun is a no-op.
bool already_done(const Store& store, const DefectInfo& want, DefectReport& rep) {
  DefectInfo have;
  if (!read_defect_info(store, have) || store.stages()["defects"] != StageStatus::Done) return false;
  if (have.lnr != want.lnr || have.tolerance != want.tolerance || have.crystal != want.crystal ||
      have.mult_positional != want.mult_positional || have.mult_extra != want.mult_extra ||
      have.mult_vacancy != want.mult_vacancy)
    return false;
  rep.already_done = true;
  rep.info = have;
  rep.flagged = have.flagged;
  return true;
}


/// --defect-from: the channels are store scalars, brick by brick.
DefectReport defects_from_columns(const DefectOptions& opt, const Store& store) {
  const StoreMeta& meta = store.meta();
  const auto& bricks = store.bricks();
  if (opt.from_columns.size() > 3)
    throw UsageError("--defect-from: at most three columns (positional, extra atom, vacancy)");
  // a store scalar (its index), or a structure channel (kStructureColumn:
  // csp as it is; cna, acna as 0 on the sample's most common structure, 1
  // elsewhere: "not the expected structure")
  constexpr size_t kStructureColumn = static_cast<size_t>(-1);
  std::vector<size_t> col;
  StructureInfo structure;
  const bool have_structure = read_structure_info(store, structure);
  std::array<float, 3> expected{};  // per column: the majority type code of a categorical channel
  for (const auto& c : opt.from_columns) {
    const auto it = std::find(meta.scalar_names.begin(), meta.scalar_names.end(), c);
    if (it == meta.scalar_names.end() && is_structure_channel(c)) {
      const auto have = have_structure ? structure.channels() : std::vector<std::string>{};
      if (std::find(have.begin(), have.end(), c) == have.end())
        throw UsageError(fmt::format("--defect-from: {} has no structure channel '{}'; add --structure {}", opt.store,
                                     c, c == "cna" ? "cna:CUTOFF" : c));
      if (is_structure_category(c) && col.size() < 3) {
        const auto& counts = c == "cna" ? structure.cna_counts : structure.acna_counts;
        int best = 1;
        for (int t = 1; t < kStructureTypes; ++t)
          if (t != static_cast<int>(StructureType::Other) && counts[size_t(t)] > counts[size_t(best)]) best = t;
        expected[col.size()] = static_cast<float>(best);
      }
      col.push_back(kStructureColumn);
      continue;
    }
    if (it == meta.scalar_names.end()) {
      std::string have;
      for (const auto& n : meta.scalar_names) have += (have.empty() ? "" : ", ") + n;
      throw UsageError(fmt::format("--defect-from: {} has no scalar '{}' (it has: {}; or a structure channel: csp, "
                                   "cna, acna)",
                                   opt.store, c, have.empty() ? "none" : have));
    }
    col.push_back(static_cast<size_t>(it - meta.scalar_names.begin()));
  }
  DefectReport rep;
  rep.bricks = bricks.size();
  DefectInfo& info = rep.info;
  info.from_columns = true;
  std::string names;
  for (size_t k = 0; k < 3; ++k) {
    info.channels[k] = k < col.size();
    if (k < col.size()) names += (k ? "," : "") + opt.from_columns[k];
  }
  info.crystal = "columns: " + names;
  // the structure channels' measures too, so a rerun after --structure
  // changed redoes the stage
  if (std::find(col.begin(), col.end(), kStructureColumn) != col.end())
    info.crystal += fmt::format(" (structure {})", structure.params);
  info.mult_positional = opt.mult_positional;
  info.mult_extra = opt.mult_extra;
  info.mult_vacancy = opt.mult_vacancy;
  const std::string params = fmt::format("defects from {} atoms={} bricks={}", names, meta.atoms, bricks.size());
  if (already_done(store, info, rep)) return rep;
  const std::vector<std::string> files = stage_work_files(opt.store, "defects", bricks.size());
  Stopwatch clock;
  struct Job {
    size_t k = 0;
    AtomBatch atoms;
    std::vector<std::vector<float>> structure;  ///< per column: its structure channel's rows (or empty)
    BrickDefects d;
  };
  run_bricks_on_ranks<Job>(
      brick_atom_costs(bricks), {"prep: defects from columns", 0},
      [&](size_t k, Job& j) {
        j.k = k;
        store.read_brick(k, j.atoms, true);
        j.structure.resize(col.size());
        for (size_t c = 0; c < col.size(); ++c)
          if (col[c] == kStructureColumn)
            j.structure[c] = read_structure_rows(store, bricks[k].offset, j.atoms.size(), {opt.from_columns[c]}).front();
      },
      [&](Job& j) {
        const size_t n = j.atoms.size();
        j.d.site.assign(n, -1);
        j.d.neighbours.assign(n, 0);
        auto take = [&](size_t c) {
          std::vector<float> v(n, 0.f);
          if (c < col.size() && col[c] == kStructureColumn && is_structure_category(opt.from_columns[c]))
            for (size_t i = 0; i < n; ++i) v[i] = j.structure[c][i] == expected[c] ? 0.f : 1.f;
          else if (c < col.size() && col[c] == kStructureColumn)
            v = j.structure[c];
          else if (c < col.size())
            for (size_t i = 0; i < n; ++i) v[i] = static_cast<float>(j.atoms.scalars[col[c]][i]);
          return v;
        };
        j.d.positional = take(0);
        j.d.extra = take(1);
        j.d.vacancy = take(2);
      },
      [&](Job& j) { write_brick_defects(files[j.k], params, j.d); });
  rep.bricks_s = clock.lap();
  on_root(world(), [&] {
    commit_defects(store, files, params, info, normalise_defects);
    drop_stage_work(files, opt.keep_work);
  });
  rep.merge_s = clock.lap();
  rep.flagged = info.flagged;  // rank 0's (the merge counts them)
  return rep;
}

}  // namespace

DefectReport run_defects(const DefectOptions& opt) {
  Stopwatch total_clock;
  auto store = Store::open(opt.store);
  const StoreMeta& meta = store->meta();
  const auto& bricks = store->bricks();
  if (!opt.from_columns.empty()) {
    if (!opt.crystal.empty()) throw UsageError("--defect-from and --crystal exclude each other");
    DefectReport rep = defects_from_columns(opt, *store);
    rep.total_s = total_clock.seconds();
    rep.setup_s = rep.total_s - rep.bricks_s - rep.merge_s;
    return rep;
  }
  CrystalSpec spec;
  if (!opt.crystal.empty())
    spec = read_crystal(opt.crystal);
  else if (meta.crystal)
    spec = *meta.crystal;
  else
    throw InputError(fmt::format("{}: no crystal spec; pass --crystal SPEC (a .toml spec or a POSCAR unit cell) or "
                                 "import with --crystal",
                                 opt.store));
  if (spec.basis.empty()) throw InputError(fmt::format("{}: the crystal spec has no basis sites", opt.store));
  bool any = false;
  for (const auto& s : spec.basis) any |= meta.species.find(s.species).has_value();
  if (!any)
    throw InputError(fmt::format("{}: none of the crystal's species ({}) is in the sample", opt.store,
                                 spec.basis.front().species));
  double longest = 0;
  for (const auto& v : spec.primitive) longest = std::max(longest, norm(v));
  DefectParams p;
  p.lnr = opt.lnr > 0 ? opt.lnr : longest;
  const double nn = nearest_site_distance(spec);
  p.tolerance = opt.tolerance > 0 ? opt.tolerance : default_site_tolerance(spec);
  p.fit_orientation = opt.fit_orientation;
  if (p.tolerance >= 0.5 * nn)
    throw UsageError(fmt::format("--defect-tolerance {:g} A: must be below half the nearest site distance ({:g} A)",
                                 p.tolerance, 0.5 * nn));
  if (p.lnr < nn)
    throw UsageError(fmt::format("--lnr {:g} A: below the nearest site distance ({:g} A); no neighbour would count",
                                 p.lnr, nn));
  for (double m : {opt.mult_positional, opt.mult_extra, opt.mult_vacancy})
    if (!(m >= 0) || !std::isfinite(m)) throw UsageError("--defect-multipliers: each must be >= 0");
  // sites up to LNR + 2 tolerance take part in the matching, so a neighbour
  // near the LNR sphere finds its site even when that site lies just outside
  FeatureSet fs = feature_set(spec, meta.species, p.lnr + 2 * p.tolerance);
  if (!opt.orientation.empty() && opt.orientation != "auto" && opt.orientation != "given")
    throw UsageError(fmt::format("--crystal-orientation: '{}' is not auto or given", opt.orientation));
  const bool fit = opt.orientation == "auto" || (opt.orientation.empty() && meta.crystal_orientation_auto);
  // one cache for the orientation fit and the bricks (the fit's bricks are
  // loaded once)
  std::optional<BrickCache> own_cache;
  if (!opt.bricks) own_cache.emplace(*store, opt.mem_bytes / 2);
  BrickCache& cache = opt.bricks ? opt.bricks->cache : *own_cache;
  OrientationFit fitted;
  if (fit) {
    const Neighbourhoods central =
        central_neighbourhoods(*store, cache, 0.5 * (meta.bounds.lo + meta.bounds.hi), p.lnr + p.tolerance, 32);
    const auto& [sp, off, nsp] = central;
    fitted = fit_orientation(fs, p, sp, off, nsp);
    if (fitted.score < 0.5)
      throw InputError(fmt::format("{}: cannot fit the orientation of {} (the best rotation puts only {:.0f} % of the "
                                   "central atoms' neighbour sites on atoms); check the spec or give "
                                   "--crystal-orientation",
                                   opt.store, spec.name, 100 * fitted.score));
    spec.orientation = fitted.rotation * spec.orientation;
    spec.name += fmt::format(" (orientation fitted, {:.1f} % of sites matched)", 100 * fitted.score);
    fs = feature_set(spec, meta.species, p.lnr + 2 * p.tolerance);
  }

  DefectReport rep;
  rep.bricks = bricks.size();
  rep.info.lnr = p.lnr;
  rep.info.tolerance = p.tolerance;
  rep.info.mult_positional = opt.mult_positional;
  rep.info.mult_extra = opt.mult_extra;
  rep.info.mult_vacancy = opt.mult_vacancy;
  rep.info.crystal = spec.name + (p.fit_orientation ? " (per-atom orientation fit)" : "");
  rep.fitted = fit;
  rep.fit = fitted;
  const std::string params = fmt::format("defects lnr={:.17g} tol={:.17g} fit={} crystal={} atoms={} bricks={}",
                                         p.lnr, p.tolerance, p.fit_orientation, spec.to_toml(), meta.atoms,
                                         bricks.size());
  if (already_done(*store, rep.info, rep)) {
    rep.total_s = rep.setup_s = total_clock.seconds();
    return rep;
  }
  const std::vector<std::string> files = stage_work_files(opt.store, "defects", bricks.size());

  rep.setup_s = total_clock.seconds();
  Stopwatch clock;
  std::atomic<size_t> reused{0};
  timing_mark("prep.defects.start");
  struct Job {
    size_t b = 0;
    bool reused = false;
    BrickDefects d;
  };
  // A brick in flight holds its values and the neighbour grid of its atoms
  // and halo (the atoms themselves are in the cache): about 300 bytes per
  // owned atom.
  uint64_t per_brick = 1;
  for (const auto& bi : bricks) per_brick = std::max<uint64_t>(per_brick, bi.count * 300);
  run_bricks_on_ranks<Job>(
      brick_atom_costs(bricks), {"prep: defects", bricks_in_flight(opt.mem_bytes / 2, per_brick)},
      [&](size_t b, Job& j) {
        j.b = b;
        j.reused = read_brick_defects(files[b], params, j.d);
        if (j.reused) ++reused;
      },
      [&](Job& j) {
        if (!j.reused) j.d = quantify_brick(*store, cache, j.b, fs, p);
      },
      [&](Job& j) {
        if (!j.reused) write_brick_defects(files[j.b], params, j.d);
      });
  rep.bricks_s = clock.lap();
  timing_mark("prep.defects.bricks");
  on_root(world(), [&] {
    commit_defects(*store, files, params, rep.info, normalise_defects);
    drop_stage_work(files, opt.keep_work);
  });
  timing_mark("prep.defects.merge");
  rep.merge_s = clock.lap();
  rep.total_s = total_clock.seconds();
  rep.reused = sum(world(), reused);
  rep.flagged = rep.info.flagged;  // rank 0's (the merge counts them)
  return rep;
}

}  // namespace mvis
