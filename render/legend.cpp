#include "render/legend.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>

#include "render/raster.h"
#include "render/transfer.h"

namespace mvis {
namespace {
Rgba8 to8(const Rgb& c, uint8_t a = 255) {
  return {uint8_t(std::lround(std::clamp(c[0], 0.0f, 1.0f) * 255)), uint8_t(std::lround(std::clamp(c[1], 0.0f, 1.0f) * 255)),
          uint8_t(std::lround(std::clamp(c[2], 0.0f, 1.0f) * 255)), a};
}
constexpr Rgba8 kInk{20, 20, 20, 255};
}  // namespace

std::string legend_number(double v) {
  const double a = std::fabs(v);
  if (v == 0) return "0";
  return (a >= 1e4 || a < 1e-2) ? fmt::format("{:.3g}", v) : fmt::format("{:.4g}", v);
}

LegendSpec colormap_legend(const std::string& title, const ColorMap& map) {
  LegendSpec l;
  l.title = title;
  for (int i = 0; i < 32; ++i) {
    const Rgba c = map.at(map.lo() + (map.hi() - map.lo()) * i / 31.0);
    l.bar.push_back({c[0], c[1], c[2]});
  }
  l.lo_label = legend_number(map.lo());
  l.hi_label = legend_number(map.hi());
  return l;
}

LegendSpec defect_legend(const Scene& scene) {
  LegendSpec l;
  l.title = "defects";
  auto at = [&](float positional, float extra, float vacancy) {
    const Rgba d = defect_color(scene, positional, extra, vacancy);
    return Rgb{d[0], d[1], d[2]};
  };
  l.swatches = {{"perfect crystal", at(0, 0, 0)}, {"positional", at(1, 0, 0)}, {"extra atom", at(0, 1, 0)},
                {"vacancy", at(0, 0, 1)}};
  return l;
}

RgbaImage legend_image(const LegendSpec& spec, int scale) {
  scale = std::max(1, scale);
  const int pad = 6 * scale, th = text_height(scale), bar_w = 220 * scale, bar_h = 14 * scale;
  int w = text_width(spec.title, scale), h = th;
  if (!spec.bar.empty()) {
    w = std::max({w, bar_w, text_width(spec.lo_label, scale) + text_width(spec.hi_label, scale) + 4 * scale});
    h += 4 * scale + bar_h + 2 * scale + th;
  }
  for (const auto& [label, c] : spec.swatches) {
    (void)c;
    w = std::max(w, bar_h + 6 * scale + text_width(label, scale));
    h += 4 * scale + std::max(th, bar_h);
  }
  RgbaImage img;
  img.width = w + 2 * pad;
  img.height = h + 2 * pad;
  img.rgba.assign(size_t(img.width) * size_t(img.height) * 4, 0);
  fill_rect(img, 0, 0, img.width, img.height, {255, 255, 255, 200});
  int y = pad;
  draw_text(img, pad, y, spec.title, kInk, scale);
  y += th + 4 * scale;
  if (!spec.bar.empty()) {
    const size_t n = spec.bar.size();
    for (int x = 0; x < bar_w; ++x) {
      const double f = n > 1 ? double(x) / (bar_w - 1) * double(n - 1) : 0;
      const size_t i = std::min(size_t(f), n - 1), j = std::min(i + 1, n - 1);
      const float u = float(f - double(i));
      Rgb c;
      for (size_t k = 0; k < 3; ++k) c[k] = spec.bar[i][k] + u * (spec.bar[j][k] - spec.bar[i][k]);
      fill_rect(img, pad + x, y, pad + x + 1, y + bar_h, to8(c));
    }
    draw_line(img, pad, y, pad + bar_w - 1, y, kInk);
    draw_line(img, pad, y + bar_h - 1, pad + bar_w - 1, y + bar_h - 1, kInk);
    draw_line(img, pad, y, pad, y + bar_h - 1, kInk);
    draw_line(img, pad + bar_w - 1, y, pad + bar_w - 1, y + bar_h - 1, kInk);
    y += bar_h + 2 * scale;
    draw_text(img, pad, y, spec.lo_label, kInk, scale);
    draw_text(img, pad + bar_w - text_width(spec.hi_label, scale), y, spec.hi_label, kInk, scale);
    y += th;
  }
  for (const auto& [label, c] : spec.swatches) {
    y += 4 * scale;
    fill_rect(img, pad, y, pad + bar_h, y + bar_h, to8(c));
    draw_text(img, pad + bar_h + 6 * scale, y + (bar_h - th) / 2, label, kInk, scale);
    y += std::max(th, bar_h);
  }
  return img;
}

void blend_legend(const RgbaImage& legend, int lx, int ly, uint8_t* band, int width, int y0, int rows) {
  for (int y = std::max(y0, ly); y < std::min(y0 + rows, ly + legend.height); ++y)
    for (int x = std::max(0, lx); x < std::min(width, lx + legend.width); ++x) {
      const uint8_t* s = legend.pixel(x - lx, y - ly);
      uint8_t* d = band + (size_t(y - y0) * size_t(width) + size_t(x)) * 4;
      const unsigned a = s[3];
      for (int k = 0; k < 3; ++k) d[k] = uint8_t((s[k] * a + d[k] * (255 - a) + 127) / 255);
    }
}

}  // namespace mvis
