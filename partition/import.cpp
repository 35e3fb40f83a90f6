#include "partition/import.h"

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <sys/stat.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_sort.h>
#include <tbb/task_arena.h>
#include <unistd.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <memory>
#include <mutex>
#include <numeric>
#include <type_traits>

#include "io/column_text.h"
#include "io/error.h"
#include "io/json.h"
#include "io/progress.h"
#include "io/species.h"
#include "io/store.h"
#include "partition/layout.h"
#include "partition/spill.h"
#include "stream/brick_pipeline.h"
#include "stream/comm.h"

namespace mvis {

namespace {

std::string dir_of(const std::string& p) {
  auto s = p.find_last_of('/');
  return s == std::string::npos ? "." : (s == 0 ? "/" : p.substr(0, s));
}

std::string base_of(const std::string& p) {
  auto s = p.find_last_of('/');
  return s == std::string::npos ? p : p.substr(s + 1);
}

uint64_t spread21(uint64_t v) {
  v &= 0x1fffff;
  v = (v | v << 32) & 0x1f00000000ffffULL;
  v = (v | v << 16) & 0x1f0000ff0000ffULL;
  v = (v | v << 8) & 0x100f00f00f00f00fULL;
  v = (v | v << 4) & 0x10c30c30c30c30c3ULL;
  v = (v | v << 2) & 0x1249249249249249ULL;
  return v;
}

bool entry_less(const MortonEntry& x, const MortonEntry& y) {
  return x.key != y.key ? x.key < y.key : x.id < y.id;
}

}  // namespace

void sort_morton(MortonEntry* a, size_t n, std::vector<MortonEntry>& tmp) {
  if (n < 64) {
    std::sort(a, a + n, entry_less);
    return;
  }
  // Bucket on the top bits (a bucket per ~8 entries), then sort each
  // bucket on its own; buckets are key ranges in order, so the result is
  // the full sort's.
  const int bits = std::clamp(static_cast<int>(std::bit_width(n)) - 3, 1, 16);
  const int shift = 64 - bits;
  const size_t nbk = size_t{1} << bits;
  std::vector<uint32_t> start(nbk + 1, 0);
  for (size_t i = 0; i < n; ++i) ++start[(a[i].key >> shift) + 1];
  for (size_t k = 0; k < nbk; ++k) start[k + 1] += start[k];
  tmp.resize(n);
  {
    std::vector<uint32_t> at(start.begin(), start.end() - 1);
    for (size_t i = 0; i < n; ++i) tmp[at[a[i].key >> shift]++] = a[i];
  }
  for (size_t k = 0; k < nbk; ++k) {
    MortonEntry* b = tmp.data() + start[k];
    const size_t m = start[k + 1] - start[k];
    if (m > 32) {
      std::sort(b, b + m, entry_less);
      continue;
    }
    for (size_t i = 1; i < m; ++i) {
      const MortonEntry x = b[i];
      size_t j = i;
      for (; j > 0 && entry_less(x, b[j - 1]); --j) b[j] = b[j - 1];
      b[j] = x;
    }
  }
  std::copy(tmp.begin(), tmp.begin() + static_cast<std::ptrdiff_t>(n), a);
}

uint64_t morton_key(const Vec3& p, const Vec3& lo, const Vec3& hi) {
  uint64_t key = 0;
  for (int a = 0; a < 3; ++a) {
    const double ext = hi[a] - lo[a];
    double f = ext > 0 ? (p[a] - lo[a]) / ext : 0.0;
    f = std::clamp(f, 0.0, 1.0);
    const uint64_t q = std::min<uint64_t>(static_cast<uint64_t>(f * 2097152.0), 2097151);
    key |= spread21(q) << a;
  }
  return key;
}

namespace {

constexpr size_t kSlices = 16;  // fixed split of a batch or scan chunk for the parallel loops
constexpr uint64_t kNone = std::numeric_limits<uint64_t>::max();

/// Parameters first, before any heavy work.
void check_options(const ImportOptions& opt) {
  if (opt.brick_atoms < 16)
    throw UsageError(fmt::format("--brick-atoms must be at least 16, got {}", opt.brick_atoms));
  if (opt.mem_bytes < (32u << 20))
    throw UsageError(fmt::format("--mem must be at least 32M, got {}", format_bytes(opt.mem_bytes)));
  struct stat st {};
  if (::stat(opt.output.c_str(), &st) == 0 && !opt.force)
    throw UsageError(fmt::format("{}: exists; pass --force to overwrite it", opt.output));
  if (::access(opt.input.c_str(), F_OK) != 0) throw IoError(fmt::format("{}: no such file", opt.input));
  const std::string outdir = dir_of(opt.output);
  if (::access(outdir.c_str(), W_OK) != 0)
    throw IoError(fmt::format("{}: output directory '{}' is missing or not writable", opt.output, outdir));
}

/// What the import holds in memory, from --mem. A round holds its records
/// (R bytes an atom, within half the budget). Each thread sorting a brick
/// holds its sort keys and their scratch (2 x 16 bytes an atom) and, when
/// the spill is in memory, the brick's gathered records (R); each brick
/// between compute and write holds the struct-of-arrays copy the store
/// takes (at most R).
struct MemoryPlan {
  size_t record = 0;  ///< R
  uint64_t round_budget = 0;
  size_t threads = 1;
  size_t in_flight = 1;    ///< bricks between load and write: one per thread
  bool in_memory = false;  ///< the spill stays in memory

  MemoryPlan(const ImportOptions& opt, size_t record_bytes) : record(record_bytes), round_budget(opt.mem_bytes / 2) {
    threads = static_cast<size_t>(std::max(1, tbb::this_task_arena::max_concurrency()));
    in_flight = threads;
  }
  uint64_t in_flight_bytes(uint64_t brick_atoms, bool spill_in_memory) const {
    const uint64_t per_thread = 2 * sizeof(MortonEntry) + (spill_in_memory ? record : 0);
    return brick_atoms * (threads * per_thread + in_flight * record);
  }
  uint64_t in_flight_bytes(uint64_t brick_atoms) const { return in_flight_bytes(brick_atoms, in_memory); }
  /// Throws when one brick of `brick_atoms` in a round plus the bricks in
  /// flight exceed the round budget; `what` names the cause for the message.
  void check_brick(uint64_t brick_atoms, const ImportOptions& opt, const std::string& what) const {
    const uint64_t need = brick_atoms * record + in_flight_bytes(brick_atoms);
    if (need > round_budget)
      throw UsageError(fmt::format("{} needs about {} with {} threads, more than --mem {} allows; "
                                   "lower --brick-atoms or --threads, or raise --mem",
                                   what, format_bytes(double(need)), threads, format_bytes(opt.mem_bytes)));
  }
  /// Inputs whose records and a 4-byte index fit three quarters of the
  /// budget never touch the disk (the last quarter is for what this does
  /// not count: the store's chunk buffers, the parser's blocks, the
  /// histogram); they are sorted in place in one round.
  bool fits_in_memory(uint64_t atoms, const ImportOptions& opt) const {
    return atoms < (uint64_t{1} << 32) &&
           atoms * (record + 4) + in_flight_bytes(opt.brick_atoms, true) <= opt.mem_bytes / 4 * 3;
  }
};

/// The range of the occupancy histogram. It spans the cell from the header,
/// so pass 1 can fill it; atoms outside the cell (unwrapped coordinates)
/// land in the edge cells. An input without a cell (plain XYZ) is read once
/// more for its bounds.
Bounds3 histogram_range(const ImportOptions& opt, const SampleHeader& hdr) {
  Bounds3 r;
  if (hdr.box.defined) {
    for (int c = 0; c < 8; ++c) r.extend(hdr.box.to_cartesian({double(c & 1), double((c >> 1) & 1), double((c >> 2) & 1)}));
    return r;
  }
  auto pre = open_reader(opt.input, opt.read);
  Progress prog("import: bounds of " + base_of(opt.input), hdr.atoms, "atoms");
  pre->stream([&](const AtomBatch& b, uint64_t first) {
    for (size_t i = 0; i < b.size(); ++i) r.extend({b.position[3 * i], b.position[3 * i + 1], b.position[3 * i + 2]});
    prog.update(first + b.size());
  });
  prog.finish();
  return r;
}

/// The duplicate-id check. Ids in [0, cap) are checked with a bitmap as
/// they stream by in pass 1; any other id sends the whole check to a
/// hash-partitioned sort of the spill. Either way the duplicate reported is
/// the one whose second occurrence comes first in the input, whatever the
/// thread count.
class IdCheck {
 public:
  explicit IdCheck(uint64_t cap) : cap_(cap) {}
  /// Atom `index` of the input has `id`; called in input order.
  void add(int64_t id, uint64_t index) {
    if (!bitmap_ok_) return;
    if (id < 0 || static_cast<uint64_t>(id) >= cap_) {
      bitmap_ok_ = false;
      bitmap_ = {};
      return;
    }
    const uint64_t k = static_cast<uint64_t>(id);
    if ((k >> 6) >= bitmap_.size()) bitmap_.resize(std::max((k >> 6) + 1, bitmap_.size() * 3 / 2), 0);
    uint64_t& w = bitmap_[k >> 6];
    const uint64_t bit = uint64_t{1} << (k & 63);
    if ((w & bit) && second_ == kNone) {
      dup_ = id;
      second_ = index;
    }
    w |= bit;
  }
  /// After pass 1. @throws InputError naming both atoms of the duplicate.
  void finish(const Spill& spill, const SpillLayout& lay, uint64_t n, uint64_t mem_bytes, const AtomReader& reader) {
    bitmap_ = {};
    const size_t R = lay.bytes();
    const size_t chunk = std::max<size_t>(1024, (16u << 20) / R);
    if (!bitmap_ok_) {
      // Hash-partition the ids into parts that fit a quarter of the budget
      // and sort each.
      const uint64_t per_part = std::max<uint64_t>(1, (mem_bytes / 4) / 16);
      const uint64_t parts = (n + per_part - 1) / per_part;
      for (uint64_t part = 0; part < parts; ++part) {
        std::vector<std::pair<int64_t, uint64_t>> ids;
        spill.scan(R, chunk, [&](const unsigned char* p, size_t m, uint64_t first) {
          for (size_t i = 0; i < m; ++i) {
            const SpillRecord r{p + i * R};
            const int64_t id = r.id();
            if ((static_cast<uint64_t>(id) * 0x9E3779B97F4A7C15ULL >> 32) % parts == part)
              ids.push_back({id, r.input_index(lay, first + i)});
          }
        });
        tbb::parallel_sort(ids.begin(), ids.end());
        for (size_t i = 1; i < ids.size(); ++i)
          if (ids[i].first == ids[i - 1].first && ids[i].second < second_) {
            dup_ = ids[i].first;
            second_ = ids[i].second;
          }
      }
    }
    if (second_ == kNone) return;
    uint64_t first_seen = 0;
    bool found = false;
    spill.scan(R, chunk, [&](const unsigned char* p, size_t m, uint64_t first) {
      for (size_t i = 0; i < m && !found; ++i)
        if (SpillRecord{p + i * R}.id() == dup_) {
          first_seen = SpillRecord{p + i * R}.input_index(lay, first + i);
          found = true;
        }
    });
    throw InputError(fmt::format("{}: duplicate atom id {} (first at {})", reader.atom_location(second_), dup_,
                                 reader.atom_location(first_seen)));
  }

 private:
  uint64_t cap_;
  std::vector<uint64_t> bitmap_;
  bool bitmap_ok_ = true;
  int64_t dup_ = 0;
  uint64_t second_ = kNone;  ///< input index of the duplicate's second occurrence
};

/// The cell from the header must span a volume and be right-handed
/// (a . (b x c) > 0): the wrapping, the histogram and every later stage
/// work in its fractional coordinates. "Zero" is relative to the edge
/// lengths, so a cell flattened to rounding error counts too.
void check_cell(const ImportOptions& opt, const Box& box) {
  if (!box.defined) return;
  const double v = det(box.edges);
  const double scale = norm(box.edges[0]) * norm(box.edges[1]) * norm(box.edges[2]);
  if (!(std::abs(v) > 1e-12 * scale))
    throw InputError(fmt::format("{}: the cell has zero volume (edges a = {}, b = {}, c = {})", opt.input,
                                 box.edges[0], box.edges[1], box.edges[2]));
  if (v < 0)
    throw InputError(fmt::format("{}: the cell is left-handed (a . (b x c) = {:.6g} < 0; edges a = {}, b = {}, "
                                 "c = {}); swap two cell vectors",
                                 opt.input, v, box.edges[0], box.edges[1], box.edges[2]));
}

struct ParseResult {
  Bounds3 bounds;        ///< of the atoms kept, after wrapping
  Bounds3 all;           ///< of every atom, masked ones too (only with `all_bounds`; for a sample without a cell)
  uint64_t masked = 0;   ///< atoms left out by --mask
  uint64_t wrapped = 0;  ///< atoms moved into the periodic cell
};

/// Pass 1: parses the input into spill records (positions, id, species,
/// histogram cell, scalars), filling the histogram, the bounds and the id
/// check on the way. Atoms outside the cell along a periodic axis are
/// wrapped into it first (Box::wrap, a function of the atom alone), so the
/// records, the bounds and the histogram see only wrapped positions.
ParseResult parse_into_spill(AtomReader& reader, const ImportOptions& opt, const SpillLayout& lay, Histogram& hist,
                             Spill& spill, IdCheck& ids, bool all_bounds = false) {
  ParseResult res;
  const size_t R = lay.bytes();
  const bool with_values = !opt.species_values.empty();
  const size_t nsrc = reader.header().scalar_names.size();
  const Box& box = reader.header().box;
  const bool wraps = box.defined && (box.periodic[0] || box.periodic[1] || box.periodic[2]);
  Progress prog("import: reading " + base_of(opt.input), reader.header().atoms, "atoms");
  // Per raw species: masked? which value?
  std::vector<int8_t> masked;
  std::vector<double> value;
  std::vector<size_t> slot;
  std::vector<uint32_t> cells;
  reader.stream([&](const AtomBatch& b, uint64_t first) {
    const SpeciesTable& st = reader.species();
    while (masked.size() < st.size()) {
      const std::string& name = st[masked.size()].name;
      masked.push_back(std::find(opt.mask.begin(), opt.mask.end(), name) != opt.mask.end());
      double v = 0;
      for (const auto& [sp, x] : opt.species_values)
        if (Species::from_name(sp).name == name) v = x;
      value.push_back(v);
    }
    const size_t m = b.size();
    // Where each kept atom's record goes (masked atoms get none).
    size_t kept = m;
    if (!opt.mask.empty()) {
      slot.resize(m);
      kept = 0;
      for (size_t i = 0; i < m; ++i) slot[i] = masked[static_cast<size_t>(b.species[i])] ? SIZE_MAX : kept++;
    }
    res.masked += m - kept;
    unsigned char* out = spill.reserve(kept * R);
    cells.resize(m);
    // Packing, the histogram cell and the bounds are per atom: in parallel
    // over fixed slices. The bounds of the slices are joined in slice
    // order, so a tie (0 and -0) resolves as a file-order scan would.
    const size_t per = (m + kSlices - 1) / kSlices;
    std::array<Bounds3, kSlices> sb, sa;
    std::array<uint64_t, kSlices> sw{};
    tbb::parallel_for(size_t(0), kSlices, [&](size_t sl) {
      Bounds3 bb, ba;
      uint64_t moved = 0;
      const size_t i1 = std::min(m, (sl + 1) * per);
      for (size_t i = sl * per; i < i1; ++i) {
        if (all_bounds) ba.extend({b.position[3 * i], b.position[3 * i + 1], b.position[3 * i + 2]});
        const size_t at = opt.mask.empty() ? i : slot[i];
        if (at == SIZE_MAX) continue;
        unsigned char* p = out + at * R;
        Vec3 q{b.position[3 * i], b.position[3 * i + 1], b.position[3 * i + 2]};
        if (wraps) moved += box.wrap(q);
        const uint32_t cell = static_cast<uint32_t>(hist.cell(q));
        cells[i] = cell;
        bb.extend(q);
        std::memcpy(p, q.data(), 24);
        std::memcpy(p + 24, &b.id[i], 8);
        std::memcpy(p + 32, &b.species[i], 4);
        std::memcpy(p + 36, &cell, 4);
        for (size_t k = 0; k < nsrc; ++k) std::memcpy(p + 40 + 8 * k, &b.scalars[k][i], 8);
        if (with_values) std::memcpy(p + 40 + 8 * nsrc, &value[static_cast<size_t>(b.species[i])], 8);
        if (lay.file_index) {
          const uint64_t fi = first + i;
          std::memcpy(p + 40 + 8 * lay.nscalars, &fi, 8);
        }
      }
      sb[sl] = bb;
      sa[sl] = ba;
      sw[sl] = moved;
    });
    for (const Bounds3& bb : sb) res.bounds.extend(bb);
    for (const Bounds3& ba : sa) res.all.extend(ba);
    for (uint64_t w : sw) res.wrapped += w;
    // Counting and the id check are cheap and stay in file order.
    for (size_t i = 0; i < m; ++i) {
      if (!opt.mask.empty() && slot[i] == SIZE_MAX) continue;
      hist.add_cell(cells[i]);
      ids.add(b.id[i], first + i);
    }
    spill.append_reserved(kept * R);
    prog.update(first + m);
  });
  prog.finish();
  return res;
}

void warn_wrapped(const ImportOptions& opt, const Box& box, uint64_t wrapped) {
  if (!wrapped) return;
  std::string axes;
  for (int a = 0; a < 3; ++a)
    if (box.periodic[a]) axes += "xyz"[a];
  warn(fmt::format("{}: wrapped {} atom{} outside the periodic cell back into it (along {})", opt.input, wrapped,
                   wrapped == 1 ? "" : "s", axes));
}

/// The species of the store: the reader's order, without masked species.
/// `remap` takes a raw species index to its final one.
SpeciesTable final_species(const AtomReader& reader, const ImportOptions& opt, std::vector<int32_t>& remap,
                           bool warnings = true) {
  SpeciesTable species, all;
  remap = reader.final_species_order(all);
  std::vector<int32_t> keep(all.size(), -1);
  for (size_t i = 0; i < all.size(); ++i)
    if (std::find(opt.mask.begin(), opt.mask.end(), all[i].name) == opt.mask.end()) {
      keep[i] = static_cast<int32_t>(species.size());
      species.push_back(all[i]);
    }
  for (auto& r : remap) r = keep[static_cast<size_t>(r)];
  if (!warnings) return species;
  for (const auto& m : opt.mask)
    if (!all.find(Species::from_name(m).name))
      warn(fmt::format("--mask: species '{}' does not occur in {}", m, opt.input));
  for (const auto& [sp, v] : opt.species_values)
    if (!all.find(Species::from_name(sp).name))
      warn(fmt::format("--scalar: species '{}' does not occur in {}", sp, opt.input));
  return species;
}

/// The brick table of a layout: regions, counts and offsets (the atom
/// bounds are filled as the bricks are written).
std::vector<BrickInfo> brick_table(const BrickLayout& layout, const Bounds3& bounds, uint64_t atoms) {
  std::vector<BrickInfo> bricks(layout.size());
  // an empty brick keeps the sample's bounds inverted, lo > hi
  for (auto& b : bricks) b.atoms = Bounds3(bounds.hi, bounds.lo);
  uint64_t off = 0;
  for (size_t b = 0; b < bricks.size(); ++b) {
    bricks[b].region = layout.regions()[b];
    bricks[b].count = layout.counts()[b];
    bricks[b].offset = off;
    off += bricks[b].count;
  }
  MVIS_CHECK(off == atoms);
  return bricks;
}

StoreMeta store_meta(const ImportOptions& opt, const AtomReader& reader, const SpeciesTable& species,
                     const std::vector<std::string>& scalar_names, uint64_t n, const Bounds3& bounds) {
  const SampleHeader& hdr = reader.header();
  StoreMeta meta;
  meta.box = hdr.box;
  if (!meta.box.defined) {
    meta.box = Box::orthogonal(bounds.lo, bounds.hi, {false, false, false});
    meta.box.defined = false;  // recorded as "no cell": the edges are the atoms' bounds
  }
  meta.species = species;
  meta.scalar_names = scalar_names;
  meta.atoms = n;
  meta.bounds = bounds;
  meta.timestep = hdr.timestep;
  meta.time = hdr.time;
  meta.has_time = hdr.has_time;
  meta.units = hdr.units;
  meta.source = opt.input;
  meta.crystal = opt.crystal ? opt.crystal : hdr.crystal;  // --crystal wins over a block in the input
  meta.crystal_orientation_auto = opt.crystal_orientation_auto;
  JsonWriter j;
  j.begin_object();
  j.key("input").value(opt.input);
  j.key("format").value(reader.format());
  j.key("frame").value(opt.read.frame);
  j.key("types").begin_array();
  for (const auto& t : opt.read.type_names) j.value(t);
  j.end_array();
  j.key("brick_atoms").value(opt.brick_atoms);
  j.key("mask").begin_array();
  for (const auto& m : opt.mask) j.value(m);
  j.end_array();
  j.key("species_values").begin_object();
  for (const auto& [sp, v] : opt.species_values) j.key(sp).value(v);
  j.end_object();
  j.end_object();
  meta.params_json = j.str();
  return meta;
}

/// Struct-of-arrays batches for the store, reused so their memory stays
/// mapped (a fresh 10 MB batch per brick costs its page faults again).
class BatchPool {
 public:
  std::unique_ptr<AtomBatch> take() {
    std::lock_guard<std::mutex> g(m_);
    if (free_.empty()) return std::make_unique<AtomBatch>();
    auto b = std::move(free_.back());
    free_.pop_back();
    return b;
  }
  void give(std::unique_ptr<AtomBatch> b) {
    std::lock_guard<std::mutex> g(m_);
    free_.push_back(std::move(b));
  }

 private:
  std::mutex m_;
  std::vector<std::unique_ptr<AtomBatch>> free_;
};

/// The bricks on their way to the store, through the brick pipeline: each
/// brick's records are sorted along a Morton curve (ties by id: ids are
/// unique, so the order depends only on the atoms, not on the scan),
/// converted to the store's struct-of-arrays batch in parallel, and
/// handed on in brick order: appended to the store, or (a rank other than
/// 0 of an import over ranks) packed for rank 0.
class BrickSink {
 public:
  /// deliver(brick, sorted atoms, their bounds), called in brick order.
  using Deliver = std::function<void(size_t, const AtomBatch&, const Bounds3&)>;
  BrickSink(const SpillLayout& lay, const std::vector<int32_t>& remap, std::vector<BrickInfo>& bricks,
            Deliver deliver, const MemoryPlan& plan, uint64_t atoms)
      : lay_(lay), remap_(remap), bricks_(bricks), deliver_(std::move(deliver)), plan_(plan),
        prog_("import: writing bricks", atoms, "atoms") {}
  BrickSink(const SpillLayout& lay, const std::vector<int32_t>& remap, std::vector<BrickInfo>& bricks,
            StoreWriter& writer, const MemoryPlan& plan, uint64_t atoms)
      : BrickSink(lay, remap, bricks,
                  [&writer](size_t, const AtomBatch& b, const Bounds3&) { writer.append_atoms(b, 0, b.size()); }, plan,
                  atoms) {}

  /// Scratch of one thread: sort keys and, for a spill in memory, the
  /// brick's gathered records.
  struct Scratch {
    std::vector<MortonEntry> keys, tmp;
    std::vector<unsigned char> rows;
  };

  /// Writes bricks [b0, b1); rows_of(b, scratch) gives brick b's records
  /// (in file order), valid until the brick is sorted.
  template <class RowsOf>
  void write(size_t b0, size_t b1, RowsOf&& rows_of) {
    struct Job {
      size_t brick = 0;
      std::unique_ptr<AtomBatch> batch;
      Bounds3 atoms;
    };
    run_bricks<Job>(
        b1 - b0, {"", plan_.in_flight}, [&](size_t i, Job& j) { j.brick = b0 + i; },
        [&](Job& j) {
          Scratch& sc = scratch_.local();
          j.batch = pool_.take();
          j.atoms = sort_brick(j.brick, rows_of(j.brick, sc), sc, *j.batch);
        },
        [&](Job& j) {
          deliver_(j.brick, *j.batch, j.atoms);
          bricks_[j.brick].atoms = j.atoms;
          pool_.give(std::move(j.batch));
          done_ += bricks_[j.brick].count;
          prog_.update(done_);
        });
  }
  void finish() { prog_.finish(); }

 private:
  Bounds3 sort_brick(size_t b, const unsigned char* r0, Scratch& sc, AtomBatch& o) const {
    const BrickInfo& br = bricks_[b];
    const size_t R = lay_.bytes();
    const size_t m = br.count;
    Bounds3 atoms;
    sc.keys.resize(m);
    MortonEntry* keys = sc.keys.data();
    for (size_t i = 0; i < m; ++i) {
      const SpillRecord r{r0 + i * R};
      const Vec3 q = r.pos();
      atoms.extend(q);
      keys[i] = {morton_key(q, br.region.lo, br.region.hi), r.id(), static_cast<uint32_t>(i)};
    }
    sort_morton(keys, m, sc.tmp);
    o.position.resize(3 * m);
    o.id.resize(m);
    o.species.resize(m);
    o.scalars.resize(lay_.nscalars);
    for (auto& v : o.scalars) v.resize(m);
    for (size_t i = 0; i < m; ++i) {
      const SpillRecord r{r0 + size_t{keys[i].row} * R};
      std::memcpy(&o.position[3 * i], r.p, 24);
      o.id[i] = keys[i].id;
      o.species[i] = remap_[static_cast<size_t>(r.species())];
      for (size_t k = 0; k < lay_.nscalars; ++k) o.scalars[k][i] = r.scalar(k);
    }
    return atoms;
  }

  const SpillLayout& lay_;
  const std::vector<int32_t>& remap_;
  std::vector<BrickInfo>& bricks_;
  Deliver deliver_;
  const MemoryPlan& plan_;
  Progress prog_;
  uint64_t done_ = 0;
  BatchPool pool_;
  tbb::enumerable_thread_specific<Scratch> scratch_;
};

/// Records in memory, those of bricks [b0, b1) and no others: one round
/// over them in place. Each record's cell field takes its brick (`layout`
/// null: it holds it already), and an index lists the records brick by
/// brick, in their order inside a brick (file order, as the rounds from disk
/// place them).
void write_records(unsigned char* const recs, uint64_t n, const SpillLayout& lay, const BrickLayout* layout,
                   const std::vector<BrickInfo>& bricks, size_t b0, size_t b1, BrickSink& sink) {
  const size_t R = lay.bytes();
  const size_t nb = b1 - b0;
  const uint64_t base = b0 < bricks.size() ? bricks[b0].offset : 0;
  RawBuffer index;
  index.ensure(std::max<uint64_t>(n, 1) * sizeof(uint32_t));
  uint32_t* const order = reinterpret_cast<uint32_t*>(index.data());
  const size_t slices = std::clamp<size_t>((size_t{1} << 22) / std::max<size_t>(nb, 1), 1, 64);
  const uint64_t per = (n + slices - 1) / slices;
  std::vector<uint64_t> at(slices * nb, 0);
  tbb::parallel_for(size_t(0), slices, [&](size_t sl) {
    uint64_t* cnt = &at[sl * nb];
    for (uint64_t i = sl * per; i < std::min(n, (sl + 1) * per); ++i) {
      unsigned char* p = recs + i * R;
      uint32_t b = SpillRecord{p}.cell();
      if (layout) {
        b = layout->brick_of_cell(b);
        std::memcpy(p + 36, &b, 4);
      }
      MVIS_CHECK(b >= b0 && b < b1);
      ++cnt[b - b0];
    }
  });
  for (size_t b = 0; b < nb; ++b) {
    uint64_t pos = bricks[b0 + b].offset - base;
    for (size_t sl = 0; sl < slices; ++sl) {
      const uint64_t c = at[sl * nb + b];
      at[sl * nb + b] = pos;
      pos += c;
    }
    MVIS_CHECK(pos == bricks[b0 + b].offset - base + bricks[b0 + b].count);
  }
  tbb::parallel_for(size_t(0), slices, [&](size_t sl) {
    uint64_t* cur = &at[sl * nb];
    for (uint64_t i = sl * per; i < std::min(n, (sl + 1) * per); ++i) {
      uint32_t b;
      std::memcpy(&b, recs + i * R + 36, 4);
      order[cur[b - b0]++] = static_cast<uint32_t>(i);
    }
  });
  at = {};
  timing_mark("import.gather");
  sink.write(b0, b1, [&](size_t b, BrickSink::Scratch& sc) -> const unsigned char* {
    const uint64_t o0 = bricks[b].offset - base, m = bricks[b].count;
    sc.rows.resize(m * R);
    // The records lie all over the spill: fetch ahead, or every one waits
    // for memory.
    constexpr uint64_t kAhead = 16;
    const uint32_t* ord = order + o0;
    for (uint64_t i = 0; i < m; ++i) {
      if (i + kAhead < m) {
        const unsigned char* f = recs + uint64_t{ord[i + kAhead]} * R;
        __builtin_prefetch(f);
        __builtin_prefetch(f + R - 1);
      }
      std::memcpy(sc.rows.data() + i * R, recs + uint64_t{ord[i]} * R, R);
    }
    return sc.rows.data();
  });
  timing_mark("import.sort");
}

/// Rounds: consecutive bricks whose records fit the budget.
struct RoundPlan {
  std::vector<size_t> first;           ///< first brick of each round, then the brick count
  std::vector<uint32_t> round_of;      ///< round of each brick
  std::vector<uint64_t> region;        ///< byte offset of each later round's records in the second spill
  size_t rounds() const { return first.size() - 1; }
};

RoundPlan plan_rounds(const std::vector<BrickInfo>& bricks, uint64_t cap, size_t R) {
  RoundPlan p;
  const size_t nb = bricks.size();
  for (size_t b = 0; b < nb;) {
    p.first.push_back(b);
    uint64_t atoms = 0;
    size_t e = b;
    while (e < nb && (e == b || atoms + bricks[e].count <= cap)) atoms += bricks[e++].count;
    b = e;
  }
  p.first.push_back(nb);
  p.round_of.assign(nb, 0);
  p.region.assign(p.rounds() + 1, 0);
  for (size_t k = 0; k < p.rounds(); ++k) {
    uint64_t atoms = 0;
    for (size_t b = p.first[k]; b < p.first[k + 1]; ++b) {
      p.round_of[b] = static_cast<uint32_t>(k);
      atoms += bricks[b].count;
    }
    p.region[k + 1] = p.region[k] + (k == 0 ? 0 : atoms * R);
  }
  return p;
}

/// A spill on disk, in rounds. The first round scans the whole spill; on
/// the way it deals every other record, in file order and with its brick in
/// place of its cell, into its own round's region of a second spill, so
/// each later round reads just its own records and looks up no brick.
/// Returns the number of rounds.
int write_from_disk(Spill& spill, const SpillLayout& lay, const BrickLayout& layout,
                    const std::vector<BrickInfo>& bricks, const MemoryPlan& plan, uint64_t max_count,
                    const std::string& rounds_path, BrickSink& sink) {
  const size_t R = lay.bytes();
  const uint64_t room = plan.round_budget - plan.in_flight_bytes(max_count);
  const uint64_t stage_total = 16u << 20;  // write buffers of the later rounds, together
  const uint64_t cap = std::max<uint64_t>(1, (room - std::min(stage_total, room / 4)) / R);
  const RoundPlan rp = plan_rounds(bricks, cap, R);
  const size_t nrounds = rp.rounds();
  std::unique_ptr<Spill> later;
  std::vector<std::vector<unsigned char>> stage;  // per later round
  std::vector<uint64_t> staged_out;               // bytes written of each region
  const size_t stage_bytes =
      nrounds > 1 ? std::max<size_t>(64, static_cast<size_t>(std::min(stage_total, room / 4) / (nrounds - 1)) / R) * R
                  : 0;
  if (nrounds > 1) {
    later = std::make_unique<Spill>(rounds_path, false, 0);
    stage.resize(nrounds);
    staged_out.assign(nrounds, 0);
  }
  auto flush_stage = [&](size_t k) {
    later->write_at(rp.region[k] + staged_out[k], stage[k].data(), stage[k].size());
    staged_out[k] += stage[k].size();
    stage[k].clear();
  };
  const size_t scan_chunk = std::max<size_t>(1024, (16u << 20) / R);
  RawBuffer buf;
  std::vector<uint32_t> chunk_brick;  // brick of each record of a scan chunk
  for (size_t round = 0; round < nrounds; ++round) {
    const size_t b0 = rp.first[round], b1 = rp.first[round + 1];
    uint64_t atoms = 0;
    for (size_t b = b0; b < b1; ++b) atoms += bricks[b].count;
    const uint64_t base = bricks[b0].offset;
    const size_t nr = b1 - b0;
    buf.ensure(atoms * R);
    unsigned char* const rows = buf.data();
    std::vector<uint64_t> cursor(nr, 0);
    std::vector<uint64_t> start(kSlices * nr);
    auto gather = [&](const unsigned char* p, size_t m, uint64_t) {
      // Count per slice and brick, place each slice after the ones before
      // it, then copy in parallel: a brick's rows stay in file order.
      const size_t per = (m + kSlices - 1) / kSlices;
      chunk_brick.resize(m);
      std::fill(start.begin(), start.end(), 0);
      tbb::parallel_for(size_t(0), kSlices, [&](size_t sl) {
        uint64_t* cnt = &start[sl * nr];
        for (size_t i = sl * per; i < std::min(m, (sl + 1) * per); ++i) {
          // later rounds read records that carry their brick already
          const SpillRecord r{p + i * R};
          const uint32_t b = round == 0 ? layout.brick_of_cell(r.cell()) : r.cell();
          chunk_brick[i] = b;
          if (b >= b0 && b < b1) ++cnt[b - b0];
        }
      });
      for (size_t b = 0; b < nr; ++b)
        for (size_t sl = 0; sl < kSlices; ++sl) {
          const uint64_t c = start[sl * nr + b];
          start[sl * nr + b] = cursor[b];
          cursor[b] += c;
        }
      tbb::parallel_for(size_t(0), kSlices, [&](size_t sl) {
        uint64_t* at = &start[sl * nr];
        for (size_t i = sl * per; i < std::min(m, (sl + 1) * per); ++i) {
          const uint32_t b = chunk_brick[i];
          if (b < b0 || b >= b1) continue;
          const uint64_t row = bricks[b].offset - base + at[b - b0]++;
          std::memcpy(rows + row * R, p + i * R, R);
        }
      });
      if (round == 0 && later) {
        for (size_t i = 0; i < m; ++i) {
          const uint32_t b = chunk_brick[i];
          const size_t k = rp.round_of[b];
          if (k == 0) continue;
          std::vector<unsigned char>& st = stage[k];
          const size_t at = st.size();
          st.resize(at + R);
          std::memcpy(st.data() + at, p + i * R, R);
          std::memcpy(st.data() + at + 36, &b, 4);
          if (st.size() >= stage_bytes) flush_stage(k);
        }
      }
    };
    if (round == 0) {
      spill.scan(R, scan_chunk, gather);
      if (later) {
        for (size_t k = 1; k < nrounds; ++k) {
          flush_stage(k);
          MVIS_CHECK(staged_out[k] == rp.region[k + 1] - rp.region[k]);
          stage[k] = {};
        }
        spill.drop();  // every record is now in its round's region
        later->take_scan_buffer(spill);
      }
    } else {
      later->scan_range(rp.region[round], rp.region[round + 1] - rp.region[round], R, scan_chunk, gather);
    }
    for (size_t b = b0; b < b1; ++b) MVIS_CHECK(cursor[b - b0] == bricks[b].count);
    timing_mark("import.gather");
    sink.write(b0, b1, [&](size_t b, BrickSink::Scratch&) -> const unsigned char* {
      return rows + (bricks[b].offset - base) * R;
    });
    timing_mark("import.sort");
  }
  return static_cast<int>(nrounds);
}

}  // namespace

ImportReport import_atoms(const ImportOptions& opt) {
  const Stopwatch clock;
  timing_mark("import.start");
  check_options(opt);
  auto reader = open_reader(opt.input, opt.read);
  if (opt.parts) {
    auto* text = dynamic_cast<ColumnTextReader*>(reader.get());
    MVIS_CHECK(text && text->splittable());
    text->use_parts(opt.parts);
  }
  const SampleHeader& hdr = reader->header();
  if (hdr.atoms == 0) throw InputError(fmt::format("{}: the frame holds no atoms", opt.input));
  check_cell(opt, hdr.box);
  std::vector<std::string> scalar_names = hdr.scalar_names;
  if (!opt.species_values.empty()) scalar_names.push_back("species_value");
  const SpillLayout lay{scalar_names.size(), !opt.mask.empty()};
  MemoryPlan plan(opt, lay.bytes());
  plan.check_brick(opt.brick_atoms, opt, fmt::format("--brick-atoms {}", opt.brick_atoms));
  plan.in_memory = plan.fits_in_memory(hdr.atoms, opt);

  const std::string tmpdir = opt.tmp_dir.empty() ? dir_of(opt.output) : opt.tmp_dir;
  Spill spill(tmpdir + "/." + base_of(opt.output) + ".spill.tmp", plan.in_memory,
              plan.in_memory ? hdr.atoms * lay.bytes() : 0);
  // The resolution depends on the atom count only, so the layout (and the
  // store) is the same for any --mem.
  const Bounds3 hr = histogram_range(opt, hdr);
  Histogram hist(hr, std::clamp<uint64_t>(hdr.atoms / 4, 64, uint64_t{1} << 20));

  // ---- pass 1: parse into the spill; bounds, histogram, duplicate ids.
  IdCheck ids((opt.mem_bytes / 8) * 8);
  const ParseResult parsed = parse_into_spill(*reader, opt, lay, hist, spill, ids);
  warn_wrapped(opt, hdr.box, parsed.wrapped);
  timing_mark("import.parse");
  const uint64_t n = spill.size() / lay.bytes();
  MVIS_CHECK(n + parsed.masked <= hdr.atoms);  // atom probe readers may drop unranged ions
  if (n == 0) {  // say which option left nothing: --mask, --drop-unranged or both
    const std::string mask = fmt::format("--mask {}", fmt::join(opt.mask, ","));
    throw InputError(opt.mask.empty()
                         ? fmt::format("{}: no atoms left: every ion lies outside the ranges (--drop-unranged)", opt.input)
                         : fmt::format("{}: no atoms left after {}{}", opt.input, mask,
                                       opt.read.drop_unranged ? " and --drop-unranged" : ""));
  }
  std::vector<int32_t> remap;
  const SpeciesTable species = final_species(*reader, opt, remap);
  ids.finish(spill, lay, n, opt.mem_bytes, *reader);
  timing_mark("import.ids");

  // ---- layout: the k-d split of the histogram; outer faces cover every atom.
  Bounds3 root = half_open_domain(parsed.bounds);
  root.extend(hist.range());
  const BrickLayout layout = BrickLayout::build(hist, opt.brick_atoms, root);
  timing_mark("import.layout");
  std::vector<BrickInfo> bricks = brick_table(layout, parsed.bounds, n);
  uint64_t max_count = 0;
  for (const auto& br : bricks) max_count = std::max(max_count, br.count);
  plan.check_brick(max_count, opt, fmt::format("the largest brick ({} atoms)", max_count));

  // ---- the store, written brick by brick
  StoreWriter writer(opt.output, opt.force, store_meta(opt, *reader, species, scalar_names, n, parsed.bounds),
                     bricks.size());
  BrickSink sink(lay, remap, bricks, writer, plan, n);
  ImportReport rep;
  if (spill.in_memory()) {
    write_records(spill.data(), n, lay, &layout, bricks, 0, bricks.size(), sink);
    rep.rounds = 1;
  } else {
    rep.rounds = write_from_disk(spill, lay, layout, bricks, plan, max_count,
                                 tmpdir + "/." + base_of(opt.output) + ".rounds.tmp", sink);
  }
  timing_mark("import.write");
  writer.set_bricks(bricks);
  writer.commit();
  timing_mark("import.commit");
  sink.finish();

  rep.atoms = n;
  rep.masked = parsed.masked;
  rep.wrapped = parsed.wrapped;
  rep.bricks = bricks.size();
  rep.min_brick = std::numeric_limits<uint64_t>::max();
  for (const auto& b : bricks) {
    rep.min_brick = std::min(rep.min_brick, b.count);
    rep.max_brick = std::max(rep.max_brick, b.count);
  }
  rep.input_bytes = reader->file_size();
  rep.seconds = clock.seconds();
  return rep;
}

// ---------------------------------------------------------------- over ranks

namespace {

/// Bytes of a collective's payload, packed and read back in one order.
class Pack {
 public:
  template <class T>
  Pack& put(const T& v) {
    static_assert(std::is_trivially_copyable_v<T>);
    s_.append(reinterpret_cast<const char*>(&v), sizeof v);
    return *this;
  }
  template <class T>
  Pack& put_all(const std::vector<T>& v) {
    put<uint64_t>(v.size());
    s_.append(reinterpret_cast<const char*>(v.data()), v.size() * sizeof(T));
    return *this;
  }
  Pack& put_str(const std::string& v) {
    put<uint64_t>(v.size());
    s_ += v;
    return *this;
  }
  std::string& str() { return s_; }
  void reserve(size_t n) { s_.reserve(n); }

 private:
  std::string s_;
};

class Unpack {
 public:
  explicit Unpack(const std::string& s) : Unpack(s.data(), s.size()) {}
  Unpack(const void* p, size_t n) : p_(static_cast<const char*>(p)), n_(n) {}
  template <class T>
  T get() {
    T v;
    take(&v, sizeof v);
    return v;
  }
  template <class T>
  void get_all(std::vector<T>& v) {
    v.resize(get<uint64_t>());
    take(v.data(), v.size() * sizeof(T));
  }
  std::string get_str() {
    std::string v(get<uint64_t>(), '\0');
    take(v.data(), v.size());
    return v;
  }

 private:
  void take(void* p, size_t n) {
    MVIS_CHECK(at_ + n <= n_);
    if (n) std::memcpy(p, p_ + at_, n);
    at_ += n;
  }
  const char* p_;
  size_t n_, at_ = 0;
};

/// A rank's sorted bricks on their way to rank 0, in one message (one
/// hand-over, not one per brick): 'B' then each brick (its index, the
/// bounds of its atoms, its arrays); or 'X': the rank failed.
void pack_brick(Pack& p, size_t b, const AtomBatch& a, const Bounds3& atoms) {
  p.put<uint64_t>(b).put(atoms);
  p.put_all(a.position).put_all(a.id).put_all(a.species).put<uint64_t>(a.scalars.size());
  for (const auto& v : a.scalars) p.put_all(v);
}

size_t unpack_brick(Unpack& u, AtomBatch& a, Bounds3& atoms) {
  const auto b = static_cast<size_t>(u.get<uint64_t>());
  atoms = u.get<Bounds3>();
  u.get_all(a.position);
  u.get_all(a.id);
  u.get_all(a.species);
  a.scalars.resize(u.get<uint64_t>());
  for (auto& v : a.scalars) u.get_all(v);
  MVIS_CHECK(a.position.size() == 3 * a.id.size() && a.species.size() == a.id.size());
  return b;
}

/// Owner rank of an id among `ranks`: [lo, hi] cut into equal ranges.
int id_owner(int64_t id, int64_t lo, int64_t hi, int ranks) {
  const uint64_t range = (static_cast<uint64_t>(hi) - static_cast<uint64_t>(lo)) / static_cast<uint64_t>(ranks) + 1;
  return static_cast<int>((static_cast<uint64_t>(id) - static_cast<uint64_t>(lo)) / range);
}

/// Whether `ids` (all owned by one rank) hold a value twice: a bitmap over
/// their range when it is not much sparser than the ids, else a sort.
bool has_duplicate(std::vector<int64_t>& ids) {
  if (ids.size() < 2) return false;
  const auto [mn, mx] = std::minmax_element(ids.begin(), ids.end());
  const uint64_t span = static_cast<uint64_t>(*mx) - static_cast<uint64_t>(*mn);
  if (span < 64 * uint64_t{ids.size()}) {
    const int64_t lo = *mn;
    std::vector<uint64_t> bits(span / 64 + 1, 0);
    for (int64_t id : ids) {
      const uint64_t k = static_cast<uint64_t>(id) - static_cast<uint64_t>(lo);
      uint64_t& w = bits[k >> 6];
      const uint64_t bit = uint64_t{1} << (k & 63);
      if (w & bit) return true;
      w |= bit;
    }
    return false;
  }
  tbb::parallel_sort(ids.begin(), ids.end());
  return std::adjacent_find(ids.begin(), ids.end()) != ids.end();
}

}  // namespace

bool import_fits_over_ranks(const ImportOptions& opt, size_t nscalars, uint64_t max_lines) {
  const SpillLayout lay{nscalars + (opt.species_values.empty() ? 0 : 1), !opt.mask.empty()};
  const MemoryPlan plan(opt, lay.bytes());
  const uint64_t R = lay.bytes();
  // a share's records, the same again binned for the exchange, the records
  // received (a share, give or take a brick either way) and their ids sent
  // and received; the sorted bricks a rank sends take less than the records
  // they replace
  const uint64_t need = max_lines * (3 * R + 16) + 2 * opt.brick_atoms * R + plan.in_flight_bytes(opt.brick_atoms, true);
  // (MPI counts are ints: a rank exchanges fewer than 2^31 records)
  return max_lines + 2 * opt.brick_atoms < (uint64_t{1} << 31) && need <= opt.mem_bytes / 4 * 3;
}

std::optional<ImportReport> import_atoms_over_ranks(const ImportOptions& opt, const Comm& c, const RankShare& share) {
  const Stopwatch clock;
  const int P = c.size(), me = c.rank();
  MVIS_CHECK(P > 1);
  std::exception_ptr failed;
  auto step = [&](const std::function<void()>& f) {
    if (failed) return;
    try {
      f();
    } catch (...) {
      failed = std::current_exception();
    }
  };
  // Each exchange carries every failure since the one before; after a
  // failure every rank returns at the same exchange.
  std::vector<std::string> got;
  auto sync = [&](const std::string& payload) {
    try {
      got = rank_exchange(c, payload, failed);
      return true;
    } catch (const RankError&) {
      return false;
    }
  };

  // ---- 1. each rank parses its share into records in memory
  std::unique_ptr<AtomReader> reader;
  ColumnTextReader* text = nullptr;
  std::vector<std::string> scalar_names;
  std::unique_ptr<SpillLayout> lay;
  std::unique_ptr<MemoryPlan> plan;
  std::unique_ptr<Spill> spill;
  std::unique_ptr<Histogram> hist;
  ParseResult parsed;
  uint64_t mine = 0;
  int64_t id_lo = std::numeric_limits<int64_t>::max(), id_hi = std::numeric_limits<int64_t>::min();
  Pack pa;
  step([&] {
    check_options(opt);
    reader = open_reader(opt.input, opt.read);
    text = dynamic_cast<ColumnTextReader*>(reader.get());
    MVIS_CHECK(text && text->splittable());
    text->use_share(me, P, share.first_atom, share.lines);
    const SampleHeader& hdr = reader->header();
    if (hdr.atoms == 0) throw InputError(fmt::format("{}: the frame holds no atoms", opt.input));
    check_cell(opt, hdr.box);
    scalar_names = hdr.scalar_names;
    if (!opt.species_values.empty()) scalar_names.push_back("species_value");
    lay = std::make_unique<SpillLayout>(SpillLayout{scalar_names.size(), !opt.mask.empty()});
    plan = std::make_unique<MemoryPlan>(opt, lay->bytes());
    plan->check_brick(opt.brick_atoms, opt, fmt::format("--brick-atoms {}", opt.brick_atoms));
    plan->in_memory = true;
    spill = std::make_unique<Spill>(std::string(), true, std::max<uint64_t>(share.lines * lay->bytes(), 1));
    // without a cell the histogram spans every atom's bounds, known only
    // once the ranks have met: the cells are counted then
    hist = hdr.box.defined ? std::make_unique<Histogram>(histogram_range(opt, hdr),
                                                         std::clamp<uint64_t>(hdr.atoms / 4, 64, uint64_t{1} << 20))
                           : std::make_unique<Histogram>(Bounds3({0, 0, 0}, {1, 1, 1}), 1);
    IdCheck no_ids(0);  // duplicates are found over all ranks below
    parsed = parse_into_spill(*reader, opt, *lay, *hist, *spill, no_ids, !hdr.box.defined);
    const size_t R = lay->bytes();
    mine = spill->size() / R;
    for (uint64_t i = 0; i < mine; ++i) {
      const int64_t id = SpillRecord{spill->data() + i * R}.id();
      id_lo = std::min(id_lo, id);
      id_hi = std::max(id_hi, id);
    }
    pa.put(mine).put(parsed.masked).put(parsed.wrapped).put(parsed.bounds).put(parsed.all).put(id_lo).put(id_hi);
    const auto entries = text->species_entries();
    pa.put<uint64_t>(entries.size());
    for (const auto& [t, name] : entries) pa.put(t).put_str(name);
  });
  if (!sync(pa.str())) return std::nullopt;

  // ---- 2. what the shares add up to; rank 0 merges their species in share order
  uint64_t n = 0, masked = 0, wrapped = 0;
  Bounds3 bounds, all;
  std::vector<std::vector<std::pair<int64_t, std::string>>> entries(static_cast<size_t>(P));
  for (int k = 0; k < P; ++k) {
    Unpack u(got[size_t(k)]);
    const auto nk = u.get<uint64_t>();
    n += nk;
    masked += u.get<uint64_t>();
    wrapped += u.get<uint64_t>();
    bounds.extend(u.get<Bounds3>());  // in share order: ties resolve as one scan of the file
    all.extend(u.get<Bounds3>());
    const auto lo = u.get<int64_t>(), hi = u.get<int64_t>();
    if (nk) {
      id_lo = std::min(id_lo, lo);
      id_hi = std::max(id_hi, hi);
    }
    entries[size_t(k)].resize(u.get<uint64_t>());
    for (auto& [t, name] : entries[size_t(k)]) {
      t = u.get<int64_t>();
      name = u.get_str();
    }
  }
  SpeciesTable species;
  std::vector<int32_t> remap;
  Pack pb;
  step([&] {
    if (n == 0) throw InputError(fmt::format("{}: no atoms left", opt.input));  // the single process says why
    const SampleHeader& hdr = reader->header();
    if (!hdr.box.defined) hist = std::make_unique<Histogram>(all, std::clamp<uint64_t>(hdr.atoms / 4, 64, uint64_t{1} << 20));
    if (me != 0) return;
    for (int k = 0; k < P; ++k) {
      std::vector<int32_t> map(entries[size_t(k)].size());
      if (k == 0) std::iota(map.begin(), map.end(), 0);
      else map = text->merge_share_species(entries[size_t(k)]);
      pb.put_all(map);
    }
    species = final_species(*reader, opt, remap, false);
    pb.put_all(remap);
  });
  if (!sync(pb.str())) return std::nullopt;

  // ---- 3. species as rank 0 numbers them; the histogram summed; ids checked
  const size_t R = lay->bytes();
  std::vector<uint64_t> id_cnt(static_cast<size_t>(P), 0);
  std::vector<int64_t> ids;
  step([&] {
    Unpack u(got[0]);
    std::vector<int32_t> map;
    for (int k = 0; k <= me; ++k) u.get_all(map);
    for (int k = me + 1; k < P; ++k) {
      std::vector<int32_t> skip;
      u.get_all(skip);
    }
    u.get_all(remap);
    unsigned char* const recs = spill->data();
    const bool count_cells = !reader->header().box.defined;
    std::vector<int> owner(mine);
    for (uint64_t i = 0; i < mine; ++i) {
      unsigned char* p = recs + i * R;
      const int32_t sp = map.at(static_cast<size_t>(SpillRecord{p}.species()));
      std::memcpy(p + 32, &sp, 4);
      if (count_cells) {
        const auto cell = static_cast<uint32_t>(hist->cell(SpillRecord{p}.pos()));
        std::memcpy(p + 36, &cell, 4);
        hist->add_cell(cell);
      }
      owner[i] = id_owner(SpillRecord{p}.id(), id_lo, id_hi, P);
      ++id_cnt[size_t(owner[i])];
    }
    // each id to the rank owning its range
    std::vector<uint64_t> at(static_cast<size_t>(P), 0);
    for (int k = 1; k < P; ++k) at[size_t(k)] = at[size_t(k) - 1] + id_cnt[size_t(k) - 1];
    ids.resize(mine);
    for (uint64_t i = 0; i < mine; ++i) ids[at[size_t(owner[i])]++] = SpillRecord{recs + i * R}.id();
  });
  if (failed) std::fill(id_cnt.begin(), id_cnt.end(), 0);
  // the collectives run on every rank; a failure since the last exchange is told at the next
  c.all_sum(hist->counts(), hist->cells());
  std::vector<int64_t> owned_ids;
  c.all_to_all(ids.data(), id_cnt, 8, [&](size_t bytes) -> void* {
    owned_ids.resize(bytes / 8);
    return owned_ids.data();
  });
  ids = std::move(owned_ids);
  step([&] {
    // the single process names both atoms (the import alone, after this)
    if (has_duplicate(ids)) throw InputError(fmt::format("{}: duplicate atom id", opt.input));
  });
  ids = {};
  if (!sync("")) return std::nullopt;

  // ---- 4. the layout (the same on every rank), bricks in runs over the ranks, records binned by rank
  std::unique_ptr<BrickLayout> layout;
  std::vector<BrickInfo> bricks;
  std::vector<size_t> first_brick(static_cast<size_t>(P) + 1, 0);
  std::vector<uint64_t> send_cnt(static_cast<size_t>(P), 0);
  RawBuffer send;
  step([&] {
    Bounds3 root = half_open_domain(bounds);
    root.extend(hist->range());
    layout = std::make_unique<BrickLayout>(BrickLayout::build(*hist, opt.brick_atoms, root));
    bricks = brick_table(*layout, bounds, n);
    uint64_t max_count = 0;
    for (const auto& br : bricks) max_count = std::max(max_count, br.count);
    plan->check_brick(max_count, opt, fmt::format("the largest brick ({} atoms)", max_count));
    const std::vector<double> cost = brick_atom_costs(bricks);
    for (int k = 0; k < P; ++k) first_brick[size_t(k) + 1] = rank_bricks(cost, k, P).second;
    std::vector<uint32_t> rank_of(bricks.size());
    for (int k = 0; k < P; ++k)
      for (size_t b = first_brick[size_t(k)]; b < first_brick[size_t(k) + 1]; ++b) rank_of[b] = uint32_t(k);
    // count per slice and rank, then copy in parallel: each rank's records
    // stay in file order
    unsigned char* const recs = spill->data();
    const uint64_t per = (mine + kSlices - 1) / kSlices;
    std::vector<uint64_t> at(kSlices * size_t(P), 0);
    tbb::parallel_for(size_t(0), kSlices, [&](size_t sl) {
      for (uint64_t i = sl * per; i < std::min(mine, (sl + 1) * per); ++i) {
        unsigned char* p = recs + i * R;
        const uint32_t b = layout->brick_of_cell(SpillRecord{p}.cell());
        std::memcpy(p + 36, &b, 4);
        ++at[sl * size_t(P) + rank_of[b]];
      }
    });
    uint64_t pos = 0;
    for (size_t k = 0; k < size_t(P); ++k)
      for (size_t sl = 0; sl < kSlices; ++sl) {
        const uint64_t cnt = at[sl * size_t(P) + k];
        at[sl * size_t(P) + k] = pos;
        pos += cnt;
        send_cnt[k] += cnt;
      }
    send.ensure(std::max<uint64_t>(mine * R, 1));
    tbb::parallel_for(size_t(0), kSlices, [&](size_t sl) {
      for (uint64_t i = sl * per; i < std::min(mine, (sl + 1) * per); ++i) {
        const unsigned char* p = recs + i * R;
        std::memcpy(send.data() + at[sl * size_t(P) + rank_of[SpillRecord{p}.cell()]]++ * R, p, R);
      }
    });
  });
  if (!sync("")) return std::nullopt;
  spill.reset();
  timing_mark("import.parse");

  // ---- 5. the exchange: every rank gets its bricks' records, in file order
  RawBuffer recs;  // not zeroed first: every byte is received
  uint64_t held = 0;
  c.all_to_all(send.data(), send_cnt, R, [&](size_t bytes) -> void* {  // no failure since the exchange above
    held = bytes / R;
    recs.ensure(std::max<size_t>(bytes, 1));
    return recs.data();
  });
  send.release();
  timing_mark("import.gather");
  const size_t b0 = first_brick[size_t(me)], b1 = first_brick[size_t(me) + 1];

  // ---- 6. each rank sorts its bricks; rank 0 writes them all, in brick order
  ImportReport rep;
  if (me != 0) {
    Pack msg;
    size_t bytes = 1;  // the message's exact size: no copies as it grows
    for (size_t b = b0; b < b1; ++b)
      bytes += 8 + sizeof(Bounds3) + 32 + bricks[b].count * (36 + 8 * scalar_names.size()) + 8 * scalar_names.size();
    msg.reserve(bytes);
    msg.put('B');
    step([&] {
      BrickSink sink(
          *lay, remap, bricks,
          [&](size_t b, const AtomBatch& a, const Bounds3& atoms) { pack_brick(msg, b, a, atoms); }, *plan, held);
      write_records(recs.data(), held, *lay, nullptr, bricks, b0, b1, sink);
    });
    recs.release();
    if (failed) msg.str() = "X";
    c.send(0, msg.str().data(), msg.str().size());
    if (!sync("")) return std::nullopt;
    return rep;
  }
  std::unique_ptr<StoreWriter> writer;
  step([&] {
    writer = std::make_unique<StoreWriter>(opt.output, opt.force,
                                           store_meta(opt, *reader, species, scalar_names, n, bounds), bricks.size());
    BrickSink sink(*lay, remap, bricks, *writer, *plan, held);
    write_records(recs.data(), held, *lay, nullptr, bricks, b0, b1, sink);
  });
  recs.release();
  bool others_failed = false;
  AtomBatch batch;
  for (int k = 1; k < P; ++k) {  // one message from every rank
    RawBuffer msg;
    size_t len = 0;
    c.recv_into(k, [&](size_t bytes) -> void* {  // whatever failed here: the sender waits for it
      len = bytes;
      msg.ensure(std::max<size_t>(bytes, 1));
      return msg.data();
    });
    if (len == 1 && msg.data()[0] == 'X') {
      others_failed = true;
      continue;
    }
    step([&] {
      Unpack u(msg.data(), len);
      MVIS_CHECK(u.get<char>() == 'B');
      for (size_t b = first_brick[size_t(k)]; b < first_brick[size_t(k) + 1]; ++b) {
        Bounds3 atoms;
        MVIS_CHECK(unpack_brick(u, batch, atoms) == b && batch.size() == bricks[b].count);
        writer->append_atoms(batch, 0, batch.size());
        bricks[b].atoms = atoms;
      }
    });
  }
  if (!others_failed)
    step([&] {
      writer->set_bricks(bricks);
      writer->commit();
    });
  if (!sync("")) return std::nullopt;
  timing_mark("import.commit");
  warn_wrapped(opt, reader->header().box, wrapped);
  std::vector<int32_t> again;
  final_species(*reader, opt, again, true);  // its warnings, once
  rep.atoms = n;
  rep.masked = masked;
  rep.wrapped = wrapped;
  rep.bricks = bricks.size();
  rep.min_brick = std::numeric_limits<uint64_t>::max();
  for (const auto& b : bricks) {
    rep.min_brick = std::min(rep.min_brick, b.count);
    rep.max_brick = std::max(rep.max_brick, b.count);
  }
  rep.rounds = 1;
  rep.input_bytes = reader->file_size();
  rep.shares = P;
  rep.sorted_on = P;
  rep.seconds = clock.seconds();
  return rep;
}

}  // namespace mvis
