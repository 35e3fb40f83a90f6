#include "io/progress.h"

#include <sys/resource.h>

#include <fmt/format.h>
#include <unistd.h>

#include <atomic>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstdlib>

#include "io/error.h"

namespace mvis {

namespace {
std::atomic<bool> g_quiet{false};

std::string human(double v) {
  if (v >= 1e9) return fmt::format("{:.2f}G", v / 1e9);
  if (v >= 1e6) return fmt::format("{:.2f}M", v / 1e6);
  if (v >= 1e3) return fmt::format("{:.1f}k", v / 1e3);
  return fmt::format("{:.0f}", v);
}
}  // namespace

void Progress::set_quiet(bool q) { g_quiet = q; }
bool Progress::quiet() { return g_quiet; }

Progress::Progress(std::string label, uint64_t total, std::string unit)
    : label_(std::move(label)), unit_(std::move(unit)), total_(total),
      start_(std::chrono::steady_clock::now()), last_(start_), tty_(isatty(2) == 1) {}

Progress::~Progress() {
  // A stage that failed leaves its bar unfinished; end the line so the
  // error message starts on a fresh one.
  if (printed_ && !finished_ && tty_) std::fputc('\n', stderr);
}

void Progress::update(uint64_t done) {
  if (g_quiet) return;
  std::lock_guard<std::mutex> lock(mu_);
  done_ = done;
  auto now = std::chrono::steady_clock::now();
  const auto interval = tty_ ? std::chrono::milliseconds(200) : std::chrono::milliseconds(5000);
  if (now - last_ < interval) return;
  last_ = now;
  print(false);
}

void Progress::finish() {
  if (g_quiet || finished_) return;
  std::lock_guard<std::mutex> lock(mu_);
  finished_ = true;
  done_ = std::max(done_, total_);
  // Short stages print nothing: only a stage that already showed progress
  // or took more than a second reports its final line.
  double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  if (printed_ || secs > 1.0) print(true);
}

void Progress::print(bool final) {
  double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  double rate = secs > 0 ? done_ / secs : 0;
  std::string eta;
  if (!final && total_ > 0 && rate > 0 && done_ < total_)
    eta = fmt::format(", ETA {:.0f}s", (total_ - done_) / rate);
  double frac = total_ ? std::min(1.0, static_cast<double>(done_) / total_) : 0.0;
  if (tty_) {
    const int width = 30;
    int fill = static_cast<int>(std::lround(frac * width));
    fmt::print(stderr, "\r{}: [{}{}] {:5.1f}% {} {}/s{}   ", label_, std::string(fill, '#'),
               std::string(width - fill, '.'), 100 * frac, human(done_), human(rate) + " " + unit_,
               eta);
    if (final) std::fputc('\n', stderr);
  } else {
    fmt::print(stderr, "{}: {:.1f}% {} {}, {} {}/s{}{}\n", label_, 100 * frac, human(done_), unit_,
               human(rate), unit_, eta, final ? fmt::format(", {:.1f}s", secs) : "");
  }
  std::fflush(stderr);
  printed_ = true;
}

void warn(const std::string& message) {
  fmt::print(stderr, "mvis: warning: {}\n", message);
  std::fflush(stderr);
}

void timing_mark(const char* label) {
  static const bool on = [] {
    const char* e = std::getenv("MVIS_TIMING");
    return e && *e && *e != '0';
  }();
  if (!on) return;
  static std::mutex mu;
  static auto last = std::chrono::steady_clock::now();
  std::lock_guard<std::mutex> lock(mu);
  auto now = std::chrono::steady_clock::now();
  // Peak resident memory so far, from the kernel (VmHWM, KiB).
  long hwm = 0;
  if (FILE* f = std::fopen("/proc/self/status", "r")) {
    char line[256];
    while (std::fgets(line, sizeof line, f))
      if (std::sscanf(line, "VmHWM: %ld", &hwm) == 1) break;
    std::fclose(f);
  }
  // Bytes passed to write() and read() so far (/proc/self/io): what each
  // stage moves through the kernel.
  unsigned long long wchar = 0, rchar = 0;
  if (FILE* f = std::fopen("/proc/self/io", "r")) {
    char line[256];
    while (std::fgets(line, sizeof line, f)) {
      std::sscanf(line, "wchar: %llu", &wchar);
      std::sscanf(line, "rchar: %llu", &rchar);
    }
    std::fclose(f);
  }
  // CPU seconds (user + system, every thread) so far: a rank's own share
  // of a stage when the ranks of an mpirun job share the cores.
  struct rusage ru {};
  getrusage(RUSAGE_SELF, &ru);
  const double cpu = static_cast<double>(ru.ru_utime.tv_sec + ru.ru_stime.tv_sec) +
                     1e-6 * static_cast<double>(ru.ru_utime.tv_usec + ru.ru_stime.tv_usec);
  fmt::print(stderr, "timing: {} {:.3f} s, peak RSS {} MiB, written {} B, read {} B, cpu {:.3f} s\n", label,
             std::chrono::duration<double>(now - last).count(), hwm / 1024, wchar, rchar, cpu);
  last = now;
}

uint64_t parse_size(const std::string& text, const std::string& what) {
  size_t i = 0;
  while (i < text.size() && (std::isdigit(static_cast<unsigned char>(text[i])) || text[i] == '.')) ++i;
  double v = 0;
  try {
    if (i == 0) throw std::invalid_argument("no number");
    v = std::stod(text.substr(0, i));
  } catch (const std::exception&) {
    throw UsageError(fmt::format("{}: '{}' is not a size (use e.g. 512M, 2G)", what, text));
  }
  std::string suffix;
  for (size_t j = i; j < text.size(); ++j)
    suffix += static_cast<char>(std::tolower(static_cast<unsigned char>(text[j])));
  double mult = 1;
  if (suffix.empty() || suffix == "b") mult = 1;
  else if (suffix == "k" || suffix == "kb" || suffix == "kib") mult = 1024.0;
  else if (suffix == "m" || suffix == "mb" || suffix == "mib") mult = 1024.0 * 1024;
  else if (suffix == "g" || suffix == "gb" || suffix == "gib") mult = 1024.0 * 1024 * 1024;
  else if (suffix == "t" || suffix == "tb" || suffix == "tib") mult = 1024.0 * 1024 * 1024 * 1024;
  else throw UsageError(fmt::format("{}: unknown size suffix in '{}' (use K, M, G or T)", what, text));
  double bytes = v * mult;
  if (!(bytes >= 1) || bytes > 1e18)
    throw UsageError(fmt::format("{}: '{}' is out of range", what, text));
  return static_cast<uint64_t>(bytes);
}

std::string format_bytes(double b) {
  if (b >= 1024.0 * 1024 * 1024) return fmt::format("{:.2f} GiB", b / (1024.0 * 1024 * 1024));
  if (b >= 1024.0 * 1024) return fmt::format("{:.1f} MiB", b / (1024.0 * 1024));
  if (b >= 1024.0) return fmt::format("{:.1f} KiB", b / 1024.0);
  return fmt::format("{:.0f} B", b);
}

}  // namespace mvis
