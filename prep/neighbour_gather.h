/// @file neighbour_gather.h
/// @brief The candidate scan of the cell-grid neighbour passes (the
/// structure and defects stages): which slots of a cell's runs lie within a
/// radius of an atom, four at a time without a branch.
#pragma once

#include <array>
#include <cstdint>
#include <cstring>
#include <utility>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

#include "io/box.h"

namespace mvis {

namespace gather_detail {
/// For a 4-bit mask, the lanes of its set bits, lowest first: what a
/// compacting store adds to the first slot of four.
struct alignas(16) PackedLanes {
  uint32_t lane[4];
};
inline constexpr std::array<PackedLanes, 16> kPackedLanes = [] {
  std::array<PackedLanes, 16> t{};
  for (uint32_t m = 0; m < 16; ++m) {
    size_t k = 0;
    for (uint32_t l = 0; l < 4; ++l)
      if (m >> l & 1) t[m].lane[k++] = l;
  }
  return t;
}();
inline constexpr std::array<uint8_t, 16> kLaneCount = {0, 1, 1, 2, 1, 2, 2, 3, 1, 2, 2, 3, 2, 3, 3, 4};
}  // namespace gather_detail

/// The slots of the runs within sqrt(r2) of x (d2 <= r2, d2 as ((dx dx +
/// dy dy) + dz dz) with dx = x - x_slot: for_each_near's arithmetic, so the
/// same bits), but `self`, into hits (room for every slot of the runs plus
/// 4); returns how many. Four candidates at a time without a branch: two
/// SSE2 compares give a 4-bit mask, and one 16-byte store writes the
/// slots of its set bits (a table packs them) where the next hit goes.
/// Reads up to 3 slots past a run (the grid pads its arrays: a lane past
/// the run is masked off).
inline size_t gather_within(const std::pair<uint32_t, uint32_t>* runs, size_t n_runs, const double* gx,
                            const double* gy, const double* gz, const Vec3& x, double r2, uint32_t self,
                            uint32_t* hits) {
  using gather_detail::kLaneCount;
  using gather_detail::kPackedLanes;
  size_t n = 0;
#if defined(__SSE2__)
  using v2d = double __attribute__((vector_size(16)));
  auto load2 = [](const double* p) {
    v2d v;
    std::memcpy(&v, p, sizeof v);
    return v;
  };
  const v2d x0 = {x[0], x[0]}, x1 = {x[1], x[1]}, x2 = {x[2], x[2]};
  const __m128d r2v = _mm_set1_pd(r2);
  for (size_t q = 0; q < n_runs; ++q) {
    const auto [a0, a1] = runs[q];
    for (uint32_t t = a0; t < a1; t += 4) {
      const v2d dxa = x0 - load2(gx + t), dya = x1 - load2(gy + t), dza = x2 - load2(gz + t);
      const v2d dxb = x0 - load2(gx + t + 2), dyb = x1 - load2(gy + t + 2), dzb = x2 - load2(gz + t + 2);
      const v2d da = dxa * dxa + dya * dya + dza * dza, db = dxb * dxb + dyb * dyb + dzb * dzb;
      uint32_t m = static_cast<uint32_t>(_mm_movemask_pd(_mm_cmple_pd(__m128d(da), r2v))) |
                   static_cast<uint32_t>(_mm_movemask_pd(_mm_cmple_pd(__m128d(db), r2v))) << 2;
      const uint32_t left = a1 - t, own = self - t;  // (own wraps past 4 when self < t)
      m &= left >= 4 ? 15u : (1u << left) - 1;
      m &= own < 4 ? ~(1u << own) : ~0u;
      const __m128i lanes4 = _mm_load_si128(reinterpret_cast<const __m128i*>(kPackedLanes[m].lane));
      _mm_storeu_si128(reinterpret_cast<__m128i*>(hits + n),
                       _mm_add_epi32(_mm_set1_epi32(static_cast<int>(t)), lanes4));
      n += kLaneCount[m];
    }
  }
#else
  for (size_t q = 0; q < n_runs; ++q)
    for (uint32_t t = runs[q].first; t < runs[q].second; ++t) {
      const double dx = x[0] - gx[t], dy = x[1] - gy[t], dz = x[2] - gz[t];
      hits[n] = t;
      n += static_cast<size_t>(dx * dx + dy * dy + dz * dz <= r2) & static_cast<size_t>(t != self);
    }
#endif
  return n;
}

}  // namespace mvis
