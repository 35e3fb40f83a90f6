#include "render/transfer.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>

#include "io/error.h"

namespace mvis {
namespace {

struct Preset {
  const char* name;
  std::vector<Rgb> colours;  ///< evenly spaced over [0, 1]
};

// Five-stop samples of matplotlib's viridis and inferno, Moreland's
// coolwarm, and a grey ramp. Opacity rises linearly from 0.002 to 0.06 per A.
const std::vector<Preset>& presets() {
  static const std::vector<Preset> p = {
      {"viridis", {{0.267f, 0.005f, 0.329f}, {0.229f, 0.322f, 0.546f}, {0.128f, 0.567f, 0.551f},
                   {0.369f, 0.789f, 0.383f}, {0.993f, 0.906f, 0.144f}}},
      {"inferno", {{0.001f, 0.000f, 0.014f}, {0.341f, 0.062f, 0.429f}, {0.735f, 0.216f, 0.330f},
                   {0.978f, 0.557f, 0.035f}, {0.988f, 0.998f, 0.645f}}},
      {"coolwarm", {{0.230f, 0.299f, 0.754f}, {0.552f, 0.690f, 0.996f}, {0.865f, 0.865f, 0.865f},
                    {0.958f, 0.604f, 0.482f}, {0.706f, 0.016f, 0.150f}}},
      {"grey", {{0.1f, 0.1f, 0.1f}, {0.9f, 0.9f, 0.9f}}}};
  return p;
}

}  // namespace

ColorMap ColorMap::from_scene(const Scene& s, double lo, double hi) {
  ColorMap m;
  if (!s.colormap_entries.empty()) {
    m.e_ = s.colormap_entries;
    return m;
  }
  const auto& ps = presets();
  auto it = std::find_if(ps.begin(), ps.end(), [&](const Preset& p) { return s.colormap == p.name; });
  if (it == ps.end()) throw UsageError(fmt::format("unknown colour map '{}'", s.colormap));
  if (!(hi > lo)) hi = lo + 1;
  const size_t n = it->colours.size();
  for (size_t i = 0; i < n; ++i) {
    const double f = double(i) / double(n - 1);
    const Rgb& c = it->colours[i];
    m.e_.push_back({lo + f * (hi - lo), c[0], c[1], c[2], 0.002 + f * 0.058});
  }
  return m;
}

Rgba ColorMap::at(double v) const {
  if (v <= e_.front()[0]) return {float(e_.front()[1]), float(e_.front()[2]), float(e_.front()[3]), float(e_.front()[4])};
  if (v >= e_.back()[0]) return {float(e_.back()[1]), float(e_.back()[2]), float(e_.back()[3]), float(e_.back()[4])};
  const auto it = std::upper_bound(e_.begin(), e_.end(), v, [](double x, const std::array<double, 5>& e) { return x < e[0]; });
  const auto& b = *it;
  const auto& a = *(it - 1);
  const double f = (v - a[0]) / (b[0] - a[0]);
  Rgba out;
  for (size_t k = 0; k < 4; ++k) out[k] = float(a[k + 1] + f * (b[k + 1] - a[k + 1]));
  return out;
}

void ColorMap::breakpoints(double a, double b, std::vector<double>& out) const {
  out.clear();
  const double lo = std::min(a, b), hi = std::max(a, b);
  for (const auto& e : e_)
    if (e[0] > lo && e[0] < hi) out.push_back(e[0]);
  if (a > b) std::reverse(out.begin(), out.end());
}

bool ColorMap::clear(double a, double b) const {
  if (!(a <= b)) return false;  // (NaN too)
  if (at(a)[3] != 0 || at(b)[3] != 0) return false;
  for (const auto& e : e_)
    if (e[0] > a && e[0] < b && e[4] != 0) return false;
  return true;
}

bool ColorMap::constant(double a, double b) const {
  if (!(a <= b)) return false;  // (NaN too)
  const Rgba c = at(a);
  if (at(b) != c) return false;
  for (const auto& e : e_)
    if (e[0] > a && e[0] < b && at(e[0]) != c) return false;
  return true;
}

double ColorMap::rounding_margin(double lo, double hi) const {
  return 1e-5 * (std::abs(lo) + std::abs(hi)) + 1e-5 * (this->hi() - this->lo());
}

bool ColorMap::has_clear() const {
  return std::any_of(e_.begin(), e_.end(), [](const std::array<double, 5>& e) { return e[4] == 0; });
}

Rgba defect_color(const Scene& s, double positional, double extra, double vacancy) {
  const double p = positional * s.multipliers[0], x = extra * s.multipliers[1], v = vacancy * s.multipliers[2];
  Rgba c;
  for (size_t k = 0; k < 4; ++k) {
    const double raw = s.base_color[k] + p * s.positional_color[k] + x * s.extra_color[k] + v * s.vacancy_color[k];
    c[k] = float(std::clamp(raw, 0.0, k == 3 ? 0.999 : 1.0));
  }
  return c;
}

double extinction(double opacity_per_a, double density) {
  return -std::log1p(-std::min(opacity_per_a, 0.999999)) * density;
}

}  // namespace mvis
