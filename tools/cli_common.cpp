#include "tools/cli_common.h"

#include <fmt/format.h>

#include <exception>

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

}  // namespace mvis
