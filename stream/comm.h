/// @file comm.h
/// @brief The ranks of an `mpirun -np N mvis ...` job, as the libraries see
/// them: a rank, a size and one collective, `rank_exchange`, on which everything
/// else here is built. The MPI implementation lives in tools/ (the only
/// target that links MPI); without mpirun the world is a single process and
/// every helper below runs its work in place, so a plain run behaves and
/// writes exactly as before.
///
/// Every collective carries each rank's failure, so a rank that fails
/// between two collectives is seen by the others at their next one: they
/// all throw the same RankError (the lowest failing brick's, or the lowest
/// failing rank's), and nobody waits forever for a rank that has given up.
#pragma once

#include <cstddef>
#include <cstdint>
#include <exception>
#include <functional>
#include <limits>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "io/error.h"

namespace mvis {

/// No brick: the key of a failure outside a brick loop (ordered after every
/// brick's, ties go to the lowest rank).
constexpr uint64_t kNoBrick = std::numeric_limits<uint64_t>::max();

class Comm {
 public:
  virtual ~Comm() = default;
  virtual int rank() const = 0;
  virtual int size() const = 0;
  /// Collective: every rank's `mine`, in rank order, on every rank.
  virtual std::vector<std::string> all_gather(const std::string& mine) const = 0;
  /// Point to point, for a chain of neighbouring ranks (the sort-last
  /// render): sends `n` bytes to rank `to` and returns once they are sent;
  /// `recv` takes the next message from rank `from`, whole. Both wait
  /// without spinning. Neither carries failures: a chain passes its own
  /// marker and meets a collective (rank_exchange) at its end.
  virtual void send(int to, const void* data, size_t n) const = 0;
  virtual std::string recv(int from) const = 0;
  /// Non-blocking send: starts sending `n` bytes at `data` to rank `to`
  /// and returns at once with a ticket (1, 2, ... in posting order). The
  /// bytes must stay in place, unchanged, until `wait_sent` of that ticket
  /// (or a later one) returns. Messages to one rank arrive in the order
  /// they are posted, sent ones (`send`) included; `recv` takes them whole.
  virtual uint64_t post(int to, const void* data, size_t n) const = 0;
  /// Waits, without spinning, until the posts up to `ticket` are sent.
  virtual void wait_sent(uint64_t ticket) const = 0;
  /// Moves the posted sends on (some transports move a large message only
  /// while its sender is inside the MPI library). Cheap; may be called
  /// from any thread, and does something only on the thread that started
  /// MPI (every MPI call comes from there).
  virtual void poll() const = 0;
  /// Collective, every rank at once (mpirun import's exchange by brick):
  /// rank r sends send_counts[k] items of `unit` bytes to rank k, the
  /// blocks lying one after another in rank order in `send`; returns the
  /// items each rank sent here, with the blocks in rank order in the
  /// buffer alloc(bytes) gives (called once, with the total). Carries no
  /// failures: meet a rank_exchange just before.
  virtual std::vector<uint64_t> all_to_all(const void* send, const std::vector<uint64_t>& send_counts, size_t unit,
                                           const std::function<void*(size_t)>& alloc) const = 0;
  /// recv into the buffer alloc(bytes) gives (not zeroed first, as a
  /// string would be: for large messages).
  virtual void recv_into(int from, const std::function<void*(size_t)>& alloc) const = 0;
  /// Collective: v[0, n) summed over the ranks, on every rank. Carries no
  /// failures either.
  virtual void all_sum(uint64_t* v, size_t n) const = 0;
  /// Ends the whole job at once (a rank that cannot reach a collective).
  [[noreturn]] virtual void abort(int code) const = 0;
  /// "mpi (Open MPI v4.1.4, ...)", or "single process" without mpirun.
  virtual std::string describe() const = 0;
};

/// The job's ranks (a single process until set_world).
const Comm& world();
/// Called by main, before any command runs (nullptr: back to a single
/// process, after MPI_Finalize).
void set_world(std::unique_ptr<Comm> c);

/// An error agreed by every rank at a collective (one of them failed): the
/// failing rank's message and exit code. main prints it on rank 0 only.
class RankError : public Error {
 public:
  RankError(ExitCode c, const std::string& what) : Error(what), code_(c) {}
  ExitCode code() const override { return code_; }

 private:
  ExitCode code_;
};

/// The collective of this file: every rank's payload, or, when any rank
/// passes a failure (`failed`, with the brick it came from), a RankError
/// with the failure of the lowest key (then the lowest rank) on every rank.
std::vector<std::string> rank_exchange(const Comm& c, const std::string& payload, std::exception_ptr failed = nullptr,
                                  uint64_t key = kNoBrick);
/// The exit code and one-line message main prints for an exception.
std::pair<ExitCode, std::string> describe_error(std::exception_ptr e);

/// Every rank waits for all (and learns of any failure).
void barrier(const Comm& c);
/// The sum over ranks.
uint64_t sum(const Comm& c, uint64_t mine);
/// Runs fn on rank 0 only, while the others wait; any failure of it is
/// thrown on every rank. For the merges and the file removals that one
/// process does once every rank's per-brick files are written.
void on_root(const Comm& c, const std::function<void()>& fn);

/// The contiguous run of bricks [first, last) rank r of `ranks` takes: the
/// bricks in their (k-d, so spatially compact) order, cut where the summed
/// cost crosses r/ranks of the total, so each rank gets about the same
/// estimated work and its halos come mostly from its own bricks.
std::pair<size_t, size_t> rank_bricks(const std::vector<double>& cost, int r, int ranks);

/// Refuses (IoError on every rank) a folder that is not the same on every
/// rank: rank 0 writes a token file into it and each rank must read it back.
void require_shared_folder(const Comm& c, const std::string& folder, const std::string& what);

}  // namespace mvis
