/// @file cli.h
/// @brief The `mvis` command line. run() may throw mvis::Error; main()
/// turns that into one line on stderr and the documented exit code.
#pragma once

namespace mvis {
int run_cli(int argc, char** argv);
}
