/// @file raster.h
/// @brief 2-D drawing into an RGBA image: rectangles, lines and text in an
/// embedded bitmap font (Terminus 8x16, scaled by whole numbers). Used by
/// the legend of every render mode and by `mvis stats --plot`.
#pragma once

#include <array>
#include <cstdint>
#include <string>

#include "io/png.h"

namespace mvis {

using Rgba8 = std::array<uint8_t, 4>;

/// Blends `c` over the pixel (source-over with c's alpha); clipped to the image.
void blend_pixel(RgbaImage& img, int x, int y, const Rgba8& c);
/// Fills [x0, x1) x [y0, y1), clipped.
void fill_rect(RgbaImage& img, int x0, int y0, int x1, int y1, const Rgba8& c);
/// A one-pixel line from (x0, y0) to (x1, y1) inclusive, clipped.
void draw_line(RgbaImage& img, int x0, int y0, int x1, int y1, const Rgba8& c);
/// Text with its top-left corner at (x, y); characters outside printable
/// ASCII draw as '?'. Returns the width drawn.
int draw_text(RgbaImage& img, int x, int y, const std::string& text, const Rgba8& c, int scale = 1);
int text_width(const std::string& text, int scale = 1);
int text_height(int scale = 1);

}  // namespace mvis
