/// @file cli.cpp
/// @brief run_cli: the global options, parsing and dispatch. Each command
/// declares its own options and run step (commands.h, cmd_*.cpp).
#include "tools/cli.h"

#include <CLI/CLI.hpp>
#include <fmt/format.h>
#include <sys/resource.h>
#include <tbb/global_control.h>

#include <algorithm>
#include <fstream>
#include <cstddef>
#include <string>
#include <thread>
#include <vector>

#include "io/error.h"
#include "io/progress.h"
#include "stream/comm.h"
#include "tools/commands.h"
#include "tools/mpi_world.h"

#ifndef MVIS_VERSION
#define MVIS_VERSION "0.0.0"
#endif

namespace mvis {

namespace {

/// The memory this process may use at most: its address-space limit
/// (ulimit -v) and its cgroup's memory.max; 0 when neither is set.
uint64_t memory_limit(std::string& which) {
  uint64_t limit = 0;
  struct rlimit rl {};
  if (::getrlimit(RLIMIT_AS, &rl) == 0 && rl.rlim_cur != RLIM_INFINITY) {
    limit = rl.rlim_cur;
    which = fmt::format("ulimit -v {}", rl.rlim_cur / 1024);
  }
  std::ifstream cg("/sys/fs/cgroup/memory.max");
  uint64_t m = 0;
  if (cg >> m && m > 0 && (limit == 0 || m < limit)) {
    limit = m;
    which = "the cgroup's memory.max";
  }
  return limit;
}

/// --mem is honoured or refused before any work: a budget above what the
/// kernel lets this process have would end in an OOM kill mid-run. The
/// default (not given) shrinks to half the limit; the other half covers
/// code, thread stacks and allocator slack outside the budget.
void check_memory_budget(GlobalOptions& g, bool given) {
  std::string which;
  const uint64_t limit = memory_limit(which);
  if (limit == 0 || g.mem_bytes <= limit / 2) return;
  if (given)
    throw UsageError(fmt::format("--mem {}: more than half of the {} this process may use ({}); pass --mem {}M or less",
                                 g.mem, format_bytes(static_cast<double>(limit)), which, limit / 2 >> 20));
  g.mem_bytes = limit / 2;
}

/// Parses the command line (with its --config file) and checks the global
/// options; then, when `dispatch`, runs the command. Without it nothing is
/// run and nothing printed (help and version requests included).
int parse_and_run(int argc, char** argv, bool dispatch) {
  CLI::App app{"mvis: atoms to tetrahedral volume, surface and defect renderings, out of core.\n"
               "Run 'mvis help COMMAND' for the options of one command."};
  app.name("mvis");
  app.set_version_flag("--version", fmt::format("mvis {} ({})", MVIS_VERSION, mpi_version()));
  app.fallthrough();
  app.require_subcommand(0, 1);
  GlobalOptions g;
  app.add_option("--threads", g.threads, "Worker threads (0 = all cores)")->check(CLI::NonNegativeNumber);
  CLI::Option* mem = app.add_option("--mem", g.mem, "Memory budget, e.g. 512M, 2G")->capture_default_str();
  app.add_flag("--quiet,-q", g.quiet, "No progress output");
  app.set_config("--config", "", "Read options from a TOML file ([import] brick-atoms = ..., ...)");
  // A key of the --config file that names no option (a typo, a table of
  // no command) is an error: ignored, the run would go on without it.
  // Set before the commands are added, which inherit it.
  app.allow_config_extras(CLI::config_extras_mode::error);

  // In this order in the help.
  const Command help = add_help(app);
  const std::vector<Command> commands = {add_gen(app, g),    add_prep(app, g),   add_import(app, g),
                                         add_info(app, g),   add_export(app, g), add_render(app, g),
                                         add_stats(app, g),  add_verify(app, g)};

  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return dispatch ? app.exit(e) : 0;
  } catch (const CLI::CallForAllHelp& e) {
    return dispatch ? app.exit(e) : 0;
  } catch (const CLI::CallForVersion& e) {
    return dispatch ? app.exit(e) : 0;
  } catch (const CLI::ConfigError& e) {
    // CLI11 says "INI was not able to parse KEY" of an unknown key
    std::string what = e.what();
    const std::string unknown = "INI was not able to parse ";
    if (what.rfind(unknown, 0) == 0) {
      const std::string key = what.substr(unknown.size());
      // "NAME.++" is CLI11's mark of a table that opens
      const bool table = key.size() > 3 && key.compare(key.size() - 3, 3, ".++") == 0;
      what = table ? fmt::format("[{}] is not a command", key.substr(0, key.size() - 3))
                   : fmt::format("'{}' is not an option here", key);
    }
    throw UsageError(fmt::format("--config {}: {} (see 'mvis help')", app.get_config_ptr()->as<std::string>(), what));
  } catch (const CLI::ParseError& e) {
    throw UsageError(fmt::format("{} (see 'mvis help')", e.what()));
  }

  g.mem_bytes = parse_size(g.mem, "--mem");
  check_memory_budget(g, mem->count() > 0);
  if (!dispatch) return 0;
  Progress::set_quiet(g.quiet || world().rank() != 0);  // under mpirun rank 0 shows progress
  const int threads = g.threads > 0 ? g.threads : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  tbb::global_control tbb_threads(tbb::global_control::max_allowed_parallelism, static_cast<size_t>(threads));

  for (const Command& c : commands) {
    if (app.got_subcommand(c.app)) {
      if (c.all_ranks)
        c.run();
      else
        on_root(world(), c.run);
      return 0;
    }
  }
  help.run();  // `help [COMMAND]`, or no command at all
  return 0;
}

}  // namespace

int run_cli(int argc, char** argv) { return parse_and_run(argc, argv, true); }

void parse_cli(int argc, char** argv) { parse_and_run(argc, argv, false); }

}  // namespace mvis
