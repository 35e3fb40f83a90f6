#include "render/raster.h"

#include <algorithm>
#include <cstdlib>

namespace mvis {
namespace {
#include "render/font_terminus16.inc"
}  // namespace

void blend_pixel(RgbaImage& img, int x, int y, const Rgba8& c) {
  if (x < 0 || y < 0 || x >= img.width || y >= img.height) return;
  uint8_t* p = img.pixel(x, y);
  const unsigned a = c[3];
  for (int k = 0; k < 3; ++k) p[k] = uint8_t((c[k] * a + p[k] * (255 - a) + 127) / 255);
  p[3] = uint8_t(a + (p[3] * (255 - a) + 127) / 255);
}

void fill_rect(RgbaImage& img, int x0, int y0, int x1, int y1, const Rgba8& c) {
  x0 = std::max(x0, 0);
  y0 = std::max(y0, 0);
  x1 = std::min(x1, img.width);
  y1 = std::min(y1, img.height);
  for (int y = y0; y < y1; ++y)
    for (int x = x0; x < x1; ++x) blend_pixel(img, x, y, c);
}

void draw_line(RgbaImage& img, int x0, int y0, int x1, int y1, const Rgba8& c) {
  const int dx = std::abs(x1 - x0), dy = -std::abs(y1 - y0);
  const int sx = x0 < x1 ? 1 : -1, sy = y0 < y1 ? 1 : -1;
  int err = dx + dy;
  for (;;) {
    blend_pixel(img, x0, y0, c);
    if (x0 == x1 && y0 == y1) break;
    const int e2 = 2 * err;
    if (e2 >= dy) {
      err += dy;
      x0 += sx;
    }
    if (e2 <= dx) {
      err += dx;
      y0 += sy;
    }
  }
}

int draw_text(RgbaImage& img, int x, int y, const std::string& text, const Rgba8& c, int scale) {
  scale = std::max(scale, 1);
  int pen = x;
  for (const char ch : text) {
    const int code = (ch >= 32 && ch <= 126) ? ch : '?';
    const unsigned char* glyph = kFontGlyphs[code - 32];
    for (int r = 0; r < kFontHeight; ++r)
      for (int b = 0; b < kFontWidth; ++b)
        if (glyph[r] & (0x80 >> b)) fill_rect(img, pen + b * scale, y + r * scale, pen + (b + 1) * scale, y + (r + 1) * scale, c);
    pen += kFontWidth * scale;
  }
  return pen - x;
}

int text_width(const std::string& text, int scale) { return int(text.size()) * kFontWidth * std::max(scale, 1); }
int text_height(int scale) { return kFontHeight * std::max(scale, 1); }

}  // namespace mvis
