/// @file cli.h
/// @brief The `mvis` command line. run() may throw mvis::Error; main()
/// turns that into one line on stderr and the documented exit code.
#pragma once

namespace mvis {
int run_cli(int argc, char** argv);
/// What run_cli does before it runs the command: the command line and its
/// --config file parsed, every option's checks, --mem parsed and checked
/// against the process's memory limit. Runs nothing and prints nothing (a
/// help or version request included). For the --config fuzz target
/// (tests/fuzz). @throws UsageError (or another mvis::Error) as run_cli.
void parse_cli(int argc, char** argv);
}
