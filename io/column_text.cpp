#include "io/column_text.h"

#include <fmt/format.h>
#include <tbb/parallel_pipeline.h>
#include <tbb/task_arena.h>

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <exception>
#include <memory>
#include <mutex>
#include <numeric>

#include "io/error.h"
#include "io/progress.h"
#include "io/text_numbers.h"

namespace mvis {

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

int32_t SpeciesRegistry::by_name(const std::string& name) {
  const size_t before = table_.size();
  const int32_t i = table_.intern(name);
  if (table_.size() > before) type_.push_back(-1);
  return i;
}

int32_t SpeciesRegistry::by_type(int64_t t, const std::vector<std::string>& names, const std::string& path) {
  std::string name;
  if (!names.empty()) {
    if (static_cast<size_t>(t) > names.size())
      throw InputError(fmt::format("{}: LAMMPS type {} has no name in --types ({} given)", path, t, names.size()));
    name = names[static_cast<size_t>(t) - 1];
  } else {
    name = fmt::format("type{}", t);
  }
  const size_t before = table_.size();
  const int32_t i = table_.intern(name);
  if (table_.size() > before) type_.push_back(t);
  return i;
}

std::vector<int32_t> SpeciesRegistry::final_order(SpeciesTable& final_table) const {
  std::vector<int32_t> order(table_.size());
  std::iota(order.begin(), order.end(), 0);
  const bool all_typed = std::all_of(type_.begin(), type_.end(), [](int64_t t) { return t >= 0; });
  if (all_typed)
    std::stable_sort(order.begin(), order.end(), [&](int32_t a, int32_t b) { return type_[a] < type_[b]; });
  std::vector<int32_t> remap(table_.size());
  final_table = SpeciesTable();
  for (size_t i = 0; i < order.size(); ++i) {
    remap[order[i]] = static_cast<int32_t>(i);
    final_table.push_back(table_[order[i]]);
  }
  return remap;
}

std::vector<int32_t> SpeciesRegistry::merge(const SpeciesRegistry& later, const std::vector<std::string>& names,
                                             const std::string& path) {
  std::vector<int32_t> map;
  for (size_t i = 0; i < later.table_.size(); ++i)
    map.push_back(later.type_[i] >= 0 ? by_type(later.type_[i], names, path) : by_name(later.table_[i].name));
  return map;
}

std::vector<std::pair<int64_t, std::string>> SpeciesRegistry::entries() const {
  std::vector<std::pair<int64_t, std::string>> e;
  for (size_t i = 0; i < table_.size(); ++i) e.emplace_back(type_[i], table_[i].name);
  return e;
}

SpeciesRegistry SpeciesRegistry::from_entries(const std::vector<std::pair<int64_t, std::string>>& e) {
  SpeciesRegistry r;
  for (const auto& [t, name] : e) {
    const size_t before = r.table_.size();
    r.table_.intern(name);
    if (r.table_.size() > before) r.type_.push_back(t);
  }
  return r;
}

ColumnTextReader::ColumnTextReader(const std::string& path)
    : path_(path), in_(std::make_unique<LineReader>(path)) {}
ColumnTextReader::~ColumnTextReader() = default;
std::string ColumnTextReader::atom_location(uint64_t i) const {
  return fmt::format("{}:{}", path_, body_.first_line + i);
}

namespace {
bool starts_with(std::string_view s, std::string_view p) { return !p.empty() && s.substr(0, p.size()) == p; }
bool parse_bool(std::string_view t, double& v) {
  if (t == "T" || t == "True" || t == "true" || t == "1") v = 1;
  else if (t == "F" || t == "False" || t == "false" || t == "0") v = 0;
  else return false;
  return true;
}
}  // namespace

namespace {

/// Blocks and parsed batches go round and round: reusing them keeps their
/// buffers mapped, where fresh ones would page-fault megabytes a block.
template <class T>
class Pool {
 public:
  T* take() {
    std::lock_guard<std::mutex> g(m_);
    if (free_.empty()) return new T;
    T* t = free_.back().release();
    free_.pop_back();
    return t;
  }
  void give(T* t) {
    std::lock_guard<std::mutex> g(m_);
    free_.emplace_back(t);
  }

 private:
  std::mutex m_;
  std::vector<std::unique_ptr<T>> free_;
};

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

void stream_columns(LineReader& in, const ColumnBody& body, SpeciesRegistry& species, const AtomSink& sink,
                    const std::string& taken) {
  const size_t taken_lines = static_cast<size_t>(std::count(taken.begin(), taken.end(), '\n'));
  bool taken_used = taken_lines == 0;
  const uint64_t total = body.first_atom + body.atoms;
  uint64_t next = body.first_atom;
  const size_t nscal = body.scalar_names.size();
  const Box& box = body.box;
  const bool check_box = body.check_box && !(box.periodic[0] && box.periodic[1] && box.periodic[2]);
  const bool ortho = box.is_orthogonal();
  Vec3 tol;
  for (int a = 0; a < 3; ++a) tol[a] = 1e-5 * norm(box.edges[a]) + 1e-9;
  Vec3 ftol;  // the tolerance in fractions of the edge (per atom it cost a sqrt and a divide)
  for (int a = 0; a < 3; ++a) ftol[a] = tol[a] / norm(box.edges[a]);
  const size_t ncols = body.columns.size();
  const bool scaled = body.scaled;
  const std::string& path_ = body.path;
  const uint64_t first_atom_line_ = body.first_line;
  bool has_element = false, has_type = false;
  for (const auto& c : body.columns) {
    has_element |= c.role == ColumnRole::Element;
    has_type |= c.role == ColumnRole::Type;
  }

  // The common line parsed in one sweep: every column a plain number (or
  // a name) followed by a blank or the newline. Anything else (odd
  // numbers, a wrong column count, a bad value) returns false and takes
  // the general path below, which parses the line again and words the
  // error; the values are the same either way (the same fast decimal
  // path, else from_chars).
  const bool fast_ok = ncols <= 64 && std::none_of(body.columns.begin(), body.columns.end(), [](const ColumnSpec& c) {
    return c.role == ColumnRole::Bool;
  });
  const bool hash = body.hash_comments;
  auto delim = [hash](const char* q) {
    return *q == ' ' || *q == '\t' || *q == '\n' || (*q == '\r' && q[1] == '\n') || (hash && *q == '#');
  };
  auto fast_line = [&](const char*& q, const char* end, double* pos, int64_t& id, int32_t& key, double* sv,
                       std::vector<int64_t>& ltypes, std::vector<std::string>& lnames) -> bool {
    const char* s = q;
    for (size_t c = 0; c < ncols; ++c) {
      while (*s == ' ' || *s == '\t') ++s;
      const ColumnSpec& col = body.columns[c];
      const bool number = col.role == ColumnRole::Pos || col.role == ColumnRole::Scalar ||
                          col.role == ColumnRole::Id || col.role == ColumnRole::Type;
      if (number && *s == '+') ++s;  // as parse_double / parse_int take it
      switch (col.role) {
        case ColumnRole::Pos:
        case ColumnRole::Scalar: {
          double v;
          const char* t = decimal_prefix(s, end, v);
          if (!t || !delim(t)) return false;
          s = t;
          if (col.role == ColumnRole::Pos) pos[col.index] = v;
          else sv[col.index] = v;
          break;
        }
        case ColumnRole::Id:
        case ColumnRole::Type: {
          int64_t v;
          const char* t = int_prefix(s, end, v);
          if (!t || !delim(t)) return false;
          s = t;
          if (col.role == ColumnRole::Id) {
            id = v;
          } else {
            if (v < 1) return false;
            if (col.index >= 0) sv[col.index] = static_cast<double>(v);
            auto it = std::find(ltypes.begin(), ltypes.end(), v);
            key = static_cast<int32_t>(it - ltypes.begin());
            if (it == ltypes.end()) ltypes.push_back(v);
          }
          break;
        }
        default: {  // a name, or a skipped column
          const char* t = s;
          while (!delim(t)) ++t;
          if (t == s) return false;
          if (col.role == ColumnRole::Element) {
            const std::string_view name(s, static_cast<size_t>(t - s));
            auto it = std::find(lnames.begin(), lnames.end(), name);
            key = static_cast<int32_t>(it - lnames.begin());
            if (it == lnames.end()) lnames.emplace_back(name);
          }
          s = t;
          break;
        }
      }
    }
    while (*s == ' ' || *s == '\t') ++s;
    if (hash && *s == '#')
      while (*s != '\n') ++s;
    if (*s == '\r' && s[1] == '\n') ++s;
    if (*s != '\n') return false;
    q = s + 1;
    return true;
  };
  Pool<Block> blocks;
  Pool<Parsed> parsed;
  auto parse = [&](Block* blk) -> Parsed* {
    Parsed* out = parsed.take();
    out->error.clear();
    out->io_error = out->unterminated = false;
    out->local_names.clear();
    out->local_types.clear();
    out->first = blk->first;
    if (!blk->error.empty()) {
      out->error = blk->error;
      out->io_error = blk->io_error;
      return out;
    }
    out->unterminated = blk->unterminated;
    out->last_line = first_atom_line_ + blk->first + blk->lines - 1;
    AtomBatch& b = out->batch;
    if (b.scalar_names != body.scalar_names) b.scalar_names = body.scalar_names;
    b.scalars.resize(nscal);
    b.clear();
    b.reserve(blk->lines);
    std::vector<int64_t>& ltypes = out->local_types;
    std::vector<std::string>& lnames = out->local_names;
    const char* p = blk->text.data();
    const char* end = p + blk->text.size();
    uint64_t idx = blk->first;
    std::string_view tok[64];
    std::vector<std::string_view> big;
    double sv[64];
    for (; p < end; ++idx) {
      if (fast_ok) {
        double fpos[3] = {0, 0, 0};
        int64_t fid = static_cast<int64_t>(idx) + 1;
        int32_t fkey = 0;
        const char* q = p;
        if (fast_line(q, end, fpos, fid, fkey, sv, ltypes, lnames)) {
          Vec3 r{fpos[0], fpos[1], fpos[2]};
          if (scaled) r = box.to_cartesian(r);
          bool inside = true;
          if (check_box) {
            Vec3 f = ortho ? Vec3{(r[0] - box.origin[0]) / box.edges[0][0],
                                  (r[1] - box.origin[1]) / box.edges[1][1],
                                  (r[2] - box.origin[2]) / box.edges[2][2]}
                           : box.to_fractional(r);
            for (int a = 0; a < 3; ++a)
              inside &= box.periodic[a] || !(f[a] < -ftol[a] || f[a] > 1 + ftol[a]);
          }
          if (inside) {  // else the general path words the error
            for (size_t c = 0; c < ncols; ++c)
              if (body.columns[c].index >= 0 &&
                  (body.columns[c].role == ColumnRole::Scalar || body.columns[c].role == ColumnRole::Type))
                b.scalars[body.columns[c].index].push_back(sv[body.columns[c].index]);
            b.position.push_back(r[0]);
            b.position.push_back(r[1]);
            b.position.push_back(r[2]);
            b.id.push_back(fid);
            b.species.push_back(fkey);
            p = q;
            continue;
          }
        }
      }
      const char* const ls = p;  // start of the line; the block ends with '\n'
      const uint64_t lineno = first_atom_line_ + idx;
      // Tokenize up to the newline in one sweep (no separate search for it);
      // a '\r' before the newline is not part of the line.
      size_t nt = 0;
      std::string_view* toks = tok;
      if (ncols > 64) {
        const char* nl = static_cast<const char*>(std::memchr(p, '\n', static_cast<size_t>(end - p)));
        std::string_view line(p, static_cast<size_t>(nl - p));
        p = nl + 1;
        if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
        if (hash) line = line.substr(0, line.find('#'));
        big = split_ws(line);
        toks = big.data();
        nt = big.size();
      } else {
        for (;;) {
          while (*p == ' ' || *p == '\t') ++p;
          if (hash && *p == '#')  // a trailing comment: the rest of the line
            while (*p != '\n') ++p;
          if (*p == '\n') break;
          const char* ts = p;
          while (*p != ' ' && *p != '\t' && *p != '\n' && !(hash && *p == '#')) ++p;
          const char* te = (*p == '\n' && p[-1] == '\r') ? p - 1 : p;
          if (te == ts) continue;  // the lone '\r' before the newline
          if (nt == 64) {
            ++nt;
            p = static_cast<const char*>(std::memchr(p, '\n', static_cast<size_t>(end - p)));
            break;
          }
          toks[nt++] = std::string_view(ts, static_cast<size_t>(te - ts));
        }
        ++p;  // past the newline
      }
      auto line_text = [&] {
        std::string_view line(ls, static_cast<size_t>(p - 1 - ls));
        if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
        return line;
      };
      if (nt != ncols) {
        if (nt > 0 && starts_with(toks[0], body.end_marker))
          out->error = fmt::format("{}:{}: found '{}' after {} atom lines, but {} says {}", path_, lineno,
                                   std::string(line_text().substr(0, 40)), idx, body.count_what, total);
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
        const ColumnSpec& col = body.columns[c];
        const std::string_view t = toks[c];
        switch (col.role) {
          case ColumnRole::Id:
            if (!parse_int(t, id)) {
              out->error = fmt::format("{}:{}: column 'id': '{}' is not an integer", path_, lineno, t);
              return out;
            }
            break;
          case ColumnRole::Type: {
            int64_t ty = 0;
            if (!parse_int(t, ty) || ty < 1) {
              out->error = fmt::format("{}:{}: column 'type': '{}' is not a positive integer", path_,
                                       lineno, t);
              return out;
            }
            auto it = std::find(ltypes.begin(), ltypes.end(), ty);
            key = static_cast<int32_t>(it - ltypes.begin());
            if (it == ltypes.end()) ltypes.push_back(ty);
            if (col.index >= 0) b.scalars[col.index].push_back(static_cast<double>(ty));
            break;
          }
          case ColumnRole::Element: {
            auto it = std::find(lnames.begin(), lnames.end(), t);
            key = static_cast<int32_t>(it - lnames.begin());
            if (it == lnames.end()) lnames.emplace_back(t);
            break;
          }
          case ColumnRole::Skip:
            break;
          case ColumnRole::Bool: {
            double v;
            if (!parse_bool(t, v)) {
              out->error = fmt::format("{}:{}: column '{}': '{}' is not T or F", path_, lineno, col.name, t);
              return out;
            }
            b.scalars[col.index].push_back(v);
            break;
          }
          case ColumnRole::Pos:
          case ColumnRole::Scalar: {
            double v;
            if (!parse_double(t, v) || !std::isfinite(v)) {
              out->error = fmt::format("{}:{}: column '{}': '{}' is not a finite number", path_,
                                       lineno, col.name, t);
              return out;
            }
            if (col.role == ColumnRole::Pos) pos[col.index] = v;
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
          if (!box.periodic[a] && (f[a] < -ftol[a] || f[a] > 1 + ftol[a])) {
            out->error = fmt::format(
                "{}:{}: atom {} lies outside the non-periodic box along {} ({} not in [{}, {}])",
                path_, lineno, id, "xyz"[a], r[a], box.origin[a],
                box.origin[a] + box.edges[0][a] + box.edges[1][a] + box.edges[2][a]);
            return out;
          }
        }
      }
      b.position.push_back(r[0]);
      b.position.push_back(r[1]);
      b.position.push_back(r[2]);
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
    if (has_element) {
      for (const auto& n : pb->local_names) map.push_back(species.by_name(n));
    } else if (has_type) {
      for (int64_t t : pb->local_types) map.push_back(species.by_type(t, body.type_names, path_));
    } else if (body.default_species == "type1") {
      map.push_back(species.by_type(1, body.type_names, path_));
    } else {
      map.push_back(species.by_name(body.default_species));
    }
    for (auto& s : pb->batch.species) s = map[s];
    if (pb->unterminated)
      warn(fmt::format("{}:{}: the file ends without a newline; the last atom line may be truncated",
                       path_, pb->last_line));
    sink(pb->batch, pb->first);
  };

  const size_t tokens = std::max(4, 2 * tbb::this_task_arena::max_concurrency());
  std::atomic<bool> failed{false};
  const size_t block_lines = std::max<size_t>(1, body.block_lines);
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
                                       Block* blk = blocks.take();
                                       blk->error.clear();
                                       blk->io_error = blk->unterminated = false;
                                       blk->lines = 0;
                                       blk->first = next;
                                       const size_t want = static_cast<size_t>(
                                           std::min<uint64_t>(block_lines, total - next));
                                       try {
                                         if (!taken_used) {
                                           taken_used = true;
                                           std::string rest;
                                           const size_t got = want > taken_lines
                                               ? in.take_lines(want - taken_lines, 64u << 20, rest) : 0;
                                           blk->text = taken + rest;
                                           blk->lines = std::min<size_t>(want, taken_lines) + got;
                                         } else {
                                           blk->lines = in.take_lines(want, 64u << 20, blk->text);
                                         }
                                         blk->unterminated = in.last_take_unterminated();
                                       } catch (const IoError& e) {
                                         blk->error = e.what();
                                         blk->io_error = true;
                                       } catch (const Error& e) {
                                         blk->error = e.what();
                                       }
                                       if (blk->lines == 0 && blk->error.empty())
                                         blk->error = fmt::format(
                                             "{}:{}: truncated: {} says {}, but the "
                                             "file ends after {} atom lines",
                                             path_, in.line_number() + 1, body.count_what, total, next);
                                       if (!blk->error.empty()) failed = true;
                                       next += blk->lines;
                                       return blk;
                                     }) &
          tbb::make_filter<Block*, Parsed*>(tbb::filter_mode::parallel,
                                            [&](Block* blk) {
                                              Parsed* pb = parse(blk);
                                              blocks.give(blk);
                                              return pb;
                                            }) &
          tbb::make_filter<Parsed*, void>(tbb::filter_mode::serial_in_order, [&](Parsed* pb) {
            // Nothing may throw out of the pipeline: blocks in flight would
            // leak. The first failure (in file order) is kept and rethrown.
            if (!pending_error) {
              try {
                deliver(pb);
              } catch (...) {
                pending_error = std::current_exception();
                failed = true;
              }
            }
            parsed.give(pb);
          }));
  if (pending_error) std::rethrow_exception(pending_error);
}

// ---------------------------------------------------------------- shares (mpirun import)

namespace {

/// A share's file: records 'B' (first atom, count, positions, ids,
/// species, scalars) then 'E' (the offset after the share's last line and
/// its species); its last 8 bytes say where 'E' starts.
class PartFile {
 public:
  PartFile(const std::string& path, const char* mode) : path_(path), f_(std::fopen(path.c_str(), mode)) {
    if (!f_) throw IoError(fmt::format("{}: cannot open: {}", path, std::strerror(errno)));
  }
  ~PartFile() {
    if (f_) std::fclose(f_);
  }
  PartFile(const PartFile&) = delete;
  PartFile& operator=(const PartFile&) = delete;
  void put(const void* p, size_t n) {
    if (n && std::fwrite(p, 1, n, f_) != n) throw IoError(fmt::format("{}: write failed: {}", path_, std::strerror(errno)));
  }
  template <class T>
  void put(const std::vector<T>& v) {
    put(v.data(), v.size() * sizeof(T));
  }
  void put64(uint64_t v) { put(&v, 8); }
  void get(void* p, size_t n) {
    if (n && std::fread(p, 1, n, f_) != n) throw IoError(fmt::format("{}: truncated share file", path_));
  }
  template <class T>
  void get(std::vector<T>& v, size_t n) {
    v.resize(n);
    get(v.data(), n * sizeof(T));
  }
  uint64_t get64() {
    uint64_t v = 0;
    get(&v, 8);
    return v;
  }
  uint64_t tell() const { return static_cast<uint64_t>(std::ftell(f_)); }
  void seek(long at, int whence) {
    if (std::fseek(f_, at, whence) != 0) throw IoError(fmt::format("{}: seek failed", path_));
  }
  void close() {
    const bool ok = std::fclose(f_) == 0;
    f_ = nullptr;
    if (!ok) throw IoError(fmt::format("{}: write failed: {}", path_, std::strerror(errno)));
  }

 private:
  std::string path_;
  std::FILE* f_;
};

}  // namespace

std::pair<uint64_t, uint64_t> ColumnTextReader::share(int k, int n) {
  if (last_share_[0] == uint64_t(k) && last_share_[1] == uint64_t(n)) return {last_share_[2], last_share_[3]};
  if (body_offset_ == UINT64_MAX) body_offset_ = in_->offset();  // before any atom line is read
  const uint64_t S = body_offset_, F = file_size(), L = F - S;
  auto at = [&](int j) { return S + L / uint64_t(n) * uint64_t(j) + L % uint64_t(n) * uint64_t(j) / uint64_t(n); };
  const uint64_t b = at(k), e = at(k + 1);
  // a line starts at S and after each newline before the last byte; share
  // k holds those in [b, e)
  uint64_t lines = k == 0 && S < F ? 1 : 0, first = k == 0 ? S : e;
  const uint64_t from = k == 0 ? S : std::max(b - 1, S), to = std::min(e, F) - (e > 0 ? 1 : 0);
  const int fd = ::open(path_.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) throw IoError(fmt::format("{}: cannot open: {}", path_, std::strerror(errno)));
  std::vector<char> buf(4u << 20);
  for (uint64_t p = from; p < to;) {
    const ssize_t got = ::pread(fd, buf.data(), std::min<uint64_t>(buf.size(), to - p), static_cast<off_t>(p));
    if (got <= 0) {
      ::close(fd);
      throw IoError(fmt::format("{}: read failed at byte {}", path_, p));
    }
    for (const char* q = buf.data(); (q = static_cast<const char*>(std::memchr(q, '\n', size_t(buf.data() + got - q))));
         ++q) {
      if (lines == 0 && k > 0) first = p + uint64_t(q - buf.data()) + 1;
      ++lines;
    }
    p += uint64_t(got);
  }
  ::close(fd);
  last_share_ = {uint64_t(k), uint64_t(n), first, lines};
  return {first, lines};
}

uint64_t ColumnTextReader::count_share_lines(int k, int n) { return share(k, n).second; }

void ColumnTextReader::write_share(int k, int n, uint64_t first_atom, uint64_t lines, const std::string& file) {
  const auto [start, count] = share(k, n);
  MVIS_CHECK(lines <= count);
  PartFile out(file, "wb");
  uint64_t end = start;
  SpeciesRegistry local;
  if (lines > 0) {
    in_->seek(start, body_.first_line + first_atom - 1);
    ColumnBody b = body_;
    b.atoms = lines;
    b.first_atom = first_atom;
    stream_columns(*in_, b, local, [&](const AtomBatch& batch, uint64_t first) {
      out.put("B", 1);
      out.put64(first);
      out.put64(batch.size());
      out.put(batch.position);
      out.put(batch.id);
      out.put(batch.species);
      for (const auto& sc : batch.scalars) out.put(sc);
    });
    end = in_->offset();
  }
  const uint64_t footer = out.tell();
  out.put("E", 1);
  out.put64(end);
  const auto species = local.entries();
  out.put64(species.size());
  for (const auto& [t, name] : species) {
    out.put(&t, 8);
    out.put64(name.size());
    out.put(name.data(), name.size());
  }
  out.put64(footer);
  out.close();
}

std::vector<int32_t> ColumnTextReader::merge_share_species(const std::vector<std::pair<int64_t, std::string>>& later) {
  return species_.merge(SpeciesRegistry::from_entries(later), body_.type_names, path_);
}

void ColumnTextReader::stream_body(const AtomSink& sink) {
  if (own_share_.k >= 0) {
    const OwnShare& o = own_share_;
    const uint64_t start = share(o.k, o.n).first;
    if (o.k > 0) species_ = SpeciesRegistry{};
    if (o.lines > 0) {
      in_->seek(start, body_.first_line + o.first_atom - 1);
      ColumnBody b = body_;
      b.atoms = o.lines;
      b.first_atom = o.first_atom;
      stream_columns(*in_, b, species_, sink);
    }
    // what follows the frame is checked (by the caller) on the share
    // where the frame ends; after any other share nothing follows
    if (!(o.lines > 0 && o.first_atom + o.lines == body_.atoms)) in_->seek(file_size(), 0);
    return;
  }
  if (!parts_) {
    stream_columns(*in_, body_, species_, sink);
    return;
  }
  ColumnBody own = body_;
  own.atoms = parts_->own_lines;
  if (own.atoms > 0) stream_columns(*in_, own, species_, sink);
  parts_->wait();
  uint64_t end = in_->offset(), next = own.atoms;
  const size_t nscal = body_.scalar_names.size();
  AtomBatch b;
  b.scalar_names = body_.scalar_names;
  for (const std::string& file : parts_->files) {
    PartFile in(file, "rb");
    in.seek(-8, SEEK_END);
    in.seek(static_cast<long>(in.get64()), SEEK_SET);
    char tag = 0;
    in.get(&tag, 1);
    MVIS_CHECK(tag == 'E');
    const uint64_t share_end = in.get64();
    std::vector<std::pair<int64_t, std::string>> entries(in.get64());
    for (auto& [t, name] : entries) {
      in.get(&t, 8);
      name.resize(in.get64());
      in.get(name.data(), name.size());
    }
    // the share's species as if met here, in its order
    const std::vector<int32_t> map = species_.merge(SpeciesRegistry::from_entries(entries), body_.type_names, path_);
    in.seek(0, SEEK_SET);
    bool had = false;  // lines of the frame: the frame ends where they end
    for (in.get(&tag, 1); tag == 'B'; in.get(&tag, 1)) {
      had = true;
      const uint64_t first = in.get64(), m = in.get64();
      MVIS_CHECK(first == next);
      in.get(b.position, 3 * m);
      in.get(b.id, m);
      in.get(b.species, m);
      b.scalars.resize(nscal);
      for (auto& sc : b.scalars) in.get(sc, m);
      for (auto& sp : b.species) sp = map.at(static_cast<size_t>(sp));
      sink(b, first);
      next += m;
    }
    if (had) end = share_end;
  }
  MVIS_CHECK(next == body_.atoms);
  in_->seek(end, body_.first_line + body_.atoms - 1);
}

}  // namespace mvis
