/// @file cli_common.h
/// @brief Small parsers the commands share (cmd_*.cpp).
#pragma once

#include <cstdint>
#include <string>

namespace mvis {

/// `--frame`: a 0-based index, "first" (0) or "last" (-1).
/// @throws UsageError for anything else.
int64_t parse_frame(const std::string& s);

}  // namespace mvis
