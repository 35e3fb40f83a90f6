#include "tools/mpi_world.h"

#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <deque>
#include <functional>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "io/error.h"
#include "stream/comm.h"

#ifdef MVIS_HAVE_MPI
#include <mpi.h>
#endif

namespace mvis {

#ifdef MVIS_HAVE_MPI

namespace {

/// Waits for a non-blocking collective without spinning: a rank waiting for
/// rank 0's merge leaves the cores to the ranks still working (Open MPI's
/// blocking calls poll at full speed).
/// `longest`: the longest nap, a bound on the wake-up delay.
void wait(MPI_Request& r, std::chrono::microseconds longest = std::chrono::microseconds(20000)) {
  int done = 0;
  auto nap = std::chrono::microseconds(50);
  for (;;) {
    MPI_Test(&r, &done, MPI_STATUS_IGNORE);
    if (done) return;
    std::this_thread::sleep_for(nap);
    nap = std::min(nap * 2, longest);
  }
}

class MpiComm final : public Comm {
 public:
  MpiComm() {
    MPI_Comm_rank(MPI_COMM_WORLD, &rank_);
    MPI_Comm_size(MPI_COMM_WORLD, &size_);
  }
  ~MpiComm() override { MPI_Finalize(); }
  int rank() const override { return rank_; }
  int size() const override { return size_; }
  std::vector<std::string> all_gather(const std::string& mine) const override {
    const int n = static_cast<int>(mine.size());
    std::vector<int> lengths(static_cast<size_t>(size_)), at(static_cast<size_t>(size_));
    MPI_Request r;
    MPI_Iallgather(&n, 1, MPI_INT, lengths.data(), 1, MPI_INT, MPI_COMM_WORLD, &r);
    wait(r);
    int total = 0;
    for (size_t k = 0; k < lengths.size(); ++k) {
      at[k] = total;
      total += lengths[k];
    }
    std::string all(static_cast<size_t>(total), '\0');
    MPI_Iallgatherv(mine.data(), n, MPI_CHAR, all.data(), lengths.data(), at.data(), MPI_CHAR, MPI_COMM_WORLD, &r);
    wait(r);
    std::vector<std::string> out;
    for (size_t k = 0; k < lengths.size(); ++k)
      out.push_back(all.substr(static_cast<size_t>(at[k]), static_cast<size_t>(lengths[k])));
    return out;
  }
  // A message is its length (8 bytes), then its bytes in pieces of at
  // most 1 GiB (MPI counts are ints). Messages between two ranks arrive in
  // the order they were sent (MPI's non-overtaking rule, one tag).
  void send(int to, const void* data, size_t n) const override { wait_sent(post(to, data, n)); }
  uint64_t post(int to, const void* data, size_t n) const override {
    Posted& q = posted_.emplace_back();
    q.ticket = ++tickets_;
    q.len = std::make_unique<uint64_t>(n);
    q.requests.emplace_back();
    MPI_Isend(q.len.get(), 8, MPI_BYTE, to, kTag, MPI_COMM_WORLD, &q.requests.back());
    const char* p = static_cast<const char*>(data);
    for (size_t at = 0; at < n; at += kPiece) {
      q.requests.emplace_back();
      MPI_Isend(p + at, static_cast<int>(std::min(kPiece, n - at)), MPI_BYTE, to, kTag, MPI_COMM_WORLD,
                &q.requests.back());
    }
    return q.ticket;
  }
  void wait_sent(uint64_t ticket) const override {
    auto nap = std::chrono::microseconds(50);
    for (;;) {
      test_posted();
      if (posted_.empty() || posted_.front().ticket > ticket) return;
      std::this_thread::sleep_for(nap);
      nap = std::min(nap * 2, std::chrono::microseconds(20000));
    }
  }
  void poll() const override {
    if (std::this_thread::get_id() == main_ && !posted_.empty()) test_posted();
  }
  std::string recv(int from) const override {
    std::string out;
    recv_into(from, [&](size_t n) -> void* {
      out.resize(n);
      return out.data();
    });
    return out;
  }
  void recv_into(int from, const std::function<void*(size_t)>& alloc) const override {
    uint64_t len = 0;
    MPI_Request r;
    MPI_Irecv(&len, 8, MPI_BYTE, from, kTag, MPI_COMM_WORLD, &r);
    // a rank of the render's chain waits here for each row: wake soon
    wait(r, std::chrono::microseconds(2000));
    char* out = static_cast<char*>(alloc(len));
    for (size_t at = 0; at < len; at += kPiece) {
      MPI_Irecv(out + at, static_cast<int>(std::min<size_t>(kPiece, len - at)), MPI_BYTE, from, kTag,
                MPI_COMM_WORLD, &r);
      wait(r);
    }
  }
  // Counts in items of `unit` bytes (an MPI contiguous type), so a
  // rank's share may pass 2^31 bytes; the items must stay under 2^31.
  // Blocking calls, unlike the others here: the ranks come to these
  // together (straight from an exchange), and a non-blocking collective
  // moves its data only while a rank is inside MPI, so napping between
  // tests made a 50 MB exchange take 0.9 s.
  std::vector<uint64_t> all_to_all(const void* send, const std::vector<uint64_t>& send_counts, size_t unit,
                                   const std::function<void*(size_t)>& alloc) const override {
    const size_t P = static_cast<size_t>(size_);
    std::vector<uint64_t> recv_counts(P);
    MPI_Alltoall(send_counts.data(), 1, MPI_UINT64_T, recv_counts.data(), 1, MPI_UINT64_T, MPI_COMM_WORLD);
    std::vector<int> sc(P), sd(P), rc(P), rd(P);
    uint64_t s_at = 0, r_at = 0;
    for (size_t k = 0; k < P; ++k) {
      if (s_at + send_counts[k] > INT32_MAX || r_at + recv_counts[k] > INT32_MAX)
        throw IoError(fmt::format("mpirun: more than 2^31 items of {} bytes for one rank in one exchange; "
                                  "use more ranks",
                                  unit));
      sc[k] = static_cast<int>(send_counts[k]);
      sd[k] = static_cast<int>(s_at);
      rc[k] = static_cast<int>(recv_counts[k]);
      rd[k] = static_cast<int>(r_at);
      s_at += send_counts[k];
      r_at += recv_counts[k];
    }
    void* recv = alloc(r_at * unit);
    MPI_Datatype item;
    MPI_Type_contiguous(static_cast<int>(unit), MPI_BYTE, &item);
    MPI_Type_commit(&item);
    MPI_Alltoallv(send, sc.data(), sd.data(), item, recv, rc.data(), rd.data(), item, MPI_COMM_WORLD);
    MPI_Type_free(&item);
    return recv_counts;
  }
  void all_sum(uint64_t* v, size_t n) const override {
    if (n > size_t(INT32_MAX)) throw IoError("mpirun: a sum of more than 2^31 values");
    MPI_Allreduce(MPI_IN_PLACE, v, static_cast<int>(n), MPI_UINT64_T, MPI_SUM, MPI_COMM_WORLD);
  }
  [[noreturn]] void abort(int code) const override {
    MPI_Abort(MPI_COMM_WORLD, code);
    std::_Exit(code);
  }
  std::string describe() const override { return fmt::format("MPI, {} ranks ({})", size_, mpi_version()); }

 private:
  /// The posted sends still in flight, oldest first: the length (sent
  /// first, so it lives here) and the requests of the length and the pieces.
  struct Posted {
    uint64_t ticket = 0;
    std::unique_ptr<uint64_t> len;
    std::vector<MPI_Request> requests;
  };
  /// Drops the posts that are sent, oldest first (and so moves them all on).
  void test_posted() const {
    while (!posted_.empty()) {
      Posted& q = posted_.front();
      int done = 0;
      MPI_Testall(static_cast<int>(q.requests.size()), q.requests.data(), &done, MPI_STATUSES_IGNORE);
      if (!done) return;
      posted_.pop_front();
    }
  }

  static constexpr int kTag = 22;
  static constexpr size_t kPiece = size_t(1) << 30;
  int rank_ = 0, size_ = 1;
  std::thread::id main_ = std::this_thread::get_id();  ///< the thread that started MPI
  mutable std::deque<Posted> posted_;
  mutable uint64_t tickets_ = 0;
};

bool launched_by_mpi() {
  const char* off = std::getenv("MVIS_MPI");
  if (off && std::string(off) == "0") return false;
  for (const char* v : {"OMPI_COMM_WORLD_SIZE", "PMIX_RANK", "PMI_RANK", "PMI_SIZE"})
    if (std::getenv(v)) return true;
  return false;
}

}  // namespace

void start_mpi_world(int& argc, char**& argv) {
  if (!launched_by_mpi()) return;
  int provided = 0;
  // every MPI call comes from the main thread (the collectives of
  // stream/comm.h sit between brick loops, never inside them)
  if (MPI_Init_thread(&argc, &argv, MPI_THREAD_FUNNELED, &provided) != MPI_SUCCESS)
    throw IoError("MPI_Init failed (started by mpirun, but the MPI run-time cannot start)");
  auto c = std::make_unique<MpiComm>();
  if (c->rank() != 0 && !std::freopen("/dev/null", "w", stdout))
    throw IoError("cannot send the stdout of a rank other than 0 to /dev/null");
  set_world(std::move(c));
}

void end_mpi_world() { set_world(nullptr); }

std::string mpi_version() {
  char v[MPI_MAX_LIBRARY_VERSION_STRING] = {};
  int len = 0;
  MPI_Get_library_version(v, &len);
  std::string s(v, static_cast<size_t>(len));
  const auto cut = s.find(',');  // "Open MPI v4.1.4, package: ..., ident: ..."
  if (cut != std::string::npos) s.resize(cut);
  while (!s.empty() && (s.back() == '\n' || s.back() == ' ')) s.pop_back();
  return fmt::format("{}, MPI {}.{}", s, MPI_VERSION, MPI_SUBVERSION);
}

#else

void start_mpi_world(int&, char**&) {}
void end_mpi_world() {}
std::string mpi_version() { return "no MPI (built with -DMVIS_MPI=OFF)"; }

#endif

}  // namespace mvis
