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

namespace mvis {

namespace {

enum class Role { Id, Type, Element, Pos, Scalar };

// Position column kinds in order of preference.
const char* const kPosNames[4][3] = {
    {"x", "y", "z"}, {"xu", "yu", "zu"}, {"xs", "ys", "zs"}, {"xsu", "ysu", "zsu"}};

bool starts_with(std::string_view s, std::string_view p) { return s.substr(0, p.size()) == p; }

std::vector<std::string_view> split_ws(std::string_view s) {
  std::vector<std::string_view> out;
  size_t i = 0;
  while (i < s.size()) {
    while (i < s.size() && (s[i] == ' ' || s[i] == '\t')) ++i;
    size_t j = i;
    while (j < s.size() && s[j] != ' ' && s[j] != '\t') ++j;
    if (j > i) out.push_back(s.substr(i, j - i));
    i = j;
  }
  return out;
}

}  // namespace

struct LammpsDumpReader::Column {
  std::string name;
  Role role;
  int index;  ///< axis for Pos, scalar index for Scalar
};

LammpsDumpReader::LammpsDumpReader(const std::string& path, DumpOptions opt)
    : path_(path), opt_(std::move(opt)) {
  int64_t target = opt_.frame;
  if (target < 0) {
    const uint64_t n = count_frames(path);
    if (n == 0) throw InputError(fmt::format("{}: no frame found (empty file?)", path));
    target = static_cast<int64_t>(n - 1);
  }
  in_ = std::make_unique<LineReader>(path);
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
}

LammpsDumpReader::~LammpsDumpReader() = default;

uint64_t LammpsDumpReader::disk_offset() const { return in_->source().disk_offset(); }
uint64_t LammpsDumpReader::file_size() const { return in_->source().file_size(); }
std::string LammpsDumpReader::atom_location(uint64_t i) const {
  return fmt::format("{}:{}", path_, atom_line(i));
}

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
        std::vector<Column> keep_cols;
        header_ = h;
        first_atom_line_ = atoms_line + 1;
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
    throw InputError(fmt::format("{}:{}: 'ITEM: ATOMS' names no columns", path_, first_atom_line_ - 1));
  std::map<std::string, int> seen;
  for (size_t i = 0; i < toks.size(); ++i) {
    std::string name(toks[i]);
    if (seen.count(name))
      throw InputError(fmt::format("{}:{}: column '{}' appears twice", path_, first_atom_line_ - 1, name));
    seen[name] = static_cast<int>(i);
  }
  pos_kind_ = -1;
  for (int k = 0; k < 4 && pos_kind_ < 0; ++k)
    if (seen.count(kPosNames[k][0]) && seen.count(kPosNames[k][1]) && seen.count(kPosNames[k][2]))
      pos_kind_ = k;
  if (pos_kind_ < 0)
    throw InputError(fmt::format(
        "{}:{}: missing position columns: need x y z, xu yu zu, xs ys zs or xsu ysu zsu", path_,
        first_atom_line_ - 1));
  has_element_ = seen.count("element") > 0;
  for (auto t : toks) {
    std::string name(t);
    Column c{name, Role::Scalar, -1};
    if (name == "id") {
      c.role = Role::Id;
      has_id_ = true;
    } else if (name == "type" && !has_element_) {
      c.role = Role::Type;
      has_type_ = true;
    } else if (name == "element") {
      c.role = Role::Element;
    } else {
      for (int a = 0; a < 3; ++a)
        if (name == kPosNames[pos_kind_][a]) c = {name, Role::Pos, a};
    }
    if (c.role == Role::Scalar) {
      c.index = static_cast<int>(header_.scalar_names.size());
      header_.scalar_names.push_back(name);
    }
    columns_.push_back(c);
  }
}

namespace {

struct Block {
  std::string text;
  uint64_t first = 0;  ///< atom index of the first line
  size_t lines = 0;
  std::string error;  ///< set by the reading stage; thrown in order
  bool io_error = false;
  bool unterminated = false;  ///< the file ends inside the block's last line
};

struct Parsed {
  AtomBatch batch;
  std::vector<std::string> local_names;  ///< local species key -> name (element) ...
  std::vector<int64_t> local_types;      ///< ... or LAMMPS type
  uint64_t first = 0;
  std::string error;  ///< first error in this block, reported in file order
  bool io_error = false;
  bool unterminated = false;
  uint64_t last_line = 0;
};

}  // namespace

void LammpsDumpReader::stream(const AtomSink& sink) {
  if (streamed_) throw InternalError("LammpsDumpReader::stream called twice");
  streamed_ = true;
  const uint64_t total = header_.atoms;
  uint64_t next = 0;
  const size_t nscal = header_.scalar_names.size();
  const Box box = header_.box;
  const bool check_box = !(box.periodic[0] && box.periodic[1] && box.periodic[2]);
  const bool ortho = box.is_orthogonal();
  Vec3 tol;
  for (int a = 0; a < 3; ++a) tol[a] = 1e-5 * norm(box.edges[a]) + 1e-9;
  const size_t ncols = columns_.size();
  const int kind = pos_kind_;
  const bool scaled = kind >= 2;

  auto parse = [&](Block* blk) -> Parsed* {
    auto* out = new Parsed;
    out->first = blk->first;
    if (!blk->error.empty()) {
      out->error = blk->error;
      out->io_error = blk->io_error;
      return out;
    }
    out->unterminated = blk->unterminated;
    out->last_line = first_atom_line_ + blk->first + blk->lines - 1;
    AtomBatch& b = out->batch;
    b.scalar_names = header_.scalar_names;
    b.scalars.assign(nscal, {});
    b.reserve(blk->lines);
    std::vector<int64_t>& ltypes = out->local_types;
    std::vector<std::string>& lnames = out->local_names;
    const char* p = blk->text.data();
    const char* end = p + blk->text.size();
    uint64_t idx = blk->first;
    std::string_view tok[64];
    std::vector<std::string_view> big;
    for (; p < end; ++idx) {
      const char* nl = static_cast<const char*>(std::memchr(p, '\n', static_cast<size_t>(end - p)));
      std::string_view line(p, static_cast<size_t>(nl - p));
      p = nl + 1;
      if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
      const uint64_t lineno = first_atom_line_ + idx;
      // tokenize
      size_t nt = 0;
      std::string_view* toks = tok;
      if (ncols > 64) {
        big = split_ws(line);
        toks = big.data();
        nt = big.size();
      } else {
        size_t i = 0;
        while (i < line.size()) {
          while (i < line.size() && (line[i] == ' ' || line[i] == '\t')) ++i;
          size_t j = i;
          while (j < line.size() && line[j] != ' ' && line[j] != '\t') ++j;
          if (j > i) {
            if (nt == 64) { ++nt; break; }
            tok[nt++] = line.substr(i, j - i);
          }
          i = j;
        }
      }
      if (nt != ncols) {
        if (nt > 0 && starts_with(toks[0], "ITEM:"))
          out->error = fmt::format("{}:{}: found '{}' after {} atom lines, but NUMBER OF ATOMS says {}",
                                   path_, lineno, std::string(line.substr(0, 40)), idx, total);
        else if (blk->unterminated && p >= end)
          out->error = fmt::format("{}:{}: truncated: the file ends inside an atom line ({} of {} columns)",
                                   path_, lineno, nt, ncols);
        else
          out->error = fmt::format("{}:{}: expected {} columns, found {}", path_, lineno, ncols, nt);
        return out;
      }
      double pos[3] = {0, 0, 0};
      int64_t id = static_cast<int64_t>(idx) + 1;
      int32_t key = 0;
      for (size_t c = 0; c < ncols; ++c) {
        const Column& col = columns_[c];
        const std::string_view t = toks[c];
        switch (col.role) {
          case Role::Id:
            if (!parse_int(t, id)) {
              out->error = fmt::format("{}:{}: column 'id': '{}' is not an integer", path_, lineno, t);
              return out;
            }
            break;
          case Role::Type: {
            int64_t ty = 0;
            if (!parse_int(t, ty) || ty < 1) {
              out->error = fmt::format("{}:{}: column 'type': '{}' is not a positive integer", path_,
                                       lineno, t);
              return out;
            }
            auto it = std::find(ltypes.begin(), ltypes.end(), ty);
            key = static_cast<int32_t>(it - ltypes.begin());
            if (it == ltypes.end()) ltypes.push_back(ty);
            break;
          }
          case Role::Element: {
            auto it = std::find(lnames.begin(), lnames.end(), t);
            key = static_cast<int32_t>(it - lnames.begin());
            if (it == lnames.end()) lnames.emplace_back(t);
            break;
          }
          case Role::Pos:
          case Role::Scalar: {
            double v;
            if (!parse_double(t, v) || !std::isfinite(v)) {
              out->error = fmt::format("{}:{}: column '{}': '{}' is not a finite number", path_,
                                       lineno, col.name, t);
              return out;
            }
            if (col.role == Role::Pos) pos[col.index] = v;
            else b.scalars[col.index].push_back(v);
            break;
          }
        }
      }
      Vec3 r{pos[0], pos[1], pos[2]};
      if (scaled) r = box.to_cartesian(r);
      if (check_box) {
        Vec3 f = ortho ? Vec3{(r[0] - box.origin[0]) / box.edges[0][0],
                              (r[1] - box.origin[1]) / box.edges[1][1],
                              (r[2] - box.origin[2]) / box.edges[2][2]}
                       : box.to_fractional(r);
        for (int a = 0; a < 3; ++a) {
          const double ftol = tol[a] / norm(box.edges[a]);
          if (!box.periodic[a] && (f[a] < -ftol || f[a] > 1 + ftol)) {
            out->error = fmt::format(
                "{}:{}: atom {} lies outside the non-periodic box along {} ({} not in [{}, {}])",
                path_, lineno, id, "xyz"[a], r[a], box.origin[a],
                box.origin[a] + box.edges[0][a] + box.edges[1][a] + box.edges[2][a]);
            return out;
          }
        }
      }
      b.position.insert(b.position.end(), {r[0], r[1], r[2]});
      b.id.push_back(id);
      b.species.push_back(key);
    }
    return out;
  };

  std::vector<int32_t> map;
  std::exception_ptr pending_error;
  auto deliver = [&](Parsed* pb) {
    if (!pb->error.empty()) {
      if (pb->io_error) throw IoError(pb->error);
      throw InputError(pb->error);
    }
    // map block-local species keys to the reader's table
    map.clear();
    if (has_element_) {
      for (const auto& n : pb->local_names) map.push_back(species_.intern(n));
    } else {
      for (int64_t t : pb->local_types) {
        std::string name;
        if (!opt_.type_names.empty()) {
          if (static_cast<size_t>(t) > opt_.type_names.size())
            throw InputError(fmt::format("{}: LAMMPS type {} has no name in --types ({} given)",
                                         path_, t, opt_.type_names.size()));
          name = opt_.type_names[t - 1];
        } else {
          name = fmt::format("type{}", t);
        }
        const size_t before = species_.size();
        int32_t idx = species_.intern(name);
        if (species_.size() > before) species_type_.push_back(t);
        map.push_back(idx);
      }
    }
    if (!has_element_ && !has_type_) {
      map.push_back(species_.intern(opt_.type_names.empty() ? "type1" : opt_.type_names[0]));
      if (species_type_.size() < species_.size()) species_type_.push_back(1);
    }
    for (auto& s : pb->batch.species) s = map[s];
    if (pb->unterminated)
      warn(fmt::format("{}:{}: the file ends without a newline; the last atom line may be truncated",
                       path_, pb->last_line));
    sink(pb->batch, pb->first);
  };

  const size_t tokens = std::max(4, 2 * tbb::this_task_arena::max_concurrency());
  std::atomic<bool> failed{false};
  const size_t block_lines = std::max<size_t>(1, opt_.block_lines);
  tbb::parallel_pipeline(
      tokens,
      tbb::make_filter<void, Block*>(tbb::filter_mode::serial_in_order,
                                     [&](tbb::flow_control& fc) -> Block* {
                                       // Errors travel with a block so the one
                                       // reported is always the first in the file.
                                       if (next >= total || failed) {
                                         fc.stop();
                                         return nullptr;
                                       }
                                       auto* blk = new Block;
                                       blk->first = next;
                                       const size_t want = static_cast<size_t>(
                                           std::min<uint64_t>(block_lines, total - next));
                                       try {
                                         blk->lines = in_->take_lines(want, 64u << 20, blk->text);
                                         blk->unterminated = in_->last_take_unterminated();
                                       } catch (const IoError& e) {
                                         blk->error = e.what();
                                         blk->io_error = true;
                                       } catch (const Error& e) {
                                         blk->error = e.what();
                                       }
                                       if (blk->lines == 0 && blk->error.empty())
                                         blk->error = fmt::format(
                                             "{}:{}: truncated: NUMBER OF ATOMS says {}, but the "
                                             "file ends after {} atom lines",
                                             path_, in_->line_number() + 1, total, next);
                                       if (!blk->error.empty()) failed = true;
                                       next += blk->lines;
                                       return blk;
                                     }) &
          tbb::make_filter<Block*, Parsed*>(tbb::filter_mode::parallel,
                                            [&](Block* blk) {
                                              std::unique_ptr<Block> owned(blk);
                                              return parse(blk);
                                            }) &
          tbb::make_filter<Parsed*, void>(tbb::filter_mode::serial_in_order, [&](Parsed* pb) {
            // Nothing may throw out of the pipeline: blocks in flight would
            // leak. The first failure (in file order) is kept and rethrown.
            std::unique_ptr<Parsed> owned(pb);
            if (pending_error) return;
            try {
              deliver(pb);
            } catch (...) {
              pending_error = std::current_exception();
              failed = true;
            }
          }));
  if (pending_error) std::rethrow_exception(pending_error);

  // Anything after the frame must be another frame (or nothing).
  std::string_view line;
  while (in_->next_line(line)) {
    if (trim(line).empty()) continue;
    if (!starts_with(line, "ITEM:"))
      throw InputError(fmt::format("{}:{}: more atom lines than NUMBER OF ATOMS ({})", path_,
                                   in_->line_number(), total));
    break;
  }
}

std::vector<int32_t> LammpsDumpReader::final_species_order(SpeciesTable& final_table) const {
  std::vector<int32_t> order(species_.size());
  std::iota(order.begin(), order.end(), 0);
  if (!has_element_ && species_type_.size() == species_.size())
    std::stable_sort(order.begin(), order.end(),
                     [&](int32_t a, int32_t b) { return species_type_[a] < species_type_[b]; });
  std::vector<int32_t> remap(species_.size());
  final_table = SpeciesTable();
  for (size_t i = 0; i < order.size(); ++i) {
    remap[order[i]] = static_cast<int32_t>(i);
    final_table.push_back(species_[order[i]]);
  }
  return remap;
}

// ---------------------------------------------------------------- writer

struct LammpsDumpWriter::Impl {
  std::string path, tmp;
  FILE* f = nullptr;
  gzFile gz = nullptr;
  bool closed = false;
  void put(const std::string& s) {
    if (gz) {
      if (!s.empty() && gzwrite(gz, s.data(), static_cast<unsigned>(s.size())) <= 0)
        throw IoError(fmt::format("{}: write failed (disk full?)", path));
    } else if (std::fwrite(s.data(), 1, s.size(), f) != s.size()) {
      throw IoError(fmt::format("{}: write failed (disk full?)", path));
    }
  }
};

LammpsDumpWriter::LammpsDumpWriter(const std::string& path, const Box& box, uint64_t atoms,
                                   int64_t timestep, const std::vector<std::string>& columns)
    : impl_(std::make_unique<Impl>()) {
  impl_->path = path;
  impl_->tmp = path + ".tmp";
  const bool gz = path.size() > 3 && path.substr(path.size() - 3) == ".gz";
  if (gz) {
    impl_->gz = gzopen(impl_->tmp.c_str(), "wb1");
    if (!impl_->gz) throw IoError(fmt::format("{}: cannot create", impl_->tmp));
    gzbuffer(impl_->gz, 1u << 20);
  } else {
    impl_->f = std::fopen(impl_->tmp.c_str(), "wb");
    if (!impl_->f) throw IoError(fmt::format("{}: cannot create", impl_->tmp));
    std::setvbuf(impl_->f, nullptr, _IOFBF, 1u << 20);
  }
  std::string h = fmt::format("ITEM: TIMESTEP\n{}\nITEM: NUMBER OF ATOMS\n{}\n", timestep, atoms);
  std::string flags;
  for (int a = 0; a < 3; ++a) flags += box.periodic[a] ? " pp" : " ff";
  if (box.is_orthogonal()) {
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
  h += "ITEM: ATOMS";
  for (const auto& c : columns) h += " " + c;
  h += "\n";
  impl_->put(h);
}

LammpsDumpWriter::~LammpsDumpWriter() {
  if (!impl_->closed) {
    if (impl_->gz) gzclose(impl_->gz);
    if (impl_->f) std::fclose(impl_->f);
    std::remove(impl_->tmp.c_str());
  }
}

void LammpsDumpWriter::write(const std::string& text) { impl_->put(text); }

void LammpsDumpWriter::close() {
  bool ok = true;
  if (impl_->gz) ok = gzclose(impl_->gz) == Z_OK;
  if (impl_->f) ok = std::fclose(impl_->f) == 0;
  impl_->gz = nullptr;
  impl_->f = nullptr;
  impl_->closed = true;
  if (!ok) {
    std::remove(impl_->tmp.c_str());
    throw IoError(fmt::format("{}: write failed (disk full?)", impl_->path));
  }
  if (std::rename(impl_->tmp.c_str(), impl_->path.c_str()) != 0) {
    std::remove(impl_->tmp.c_str());
    throw IoError(fmt::format("{}: cannot rename into place", impl_->path));
  }
}

}  // namespace mvis
