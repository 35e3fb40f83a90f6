#include "tools/cli_common.h"

#include <fmt/format.h>

#include <exception>
#include <filesystem>

#include "io/error.h"

namespace mvis {

int64_t parse_frame(const std::string& s) {
  if (s == "first") return 0;
  if (s == "last") return -1;
  try {
    size_t used = 0;
    long long v = std::stoll(s, &used);
    if (used == s.size() && v >= 0) return v;
  } catch (const std::exception&) {
  }
  throw UsageError(fmt::format("--frame: '{}' is not a frame (use a 0-based number, first or last)", s));
}

std::unique_ptr<FileLock> lock_store(const std::string& store, FileLock::Mode mode, const std::string& who) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(store, ec)) return nullptr;
  return std::make_unique<FileLock>(store, mode, who);
}

}  // namespace mvis
