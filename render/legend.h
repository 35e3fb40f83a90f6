/// @file legend.h
/// @brief The legend drawn into rendered images: a colour bar with its
/// range and the channel name (colour maps, XRAY), or labelled swatches
/// (the defect colour formula's three defect colours over the base).
#pragma once

#include <string>
#include <utility>
#include <vector>

#include "io/png.h"
#include "render/scene.h"

namespace mvis {

struct LegendSpec {
  std::string title;
  /// colour bar: colours at evenly spaced positions from lo to hi
  std::vector<Rgb> bar;
  std::string lo_label, hi_label;
  /// swatches instead of a bar: label and colour
  std::vector<std::pair<std::string, Rgb>> swatches;
};

/// A number as a legend label: 4 significant digits, exponent form for
/// very large and very small magnitudes.
std::string legend_number(double v);

class ColorMap;
/// A colour bar over the map's range, titled with the channel.
LegendSpec colormap_legend(const std::string& title, const ColorMap& map);
/// The defect formula's colours: the base, and an atom with one channel at 1.
LegendSpec defect_legend(const Scene& scene);

/// The legend as an image with a translucent white panel behind it;
/// `scale` multiplies the font (1 for images up to ~1200 pixels high).
RgbaImage legend_image(const LegendSpec& spec, int scale);

/// Blends `legend` into rows [y0, y0 + rows) of an image `width` wide
/// (band holds those rows), with the legend's top-left corner at (lx, ly).
void blend_legend(const RgbaImage& legend, int lx, int ly, uint8_t* band, int width, int y0, int rows);

}  // namespace mvis
