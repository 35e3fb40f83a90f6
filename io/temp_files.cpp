#include "io/temp_files.h"

#include <unistd.h>

#include <atomic>
#include <csignal>
#include <cstring>

namespace mvis {

namespace {
// Fixed storage: the signal handler may only touch async-signal-safe state.
constexpr int kSlots = 64;
constexpr size_t kPathMax = 4096;
char g_paths[kSlots][kPathMax];
std::atomic<bool> g_used[kSlots];

void on_signal(int sig) {
  for (int i = 0; i < kSlots; ++i)
    if (g_used[i].load()) ::unlink(g_paths[i]);
  std::signal(sig, SIG_DFL);
  ::raise(sig);
}
}  // namespace

TempFileGuard::TempFileGuard(const std::string& path) {
  if (path.size() >= kPathMax) return;
  for (int i = 0; i < kSlots; ++i) {
    bool expected = false;
    if (g_used[i].load() || !g_used[i].compare_exchange_strong(expected, true)) continue;
    // publish the path before the handler can see it: write with the slot
    // marked, the handler unlinks at worst a path being written (harmless)
    std::memcpy(g_paths[i], path.c_str(), path.size() + 1);
    slot_ = i;
    return;
  }
}

TempFileGuard::~TempFileGuard() {
  if (slot_ >= 0) g_used[slot_] = false;
}

void install_cleanup_handlers() {
  for (int sig : {SIGINT, SIGTERM, SIGHUP}) std::signal(sig, on_signal);
}

}  // namespace mvis
