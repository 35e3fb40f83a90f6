/// @file plot.h
/// @brief Histogram plots (`mvis stats --plot`): one panel per channel, bars
/// on a logarithmic count axis (defect channels are mostly zero), with the
/// title, the value range and the count ticks written in the image.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "io/png.h"

namespace mvis {

struct HistogramPanel {
  std::string title;              ///< e.g. "positional (A)"
  double lo = 0, hi = 1;          ///< value range of the bins
  std::vector<uint64_t> counts;   ///< equal-width bins over [lo, hi]
  bool whole = false;             ///< one bin per whole number: label the end bins' centres
};

/// Panels in a grid of `columns`, each `panel_w` x `panel_h` pixels.
/// @throws UsageError on an empty panel list or a panel without bins.
RgbaImage plot_histograms(const std::vector<HistogramPanel>& panels, int columns = 2, int panel_w = 560,
                          int panel_h = 340);

}  // namespace mvis
