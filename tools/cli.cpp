/// @file cli.cpp
/// @brief run_cli: the global options, parsing and dispatch. Each command
/// declares its own options and run step (commands.h, cmd_*.cpp).
#include "tools/cli.h"

#include <CLI/CLI.hpp>
#include <fmt/format.h>
#include <tbb/global_control.h>

#include <algorithm>
#include <cstddef>
#include <string>
#include <thread>
#include <vector>

#include "io/error.h"
#include "io/progress.h"
#include "tools/commands.h"

#ifndef MVIS_VERSION
#define MVIS_VERSION "0.0.0"
#endif

namespace mvis {

int run_cli(int argc, char** argv) {
  CLI::App app{"mvis: atoms to tetrahedral volume, surface and defect renderings, out of core.\n"
               "Run 'mvis help COMMAND' for the options of one command."};
  app.name("mvis");
  app.set_version_flag("--version", std::string("mvis ") + MVIS_VERSION);
  app.fallthrough();
  app.require_subcommand(0, 1);
  GlobalOptions g;
  app.add_option("--threads", g.threads, "Worker threads (0 = all cores)")->check(CLI::NonNegativeNumber);
  app.add_option("--mem", g.mem, "Memory budget, e.g. 512M, 2G")->capture_default_str();
  app.add_flag("--quiet,-q", g.quiet, "No progress output");
  app.set_config("--config", "", "Read options from a TOML file ([import] brick-atoms = ..., ...)");

  // In this order in the help.
  const Command help = add_help(app);
  const std::vector<Command> commands = {add_gen(app, g),    add_prep(app, g),   add_import(app, g),
                                         add_info(app, g),   add_export(app, g), add_render(app, g),
                                         add_stats(app, g),  add_verify(app, g)};

  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForVersion& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    throw UsageError(fmt::format("{} (see 'mvis help')", e.what()));
  }

  Progress::set_quiet(g.quiet);
  g.mem_bytes = parse_size(g.mem, "--mem");
  const int threads = g.threads > 0 ? g.threads : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  tbb::global_control tbb_threads(tbb::global_control::max_allowed_parallelism, static_cast<size_t>(threads));

  for (const Command& c : commands) {
    if (app.got_subcommand(c.app)) {
      c.run();
      return 0;
    }
  }
  help.run();  // `help [COMMAND]`, or no command at all
  return 0;
}

}  // namespace mvis
