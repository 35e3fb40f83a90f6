/// @file progress.h
/// @brief Progress on long work: a bar on a terminal, a plain line every few
/// seconds otherwise (rate and ETA), nothing when quiet.
#pragma once

#include <chrono>
#include <cstdint>
#include <mutex>
#include <string>

namespace mvis {

class Progress {
 public:
  /// @param unit what is counted, e.g. "atoms" or "bytes".
  Progress(std::string label, uint64_t total, std::string unit);
  ~Progress();
  /// Sets the amount done so far (monotone). Cheap when nothing is printed.
  void update(uint64_t done);
  void finish();

  /// Global switch set by `--quiet`.
  static void set_quiet(bool q);
  static bool quiet();

 private:
  void print(bool final);

  std::string label_, unit_;
  uint64_t total_, done_ = 0;
  std::chrono::steady_clock::time_point start_, last_;
  bool tty_, finished_ = false, printed_ = false;
  std::mutex mu_;
};

/// Wall-clock seconds since construction (or the last restart): for the
/// per-phase times the long commands report.
class Stopwatch {
 public:
  Stopwatch() : start_(std::chrono::steady_clock::now()) {}
  double seconds() const { return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count(); }
  /// The seconds so far, and starts again.
  double lap() {
    const auto now = std::chrono::steady_clock::now();
    const double s = std::chrono::duration<double>(now - start_).count();
    start_ = now;
    return s;
  }

 private:
  std::chrono::steady_clock::time_point start_;
};

/// One line "mvis: warning: ..." on stderr (also with --quiet): for input
/// that is suspicious but not wrong.
void warn(const std::string& message);

/// With MVIS_TIMING=1 in the environment, prints "timing: <label> <seconds
/// since the previous mark>" to stderr; for profiling benchmarks.
void timing_mark(const char* label);

/// Parses "2G", "512M", "1.5GiB", "100k", "4096" into bytes.
/// @throws UsageError naming `what` for anything else.
uint64_t parse_size(const std::string& text, const std::string& what);
/// "1.5 GiB"
std::string format_bytes(double bytes);

}  // namespace mvis
