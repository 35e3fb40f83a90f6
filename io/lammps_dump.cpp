#include "io/lammps_dump.h"

#include <fmt/format.h>
#include <tbb/parallel_pipeline.h>
#include <tbb/task_arena.h>
#include <zlib.h>

#include <algorithm>
#include <atomic>
#include <exception>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <numeric>

#include "io/error.h"
#include "io/progress.h"
#include "io/text_numbers.h"
#include "io/text_writer.h"

namespace mvis {

namespace {

// Position column kinds in order of preference.
const char* const kPosNames[4][3] = {
    {"x", "y", "z"}, {"xu", "yu", "zu"}, {"xs", "ys", "zs"}, {"xsu", "ysu", "zsu"}};

bool starts_with(std::string_view s, std::string_view p) { return s.substr(0, p.size()) == p; }


}  // namespace

LammpsDumpReader::LammpsDumpReader(const std::string& path, DumpOptions opt)
    : ColumnTextReader(path), opt_(std::move(opt)) {
  int64_t target = opt_.frame;
  if (target < 0) {
    const uint64_t n = count_frames(path);
    if (n == 0) throw InputError(fmt::format("{}: no frame found (empty file?)", path));
    target = static_cast<int64_t>(n - 1);
  }
  for (int64_t f = 0;; ++f) {
    if (in_->at_eof()) {
      if (f == 0) throw InputError(fmt::format("{}: empty file, not a LAMMPS dump", path));
      throw InputError(fmt::format("{}: has {} frame(s); frame {} does not exist", path, f, target));
    }
    const bool keep = (f == target);
    parse_frame_header(keep);
    if (keep) break;
    uint64_t skipped = in_->skip_lines(header_.atoms);
    if (skipped != header_.atoms)
      throw InputError(fmt::format("{}:{}: truncated: frame {} has {} of {} atom lines", path,
                                   in_->line_number(), f, skipped, header_.atoms));
  }
  body_.path = path_;
  body_.atoms = header_.atoms;
  body_.scalar_names = header_.scalar_names;
  body_.box = header_.box;
  body_.check_box = true;
  body_.type_names = opt_.type_names;
  body_.block_lines = opt_.block_lines;
  body_.end_marker = "ITEM:";
}

LammpsDumpReader::~LammpsDumpReader() = default;


uint64_t LammpsDumpReader::count_frames(const std::string& path) {
  LineReader in(path);
  uint64_t frames = 0;
  std::string_view line;
  while (in.next_line(line)) {
    if (line.find_first_not_of(" \t") == std::string_view::npos) continue;
    if (starts_with(line, "ITEM: NUMBER OF ATOMS")) {
      if (!in.next_line(line))
        throw InputError(fmt::format("{}:{}: truncated after NUMBER OF ATOMS", path, in.line_number()));
      uint64_t n = 0;
      if (!parse_uint(trim(line), n))
        throw InputError(fmt::format("{}:{}: NUMBER OF ATOMS is not a count: '{}'", path,
                                     in.line_number(), line));
      // Skip the rest of the header up to ITEM: ATOMS, then the atom lines.
      while (in.next_line(line) && !starts_with(line, "ITEM: ATOMS")) {
      }
      if (in.skip_lines(n) != n)
        throw InputError(fmt::format("{}:{}: truncated in frame {}", path, in.line_number(), frames));
      ++frames;
    }
  }
  return frames;
}

void LammpsDumpReader::parse_frame_header(bool keep) {
  std::string_view line;
  const std::string& p = path_;
  auto need_line = [&](const char* what) -> std::string_view {
    if (!in_->next_line(line))
      throw InputError(fmt::format("{}:{}: truncated: expected {}", p, in_->line_number() + 1, what));
    return line;
  };
  bool have_count = false, have_box = false;
  SampleHeader h;
  for (;;) {
    if (!in_->next_line(line))
      throw InputError(fmt::format("{}:{}: truncated header: no 'ITEM: ATOMS' line", p,
                                   in_->line_number() + 1));
    if (trim(line).empty()) continue;
    if (!starts_with(line, "ITEM:"))
      throw InputError(fmt::format("{}:{}: expected an 'ITEM:' line, found '{}'", p,
                                   in_->line_number(), std::string(line.substr(0, 60))));
    std::string item(trim(line.substr(5)));
    if (item == "UNITS") {
      h.units = std::string(trim(need_line("the units style")));
    } else if (item == "TIME") {
      if (!parse_double(trim(need_line("the time")), h.time))
        throw InputError(fmt::format("{}:{}: TIME is not a number", p, in_->line_number()));
      h.has_time = true;
    } else if (item == "TIMESTEP") {
      if (!parse_int(trim(need_line("the timestep")), h.timestep))
        throw InputError(fmt::format("{}:{}: TIMESTEP is not an integer: '{}'", p,
                                     in_->line_number(), line));
    } else if (item == "NUMBER OF ATOMS") {
      if (!parse_uint(trim(need_line("the number of atoms")), h.atoms))
        throw InputError(fmt::format("{}:{}: NUMBER OF ATOMS is not a count: '{}'", p,
                                     in_->line_number(), line));
      have_count = true;
    } else if (starts_with(item, "BOX BOUNDS")) {
      auto toks = split_ws(std::string_view(item).substr(10));
      bool tri = false, general = false;
      std::vector<std::string_view> flags;
      for (auto t : toks) {
        if (t == "xy" || t == "xz" || t == "yz") tri = true;
        else if (t == "abc" || t == "origin") general = true;
        else flags.push_back(t);
      }
      std::array<bool, 3> periodic{true, true, true};
      if (!flags.empty()) {
        if (flags.size() != 3)
          throw InputError(fmt::format("{}:{}: BOX BOUNDS needs 3 boundary flags (e.g. pp pp pp)", p,
                                       in_->line_number()));
        for (int a = 0; a < 3; ++a) periodic[a] = flags[a] == "pp";
      }
      double v[3][4] = {};
      const int ncols = general ? 4 : (tri ? 3 : 2);
      for (int a = 0; a < 3; ++a) {
        auto t = split_ws(need_line("a box bounds line"));
        if (static_cast<int>(t.size()) < ncols)
          throw InputError(fmt::format("{}:{}: box bounds line needs {} numbers", p,
                                       in_->line_number(), ncols));
        for (int c = 0; c < ncols; ++c)
          if (!parse_double(t[c], v[a][c]) || !std::isfinite(v[a][c]))
            throw InputError(fmt::format("{}:{}: box bound '{}' is not a finite number", p,
                                         in_->line_number(), t[c]));
      }
      if (general) {
        h.box.edges = {{{v[0][0], v[0][1], v[0][2]}, {v[1][0], v[1][1], v[1][2]},
                        {v[2][0], v[2][1], v[2][2]}}};
        h.box.origin = {v[0][3], v[1][3], v[2][3]};
        h.box.periodic = periodic;
        h.box.defined = true;
      } else if (tri) {
        const double xy = v[0][2], xz = v[1][2], yz = v[2][2];
        // Bounding box -> true cell (LAMMPS "Howto triclinic", dump section).
        const double xlo = v[0][0] - std::min({0.0, xy, xz, xy + xz});
        const double xhi = v[0][1] - std::max({0.0, xy, xz, xy + xz});
        const double ylo = v[1][0] - std::min(0.0, yz);
        const double yhi = v[1][1] - std::max(0.0, yz);
        h.box = Box::lammps_triclinic({xlo, ylo, v[2][0]}, {xhi, yhi, v[2][1]}, xy, xz, yz, periodic);
      } else {
        h.box = Box::orthogonal({v[0][0], v[1][0], v[2][0]}, {v[0][1], v[1][1], v[2][1]}, periodic);
      }
      if (!(h.box.volume() > 0))
        throw InputError(fmt::format("{}:{}: the box has zero or negative volume", p, in_->line_number()));
      have_box = true;
    } else if (starts_with(item, "ATOMS")) {
      if (!have_count)
        throw InputError(fmt::format("{}:{}: 'ITEM: ATOMS' before 'ITEM: NUMBER OF ATOMS'", p,
                                     in_->line_number()));
      if (!have_box)
        throw InputError(fmt::format("{}:{}: 'ITEM: ATOMS' before 'ITEM: BOX BOUNDS'", p,
                                     in_->line_number()));
      const uint64_t atoms_line = in_->line_number();
      if (keep) {
        header_ = h;
        body_.first_line = atoms_line + 1;
        parse_columns(std::string(item.substr(5)));
      } else {
        header_.atoms = h.atoms;
      }
      return;
    } else {
      throw InputError(fmt::format("{}:{}: unknown dump item 'ITEM: {}'", p, in_->line_number(), item));
    }
  }
}

void LammpsDumpReader::parse_columns(const std::string& text) {
  auto toks = split_ws(text);
  if (toks.empty())
    throw InputError(fmt::format("{}:{}: 'ITEM: ATOMS' names no columns", path_, body_.first_line - 1));
  std::map<std::string, int> seen;
  for (size_t i = 0; i < toks.size(); ++i) {
    std::string name(toks[i]);
    if (seen.count(name))
      throw InputError(fmt::format("{}:{}: column '{}' appears twice", path_, body_.first_line - 1, name));
    seen[name] = static_cast<int>(i);
  }
  int kind = -1;
  for (int k = 0; k < 4 && kind < 0; ++k)
    if (seen.count(kPosNames[k][0]) && seen.count(kPosNames[k][1]) && seen.count(kPosNames[k][2]))
      kind = k;
  if (kind < 0)
    throw InputError(fmt::format(
        "{}:{}: missing position columns: need x y z, xu yu zu, xs ys zs or xsu ysu zsu", path_,
        body_.first_line - 1));
  body_.scaled = kind >= 2;  // xs/xsu: fractional, converted with the box
  const bool has_element = seen.count("element") > 0;
  for (auto t : toks) {
    std::string name(t);
    ColumnSpec c{name, ColumnRole::Scalar, -1};
    if (name == "id") {
      c.role = ColumnRole::Id;
    } else if (name == "type" && !has_element) {
      c.role = ColumnRole::Type;
    } else if (name == "element") {
      c.role = ColumnRole::Element;
    } else {
      for (int a = 0; a < 3; ++a)
        if (name == kPosNames[kind][a]) c = {name, ColumnRole::Pos, a};
    }
    if (c.role == ColumnRole::Scalar) {
      c.index = static_cast<int>(header_.scalar_names.size());
      header_.scalar_names.push_back(name);
    }
    body_.columns.push_back(c);
  }
}

void LammpsDumpReader::stream(const AtomSink& sink) {
  if (streamed_) throw InternalError("LammpsDumpReader::stream called twice");
  streamed_ = true;
  stream_body(sink);

  // Anything after the frame must be another frame (or nothing).
  std::string_view line;
  while (in_->next_line(line)) {
    if (trim(line).empty()) continue;
    if (!starts_with(line, "ITEM:"))
      throw InputError(fmt::format("{}:{}: more atom lines than NUMBER OF ATOMS ({})", path_,
                                   in_->line_number(), header_.atoms));
    break;
  }
}

// ---------------------------------------------------------------- writer

std::string lammps_box_bounds(const Box& box) {
  std::string h;
  std::string flags;
  for (int a = 0; a < 3; ++a) flags += box.periodic[a] ? " pp" : " ff";
  const bool restricted = box.edges[0][1] == 0 && box.edges[0][2] == 0 && box.edges[1][2] == 0;
  if (!restricted) {
    // a general cell: LAMMPS' "abc origin" form, one edge vector and one
    // origin coordinate a line
    h += "ITEM: BOX BOUNDS abc origin" + flags + "\n";
    for (int a = 0; a < 3; ++a)
      h += fmt::format("{:.16e} {:.16e} {:.16e} {:.16e}\n", box.edges[a][0], box.edges[a][1], box.edges[a][2],
                       box.origin[a]);
  } else if (box.is_orthogonal()) {
    h += "ITEM: BOX BOUNDS" + flags + "\n";
    for (int a = 0; a < 3; ++a)
      h += fmt::format("{:.16e} {:.16e}\n", box.origin[a], box.origin[a] + box.edges[a][a]);
  } else {
    const double xy = box.edges[1][0], xz = box.edges[2][0], yz = box.edges[2][1];
    const double xlo = box.origin[0], xhi = xlo + box.edges[0][0];
    const double ylo = box.origin[1], yhi = ylo + box.edges[1][1];
    h += "ITEM: BOX BOUNDS xy xz yz" + flags + "\n";
    h += fmt::format("{:.16e} {:.16e} {:.16e}\n", xlo + std::min({0.0, xy, xz, xy + xz}),
                     xhi + std::max({0.0, xy, xz, xy + xz}), xy);
    h += fmt::format("{:.16e} {:.16e} {:.16e}\n", ylo + std::min(0.0, yz), yhi + std::max(0.0, yz), xz);
    h += fmt::format("{:.16e} {:.16e} {:.16e}\n", box.origin[2], box.origin[2] + box.edges[2][2], yz);
  }
  return h;
}


struct LammpsDumpWriter::Impl {
  explicit Impl(const std::string& path) : out(path) {}
  TextFileWriter out;
};

LammpsDumpWriter::LammpsDumpWriter(const std::string& path, const Box& box, uint64_t atoms,
                                   int64_t timestep, const std::vector<std::string>& columns)
    : impl_(std::make_unique<Impl>(path)) {
  std::string h = fmt::format("ITEM: TIMESTEP\n{}\nITEM: NUMBER OF ATOMS\n{}\n", timestep, atoms);
  h += lammps_box_bounds(box);
  h += "ITEM: ATOMS";
  for (const auto& c : columns) h += " " + c;
  h += "\n";
  impl_->out.put(h);
}

LammpsDumpWriter::~LammpsDumpWriter() = default;

void LammpsDumpWriter::write(const std::string& text) { impl_->out.put(text); }

void LammpsDumpWriter::close() { impl_->out.commit(); }

}  // namespace mvis
