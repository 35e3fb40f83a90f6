/// @file brick_pipeline.h
/// @brief The one brick loop of mvis: every stage that works brick by brick
/// (import's rounds, reduce, tetra+surface, defects) runs through
/// run_bricks, so they share one memory bound, one error policy, progress
/// and per-step timings.
///
/// Bricks enter in order. `load` and `write` run one brick at a time, in
/// brick order (HDF5 is serial, and an ordered write lets results go straight
/// to their datasets); `compute` runs for up to `in_flight` bricks at once,
/// so at most `in_flight` bricks' data exist between load and write (the
/// memory bound a stage derives from --mem). After a brick fails no new brick
/// starts; the bricks before it, all already started, finish, so the error
/// reported is always the lowest failing brick's, whatever the thread
/// count or timing. Ctrl-C: the cleanup handlers of io/temp_files.h remove
/// the files being written; what `write` had finished stays, so a stage that
/// keeps per-brick results resumes after it.
#pragma once

#include <tbb/parallel_pipeline.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <atomic>
#include <cstddef>
#include <exception>
#include <functional>
#include <limits>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "io/progress.h"
#include "io/store.h"
#include "stream/comm.h"

namespace mvis {

struct BrickPipelineOptions {
  std::string label;     ///< progress label ("prep: defects"); empty: no progress
  size_t in_flight = 0;  ///< bricks between load and write; 0: the thread count
  size_t* failed = nullptr;  ///< where to put the lowest failing brick before the rethrow
};

/// Seconds each step took, summed over bricks (compute overlaps, so with N
/// threads busy it adds up to about N times the wall time).
struct BrickPipelineTimes {
  double load = 0, compute = 0, write = 0;
  double wall = 0;
};

/// In-flight bricks for a per-brick cost: as many as fit `budget` bytes,
/// at least 1, at most the thread count.
inline size_t bricks_in_flight(uint64_t budget, uint64_t per_brick) {
  const auto threads = static_cast<uint64_t>(std::max(1, tbb::this_task_arena::max_concurrency()));
  return static_cast<size_t>(std::clamp<uint64_t>(budget / std::max<uint64_t>(per_brick, 1), 1, threads));
}

/// Runs load(b, job), compute(job), write(job) for b = 0..count-1, each brick
/// with a fresh Job. @throws the exception of the lowest failing brick.
template <class Job>
BrickPipelineTimes run_bricks(size_t count, const BrickPipelineOptions& opt,
                              const std::function<void(size_t, Job&)>& load, const std::function<void(Job&)>& compute,
                              const std::function<void(Job&)>& write) {
  struct Token {
    size_t brick = 0;
    bool failed = false;
    Job job;
  };
  BrickPipelineTimes times;
  std::mutex mu;  // guards the error and the summed times
  std::exception_ptr error;
  size_t error_brick = std::numeric_limits<size_t>::max();
  std::atomic<bool> stop{false};
  auto fail = [&](Token& t) {
    t.failed = true;
    stop = true;
    std::lock_guard<std::mutex> l(mu);
    if (t.brick < error_brick) {
      error_brick = t.brick;
      error = std::current_exception();
    }
  };
  auto add = [&](double& sum, const Stopwatch& w) {
    const double s = w.seconds();
    std::lock_guard<std::mutex> l(mu);
    sum += s;
  };
  std::unique_ptr<Progress> prog;
  if (!opt.label.empty()) prog = std::make_unique<Progress>(opt.label, count, "bricks");
  const size_t in_flight =
      opt.in_flight ? opt.in_flight : static_cast<size_t>(std::max(1, tbb::this_task_arena::max_concurrency()));
  Stopwatch wall;
  size_t next = 0, done = 0;
  using Ptr = Token*;
  tbb::parallel_pipeline(
      in_flight,
      tbb::make_filter<void, Ptr>(tbb::filter_mode::serial_in_order,
                                  [&](tbb::flow_control& fc) -> Ptr {
                                    if (next >= count || stop.load()) {
                                      fc.stop();
                                      return nullptr;
                                    }
                                    auto t = std::make_unique<Token>();
                                    t->brick = next++;
                                    Stopwatch w;
                                    try {
                                      load(t->brick, t->job);
                                    } catch (...) {
                                      fail(*t);
                                    }
                                    add(times.load, w);
                                    return t.release();
                                  }) &
          tbb::make_filter<Ptr, Ptr>(tbb::filter_mode::parallel,
                                     [&](Ptr t) {
                                       if (t->failed) return t;
                                       Stopwatch w;
                                       try {
                                         compute(t->job);
                                       } catch (...) {
                                         fail(*t);
                                       }
                                       add(times.compute, w);
                                       return t;
                                     }) &
          tbb::make_filter<Ptr, void>(tbb::filter_mode::serial_in_order, [&](Ptr raw) {
            std::unique_ptr<Token> t(raw);
            // bricks before a failure are written (their own write may
            // fail and is then the lower error; their result lets a rerun
            // resume); bricks after it are not: their result is dropped
            bool go = !t->failed;
            if (go) {
              std::lock_guard<std::mutex> l(mu);
              go = t->brick < error_brick;
            }
            if (go) {
              Stopwatch w;
              try {
                write(t->job);
              } catch (...) {
                fail(*t);
              }
              add(times.write, w);
            }
            if (prog) prog->update(++done);
          }));
  if (error) {
    if (opt.failed) *opt.failed = error_brick;
    std::rethrow_exception(error);
  }
  if (prog) prog->finish();
  times.wall = wall.seconds();
  return times;
}

/// Each brick's atom count: the cost of a stage whose work grows with the
/// brick's atoms (the halo a fixed share of them).
inline std::vector<double> brick_atom_costs(const std::vector<BrickInfo>& bricks) {
  std::vector<double> cost;
  for (const BrickInfo& b : bricks) cost.push_back(static_cast<double>(b.count));
  return cost;
}

/// run_bricks over the ranks of the job (stream/comm.h): rank r runs its
/// contiguous share of the bricks by `cost` (rank_bricks), then every rank
/// learns of every failure; the lowest failing brick's error is thrown on
/// all ranks. What `write` finished stays on disk on every rank, so a rerun
/// resumes per brick. A single process runs run_bricks itself, unchanged.
/// @note Collective: every rank calls it with the same costs.
template <class Job>
BrickPipelineTimes run_bricks_on_ranks(const std::vector<double>& cost, const BrickPipelineOptions& opt,
                                       const std::function<void(size_t, Job&)>& load,
                                       const std::function<void(Job&)>& compute,
                                       const std::function<void(Job&)>& write) {
  const Comm& c = world();
  if (c.size() == 1) return run_bricks<Job>(cost.size(), opt, load, compute, write);
  const auto [first, last] = rank_bricks(cost, c.rank(), c.size());
  BrickPipelineOptions local = opt;
  size_t failed = 0;
  local.failed = &failed;
  BrickPipelineTimes times;
  std::exception_ptr error;
  try {
    times = run_bricks<Job>(
        last - first, local, [&, first = first](size_t i, Job& j) { load(first + i, j); }, compute, write);
  } catch (...) {
    error = std::current_exception();
  }
  rank_exchange(c, "", error, first + failed);
  return times;
}

}  // namespace mvis
