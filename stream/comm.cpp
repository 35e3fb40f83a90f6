#include "stream/comm.h"

#include <fmt/format.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <iterator>
#include <new>
#include <random>
#include <sstream>

namespace mvis {

namespace {

class SingleProcess final : public Comm {
 public:
  int rank() const override { return 0; }
  int size() const override { return 1; }
  std::vector<std::string> all_gather(const std::string& mine) const override { return {mine}; }
  void send(int, const void*, size_t) const override { throw InternalError("send: a single process has no other rank"); }
  std::string recv(int) const override { throw InternalError("recv: a single process has no other rank"); }
  uint64_t post(int, const void*, size_t) const override {
    throw InternalError("post: a single process has no other rank");
  }
  void wait_sent(uint64_t) const override {}
  void poll() const override {}
  std::vector<uint64_t> all_to_all(const void* send, const std::vector<uint64_t>& send_counts, size_t unit,
                                   const std::function<void*(size_t)>& alloc) const override {
    const size_t n = send_counts.at(0) * unit;
    void* to = alloc(n);
    if (n) std::memcpy(to, send, n);
    return send_counts;
  }
  void recv_into(int, const std::function<void*(size_t)>&) const override {
    throw InternalError("recv: a single process has no other rank");
  }
  void all_sum(uint64_t*, size_t) const override {}
  [[noreturn]] void abort(int code) const override { std::_Exit(code); }
  std::string describe() const override { return "single process"; }
};

std::unique_ptr<Comm>& world_slot() {
  static std::unique_ptr<Comm> w = std::make_unique<SingleProcess>();
  return w;
}

}  // namespace

const Comm& world() { return *world_slot(); }
void set_world(std::unique_ptr<Comm> c) {
  world_slot() = c ? std::move(c) : std::make_unique<SingleProcess>();
}

std::pair<ExitCode, std::string> describe_error(std::exception_ptr e) {
  try {
    std::rethrow_exception(e);
  } catch (const Error& x) {
    return {x.code(), x.what()};
  } catch (const std::bad_alloc&) {
    return {ExitCode::Io, "out of memory (lower --mem or --brick-atoms)"};
  } catch (const std::exception& x) {
    return {ExitCode::Internal, fmt::format("internal error: {}", x.what())};
  } catch (...) {
    return {ExitCode::Internal, "internal error: unknown exception"};
  }
}

std::vector<std::string> rank_exchange(const Comm& c, const std::string& payload, std::exception_ptr failed,
                                  uint64_t key) {
  if (c.size() == 1) {
    if (failed) std::rethrow_exception(failed);  // a single process: as before, the exception itself
    return {payload};
  }
  // 'O' payload, or 'F' key code message
  std::string mine = "O" + payload;
  if (failed) {
    const auto [code, msg] = describe_error(failed);
    mine = fmt::format("F{} {} {}", key, static_cast<int>(code), msg);
  }
  std::vector<std::string> all = c.all_gather(mine);
  int worst = -1;
  uint64_t worst_key = 0;
  int worst_code = 0;
  std::string worst_msg;
  for (size_t r = 0; r < all.size(); ++r) {
    if (all[r].empty() || all[r][0] != 'F') continue;
    std::istringstream in(all[r].substr(1));
    uint64_t k = 0;
    int code = 0;
    in >> k >> code;
    in.get();  // the space before the message
    if (worst >= 0 && k >= worst_key) continue;
    worst = static_cast<int>(r);
    worst_key = k;
    worst_code = code;
    worst_msg.assign(std::istreambuf_iterator<char>(in), {});
  }
  if (worst >= 0) throw RankError(static_cast<ExitCode>(worst_code), worst_msg);
  for (auto& s : all) s.erase(0, 1);
  return all;
}

void barrier(const Comm& c) { rank_exchange(c, ""); }

uint64_t sum(const Comm& c, uint64_t mine) {
  uint64_t s = 0;
  for (const auto& v : rank_exchange(c, std::to_string(mine))) s += std::stoull(v);
  return s;
}

void on_root(const Comm& c, const std::function<void()>& fn) {
  std::exception_ptr failed;
  if (c.rank() == 0) {
    try {
      fn();
    } catch (...) {
      failed = std::current_exception();
    }
  }
  rank_exchange(c, "", failed);
}

std::pair<size_t, size_t> rank_bricks(const std::vector<double>& cost, int r, int ranks) {
  const size_t n = cost.size();
  double total = 0;
  for (double x : cost) total += x;
  const bool uniform = !(total > 0);
  if (uniform) total = static_cast<double>(n);
  // rank k starts at the first brick whose cost midpoint lies at or past
  // k/ranks of the total
  auto start = [&](int k) -> size_t {
    if (k <= 0) return 0;
    if (k >= ranks) return n;
    const double at = total * k / ranks;
    double before = 0;
    for (size_t i = 0; i < n; ++i) {
      const double ci = uniform ? 1.0 : cost[i];
      if (before + ci / 2 >= at) return i;
      before += ci;
    }
    return n;
  };
  return {start(r), start(r + 1)};
}

void require_shared_folder(const Comm& c, const std::string& folder, const std::string& what) {
  if (c.size() == 1) return;
  std::string token, path;
  std::exception_ptr failed;
  if (c.rank() == 0) {
    try {
      std::random_device rd;
      token = fmt::format("{:08x}{:08x}-{}-{}", rd(), rd(), ::getpid(),
                          std::chrono::steady_clock::now().time_since_epoch().count());
      path = fmt::format("{}/.mvis-shared-{}", folder, token);
      std::ofstream out(path);
      out << token;
      out.close();
      if (!out) throw IoError(fmt::format("{}: cannot write into {} (folder missing or not writable?)", what, folder));
    } catch (...) {
      failed = std::current_exception();
    }
  }
  token = rank_exchange(c, token, failed)[0];
  path = fmt::format("{}/.mvis-shared-{}", folder, token);
  failed = nullptr;
  if (c.rank() != 0) {
    std::ifstream in(path);
    std::string seen;
    std::getline(in, seen);
    if (seen != token) {
      char host[256] = "?";
      ::gethostname(host, sizeof host - 1);
      failed = std::make_exception_ptr(IoError(
          fmt::format("{}: not on a file system shared by all ranks (rank {} on {} cannot see the file rank 0 wrote "
                      "into {}); put the store on a shared file system",
                      what, c.rank(), host, folder)));
    }
  }
  // rank 0 removes its token whatever the others saw
  struct Remove {
    const std::string& p;
    bool root;
    ~Remove() {
      if (root) std::remove(p.c_str());
    }
  } remove{path, c.rank() == 0};
  rank_exchange(c, "", failed);
}

}  // namespace mvis
