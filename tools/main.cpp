// The mvis program: everything happens in run_cli(); this is the one place
// that turns exceptions into a message and an exit code.
#include <fmt/format.h>

#include <csignal>
#include <new>

#include "io/error.h"
#include "io/temp_files.h"
#include "tools/cli.h"

int main(int argc, char** argv) {
  // A file-size limit (or a full quota) must surface as a write error we
  // can report, not as a silent kill.
  std::signal(SIGXFSZ, SIG_IGN);
  // Ctrl-C or a scheduler's SIGTERM removes the half-written files.
  mvis::install_cleanup_handlers();
  try {
    return mvis::run_cli(argc, argv);
  } catch (const mvis::Error& e) {
    fmt::print(stderr, "mvis: error: {}\n", e.what());
    return static_cast<int>(e.code());
  } catch (const std::bad_alloc&) {
    fmt::print(stderr, "mvis: error: out of memory (lower --mem or --brick-atoms)\n");
    return static_cast<int>(mvis::ExitCode::Io);
  } catch (const std::exception& e) {
    fmt::print(stderr, "mvis: internal error: {}\n", e.what());
    return static_cast<int>(mvis::ExitCode::Internal);
  }
}
