/// @file lru_cache.h
/// @brief A thread-safe least-recently-used cache of shared, immutable
/// values under a byte budget (brick atoms, render vertex data). A value
/// larger than the budget is still returned to its caller, just not kept;
/// the shared pointer keeps an evicted value alive for whoever holds it.
#pragma once

#include <algorithm>
#include <condition_variable>
#include <cstdint>
#include <exception>
#include <list>
#include <memory>
#include <mutex>
#include <unordered_map>

#include <tbb/task_arena.h>

namespace mvis {

template <class Key, class T>
class LruCache {
 public:
  explicit LruCache(uint64_t budget) : budget_(budget) {}

  /// The value for `key`; on a miss `load()` makes it (outside the lock)
  /// and `size(value)` gives its bytes. One load per key at a time: a
  /// thread missing a key another thread is loading waits for that load
  /// (and gets its exception, if it throws) instead of loading it again (two
  /// stages' threads starting on neighbouring bricks all miss the same
  /// halo bricks at once; HDF5 reads them one at a time).
  template <class Load, class Size>
  std::shared_ptr<const T> get(const Key& key, Load&& load, Size&& size) {
    std::shared_ptr<Flight> flight;
    {
      std::unique_lock<std::mutex> lock(mu_);
      auto it = map_.find(key);
      if (it != map_.end()) {
        lru_.splice(lru_.begin(), lru_, it->second.pos);
        return it->second.value;
      }
      auto f = flying_.find(key);
      if (f != flying_.end()) {
        const std::shared_ptr<Flight> other = f->second;
        other->landed.wait(lock, [&] { return other->done; });
        if (other->error) std::rethrow_exception(other->error);
        return other->value;
      }
      flight = std::make_shared<Flight>();
      flying_.emplace(key, flight);
    }
    std::shared_ptr<const T> data;
    try {
      // isolated: while load() waits on parallel work of its own, its
      // thread must not take up an outer task that could ask for this key
      // and wait on itself (render's tets load their vertices in a
      // parallel_for)
      tbb::this_task_arena::isolate([&] { data = load(); });
    } catch (...) {
      std::lock_guard<std::mutex> lock(mu_);
      flight->error = std::current_exception();
      flight->done = true;
      flying_.erase(key);
      flight->landed.notify_all();
      throw;
    }
    const uint64_t sz = size(*data);
    std::lock_guard<std::mutex> lock(mu_);
    ++loads_;
    flight->value = data;
    flight->done = true;
    flying_.erase(key);
    flight->landed.notify_all();
    auto it = map_.find(key);
    if (it != map_.end()) return it->second.value;
    if (sz > budget_) return data;
    while (bytes_ + sz > budget_ && !lru_.empty()) {
      const Key victim = lru_.back();
      lru_.pop_back();
      bytes_ -= map_[victim].bytes;
      map_.erase(victim);
    }
    lru_.push_front(key);
    map_[key] = Entry{data, lru_.begin(), sz};
    bytes_ += sz;
    peak_ = std::max(peak_, bytes_);
    return data;
  }

  uint64_t budget() const { return budget_; }
  /// Forgets every value (holders keep theirs).
  void clear() {
    std::lock_guard<std::mutex> lock(mu_);
    map_.clear();
    lru_.clear();
    bytes_ = 0;
  }
  /// In the cache or being loaded (a hint: it may change at once).
  bool present_or_loading(const Key& key) const {
    std::lock_guard<std::mutex> lock(mu_);
    return map_.count(key) > 0 || flying_.count(key) > 0;
  }
  bool contains(const Key& key) const {
    std::lock_guard<std::mutex> lock(mu_);
    return map_.count(key) > 0;
  }
  uint64_t bytes() const {
    std::lock_guard<std::mutex> lock(mu_);
    return bytes_;
  }
  uint64_t loads() const {
    std::lock_guard<std::mutex> lock(mu_);
    return loads_;
  }
  uint64_t peak_bytes() const {
    std::lock_guard<std::mutex> lock(mu_);
    return peak_;
  }

 private:
  /// A load in progress, for the threads that wait on it.
  struct Flight {
    std::condition_variable landed;
    bool done = false;
    std::shared_ptr<const T> value;
    std::exception_ptr error;
  };
  struct Entry {
    std::shared_ptr<const T> value;
    typename std::list<Key>::iterator pos;
    uint64_t bytes = 0;
  };
  uint64_t budget_;
  mutable std::mutex mu_;
  std::list<Key> lru_;  ///< front = most recent
  std::unordered_map<Key, Entry> map_;
  std::unordered_map<Key, std::shared_ptr<Flight>> flying_;  ///< keys being loaded
  uint64_t bytes_ = 0, peak_ = 0, loads_ = 0;
};

}  // namespace mvis
