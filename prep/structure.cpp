#include "prep/structure.h"

#include <fmt/format.h>

#include <algorithm>
#include <atomic>
#include <bit>
#include <cstring>
#include <cmath>
#include <filesystem>
#include <limits>
#include <numbers>
#include <optional>
#include <tuple>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

#include "io/error.h"
#include "io/progress.h"
#include "io/store.h"
#include "io/text_numbers.h"
#include "prep/neighbour_gather.h"
#include "prep/work_files.h"
#include "stream/brick_cache.h"
#include "stream/brick_pipeline.h"
#include "stream/cell_grid.h"
#include "stream/huge_pages.h"

namespace mvis {

std::string StructureMeasures::canonical() const {
  std::string s;
  auto add = [&](const std::string& x) { s += (s.empty() ? "" : ",") + x; };
  if (cna_cutoff > 0) add(fmt::format("cna:{}", cna_cutoff));
  if (acna) add("acna");
  if (csp > 0) add(fmt::format("csp:{}", csp));
  return s;
}

StructureMeasures parse_structure_list(const std::string& list) {
  StructureMeasures m;
  const auto items = split_commas(list);
  if (items.empty()) throw UsageError("--structure: empty list (give cna:CUTOFF, acna and/or csp[:N])");
  bool seen_cna = false, seen_csp = false;
  for (const auto& item : items) {
    const auto colon = item.find(':');
    const std::string name = item.substr(0, colon), arg = colon == std::string::npos ? "" : item.substr(colon + 1);
    const bool has_arg = colon != std::string::npos;
    if (name == "cna") {
      double c = 0;
      if (!has_arg || !parse_double(arg, c) || !(c > 0) || !std::isfinite(c))
        throw UsageError(fmt::format("--structure: '{}': cna needs a positive cutoff, e.g. cna:3.0 (between the "
                                     "first and second neighbour shells)",
                                     item));
      if (seen_cna) throw UsageError(fmt::format("--structure: '{}': cna given twice", item));
      seen_cna = true;
      m.cna_cutoff = c;
    } else if (name == "acna") {
      if (has_arg) throw UsageError(fmt::format("--structure: '{}': acna takes no value (its cutoff is adaptive)", item));
      if (m.acna) throw UsageError("--structure: acna given twice");
      m.acna = true;
    } else if (name == "csp") {
      double n = 12;
      if (has_arg && (!parse_double(arg, n) || n != std::floor(n) || n < 2 || n > 64 || static_cast<int>(n) % 2))
        throw UsageError(fmt::format("--structure: '{}': csp takes an even number of neighbours from 2 to 64, e.g. "
                                     "csp:12 (fcc) or csp:8 (bcc)",
                                     item));
      if (seen_csp) throw UsageError(fmt::format("--structure: '{}': csp given twice", item));
      seen_csp = true;
      m.csp = static_cast<int>(n);
    } else {
      throw UsageError(fmt::format("--structure: unknown measure '{}' (known: cna:CUTOFF, acna, csp[:N])", item));
    }
  }
  return m;
}

namespace {

using Mask = uint32_t;  // a set of neighbours (at most 16)

/// std::popcount without the popcnt instruction (the release build targets
/// plain x86-64) is a call into libgcc per use, a tenth of the stage; the
/// masks hold 16 bits, so a few shifts count them in line. Hw: the popcnt
/// instruction, for code inlined into a function built for it (Popcnt
/// below), chosen at run time where the processor has it; the same counts.
template <bool Hw>
[[gnu::always_inline]] inline int pop(Mask m) {
  if constexpr (Hw) {
    return __builtin_popcount(m);
  } else {
    m = m - ((m >> 1) & 0x55555555u);
    m = (m & 0x33333333u) + ((m >> 2) & 0x33333333u);
    m = (m + (m >> 4)) & 0x0f0f0f0fu;
    return static_cast<int>((m * 0x01010101u) >> 24);
  }
}

/// Whether to take the popcnt paths: x86-64 processors since 2008 have it.
bool has_popcnt() {
#if defined(__x86_64__) || defined(__i386__)
  static const bool hw = __builtin_cpu_supports("popcnt");
  return hw;
#else
  return false;
#endif
}
#if defined(__x86_64__) || defined(__i386__)
#define MVIS_TARGET_POPCNT __attribute__((target("popcnt")))
#else
#define MVIS_TARGET_POPCNT
#endif

/// Offers v to best[0..have), kept sorted by `less` and at most k long
/// (the k first of everything offered, one insertion each); returns the
/// new length.
template <class T, class Less>
size_t keep_first(T* best, size_t have, size_t k, const T& v, Less&& less) {
  if (have == k) {
    if (k == 0 || !less(v, best[k - 1])) return have;
    --have;
  }
  size_t t = have++;
  for (; t > 0 && less(v, best[t - 1]); --t) best[t] = best[t - 1];
  best[t] = v;
  return have;
}

/// bond[j]: the neighbours among the first n within sqrt(cut2) of neighbour
/// j, the distance as `delta` gives it.
template <class Delta>
void bonds_among(size_t n, double cut2, bool strict, std::array<Mask, 16>& bond, Delta&& delta) {
  // without a branch per pair: in a noisy crystal the outcome is a coin
  // toss for the predictor, and the misses were a fifth of the stage
  bond.fill(0);
  for (size_t j = 0; j < n; ++j) {
    Mask row = 0;
    for (size_t k = j + 1; k < n; ++k) {
      const Vec3 e = delta(j, k);
      const double r2 = e[0] * e[0] + e[1] * e[1] + e[2] * e[2];
      row |= static_cast<Mask>(strict ? r2 < cut2 : r2 <= cut2) << k;
    }
    bond[j] |= row;
    for (size_t k = j + 1; k < n; ++k) bond[k] |= ((row >> k) & 1u) << j;
  }
}

/// The common neighbours of the atom and its neighbour j, the bonds among
/// them and the most bonds in one connected cluster of them (OVITO's
/// longest chain).
struct Signature {
  int common = 0, bonds = 0, chain = 0, max_bonds = 0, min_bonds = 0;
};
/// Chain: whether to find the longest chain (acna's; cna needs only the
/// counts, and the clusters are most of the cost).
template <bool Chain, bool Hw>
[[gnu::always_inline]] inline Signature signature(const std::array<Mask, 16>& bond, size_t j) {
  Signature s;
  const Mask common = bond[j];
  s.common = pop<Hw>(common);
  s.min_bonds = 8;  // LAMMPS's MAXCOMMON when there are none
  int bonds2 = 0;
  for (Mask c = common; c; c &= c - 1) {
    const int k = std::countr_zero(c);
    const int b = pop<Hw>(bond[static_cast<size_t>(k)] & common);
    bonds2 += b;
    s.max_bonds = std::max(s.max_bonds, b);
    s.min_bonds = std::min(s.min_bonds, b);
  }
  s.bonds = bonds2 / 2;
  if constexpr (!Chain) return s;
  // clusters of bonds: grow each from an atom through the bonds it shares
  Mask left = common;
  while (left) {
    Mask cluster = left & (~left + 1), frontier = cluster;
    while (frontier) {
      const int k = std::countr_zero(frontier);
      frontier &= frontier - 1;
      const Mask next = bond[static_cast<size_t>(k)] & common & ~cluster;
      cluster |= next;
      frontier |= next;
    }
    left &= ~cluster;
    int b2 = 0;
    for (Mask c = cluster; c; c &= c - 1) b2 += pop<Hw>(bond[static_cast<size_t>(std::countr_zero(c))] & cluster);
    s.chain = std::max(s.chain, b2 / 2);
  }
  return s;
}

constexpr uint8_t code(StructureType t) { return static_cast<uint8_t>(t); }

using v2d = double __attribute__((vector_size(16)));
[[gnu::always_inline]] inline v2d load2(const double* p) {
  v2d v;
  std::memcpy(&v, p, sizeof v);
  return v;
}
/// Two lanes of a compare (all ones or zero each) as two bits.
[[gnu::always_inline]] inline Mask lanes(v2d a, v2d b) {
#if defined(__SSE2__)
  return static_cast<Mask>(_mm_movemask_pd(_mm_cmplt_pd(a, b)));
#else
  const auto in = a < b;
  return static_cast<Mask>(in[0] & 1) | static_cast<Mask>(in[1] & 1) << 1;
#endif
}

/// One atom's neighbours for cna and csp, one array per axis (in any order:
/// neither value depends on it), each followed by a far point (1e300) so a
/// loop over pairs of them may read one past the last.
struct NeighbourAxes {
  static constexpr size_t kMax = 64;
  std::array<double, kMax + 2> x, y, z;
  size_t size = 0;
  void pad() { x[size] = y[size] = z[size] = 1e300; }
  /// The first n positions of `pos`, split by axis, padded.
  template <class Positions>
  void set(const Positions& pos, size_t n) {
    for (size_t j = 0; j < n; ++j) {
      x[j] = pos[j][0];
      y[j] = pos[j][1];
      z[j] = pos[j][2];
    }
    size = n;
    pad();
  }
};

/// LAMMPS's bond table of cna: neighbours j and k bond when |x_j - x_k|^2
/// < cut2, that distance as ((dx dx + dy dy) + dz dz), two k at a time
/// (the same operations, so the same bits). n <= 16. With SSE2 only the
/// pairs k > j are computed and the table is made whole by adding its
/// transpose: |x_k - x_j| has the same bits as |x_j - x_k| (a negation is
/// exact), so row k's bit j is row j's bit k.
[[gnu::always_inline]] inline void cna_bonds(const NeighbourAxes& a, size_t n, double cut2, std::array<Mask, 16>& bond) {
  const v2d c = {cut2, cut2};
#if defined(__SSE2__)
  alignas(16) std::array<uint16_t, 16> upper{};
  for (size_t j = 0; j + 1 < n; ++j) {
    const v2d xj = {a.x[j], a.x[j]}, yj = {a.y[j], a.y[j]}, zj = {a.z[j], a.z[j]};
    Mask row = 0;
    for (size_t k = j + 1; k < n; k += 2) {  // (lane k + 1 = n reads the far point: no bond)
      const v2d dx = xj - load2(&a.x[k]), dy = yj - load2(&a.y[k]), dz = zj - load2(&a.z[k]);
      row |= lanes(dx * dx + dy * dy + dz * dz, c) << k;
    }
    upper[j] = static_cast<uint16_t>(row);
  }
  // the transpose of the 16 x 16 bit table: bytes of the rows' low and high
  // halves, whose top bits (movemask) are one column; doubling each byte
  // brings up the next column down
  const __m128i r0 = _mm_load_si128(reinterpret_cast<const __m128i*>(upper.data()));
  const __m128i r1 = _mm_load_si128(reinterpret_cast<const __m128i*>(upper.data() + 8));
  const __m128i low8 = _mm_set1_epi16(0xff);
  __m128i lo = _mm_packus_epi16(_mm_and_si128(r0, low8), _mm_and_si128(r1, low8));
  __m128i hi = _mm_packus_epi16(_mm_srli_epi16(r0, 8), _mm_srli_epi16(r1, 8));
  for (size_t col = 8; col-- > 0;) {
    bond[col] = upper[col] | static_cast<Mask>(_mm_movemask_epi8(lo));
    bond[col + 8] = upper[col + 8] | static_cast<Mask>(_mm_movemask_epi8(hi));
    lo = _mm_add_epi8(lo, lo);
    hi = _mm_add_epi8(hi, hi);
  }
#else
  for (size_t j = 0; j < n; ++j) {
    const v2d xj = {a.x[j], a.x[j]}, yj = {a.y[j], a.y[j]}, zj = {a.z[j], a.z[j]};
    Mask row = 0;
    for (size_t k = 0; k < n; k += 2) {  // (lane k + 1 = n reads the far point: no bond)
      const v2d dx = xj - load2(&a.x[k]), dy = yj - load2(&a.y[k]), dz = zj - load2(&a.z[k]);
      row |= lanes(dx * dx + dy * dy + dz * dz, c) << k;
    }
    bond[j] = row & ~(Mask{1} << j);
  }
#endif
}

/// cna of the n neighbours within the cutoff (cna_atom's classification).
template <bool Hw>
[[gnu::always_inline]] inline uint8_t cna_axes(const NeighbourAxes& a, size_t n, double cut2) {
  if (n != 12 && n != 14) return code(StructureType::Other);
  std::array<Mask, 16> bond;
  cna_bonds(a, n, cut2, bond);
  int fcc = 0, hcp = 0, ico = 0, bcc4 = 0, bcc6 = 0;
  for (size_t j = 0; j < n; ++j) {
    const Signature s = signature<false, Hw>(bond, j);
    // LAMMPS: (common, bonds, max bonds of a common neighbour, min bonds)
    const auto key = std::make_tuple(s.common, s.bonds, s.max_bonds, s.min_bonds);
    if (n == 12) {
      if (key == std::make_tuple(4, 2, 1, 1)) ++fcc;
      else if (key == std::make_tuple(4, 2, 2, 0)) ++hcp;
      else if (key == std::make_tuple(5, 5, 2, 2)) ++ico;
      else return code(StructureType::Other);  // no type has a bond of another kind
    } else {
      if (key == std::make_tuple(4, 4, 2, 2)) ++bcc4;
      else if (key == std::make_tuple(6, 6, 2, 2)) ++bcc6;
      else return code(StructureType::Other);
    }
  }
  if (n == 12) {
    if (fcc == 12) return code(StructureType::Fcc);
    if (fcc == 6 && hcp == 6) return code(StructureType::Hcp);
    if (ico == 12) return code(StructureType::Icosahedral);
  } else if (bcc4 == 6 && bcc6 == 8) {
    return code(StructureType::Bcc);
  }
  return code(StructureType::Other);
}

template <bool Hw>
[[gnu::always_inline]] inline uint8_t cna_impl(const SortedNeighbours& nb, double cutoff) {
  const double cut2 = cutoff * cutoff;
  size_t n = 0;
  while (n < nb.size && nb.d2[n] < cut2) ++n;
  if (n != 12 && n != 14) return code(StructureType::Other);
  // LAMMPS's arithmetic: the distance between two neighbours from their
  // positions (x_j - x_k), strictly inside the cutoff
  NeighbourAxes a;
  a.set(nb.pos, n);
  return cna_axes<Hw>(a, n, cut2);
}

MVIS_TARGET_POPCNT uint8_t cna_axes_popcnt(const NeighbourAxes& a, size_t n, double cut2) {
  return cna_axes<true>(a, n, cut2);
}
uint8_t cna_of_axes(const NeighbourAxes& a, size_t n, double cut2) {
  return has_popcnt() ? cna_axes_popcnt(a, n, cut2) : cna_axes<false>(a, n, cut2);
}

MVIS_TARGET_POPCNT uint8_t cna_popcnt(const SortedNeighbours& nb, double cutoff) {
  return cna_impl<true>(nb, cutoff);
}

}  // namespace

uint8_t cna_atom(const SortedNeighbours& nb, double cutoff) {
  return has_popcnt() ? cna_popcnt(nb, cutoff) : cna_impl<false>(nb, cutoff);
}

namespace {

/// The diamond test of acna_atom (cubic 6, hexagonal 7, else other 5).
template <bool Hw>
[[gnu::always_inline]] inline std::optional<uint8_t> diamond_atom(const SortedNeighbours& nb,
                                                                  const NearestOfNeighbour& nearest_of) {
  if (nb.size < 4) return code(StructureType::Other);
  // Each first neighbour's 4 nearest must hold the atom (else it gives 4
  // and the count is not 12). Four of the atom's own neighbours nearer to
  // it than the atom disprove that without a search (most atoms of an
  // amorphous sample): the same distance arithmetic as the search's.
  for (size_t j = 0; j < 4; ++j) {
    int nearer = 0;
    for (size_t k = 0; k < nb.size && nearer < 4; ++k) {
      const Vec3 e = nb.pos[j] - nb.pos[k];
      nearer += static_cast<int>(k != j && (e[0] * e[0] + e[1] * e[1]) + e[2] * e[2] < nb.d2[j]);
    }
    if (nearer == 4) return code(StructureType::Other);
  }
  // the 12 second neighbours, relative to the atom: each first neighbour's
  // nearest other than the atom (OVITO: 4 x 3, else not diamond)
  // (the farthest first neighbour first: the likeliest to lack the atom)
  std::array<std::array<Vec3, 4>, 4> near;
  for (size_t j = 4; j-- > 0;) {
    const int got = nearest_of(j, near[j]);
    if (got < 0) return std::nullopt;
    if (got < 4 || std::find(near[j].begin(), near[j].end(), nb.x) == near[j].end())
      return code(StructureType::Other);
  }
  std::array<Vec3, 12> v;
  size_t n = 0;
  double scale = 0;
  for (size_t j = 0; j < 4; ++j)
    for (const Vec3& y : near[j]) {
      if (y == nb.x) continue;  // the atom itself
      v[n] = y - nb.x;
      scale += norm(v[n]);
      ++n;
    }
  if (n != 12) return code(StructureType::Other);  // an atom on top of the atom
  const double cut = scale / 12 * (1 + std::numbers::sqrt2) / 2;
  std::array<Mask, 16> bond;
  bonds_among(12, cut * cut, false, bond, [&](size_t j, size_t k) { return v[j] - v[k]; });
  int n421 = 0, n422 = 0;
  for (size_t j = 0; j < 12; ++j) {
    const Signature s = signature<true, Hw>(bond, j);
    if (s.common == 4 && s.bonds == 2 && s.chain == 1) ++n421;
    else if (s.common == 4 && s.bonds == 2 && s.chain == 2) ++n422;
    else return code(StructureType::Other);
  }
  if (n421 == 12) return code(StructureType::CubicDiamond);
  if (n421 == 6 && n422 == 6) return code(StructureType::HexagonalDiamond);
  return code(StructureType::Other);
}

template <bool Hw>
[[gnu::always_inline]] inline std::optional<uint8_t> acna_impl(const SortedNeighbours& nb,
                                                               const NearestOfNeighbour& nearest_of) {
  std::array<Mask, 16> bond;
  auto delta = [&](size_t j, size_t k) { return (nb.pos[j] - nb.x) - (nb.pos[k] - nb.x); };
  // 12 nearest: fcc, hcp, icosahedral (Stukowski 2012, eq. 1)
  if (nb.size < 12) return diamond_atom<Hw>(nb, nearest_of);
  double scale = 0;
  for (size_t j = 0; j < 12; ++j) scale += std::sqrt(nb.d2[j]);
  double cut = scale / 12 * (1 + std::numbers::sqrt2) / 2;
  bonds_among(12, cut * cut, false, bond, delta);
  int n421 = 0, n422 = 0, n555 = 0;
  for (size_t j = 0; j < 12; ++j) {
    const Signature s = signature<true, Hw>(bond, j);
    if (s.common == 4 && s.bonds == 2 && s.chain == 1) ++n421;
    else if (s.common == 4 && s.bonds == 2 && s.chain == 2) ++n422;
    else if (s.common == 5 && s.bonds == 5 && s.chain == 5) ++n555;
    else break;
  }
  if (n421 == 12) return code(StructureType::Fcc);
  if (n421 == 6 && n422 == 6) return code(StructureType::Hcp);
  if (n555 == 12) return code(StructureType::Icosahedral);
  // 14 nearest: bcc, the first shell scaled to the second (eq. 2)
  if (nb.size < 14) return diamond_atom<Hw>(nb, nearest_of);
  scale = 0;
  for (size_t j = 0; j < 8; ++j) scale += std::sqrt(nb.d2[j] / 0.75);
  for (size_t j = 8; j < 14; ++j) scale += std::sqrt(nb.d2[j]);
  cut = scale / 14 * (1 + std::numbers::sqrt2) / 2;
  bonds_among(14, cut * cut, false, bond, delta);
  int n444 = 0, n666 = 0;
  for (size_t j = 0; j < 14; ++j) {
    const Signature s = signature<true, Hw>(bond, j);
    if (s.common == 4 && s.bonds == 4 && s.chain == 4) ++n444;
    else if (s.common == 6 && s.bonds == 6 && s.chain == 6) ++n666;
    else break;
  }
  if (n444 == 6 && n666 == 8) return code(StructureType::Bcc);
  return diamond_atom<Hw>(nb, nearest_of);
}

MVIS_TARGET_POPCNT std::optional<uint8_t> acna_popcnt(const SortedNeighbours& nb,
                                                     const NearestOfNeighbour& nearest_of) {
  return acna_impl<true>(nb, nearest_of);
}

}  // namespace

std::optional<uint8_t> acna_atom(const SortedNeighbours& nb, const NearestOfNeighbour& nearest_of) {
  return has_popcnt() ? acna_popcnt(nb, nearest_of) : acna_impl<false>(nb, nearest_of);
}

namespace {

/// The h smallest of t[0..n) (n rounded up to even, t[n] readable), with
/// their multiplicity, ascending, into low, without a branch per value (in
/// a noisy crystal where a csp pair term falls is a coin toss for the
/// predictor): each of two lanes keeps the smallest of every other value
/// sorted, a value entering by low[i] = min(low[i], max(low[i - 1], v))
/// from the top; then the second lane's enter the first's the same way.
/// H > 0: h = H, known when compiled (the lists stay in registers).
template <size_t H>
void smallest_sorted(const double* t, size_t n, double* low, size_t h = H) {
  using v2d = double __attribute__((vector_size(16)));
  constexpr size_t kMax = H > 0 ? H : 32;
  if constexpr (H > 0) h = H;
  constexpr double kFar = std::numeric_limits<double>::infinity();
  std::array<v2d, kMax> low2;
  for (size_t i = 0; i < h; ++i) low2[i] = v2d{kFar, kFar};
  auto vmin = [](v2d a, v2d b) { return a < b ? a : b; };
  auto vmax = [](v2d a, v2d b) { return a < b ? b : a; };
  for (size_t q = 0; q < n; q += 2) {
    v2d v;
    std::memcpy(&v, t + q, sizeof v);
    for (size_t i = h - 1; i > 0; --i) low2[i] = vmin(low2[i], vmax(low2[i - 1], v));
    low2[0] = vmin(low2[0], v);
  }
  for (size_t i = 0; i < h; ++i) low[i] = low2[i][0];
  for (size_t q = 0; q < h; ++q) {
    const double v = low2[q][1];
    for (size_t i = h - 1; i > 0; --i) low[i] = std::min(low[i], std::max(low[i - 1], v));
    low[0] = std::min(low[0], v);
  }
}

}  // namespace

namespace {

/// csp_atom over the first nn of `a` (a.size >= nn, padded), the atom at x.
double csp_axes(const NeighbourAxes& a, size_t nn, const Vec3& x) {
  // LAMMPS's arithmetic, |x_j + x_k - 2 x_i|^2 as ((x_j + x_k) - 2 x_i)^2
  // summed x, y, z, for two k at a time (the same operations, so the same
  // bits; x_j + x_k = x_k + x_j, so neither the neighbours' order nor a
  // pair's matters); the last pair of a row reads the far point past the
  // n-th, whose term is +inf
  const v2d tx = {2.0 * x[0], 2.0 * x[0]}, ty = {2.0 * x[1], 2.0 * x[1]}, tz = {2.0 * x[2], 2.0 * x[2]};
  constexpr double kFar = std::numeric_limits<double>::infinity();
  auto vmin = [](v2d p, v2d q) { return p < q ? p : q; };
  std::array<double, 64 * 63 / 2 + 2> term;
  // best[j]: the smallest term of a pair holding j, found as the terms
  // come: the row's by a running minimum, the column's in one of two
  // arrays, by the parity of the first k of the row (so one row's vector
  // store and the next's load overlap whole). The nn pairs (j, its best)
  // are at least half distinct ones, each term <= the largest best: so
  // at least half the terms are, and every one of the half smallest is.
  std::array<double, 64 + 2> col_even, col_odd;
  col_even.fill(kFar);
  col_odd.fill(kFar);
  std::array<double, 64> row;
  size_t terms = 0;
  for (size_t j = 0; j + 1 < nn; ++j) {
    const v2d xj = {a.x[j], a.x[j]}, yj = {a.y[j], a.y[j]}, zj = {a.z[j], a.z[j]};
    double* col = (j + 1) % 2 ? col_odd.data() : col_even.data();
    v2d low = {kFar, kFar};
    for (size_t k = j + 1; k < nn; k += 2) {
      const v2d dx = (xj + load2(&a.x[k])) - tx, dy = (yj + load2(&a.y[k])) - ty, dz = (zj + load2(&a.z[k])) - tz;
      const v2d d = dx * dx + dy * dy + dz * dz;
      std::memcpy(&term[terms], &d, sizeof d);
      low = vmin(low, d);
      const v2d c = vmin(load2(col + k), d);
      std::memcpy(col + k, &c, sizeof c);
      terms += k + 1 < nn ? 2 : 1;  // (a last lane past the n-th is overwritten)
    }
    row[j] = std::min(low[0], low[1]);
  }
  row[nn - 1] = kFar;
  const size_t half = nn / 2;
  double bound = 0;
  for (size_t j = 0; j < nn; ++j) bound = std::max(bound, std::min(row[j], std::min(col_even[j], col_odd[j])));
  std::array<double, 32> low;
  // The terms <= bound (in a crystal the half of opposite pairs, a few
  // more where it is disordered), then the half smallest of them: the half
  // smallest of all, with their multiplicity (the same values a full sort
  // puts first, so the same sum).
  std::array<double, 64 * 63 / 2 + 2> kept;
  size_t n_kept = 0;
  for (size_t q = 0; q < terms; ++q) {
    kept[n_kept] = term[q];
    n_kept += static_cast<size_t>(term[q] <= bound);
  }
  double sum = 0;
  if (n_kept <= 8) {
    // (a crystal's case: its 6 opposite pairs) sorted by a network of 19
    // compare-exchanges, min and max without a branch (where a term falls
    // is a coin toss for the predictor); far values pad it and sort last
    std::array<double, 8> v;
    for (size_t q = 0; q < 8; ++q) v[q] = q < n_kept ? kept[q] : kFar;
    static constexpr std::array<std::pair<uint8_t, uint8_t>, 19> kNetwork = {{{0, 2}, {1, 3}, {4, 6}, {5, 7},
                                                                             {0, 4}, {1, 5}, {2, 6}, {3, 7},
                                                                             {0, 1}, {2, 3}, {4, 5}, {6, 7},
                                                                             {2, 4}, {3, 5}, {1, 4}, {3, 6},
                                                                             {1, 2}, {3, 4}, {5, 6}}};
    for (const auto& [p, q] : kNetwork) {
      const double lo = std::min(v[p], v[q]), hi = std::max(v[p], v[q]);
      v[p] = lo;
      v[q] = hi;
    }
    for (size_t k = 0; k < half; ++k) sum += v[k];  // smallest first, as below
    return sum;
  }
  if (n_kept <= 24) {
    for (size_t q = 1; q < n_kept; ++q) {
      const double v = kept[q];
      size_t t = q;
      for (; t > 0 && v < kept[t - 1]; --t) kept[t] = kept[t - 1];
      kept[t] = v;
    }
    for (size_t k = 0; k < half; ++k) sum += kept[k];  // smallest first: the same bits for any neighbour order
    return sum;
  }
  if (n_kept % 2) kept[n_kept] = kFar;
  if (half == 6) {
    smallest_sorted<6>(kept.data(), n_kept, low.data());
  } else if (half == 4) {
    smallest_sorted<4>(kept.data(), n_kept, low.data());
  } else {
    smallest_sorted<0>(kept.data(), n_kept, low.data(), half);
  }
  for (size_t k = 0; k < half; ++k) sum += low[k];
  return sum;
}

}  // namespace

double csp_atom(const SortedNeighbours& nb, int n) {
  const size_t nn = static_cast<size_t>(n);
  if (nb.size < nn) return 0;
  NeighbourAxes a;
  a.set(nb.pos, nn);
  return csp_axes(a, nn, nb.x);
}

namespace {

/// Per-thread working memory of a brick, kept from brick to brick.
struct Scratch {
  CellGrid grid;
  std::vector<uint32_t, HugePageAllocator<uint32_t>> atom;  ///< per grid slot: the pending brick atom, or kNone
  /// A candidate within the halo: its squared distance and grid slot.
  struct Near {
    double d2;
    uint32_t slot;
  };
  std::vector<Near> near;
  std::vector<uint32_t> hits;    ///< gather's: the slots within the halo radius
  std::vector<uint8_t> pending;  ///< per brick atom
  std::vector<Vec3> pos;
  std::vector<double> d2;
  std::vector<uint32_t> slot;  ///< the grid slots of pos
  std::vector<Near> around;    ///< acna: every atom within the halo radius of the atom, unsorted
  NeighbourAxes axes;          ///< cna's and csp's neighbours, the fast path's
};
constexpr uint32_t kNone = ~uint32_t{0};


/// The neighbours every measure needs at least (csp's n, acna's 14).
size_t needed(const StructureMeasures& m) {
  return std::max<size_t>(m.acna ? 14 : 0, static_cast<size_t>(std::max(0, m.csp)));
}

/// The channels of every atom of brick b. The halo starts at r0; atoms with
/// fewer neighbours within it than the measures need (at a free surface,
/// in a sparse region) are done again with the halo doubled, until they
/// have them or the halo holds every atom. An atom's values depend only on
/// the atoms within the radius it was done with, all of which it sees, so
/// they do not depend on r0 or the brick layout.
BrickStructure structure_brick(const Store& store, BrickCache& cache, size_t b, const StructureMeasures& m,
                               const std::pair<double, double>& radii) {
  auto own = cache.get(b);
  const size_t n_own = own->size(), need = needed(m);
  BrickStructure out;
  if (m.cna_cutoff > 0) out.cna.assign(n_own, code(StructureType::Other));
  if (m.acna) out.acna.assign(n_own, code(StructureType::Other));
  if (m.csp > 0) out.csp.assign(n_own, 0.f);
  thread_local Scratch s;
  std::vector<uint32_t> pending(n_own), later;
  for (size_t i = 0; i < n_own; ++i) pending[i] = static_cast<uint32_t>(i);
  const bool periodic = has_periodic_axes(store.meta());
  const double r0 = radii.first, r1 = radii.second;
  for (double r = r0; !pending.empty(); r = r < r1 ? r1 : 2 * r) {
    const Halo halo = halo_query(store, cache, b, r, HaloShape::Ball, HaloImages::Periodic);
    const bool everything = !periodic && n_own + halo.atoms.size() >= store.meta().atoms;
    s.grid.build(own->position.data(), n_own, halo.atoms.position.data(), halo.atoms.size(), r);
    reserve_fresh(s.atom, s.grid.size());
    s.atom.resize(s.grid.size());
    s.pending.assign(n_own, 0);
    for (const uint32_t i : pending) s.pending[i] = 1;
    for (size_t k = 0; k < s.grid.size(); ++k) {
      const size_t o = s.grid.original(k);
      s.atom[k] = o < n_own && s.pending[o] ? static_cast<uint32_t>(o) : kNone;
    }
    const double r2 = r * r, cut2 = m.cna_cutoff * m.cna_cutoff;
    later.clear();
    // Cell by cell: the runs of slots of the 27 cells around a cell are
    // found once for its atoms, and each atom tests them two slots at a
    // time without a branch per candidate (defects.cpp's quantify_cells).
    // d2 is for_each_near's arithmetic, (dx dx + dy dy) + dz dz with
    // dx = x_i - x_j up to sign, so the same bits.
    const double *gx = s.grid.x(), *gy = s.grid.y(), *gz = s.grid.z();
    // the id of a slot's atom (only the ordered path reads one)
    auto id_of = [&](uint32_t slot) {
      const size_t o = s.grid.original(slot);
      return o < n_own ? own->id[o] : halo.atoms.id[o - n_own];
    };
    // (distance, id, position): the order of the neighbours, ties at the
    // Nth included, whatever the slots
    auto before = [&](const Scratch::Near& a, const Scratch::Near& c) {
      if (a.d2 != c.d2) return a.d2 < c.d2;
      const int64_t ia = id_of(a.slot), ic = id_of(c.slot);
      if (ia != ic) return ia < ic;
      return s.grid.position(a.slot) < s.grid.position(c.slot);
    };
    // acna's diamond test: the 4 nearest of the atom's neighbour j (slot
    // s.slot[j]), in the same order. They are known when every atom nearer
    // than the 4th lies among the atoms at hand: within r of the brick's
    // region (the halo's reach), or anywhere when the grid holds the
    // whole sample and the 27 cells around the neighbour reach that far.
    const Bounds3& region = store.bricks()[b].region;
    // First among the atoms within r of the atom (s.around, and the atom's
    // own slot s.self): enough when the neighbour's 4th nearest lies
    // within r of the atom; else the 27 cells around the neighbour.
    uint32_t self = 0;
    const NearestOfNeighbour nearest_of = [&](size_t j, std::array<Vec3, 4>& nearest) -> int {
      const uint32_t qs = s.slot[j];
      const Vec3 q = s.grid.position(qs);
      std::array<Scratch::Near, 4> best;
      size_t have = 0;
      auto offer = [&](uint32_t t) {
        if (t == qs) return true;
        const Vec3 e = q - s.grid.position(t);
        have = keep_first(best.data(), have, 4, Scratch::Near{(e[0] * e[0] + e[1] * e[1]) + e[2] * e[2], t}, before);
        return true;
      };
      offer(self);
      for (const Scratch::Near& c : s.around) offer(c.slot);
      // Four atoms nearer than the atom itself also settle it: the atom is
      // not among the neighbour's 4 nearest, which makes it not diamond
      // whichever 4 they are.
      const bool without_self = have == 4 && std::none_of(best.begin(), best.end(), [&](const Scratch::Near& c) {
                                  return c.slot == self;
                                });
      if (without_self || (have == 4 && (std::sqrt(s.d2[j]) + std::sqrt(best[3].d2)) * (1 + 1e-9) <= r)) {
        for (size_t k = 0; k < 4; ++k) nearest[k] = s.grid.position(best[k].slot);
        return 4;
      }
      have = 0;
      s.grid.for_each_near(q, [&](size_t t) { return offer(static_cast<uint32_t>(t)); });
      if (have == 4) {
        const double rho = std::sqrt(best[3].d2);
        const double reach = everything ? rho : std::sqrt(region.distance2(q)) + rho;
        if (reach * (1 + 1e-9) > r) return -1;
      } else if (!everything || have + 1 != s.grid.size()) {
        return -1;
      }
      for (size_t k = 0; k < have; ++k) nearest[k] = s.grid.position(best[k].slot);
      return static_cast<int>(have);
    };
    std::array<std::pair<uint32_t, uint32_t>, 9> runs;
    const bool fast = !m.acna && m.cna_cutoff > 0;
    for (size_t c = 0; c < s.grid.cells(); ++c) {
      const uint32_t c0 = s.grid.cell_begin(c), c1 = s.grid.cell_begin(c + 1);
      bool any = false;
      for (uint32_t k = c0; k < c1 && !any; ++k) any = s.atom[k] != kNone;
      if (!any) continue;
      size_t n_runs = 0, total = 0;
      s.grid.for_each_run_near_cell(c, [&](uint32_t a0, uint32_t a1) {
        runs[n_runs++] = {a0, a1};
        total += a1 - a0;
      });
      if (s.near.size() < total + 4) s.near.resize(total + 4);
      if (s.hits.size() < total + 4) s.hits.resize(total + 4);
      for (uint32_t k0 = c0; k0 < c1; ++k0) {
        const uint32_t i = s.atom[k0];
        if (i == kNone) continue;
        // (the grid's copy: the same coordinates as the brick's, and in
        // the cell's memory rather than a miss into the brick's)
        const Vec3 x{gx[k0], gy[k0], gz[k0]};
        uint32_t* hits = s.hits.data();
        size_t n = gather_within(runs.data(), n_runs, gx, gy, gz, x, r2, k0, hits);
        // their squared distances again, the same arithmetic (so the same
        // bits): for the few hits, not the many candidates
        Scratch::Near* hit = s.near.data();
        for (size_t q = 0; q < n; ++q) {
          const uint32_t t = hits[q];
          const double ex = x[0] - gx[t], ey = x[1] - gy[t], ez = x[2] - gz[t];
          hit[q] = {ex * ex + ey * ey + ez * ez, t};
        }
        // fewer than needed within r: done again with a wider halo, unless
        // they are every other atom of the sample (a grid over the whole
        // sample still finds only the atoms within r)
        if (n < need && !(everything && n + 1 == s.grid.size())) {
          later.push_back(i);
          continue;
        }
        if (fast) {
          // Without acna no value depends on the neighbours' order (cna's
          // counts do not, nor csp's sum of its smallest terms), only on
          // which they are: every one inside the cutoff for cna, and when
          // those are csp's count, they are csp's nearest (the rest lie at
          // or past the cutoff, so no tie crosses it). Then no ordering.
          NeighbourAxes& a = s.axes;
          size_t inside = 0;
          for (size_t q = 0; q < n && inside < NeighbourAxes::kMax; ++q) {
            const uint32_t t = hit[q].slot;
            a.x[inside] = gx[t];
            a.y[inside] = gy[t];
            a.z[inside] = gz[t];
            inside += static_cast<size_t>(hit[q].d2 < cut2);
          }
          if (inside < NeighbourAxes::kMax && inside >= need && (m.csp == 0 || inside == need)) {
            a.size = inside;
            a.pad();
            out.cna[i] = cna_of_axes(a, inside, cut2);
            if (m.csp > 0) out.csp[i] = static_cast<float>(csp_axes(a, need, x));
            continue;
          }
        }
        if (m.acna) {
          s.around.assign(hit, hit + n);
          self = k0;
        }
        // Only the K nearest are read: the measures' need, and for cna every
        // one inside its cutoff (its count decides, so all of them, whatever
        // it is). They are the first K in (distance, id, position) order:
        // kept sorted as they come, one insertion each, the rest dropped.
        size_t k_keep = need;
        if (m.cna_cutoff > 0) {
          size_t inside = 0;
          for (size_t q = 0; q < n; ++q) inside += static_cast<size_t>(hit[q].d2 < cut2);
          k_keep = std::max(k_keep, inside);
        }
        k_keep = std::min(k_keep, n);
        if (n > 64) {
          std::partial_sort(hit, hit + k_keep, hit + n, before);
        } else {
          size_t have = 0;
          // (in place: what it writes, at or below q, is read already)
          for (size_t q = 0; q < n; ++q) have = keep_first(hit, have, k_keep, Scratch::Near(hit[q]), before);
        }
        n = k_keep;
        s.pos.resize(n);
        s.d2.resize(n);
        s.slot.resize(n);
        for (size_t q = 0; q < n; ++q) {
          s.pos[q] = s.grid.position(hit[q].slot);
          s.d2[q] = hit[q].d2;
          s.slot[q] = hit[q].slot;
        }
        const SortedNeighbours nb{x, s.pos.data(), s.d2.data(), n};
        if (m.acna) {
          const auto a = acna_atom(nb, nearest_of);
          if (!a) {  // a neighbour's nearest lie past the halo
            later.push_back(i);
            continue;
          }
          out.acna[i] = *a;
        }
        if (m.cna_cutoff > 0) out.cna[i] = cna_atom(nb, m.cna_cutoff);
        if (m.csp > 0) out.csp[i] = static_cast<float>(csp_atom(nb, m.csp));
      }
    }
    std::sort(later.begin(), later.end());
    pending.swap(later);
  }
  return out;
}

double starting_radius(const StoreMeta& meta, const StructureMeasures& m) {
  double r = m.cna_cutoff;
  const size_t need = needed(m);
  if (need == 0) return r;
  double volume = 0;
  if (meta.box.defined) volume = std::abs(dot(meta.box.edges[0], cross(meta.box.edges[1], meta.box.edges[2])));
  if (!(volume > 0)) {
    const Vec3 e = meta.bounds.hi - meta.bounds.lo;
    volume = e[0] * e[1] * e[2];
  }
  const double density = volume > 0 ? static_cast<double>(meta.atoms) / volume : 0;
  const double guess =
      density > 0 ? std::cbrt(3 * 1.3 * static_cast<double>(need + 1) / (4 * std::numbers::pi * density)) : 0;
  if (guess > r) r = guess;
  if (!(r > 0)) {
    // no volume (a plane or a line of atoms): the bounds' diagonal
    const Vec3 e = meta.bounds.hi - meta.bounds.lo;
    r = std::max(1e-3, norm(e) / 4);
  }
  return r;
}

/// The halo's first two radii (then it doubles). The second: the cna
/// cutoff, and a radius that holds 1.3 times the needed neighbours at the
/// sample's mean density (a crystal's atoms all have them; the rest
/// widen). Without acna the first is the cna cutoff alone where it is
/// smaller: in a crystal the first shell, inside it, is what cna and csp
/// read, so most atoms need no more (values never depend on the radii).
std::pair<double, double> halo_radii(const StoreMeta& meta, const StructureMeasures& m) {
  const double r1 = starting_radius(meta, m);
  return {m.cna_cutoff > 0 && !m.acna ? std::min(m.cna_cutoff, r1) : r1, r1};
}

}  // namespace

StructureReport run_structure(const StructureOptions& opt) {
  Stopwatch total;
  const StructureMeasures& m = opt.measures;
  if (m.empty()) throw UsageError("--structure: nothing to compute");
  auto store = Store::open(opt.store);
  const StoreMeta& meta = store->meta();
  const auto& bricks = store->bricks();
  StructureReport rep;
  rep.bricks = bricks.size();
  rep.info.cna_cutoff = m.cna_cutoff;
  rep.info.acna = m.acna;
  rep.info.csp_neighbours = m.csp;
  rep.info.params = m.canonical();
  const std::string params =
      fmt::format("structure {} cna={:.17g} atoms={} bricks={} store={}", rep.info.params, m.cna_cutoff, meta.atoms,
                  bricks.size(), store->id());
  {
    StructureInfo have;
    if (read_structure_info(*store, have) && have.params == rep.info.params && have.cna_cutoff == m.cna_cutoff &&
        store->stages()["structure"] == StageStatus::Done) {
      rep.already_done = true;
      rep.info = have;
      rep.total_s = total.seconds();
      return rep;
    }
  }
  const auto radii = halo_radii(meta, m);
  const std::vector<std::string> files = stage_work_files(opt.store, "structure", bricks.size());
  std::optional<BrickCache> own_cache;
  if (!opt.bricks) own_cache.emplace(*store, opt.mem_bytes / 2);
  BrickCache& cache = opt.bricks ? opt.bricks->cache : *own_cache;
  struct Job {
    size_t b = 0;
    bool reused = false;
    BrickStructure s;
  };
  std::atomic<size_t> reused{0};
  // A brick in flight holds its channels and the grid of its atoms and halo
  // (the atoms themselves are in the cache): about 200 bytes per atom.
  uint64_t per_brick = 1;
  for (const auto& bi : bricks) per_brick = std::max<uint64_t>(per_brick, bi.count * 200);
  Stopwatch clock;
  timing_mark("prep.structure.start");
  run_bricks_on_ranks<Job>(
      brick_atom_costs(bricks), {"prep: structure", bricks_in_flight(opt.mem_bytes / 2, per_brick)},
      [&](size_t b, Job& j) {
        j.b = b;
        j.reused = read_brick_structure(files[b], params, j.s);
        if (j.reused) ++reused;
      },
      [&](Job& j) {
        if (!j.reused) j.s = structure_brick(*store, cache, j.b, m, radii);
      },
      [&](Job& j) {
        if (!j.reused) write_brick_structure(files[j.b], params, j.s);
      });
  rep.bricks_s = clock.lap();
  timing_mark("prep.structure.bricks");
  on_root(world(), [&] {
    commit_structure(*store, files, params, rep.info);
    drop_stage_work(files, opt.keep_work);
  });
  rep.merge_s = clock.lap();
  rep.reused = sum(world(), reused);
  rep.total_s = total.seconds();
  return rep;
}

}  // namespace mvis
