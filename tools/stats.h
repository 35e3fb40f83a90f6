/// @file stats.h
/// @brief `mvis stats STORE [--bins N] [--plot FILE.png] [--json]`: the
/// distribution of every defect and structure channel, streamed over the store a million
/// atoms at a time (two passes: range, then histogram).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace mvis {

struct ChannelStats {
  std::string name;     ///< store channel: positional, vacancy, extra, scalar
  std::string label;    ///< plot title, with the unit
  uint64_t atoms = 0, nonzero = 0;
  double min = 0, max = 0, mean = 0;
  /// Bins of equal width over [lo, hi]. A channel of whole numbers with a
  /// small range gets one bin per value (lo = min - 0.5, hi = max + 0.5);
  /// any other channel `bins` bins over [min, max].
  double lo = 0, hi = 0;
  std::vector<uint64_t> counts;
  bool whole = false;  ///< one bin per whole number
};

/// The raw positional, vacancy and extra channels and the combined scalar.
/// @throws InputError (no defects: says which prep to run), UsageError (bins < 1).
std::vector<ChannelStats> defect_stats(const std::string& store_path, int bins);
/// The structure channels (cna, acna: one bin per type code; csp); none
/// when the store has no structure stage. @throws UsageError (bins < 1).
std::vector<ChannelStats> structure_stats(const std::string& store_path, int bins);
/// Every channel the store has: the defect channels, then the structure
/// channels. @throws InputError when it has neither (says which prep to run).
std::vector<ChannelStats> store_stats(const std::string& store_path, int bins);

std::string stats_text(const std::string& store_path, const std::vector<ChannelStats>& s);
std::string stats_json(const std::string& store_path, const std::vector<ChannelStats>& s);
/// One histogram panel per channel, logarithmic counts, written over `png`
/// (the command refuses an existing plot before computing). @throws IoError.
void plot_stats(const std::vector<ChannelStats>& s, const std::string& png);

}  // namespace mvis
