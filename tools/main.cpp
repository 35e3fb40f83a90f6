// The mvis program: everything happens in run_cli(); this is the one place
// that turns exceptions into a message and an exit code.
#include <fmt/format.h>

#include <csignal>
#include <exception>
#include <new>

#include "io/error.h"
#include "io/temp_files.h"
#include "stream/comm.h"
#include "tools/cli.h"
#include "tools/mpi_world.h"

namespace {

/// A single process: the message of each kind of failure, as always.
int report(std::exception_ptr e) {
  try {
    std::rethrow_exception(e);
  } catch (const mvis::Error& x) {
    fmt::print(stderr, "mvis: error: {}\n", x.what());
    return static_cast<int>(x.code());
  } catch (const std::bad_alloc&) {
    fmt::print(stderr, "mvis: error: out of memory (lower --mem or --brick-atoms)\n");
    return static_cast<int>(mvis::ExitCode::Io);
  } catch (const std::exception& x) {
    fmt::print(stderr, "mvis: internal error: {}\n", x.what());
    return static_cast<int>(mvis::ExitCode::Internal);
  }
}

/// Several ranks: a failure every rank has not yet seen is passed to the
/// others at a last collective, which they meet at their next one; then
/// rank 0 alone prints the error they agreed on (the lowest failing brick's).
int report_ranks(std::exception_ptr e) {
  const mvis::Comm& w = mvis::world();
  try {
    std::rethrow_exception(e);
  } catch (const mvis::RankError&) {
  } catch (...) {
    try {
      mvis::rank_exchange(w, "", e);
    } catch (...) {
      e = std::current_exception();
    }
  }
  const auto [code, msg] = mvis::describe_error(e);
  if (w.rank() == 0) fmt::print(stderr, "mvis: error: {}\n", msg);
  return static_cast<int>(code);
}

}  // namespace

int main(int argc, char** argv) {
  // A file-size limit (or a full quota) must surface as a write error we
  // can report, not as a silent kill.
  std::signal(SIGXFSZ, SIG_IGN);
  // Ctrl-C or a scheduler's SIGTERM removes the half-written files.
  mvis::install_cleanup_handlers();
  int code = 0;
  try {
    mvis::start_mpi_world(argc, argv);
    code = mvis::run_cli(argc, argv);
    // under mpirun: a rank that failed late is heard of here
    if (mvis::world().size() > 1) mvis::barrier(mvis::world());
  } catch (...) {
    code = mvis::world().size() > 1 ? report_ranks(std::current_exception()) : report(std::current_exception());
  }
  mvis::end_mpi_world();
  return code;
}
