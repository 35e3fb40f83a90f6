#include "io/reader.h"

#include <fmt/format.h>

#include <fstream>
#include <numeric>

#include "io/error.h"
#include "io/apt.h"
#include "io/cif.h"
#include "io/extxyz.h"
#include "io/h5md.h"
#include "io/lammps_data.h"
#include "io/lammps_dump.h"
#include "io/native.h"
#include "io/poscar.h"
#include "io/text_numbers.h"
#include "io/column_text.h"
#include "io/text_reader.h"

namespace mvis {

std::vector<int32_t> identity_species_order(const SpeciesTable& table, SpeciesTable& final_table) {
  final_table = table;
  std::vector<int32_t> id(table.size());
  std::iota(id.begin(), id.end(), 0);
  return id;
}

std::vector<std::string> supported_formats() { return {"lammps-dump", "lammps-data", "extxyz", "poscar", "h5md", "pos", "epos", "cif", "mvis-text", "apt"}; }

namespace {
/// Looks at the first line of the (possibly gzipped) file.
std::string sniff(const std::string& path) {
  LineReader in(path, 1u << 16);
  std::string_view line;
  while (in.next_line(line)) {
    if (line.find_first_not_of(" \t") == std::string_view::npos || line[0] == '#') continue;
    if (line.substr(0, 5) == "ITEM:") return "lammps-dump";
    if (line.substr(0, 10) == kNativeMagic) return "mvis-text";
    uint64_t n = 0;
    if (parse_uint(trim(line), n)) return "extxyz";  // an atom count: (extended) XYZ
    break;  // LAMMPS data files start with a free comment line: decided below
  }
  // A data file has "N atoms" among its first lines.
  LineReader again(path, 1u << 16);
  for (int k = 0; k < 40 && again.next_line(line); ++k) {
    const auto t = split_ws(line);
    uint64_t n = 0;
    if (t.size() == 2 && t[1] == "atoms" && parse_uint(t[0], n)) return "lammps-data";
  }
  return "";
}
}  // namespace

std::unique_ptr<AtomReader> open_reader(const std::string& path, const ReadOptions& opt) {
  std::string fmt_name = opt.format;
  auto ends = [&](const char* e) {
    const std::string x(e);
    return path.size() >= x.size() && path.compare(path.size() - x.size(), x.size(), x) == 0;
  };
  if (fmt_name == "auto" && (ends(".epos") || ends(".EPOS"))) fmt_name = "epos";
  if (fmt_name == "auto" && (ends(".pos") || ends(".POS"))) fmt_name = "pos";
  if (fmt_name == "auto" && (ends(".cif") || ends(".CIF"))) fmt_name = "cif";
  if (fmt_name == "auto" && (ends(".apt") || ends(".APT"))) fmt_name = "apt";
  if (fmt_name == "auto") {
    fmt_name = Store::is_hdf5(path) ? "h5md" : looks_like_poscar_name(path) ? "poscar" : sniff(path);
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
  if (fmt_name == "apt") return std::make_unique<AptSuiteReader>(path, opt);
  if (fmt_name == "mvis-text") return std::make_unique<NativeReader>(path, opt);
  if (fmt_name == "cif") return std::make_unique<CifReader>(path, opt);
  if (fmt_name == "pos" || fmt_name == "epos") return std::make_unique<PosReader>(path, opt, fmt_name == "epos");
  if (fmt_name == "h5md") return std::make_unique<H5mdReader>(path, opt);
  if (fmt_name == "lammps-data") return std::make_unique<LammpsDataReader>(path, opt);
  if (fmt_name == "poscar" || fmt_name == "vasp") return std::make_unique<PoscarReader>(path, opt);
  if (fmt_name == "extxyz" || fmt_name == "xyz") return std::make_unique<ExtXyzReader>(path, opt);
  throw UsageError(fmt::format("--format: unknown format '{}' (supported: {})", fmt_name,
                               fmt::join(supported_formats(), ", ")));
}

}  // namespace mvis
