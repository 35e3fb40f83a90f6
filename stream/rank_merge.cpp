#include "stream/rank_merge.h"

#include <fmt/format.h>
#include <tbb/parallel_for.h>

#include <deque>
#include <exception>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace mvis {

namespace {

using Entry = std::pair<uint32_t, uint64_t>;

/// A rank's chunks, in the plan's order, cut into batches of about `bytes`
/// raw bytes each.
std::vector<std::vector<Entry>> batches_of(const chunk_merge::Plan& p, int rank, int ranks, size_t bytes) {
  std::vector<std::vector<Entry>> out(1);
  size_t in = 0;
  for (const Entry& e : p.order) {
    if (p.owner(e.first, e.second, ranks) != rank) continue;
    const chunk_merge::Column& col = p.columns[e.first];
    if (in >= bytes) {
      out.emplace_back();
      in = 0;
    }
    out.back().push_back(e);
    in += col.chunk_rows * col.row_bytes;
  }
  return out;
}

std::vector<std::string> pack_batch(const chunk_merge::Plan& p, const std::vector<Entry>& batch) {
  std::vector<std::string> packed(batch.size());
  tbb::parallel_for(size_t(0), batch.size(),
                    [&](size_t i) { packed[i] = chunk_merge::pack(p, batch[i].first, batch[i].second); });
  return packed;
}

// A message: one status byte, then the batch (chunk_merge::encode) or an
// error's text.
constexpr char kMore = 'm', kLast = 'l', kFailed = 'f';

}  // namespace

void merge_on_ranks(const Comm& c, const chunk_merge::Plan& plan,
                    const std::function<void(const chunk_merge::Fetch&)>& commit, size_t batch_bytes) {
  const int P = c.size(), me = c.rank();
  const std::vector<std::vector<Entry>> mine = batches_of(plan, me, P, batch_bytes);
  std::exception_ptr failed;
  if (me != 0) {
    // pack batch i+1 while batch i is on its way
    std::string out[2];
    uint64_t ticket = 0;
    for (size_t i = 0; i < mine.size(); ++i) {
      std::string m;
      try {
        m = (i + 1 == mine.size() ? kLast : kMore) + chunk_merge::encode(pack_batch(plan, mine[i]));
      } catch (const std::exception& e) {
        failed = std::current_exception();
        m = kFailed + std::string(e.what());
      } catch (...) {
        failed = std::current_exception();
        m = kFailed + std::string("packing a chunk failed");
      }
      if (ticket) c.wait_sent(ticket);
      out[i % 2] = std::move(m);
      ticket = c.post(0, out[i % 2].data(), out[i % 2].size());
      if (failed) break;
    }
    if (ticket) c.wait_sent(ticket);
    rank_exchange(c, "", failed);
    return;
  }
  // rank 0: its own chunks packed here a batch at a time, the others'
  // taken from their messages, each in the plan's order; a chunk is handed
  // out in place (valid until the next fetch)
  struct From {
    std::string message;                        ///< the batch being handed out
    std::vector<std::pair<size_t, size_t>> at;  ///< its chunks (offset, length)
    std::vector<std::string> own;               ///< rank 0's batch being handed out
    size_t next = 0;                            ///< the next chunk of the batch
    std::deque<Entry> expect;                   ///< the entries still to come
    size_t next_batch = 0;                      ///< rank 0's own
    bool done = false;                          ///< its last message is in
  };
  std::vector<From> from(P);
  auto take = [&](int r) {
    From& f = from[r];
    f.message = c.recv(r);
    f.at.clear();
    f.next = 0;
    if (f.message.empty()) throw InternalError(fmt::format("merge: an empty message from rank {}", r));
    if (f.message[0] == kFailed) {
      f.done = true;
      throw IoError(f.message.substr(1));
    }
    f.done = f.message[0] == kLast;
    f.at = chunk_merge::decode(f.message, 1);
  };
  // the entries of each rank's chunks, to check the order
  for (int r = 0; r < P; ++r)
    for (const auto& b : batches_of(plan, r, P, batch_bytes))
      for (const Entry& e : b) from[r].expect.push_back(e);
  const chunk_merge::Fetch fetch = [&](uint32_t col, uint64_t k) -> std::string_view {
    const int r = plan.owner(col, k, P);
    From& f = from[r];
    if (f.expect.empty() || f.expect.front() != Entry{col, k})
      throw InternalError(fmt::format("merge: chunk {} of column {} asked out of the plan's order", k, col));
    f.expect.pop_front();
    if (r == 0) {
      while (f.next >= f.own.size()) {
        if (f.next_batch >= mine.size()) throw InternalError("merge: rank 0 has no more chunks");
        f.own = pack_batch(plan, mine[f.next_batch++]);
        f.next = 0;
      }
      return f.own[f.next++];
    }
    while (f.next >= f.at.size()) {
      if (f.done) throw InternalError(fmt::format("merge: rank {} sent fewer chunks than planned", r));
      take(r);
    }
    const auto [off, len] = f.at[f.next++];
    return std::string_view(f.message).substr(off, len);
  };
  try {
    commit(fetch);
  } catch (...) {
    failed = std::current_exception();
  }
  // every message in, whatever happened (a rank never waits on a send)
  for (int r = 1; r < P; ++r)
    while (!from[r].done) {
      try {
        take(r);
      } catch (...) {
        if (!failed) failed = std::current_exception();
      }
    }
  rank_exchange(c, "", failed);
}

}  // namespace mvis
