#include "tools/stats.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>

#include "io/defects.h"
#include "io/error.h"
#include "io/json.h"
#include "io/png.h"
#include "io/store.h"
#include "io/structure.h"
#include "render/plot.h"

namespace mvis {

namespace {

using Visitor = std::function<void(const float*, size_t)>;

/// Two passes over one channel (`visit` calls its argument a million rows
/// at a time): the range, then the histogram.
ChannelStats channel_stats(const std::string& name, const std::string& label, int bins,
                           const std::function<void(const Visitor&)>& visit) {
  ChannelStats s;
  s.name = name;
  s.label = label;
  double lo = std::numeric_limits<double>::infinity(), hi = -lo, sum = 0;
  bool whole = true;
  visit([&](const float* v, size_t n) {
    for (size_t i = 0; i < n; ++i) {
      const double x = v[i];
      lo = std::min(lo, x);
      hi = std::max(hi, x);
      sum += x;
      s.nonzero += x != 0;
      whole = whole && x == std::floor(x);
    }
    s.atoms += n;
  });
  if (s.atoms == 0) {
    lo = hi = 0;
  }
  s.min = lo;
  s.max = hi;
  s.mean = s.atoms ? sum / double(s.atoms) : 0;
  s.whole = whole && hi - lo < bins;
  if (s.whole) {
    s.lo = lo - 0.5;
    s.hi = hi + 0.5;
    s.counts.assign(size_t(hi - lo) + 1, 0);
  } else {
    s.lo = lo;
    s.hi = hi > lo ? hi : lo + 1;
    s.counts.assign(size_t(bins), 0);
  }
  const double scale = double(s.counts.size()) / (s.hi - s.lo);
  visit([&](const float* v, size_t n) {
    for (size_t i = 0; i < n; ++i) {
      const auto b = std::clamp<int64_t>(int64_t(std::floor((v[i] - s.lo) * scale)), 0, int64_t(s.counts.size()) - 1);
      ++s.counts[size_t(b)];
    }
  });
  return s;
}

}  // namespace

std::vector<ChannelStats> defect_stats(const std::string& path, int bins) {
  if (bins < 1 || bins > 100000) throw UsageError(fmt::format("--bins {}: must be 1..100000", bins));
  auto store = Store::open(path);
  DefectInfo info;
  if (!read_defect_info(*store, info))
    throw InputError(fmt::format("{}: no defect values yet; run 'mvis prep {} --crystal SPEC' first", path, path));
  struct Def {
    DefectChannel channel;
    std::string label;
  };
  const bool cols = info.from_columns;
  const std::vector<Def> defs = {
      {DefectChannel::Positional,
       cols ? "positional (input column)" : fmt::format("positional ({})", length_unit(store->meta().units))},
      {DefectChannel::Vacancy, cols ? "vacancy (input column)" : "vacancy (empty sites)"},
      {DefectChannel::Extra, cols ? "extra (input column)" : "extra (off-site atoms)"},
      {DefectChannel::Scalar, "combined scalar"}};
  std::vector<ChannelStats> out;
  for (const Def& d : defs) {
    if (!info.given(d.channel)) continue;
    out.push_back(channel_stats(defect_dataset_name(d.channel), d.label, bins, [&](const Visitor& f) {
      visit_defect_channel(*store, d.channel, f);
    }));
  }
  return out;
}

std::vector<ChannelStats> structure_stats(const std::string& path, int bins) {
  if (bins < 1 || bins > 100000) throw UsageError(fmt::format("--bins {}: must be 1..100000", bins));
  auto store = Store::open(path);
  StructureInfo info;
  std::vector<ChannelStats> out;
  if (!read_structure_info(*store, info)) return out;
  for (const auto& name : info.channels()) {
    std::string label;
    if (is_structure_category(name)) {
      // the codes the bars stand for, in the panel's title
      label = name + " (";
      for (int t = 1; t <= (name == "acna" ? 7 : 5); ++t)
        label += fmt::format("{}{} {}", t > 1 ? " " : "", t, structure_type_name(t));
      label += ")";
    } else {
      label = fmt::format("csp, {} neighbours ({}^2)", info.csp_neighbours, length_unit(store->meta().units));
    }
    out.push_back(channel_stats(name, label, bins, [&](const Visitor& f) { visit_structure_channel(*store, name, f); }));
  }
  return out;
}

std::vector<ChannelStats> store_stats(const std::string& path, int bins) {
  auto store = Store::open(path);
  DefectInfo di;
  StructureInfo si;
  const bool defects = read_defect_info(*store, di), structure = read_structure_info(*store, si);
  if (!defects && !structure)
    throw InputError(fmt::format("{}: no defect values or structure channels yet; run 'mvis prep {} --crystal SPEC' "
                                 "or 'mvis prep {} --structure cna:CUTOFF,csp' first",
                                 path, path, path));
  std::vector<ChannelStats> out = defects ? defect_stats(path, bins) : std::vector<ChannelStats>{};
  for (auto& c : structure_stats(path, bins)) out.push_back(std::move(c));
  return out;
}

std::string stats_text(const std::string& path, const std::vector<ChannelStats>& st) {
  std::string t = fmt::format("{}: channels ({} atoms)\n", path, st.empty() ? 0 : st[0].atoms);
  t += fmt::format("  {:<11} {:>12} {:>12} {:>12} {:>12}\n", "channel", "min", "max", "mean", "non-zero");
  for (const auto& s : st)
    t += fmt::format("  {:<11} {:>12.5g} {:>12.5g} {:>12.5g} {:>12}\n", s.name, s.min, s.max, s.mean, s.nonzero);
  for (const auto& s : st) {
    t += fmt::format("  {} histogram, {} bins of {:.4g} from {:.4g}:", s.name, s.counts.size(),
                     (s.hi - s.lo) / double(s.counts.size()), s.lo);
    for (uint64_t c : s.counts) t += fmt::format(" {}", c);
    t += "\n";
  }
  return t;
}

std::string stats_json(const std::string& path, const std::vector<ChannelStats>& st) {
  JsonWriter j;
  j.begin_object();
  j.key("file").value(path);
  j.key("channels").begin_array();
  for (const auto& s : st) {
    j.begin_object();
    j.key("name").value(s.name);
    j.key("atoms").value(s.atoms);
    j.key("nonzero").value(s.nonzero);
    j.key("min").value(s.min);
    j.key("max").value(s.max);
    j.key("mean").value(s.mean);
    j.key("bin_lo").value(s.lo);
    j.key("bin_hi").value(s.hi);
    j.key("counts").begin_array();
    for (uint64_t c : s.counts) j.value(c);
    j.end_array();
    j.end_object();
  }
  j.end_array();
  j.end_object();
  return j.str() + "\n";
}

void plot_stats(const std::vector<ChannelStats>& st, const std::string& png) {
  std::vector<HistogramPanel> panels;
  for (const auto& s : st) panels.push_back({s.label, s.lo, s.hi, s.counts, s.whole});
  write_png(png, plot_histograms(panels), {{"Software", "mvis stats"}});
}

}  // namespace mvis
