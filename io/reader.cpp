#include "io/reader.h"

#include <fmt/format.h>

#include <fstream>

#include "io/error.h"
#include "io/lammps_dump.h"
#include "io/text_reader.h"

namespace mvis {

std::vector<std::string> supported_formats() { return {"lammps-dump"}; }

namespace {
/// Looks at the first line of the (possibly gzipped) file.
std::string sniff(const std::string& path) {
  LineReader in(path, 1u << 16);
  std::string_view line;
  while (in.next_line(line)) {
    if (line.find_first_not_of(" \t") == std::string_view::npos) continue;
    if (line.substr(0, 5) == "ITEM:") return "lammps-dump";
    return "";
  }
  return "";
}
}  // namespace

std::unique_ptr<AtomReader> open_reader(const std::string& path, const ReadOptions& opt) {
  std::string fmt_name = opt.format;
  if (fmt_name == "auto") {
    fmt_name = sniff(path);
    if (fmt_name.empty())
      throw InputError(fmt::format("{}: unknown input format (supported: {}); use --format",
                                   path, fmt::join(supported_formats(), ", ")));
  }
  if (fmt_name == "lammps-dump") {
    DumpOptions d;
    d.frame = opt.frame;
    d.type_names = opt.type_names;
    return std::make_unique<LammpsDumpReader>(path, d);
  }
  throw UsageError(fmt::format("--format: unknown format '{}' (supported: {})", fmt_name,
                               fmt::join(supported_formats(), ", ")));
}

}  // namespace mvis
