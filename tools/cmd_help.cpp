/// @file cmd_help.cpp
/// @brief `mvis help [COMMAND]`, and the overview for a line without a command.
#include <CLI/CLI.hpp>
#include <fmt/format.h>

#include <memory>
#include <string>

#include "io/error.h"
#include "tools/commands.h"

namespace mvis {

namespace {

void execute(const CLI::App& app, const std::string& command) {
  if (command.empty()) {
    // App::help() would describe the selected subcommand ("help" itself).
    fmt::print("{}", app.get_formatter()->make_help(&app, "mvis", CLI::AppFormatMode::Normal));
    return;
  }
  for (const auto* sc : app.get_subcommands({})) {
    if (sc->get_name() == command) {
      fmt::print("{}", sc->help());
      return;
    }
  }
  throw UsageError(fmt::format("help: unknown command '{}'", command));
}

}  // namespace

Command add_help(CLI::App& app) {
  auto command = std::make_shared<std::string>();
  auto* sub = app.add_subcommand("help", "Show help for mvis or one command");
  sub->add_option("command", *command, "Command to describe");
  return {sub, [&app, command] { execute(app, *command); }};
}

}  // namespace mvis
