/// @file commands.h
/// @brief The subcommands of `mvis`, one file each (cmd_gen.cpp, ...).
/// add_NAME declares the subcommand and its options on the top-level app and
/// returns the step that runs it; run_cli (cli.cpp) parses and dispatches.
/// @note A Command's run is called only after the whole command line has
/// been parsed and the global options applied (--quiet, --mem, --threads).
/// CLI11's own subcommand callbacks would run inside App::parse, before
/// that, so the commands hand their step back instead.
#pragma once

#include <cstdint>
#include <functional>
#include <string>

namespace CLI {
class App;
}

namespace mvis {

/// The options given before the command.
struct GlobalOptions {
  int threads = 0;
  std::string mem = "2G";
  bool quiet = false;
  uint64_t mem_bytes = 0;  ///< `mem` parsed, set by run_cli before any run
};

struct Command {
  CLI::App* app = nullptr;  ///< the subcommand, for App::got_subcommand
  /// Reads the parsed options (held by the closure) and `g`; throws
  /// mvis::Error for main() to report.
  std::function<void()> run;
  /// Under mpirun: runs on every rank, sharing the work (prep); otherwise
  /// rank 0 alone runs it while the others wait, so N ranks write what one
  /// process writes.
  bool all_ranks = false;
};

/// `help [COMMAND]`, which describes the commands declared on `app` by the
/// time it runs; its run also serves a command line without a command.
Command add_help(CLI::App& app);
Command add_gen(CLI::App& app, const GlobalOptions& g);
Command add_prep(CLI::App& app, const GlobalOptions& g);
Command add_import(CLI::App& app, const GlobalOptions& g);
Command add_info(CLI::App& app, const GlobalOptions& g);
Command add_export(CLI::App& app, const GlobalOptions& g);
Command add_render(CLI::App& app, const GlobalOptions& g);
Command add_stats(CLI::App& app, const GlobalOptions& g);
Command add_verify(CLI::App& app, const GlobalOptions& g);

}  // namespace mvis
