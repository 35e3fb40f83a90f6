/// @file text_numbers.h
/// @brief Locale-independent, allocation-free number parsing for text formats.
#pragma once

#include <charconv>
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

namespace mvis {

inline std::string_view trim(std::string_view s) {
  size_t b = 0, e = s.size();
  while (b < e && (s[b] == ' ' || s[b] == '\t' || s[b] == '\r')) ++b;
  while (e > b && (s[e - 1] == ' ' || s[e - 1] == '\t' || s[e - 1] == '\r')) --e;
  return s.substr(b, e - b);
}

namespace detail {

/// Powers of ten that a double holds exactly (10^22 is the last).
inline constexpr double kExactPow10[23] = {1e0,  1e1,  1e2,  1e3,  1e4,  1e5,  1e6,  1e7,
                                           1e8,  1e9,  1e10, 1e11, 1e12, 1e13, 1e14, 1e15,
                                           1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};

}  // namespace detail

/// Clinger's fast path for plain decimals ("-12.345", "6.25E+00"): when
/// the digits fit 2^53 and the power of ten is exact, one IEEE multiply or
/// divide is correctly rounded, so the value is the one from_chars gives.
/// Parses the longest such number at p (within e) and returns where it
/// stopped, or nullptr (v untouched) when the number there is not a plain
/// decimal or needs more than the fast path; the caller falls back.
inline const char* decimal_prefix(const char* p, const char* e, double& v) {
  bool neg = false;
  if (p < e && *p == '-') {
    neg = true;
    ++p;
  }
  uint64_t m = 0;
  int digits = 0, frac = 0;
  const char* const d0 = p;
  while (p < e && static_cast<unsigned char>(*p - '0') < 10) {
    m = m * 10 + static_cast<unsigned>(*p - '0');
    digits += m != 0;  // leading zeros are not significant
    ++p;
  }
  bool any = p > d0;
  if (p < e && *p == '.') {
    ++p;
    const char* f0 = p;
    while (p < e && static_cast<unsigned char>(*p - '0') < 10) {
      m = m * 10 + static_cast<unsigned>(*p - '0');
      digits += m != 0;
      ++p;
    }
    frac = static_cast<int>(p - f0);
    any |= p > f0;
  }
  if (!any || digits > 19) return nullptr;
  int ex = 0;
  if (p < e && (*p == 'e' || *p == 'E')) {
    ++p;
    bool eneg = false;
    if (p < e && (*p == '+' || *p == '-')) eneg = *p++ == '-';
    const char* x0 = p;
    while (p < e && static_cast<unsigned char>(*p - '0') < 10 && ex < 10000) ex = ex * 10 + (*p++ - '0');
    if (p == x0 || (p < e && static_cast<unsigned char>(*p - '0') < 10)) return nullptr;
    if (eneg) ex = -ex;
  }
  const int k = ex - frac;
  double d = static_cast<double>(m);
  if (m == 0) {
    d = 0;  // any exponent
  } else {
    if (m > (uint64_t{1} << 53) || k < -22 || k > 22) return nullptr;
    d = k < 0 ? d / detail::kExactPow10[-k] : d * detail::kExactPow10[k];
  }
  v = neg ? -d : d;
  return p;
}

/// The whole of [p, e) as a plain decimal (see decimal_prefix).
inline bool fast_decimal(const char* p, const char* e, double& v) {
  double x;
  if (decimal_prefix(p, e, x) != e) return false;
  v = x;
  return true;
}

/// An integer of up to 18 digits at p (so it cannot overflow), '-' allowed;
/// returns where it stopped, or nullptr when there is none or it is longer.
inline const char* int_prefix(const char* p, const char* e, int64_t& v) {
  const bool neg = p < e && *p == '-';
  p += neg;
  const char* const d0 = p;
  int64_t x = 0;
  while (p < e && static_cast<unsigned char>(*p - '0') < 10 && p - d0 < 19) x = x * 10 + (*p++ - '0');
  if (p == d0 || p - d0 > 18) return nullptr;
  v = neg ? -x : x;
  return p;
}

/// Whole token must be a number; a leading '+' is accepted. Plain decimals
/// take a fast exact path; the rest goes to from_chars (same values).
inline bool parse_double(std::string_view t, double& v) {
  if (!t.empty() && t[0] == '+') t.remove_prefix(1);
  if (t.empty()) return false;
  if (fast_decimal(t.data(), t.data() + t.size(), v)) return true;
  auto r = std::from_chars(t.data(), t.data() + t.size(), v);
  return r.ec == std::errc() && r.ptr == t.data() + t.size();
}

inline bool parse_int(std::string_view t, int64_t& v) {
  if (!t.empty() && t[0] == '+') t.remove_prefix(1);
  if (t.empty()) return false;
  // Up to 18 digits cannot overflow: no check needed on the fast path.
  {
    const char* p = t.data();
    const char* e = p + t.size();
    const bool neg = *p == '-';
    p += neg;
    if (p < e && e - p <= 18) {
      int64_t x = 0;
      while (p < e && static_cast<unsigned char>(*p - '0') < 10) x = x * 10 + (*p++ - '0');
      if (p == e) {
        v = neg ? -x : x;
        return true;
      }
      return false;  // a non-digit: from_chars would stop there too
    }
  }
  auto r = std::from_chars(t.data(), t.data() + t.size(), v);
  return r.ec == std::errc() && r.ptr == t.data() + t.size();
}

inline bool parse_uint(std::string_view t, uint64_t& v) {
  if (!t.empty() && t[0] == '+') t.remove_prefix(1);
  if (t.empty()) return false;
  auto r = std::from_chars(t.data(), t.data() + t.size(), v);
  return r.ec == std::errc() && r.ptr == t.data() + t.size();
}

/// "Cu,Ni,,Al" -> {"Cu", "Ni", "Al"} (empty items dropped).
inline std::vector<std::string> split_commas(const std::string& s) {
  std::vector<std::string> out;
  size_t b = 0;
  while (b <= s.size()) {
    size_t e = s.find(',', b);
    if (e == std::string::npos) e = s.size();
    if (e > b) out.push_back(s.substr(b, e - b));
    b = e + 1;
  }
  return out;
}

}  // namespace mvis
