/// @file cmd_stats.cpp
/// @brief `mvis stats STORE`: the options and the checks before the two
/// passes; the statistics, their text, JSON and plot are stats.h.
#include <CLI/CLI.hpp>
#include <fmt/format.h>

#include <filesystem>
#include <memory>
#include <string>

#include "io/error.h"
#include "io/store.h"
#include "tools/commands.h"
#include "tools/stats.h"

namespace mvis {

namespace {

struct StatsArgs {
  std::string store, plot;
  int bins = 40;
  bool json = false, force = false;
};

void execute(const StatsArgs& a, const GlobalOptions& g) {
  if (!Store::is_store(a.store)) Store::open(a.store);  // its one-line error
  if (!a.plot.empty() && !a.force && std::filesystem::exists(a.plot))
    throw UsageError(fmt::format("{}: exists; pass --force to overwrite it", a.plot));
  const auto st = store_stats(a.store, a.bins);
  fmt::print("{}", a.json ? stats_json(a.store, st) : stats_text(a.store, st));
  if (!a.plot.empty()) {
    plot_stats(st, a.plot);
    if (!g.quiet && !a.json) fmt::print("plot: {}\n", a.plot);
  }
}

}  // namespace

Command add_stats(CLI::App& app, const GlobalOptions& g) {
  auto a = std::make_shared<StatsArgs>();
  auto* sub = app.add_subcommand("stats", "Distribution of every defect and structure channel, as text, JSON or a PNG plot");
  sub->add_option("store", a->store, "Store (.h5) with defect values (mvis prep --crystal)")->required();
  sub->add_option("--bins", a->bins,
                  "Histogram bins over [min, max] (default 40); whole-number channels with a smaller range "
                  "get one bin per value");
  sub->add_option("--plot", a->plot, "Write the histograms (logarithmic counts) to this PNG");
  sub->add_flag("--json", a->json, "Machine-readable output");
  sub->add_flag("--force", a->force, "Overwrite an existing plot");
  return {sub, [a, &g] { execute(*a, g); }};
}

}  // namespace mvis
