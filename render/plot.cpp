#include "render/plot.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>

#include "io/error.h"
#include "render/legend.h"
#include "render/raster.h"

namespace mvis {
namespace {

constexpr Rgba8 kInk{30, 30, 30, 255}, kGrid{215, 215, 215, 255}, kBar{52, 101, 164, 255}, kPaper{255, 255, 255, 255};

void draw_panel(RgbaImage& img, int ox, int oy, int w, int h, const HistogramPanel& p) {
  const int left = ox + 72, right = ox + w - 16, top = oy + 30, bottom = oy + h - 40;
  draw_text(img, ox + (w - text_width(p.title)) / 2, oy + 6, p.title, kInk);
  uint64_t peak = 1, total = 0;
  for (uint64_t c : p.counts) {
    peak = std::max(peak, c);
    total += c;
  }
  // log10(count + 1) axis up to the next power of ten above the peak
  const int decades = std::max(1, int(std::ceil(std::log10(double(peak) + 1))));
  auto y_of = [&](double count) {
    return bottom - int(std::lround(std::log10(count + 1) / decades * (bottom - top)));
  };
  for (int d = 0; d <= decades; ++d) {
    const double c = std::pow(10.0, d) - (d == 0 ? 1 : 0);
    const int y = y_of(c);
    draw_line(img, left, y, right, y, kGrid);
    const std::string label = d == 0 ? "0" : fmt::format("1e{}", d);
    draw_text(img, left - 6 - text_width(label), y - text_height() / 2, label, kInk);
  }
  const size_t n = p.counts.size();
  for (size_t i = 0; i < n; ++i) {
    if (p.counts[i] == 0) continue;
    const int x0 = left + int(i * size_t(right - left) / n), x1 = left + int((i + 1) * size_t(right - left) / n);
    fill_rect(img, x0 + (x1 - x0 > 3 ? 1 : 0), y_of(double(p.counts[i])), x1, bottom, kBar);
  }
  draw_line(img, left, top, left, bottom, kInk);
  draw_line(img, left, bottom, right, bottom, kInk);
  const double half = p.whole ? 0.5 * (p.hi - p.lo) / double(n) : 0;
  const std::string lo = legend_number(p.lo + half), hi = legend_number(p.hi - half);
  draw_text(img, left, bottom + 4, lo, kInk);
  draw_text(img, right - text_width(hi), bottom + 4, hi, kInk);
  const std::string atoms = fmt::format("{} atoms", total);
  draw_text(img, ox + (w - text_width(atoms)) / 2, bottom + 20, atoms, kInk);
}

}  // namespace

RgbaImage plot_histograms(const std::vector<HistogramPanel>& panels, int columns, int panel_w, int panel_h) {
  if (panels.empty()) throw UsageError("plot: no histograms to draw");
  for (const auto& p : panels)
    if (p.counts.empty()) throw UsageError(fmt::format("plot: histogram '{}' has no bins", p.title));
  columns = std::clamp(columns, 1, int(panels.size()));
  const int rows = int((panels.size() + size_t(columns) - 1) / size_t(columns));
  RgbaImage img;
  img.width = columns * panel_w;
  img.height = rows * panel_h;
  img.rgba.assign(size_t(img.width) * size_t(img.height) * 4, 0);
  fill_rect(img, 0, 0, img.width, img.height, kPaper);
  for (size_t i = 0; i < panels.size(); ++i)
    draw_panel(img, int(i % size_t(columns)) * panel_w, int(i / size_t(columns)) * panel_h, panel_w, panel_h, panels[i]);
  return img;
}

}  // namespace mvis
