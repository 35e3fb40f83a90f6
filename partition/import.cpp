#include "partition/import.h"

#include <fcntl.h>
#include <fmt/format.h>
#include <fmt/ranges.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <tbb/blocked_range.h>
#include <tbb/concurrent_queue.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_pipeline.h>
#include <tbb/parallel_sort.h>
#include <tbb/task_arena.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <bit>
#include <limits>
#include <memory>
#include <mutex>
#include <thread>

#include "io/error.h"
#include "io/json.h"
#include "io/progress.h"
#include "io/species.h"
#include "io/store.h"
#include "io/temp_files.h"
#include "partition/layout.h"

namespace mvis {

namespace {

struct SpillLayout {
  size_t nscalars;
  bool file_index;  ///< records carry their atom's index in the input (when --mask drops some)
  size_t bytes() const { return 40 + 8 * nscalars + (file_index ? 8 : 0); }
};

/// Fixed-size binary record of one atom in the spill: position (24 bytes),
/// id (8), species (4), histogram cell (4), then the scalars (8 each).
struct Record {
  const unsigned char* p;
  Vec3 pos() const {
    Vec3 v;
    std::memcpy(v.data(), p, 24);
    return v;
  }
  int64_t id() const {
    int64_t v;
    std::memcpy(&v, p + 24, 8);
    return v;
  }
  int32_t species() const {
    int32_t v;
    std::memcpy(&v, p + 32, 4);
    return v;
  }
  uint32_t cell() const {
    uint32_t v;
    std::memcpy(&v, p + 36, 4);
    return v;
  }
  double scalar(size_t k) const {
    double v;
    std::memcpy(&v, p + 40 + 8 * k, 8);
    return v;
  }
  /// Index of the atom in the input: stored after the scalars when atoms
  /// were masked, else the record's own index.
  uint64_t input_index(const SpillLayout& lay, uint64_t record_index) const {
    if (!lay.file_index) return record_index;
    uint64_t v;
    std::memcpy(&v, p + 40 + 8 * lay.nscalars, 8);
    return v;
  }
};

/// A large buffer of uninitialised bytes in transparent huge pages where
/// the kernel offers them: the round buffer is rewritten every round, and
/// zeroing it or faulting it in 4 KiB pages cost more than the copy itself.
class RawBuffer {
 public:
  RawBuffer() = default;
  RawBuffer(const RawBuffer&) = delete;
  RawBuffer& operator=(const RawBuffer&) = delete;
  ~RawBuffer() { release(); }
  unsigned char* data() { return p_; }
  const unsigned char* data() const { return p_; }
  size_t capacity() const { return cap_; }
  /// Holds at least n bytes; the contents are not kept.
  void ensure(size_t n) {
    if (n <= cap_) return;
    release();  // free first: the old and the new buffer never coexist
    void* p = ::mmap(nullptr, n, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
    if (p == MAP_FAILED) throw IoError(fmt::format("cannot allocate {} for the import", format_bytes(double(n))));
#ifdef MADV_HUGEPAGE
    ::madvise(p, n, MADV_HUGEPAGE);
#endif
    p_ = static_cast<unsigned char*>(p);
    cap_ = n;
  }
  void release() {
    if (p_) ::munmap(p_, cap_);
    p_ = nullptr;
    cap_ = 0;
  }

 private:
  unsigned char* p_ = nullptr;
  size_t cap_ = 0;
};

/// The parsed atoms between pass 1 and the rounds: in memory when they fit
/// the budget, else a temporary file removed when this object dies.
class Spill {
 public:
  Spill(std::string path, bool in_memory, uint64_t reserve_bytes) : path_(std::move(path)), mem_(in_memory) {
    if (mem_) {
      data_.ensure(reserve_bytes);
      return;
    }
    guard_ = std::make_unique<TempFileGuard>(path_);
    fd_ = ::open(path_.c_str(), O_RDWR | O_CREAT | O_TRUNC | O_CLOEXEC, 0600);
    if (fd_ < 0)
      throw IoError(fmt::format("{}: cannot create temporary file: {}", path_, std::strerror(errno)));
  }
  ~Spill() {
    if (fd_ >= 0) {
      ::close(fd_);
      ::unlink(path_.c_str());
    }
  }
  bool in_memory() const { return mem_; }
  /// Room for n more bytes: in the spill itself when it is in memory, else
  /// in a staging buffer; append_reserved(n) then keeps them.
  unsigned char* reserve(size_t n) {
    if (mem_) {
      MVIS_CHECK(size_ + n <= data_.capacity());
      return data_.data() + size_;
    }
    if (stage_.size() < n) stage_.resize(n);
    return stage_.data();
  }
  void append_reserved(size_t n) {
    if (mem_) {
      size_ += n;
      return;
    }
    append(stage_.data(), n);
  }
  void append(const void* data, size_t n) {
    const char* p = static_cast<const char*>(data);
    if (mem_) {
      std::memcpy(reserve(n), p, n);
      size_ += n;
      return;
    }
    while (n > 0) {
      ssize_t w = ::write(fd_, p, n);
      if (w < 0) {
        if (errno == EINTR) continue;
        throw IoError(fmt::format("{}: write failed: {} (temporary spill of the import; see --tmp)",
                                  path_, std::strerror(errno)));
      }
      p += w;
      n -= static_cast<size_t>(w);
      size_ += static_cast<uint64_t>(w);
    }
  }
  /// Writes n bytes at byte offset off of the file (a spill on disk).
  void write_at(uint64_t off, const void* data, size_t n) {
    const char* p = static_cast<const char*>(data);
    while (n > 0) {
      ssize_t w = ::pwrite(fd_, p, n, static_cast<off_t>(off));
      if (w < 0) {
        if (errno == EINTR) continue;
        throw IoError(fmt::format("{}: write failed: {} (temporary spill of the import; see --tmp)",
                                  path_, std::strerror(errno)));
      }
      p += w;
      off += static_cast<uint64_t>(w);
      n -= static_cast<size_t>(w);
      size_ = std::max(size_, off);
    }
  }
  /// Frees the file's blocks (and page cache) once no scan needs it.
  void drop() {
    if (fd_ >= 0 && ::ftruncate(fd_, 0) == 0) size_ = 0;
  }
  /// Scans with other's read buffer from now on (one buffer, not two: a
  /// freed one may stay in the heap).
  void take_scan_buffer(Spill& other) { scan_buf_.swap(other.scan_buf_); }
  /// Calls f(records, count, first_index) over all records in order.
  template <class F>
  void scan(size_t rec_bytes, size_t chunk_records, F&& f) const {
    if (!mem_) {
      scan_range(0, size_, rec_bytes, chunk_records, f);
      return;
    }
    const uint64_t n = size_ / rec_bytes;
    for (uint64_t i = 0; i < n; i += chunk_records)
      f(data_.data() + i * rec_bytes, static_cast<size_t>(std::min<uint64_t>(chunk_records, n - i)), i);
  }
  /// Calls f(records, count, first_index) over the records in the bytes
  /// [begin, begin + bytes) of a spill on disk; first_index counts from begin.
  template <class F>
  void scan_range(uint64_t begin, uint64_t bytes, size_t rec_bytes, size_t chunk_records, F&& f) const {
    std::vector<unsigned char>& buf = scan_buf_;  // kept: every round scans again
    buf.resize(rec_bytes * chunk_records);
    const uint64_t stop = begin + bytes;
    uint64_t off = begin, index = 0;
    while (off < stop) {
      size_t want = static_cast<size_t>(std::min<uint64_t>(buf.size(), stop - off));
      size_t got = 0;
      while (got < want) {
        ssize_t r = ::pread(fd_, buf.data() + got, want - got, static_cast<off_t>(off + got));
        if (r < 0 && errno == EINTR) continue;
        if (r <= 0) throw IoError(fmt::format("{}: read failed: {}", path_, std::strerror(errno)));
        got += static_cast<size_t>(r);
      }
      const size_t n = got / rec_bytes;
      f(buf.data(), n, index);
      index += n;
      off += got;
    }
  }
  uint64_t size() const { return size_; }
  /// The records, when in memory.
  unsigned char* data() { return data_.data(); }

 private:
  std::string path_;
  bool mem_;
  int fd_ = -1;
  uint64_t size_ = 0;
  RawBuffer data_;
  std::vector<unsigned char> stage_;
  mutable std::vector<unsigned char> scan_buf_;
  std::unique_ptr<TempFileGuard> guard_;  ///< removes the spill if the run is interrupted
};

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

/// Bricks on their way to the store, written by a thread of their own so
/// that the next round's gather and sort run while HDF5 writes (the store
/// takes one caller at a time). Bounded: a full queue makes push wait.
class BrickWriter {
 public:
  BrickWriter(StoreWriter& w, size_t depth) : w_(w) {
    queue_.set_capacity(static_cast<std::ptrdiff_t>(depth));
    for (size_t i = 0; i < depth + 1; ++i) free_.push_back(std::make_unique<AtomBatch>());
    thread_ = std::thread([this] { run(); });
  }
  ~BrickWriter() {
    if (thread_.joinable()) {
      queue_.push(nullptr);
      thread_.join();
    }
  }
  /// A batch to fill (from a small pool, so its memory stays mapped).
  std::unique_ptr<AtomBatch> take() {
    std::lock_guard<std::mutex> g(m_);
    if (free_.empty()) return std::make_unique<AtomBatch>();
    auto b = std::move(free_.back());
    free_.pop_back();
    return b;
  }
  /// Queues b for the store (in the order of the calls).
  void push(std::unique_ptr<AtomBatch> b) { queue_.push(b.release()); }
  bool failed() const { return failed_; }
  /// Seconds the store took to write the bricks (after finish()).
  double busy_seconds() const { return busy_; }
  /// Waits for the queued bricks; rethrows the store's first failure.
  void finish() {
    queue_.push(nullptr);
    thread_.join();
    if (error_) std::rethrow_exception(error_);
  }

 private:
  void run() {
    for (;;) {
      AtomBatch* raw = nullptr;
      queue_.pop(raw);
      if (!raw) return;
      std::unique_ptr<AtomBatch> b(raw);
      if (!error_) {
        try {
          const Stopwatch busy;
          w_.append_atoms(*b, 0, b->size());
          busy_ += busy.seconds();
        } catch (...) {
          error_ = std::current_exception();
          failed_ = true;
        }
      }
      std::lock_guard<std::mutex> g(m_);
      free_.push_back(std::move(b));
    }
  }

  StoreWriter& w_;
  tbb::concurrent_bounded_queue<AtomBatch*> queue_;
  std::mutex m_;
  std::vector<std::unique_ptr<AtomBatch>> free_;
  std::exception_ptr error_;
  std::atomic<bool> failed_{false};
  double busy_ = 0;
  std::thread thread_;
};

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

ImportReport import_atoms(const ImportOptions& opt) {
  const Stopwatch clock;
  timing_mark("import.start");
  // Parameters first, before any heavy work.
  if (opt.brick_atoms < 16)
    throw UsageError(fmt::format("--brick-atoms must be at least 16, got {}", opt.brick_atoms));
  if (opt.mem_bytes < (32u << 20))
    throw UsageError(fmt::format("--mem must be at least 32M, got {}", format_bytes(opt.mem_bytes)));
  {
    struct stat st {};
    if (::stat(opt.output.c_str(), &st) == 0 && !opt.force)
      throw UsageError(fmt::format("{}: exists; pass --force to overwrite it", opt.output));
    if (::access(opt.input.c_str(), F_OK) != 0)
      throw IoError(fmt::format("{}: no such file", opt.input));
    const std::string outdir = dir_of(opt.output);
    if (::access(outdir.c_str(), W_OK) != 0)
      throw IoError(fmt::format("{}: output directory '{}' is missing or not writable", opt.output, outdir));
  }

  auto reader = open_reader(opt.input, opt.read);
  const SampleHeader& hdr = reader->header();
  uint64_t n = hdr.atoms;  // after pass 1: the atoms kept
  uint64_t masked_atoms = 0;
  if (n == 0) throw InputError(fmt::format("{}: the frame holds no atoms", opt.input));
  std::vector<std::string> scalar_names = hdr.scalar_names;
  const bool with_values = !opt.species_values.empty();
  if (with_values) scalar_names.push_back("species_value");
  const SpillLayout lay{scalar_names.size(), !opt.mask.empty()};
  const size_t R = lay.bytes();
  // Memory of a round: its records (R bytes an atom), plus sort keys and a
  // struct-of-arrays copy (R + 24 bytes an atom) of the bricks in flight,
  // one per thread. The largest brick is checked again once it is known.
  const uint64_t round_budget = opt.mem_bytes / 2;
  const uint64_t threads = static_cast<uint64_t>(std::max(1, tbb::this_task_arena::max_concurrency()));
  const uint64_t in_flight_bytes = threads * opt.brick_atoms * (R + 24);
  if (opt.brick_atoms * R + in_flight_bytes > round_budget)
    throw UsageError(fmt::format("--brick-atoms {} needs about {} per brick, more than --mem {} allows; "
                                 "lower --brick-atoms or raise --mem",
                                 opt.brick_atoms, format_bytes(double(opt.brick_atoms * R + in_flight_bytes)),
                                 format_bytes(opt.mem_bytes)));

  // Bricks queued for the store beyond those being sorted (each holds a
  // struct-of-arrays copy, R bytes an atom at most, until HDF5 takes it)
  // and the sort's scratch, one per thread.
  const size_t queue_depth = 2;
  auto queue_bytes_for = [&](uint64_t brick) { return queue_depth * brick * R + threads * brick * sizeof(MortonEntry); };
  const std::string tmpdir = opt.tmp_dir.empty() ? dir_of(opt.output) : opt.tmp_dir;
  // Inputs whose records and a 4-byte index fit three quarters of the
  // budget never touch the disk (the last quarter is for what this does
  // not count: the store's chunk buffers, the parser's blocks, the
  // histogram); they are sorted in place in one round.
  const bool in_memory = n < (uint64_t{1} << 32) &&
                         n * (R + 4) + in_flight_bytes + queue_bytes_for(opt.brick_atoms) <= opt.mem_bytes / 4 * 3;
  Spill spill(tmpdir + "/." + base_of(opt.output) + ".spill.tmp", in_memory, in_memory ? n * R : 0);

  // The histogram spans the cell from the header, so pass 1 can fill it;
  // atoms outside the cell (unwrapped coordinates) land in the edge cells.
  // An input without a cell (plain XYZ) is read once more for its bounds.
  Vec3 hlo, hhi;
  for (int a = 0; a < 3; ++a) {
    hlo[a] = std::numeric_limits<double>::infinity();
    hhi[a] = -hlo[a];
  }
  if (!hdr.box.defined) {
    auto pre = open_reader(opt.input, opt.read);
    Progress prog("import: bounds of " + base_of(opt.input), n, "atoms");
    pre->stream([&](const AtomBatch& b, uint64_t first) {
      for (size_t i = 0; i < b.size(); ++i)
        for (int a = 0; a < 3; ++a) {
          hlo[a] = std::min(hlo[a], b.position[3 * i + a]);
          hhi[a] = std::max(hhi[a], b.position[3 * i + a]);
        }
      prog.update(first + b.size());
    });
    prog.finish();
  } else {
    const Box& bx = hdr.box;
    for (int c = 0; c < 8; ++c) {
      const Vec3 corner = bx.to_cartesian({double(c & 1), double((c >> 1) & 1), double((c >> 2) & 1)});
      for (int a = 0; a < 3; ++a) {
        hlo[a] = std::min(hlo[a], corner[a]);
        hhi[a] = std::max(hhi[a], corner[a]);
      }
    }
  }
  // The resolution depends on the atom count only, so the layout (and the
  // store) is the same for any --mem.
  const uint64_t max_cells = std::clamp<uint64_t>(n / 4, 64, uint64_t{1} << 20);
  Histogram hist(hlo, hhi, max_cells);

  // ---- pass 1: parse into the spill; bounds, histogram, duplicate ids.
  Vec3 mn{std::numeric_limits<double>::infinity(), std::numeric_limits<double>::infinity(),
          std::numeric_limits<double>::infinity()};
  Vec3 mx{-mn[0], -mn[1], -mn[2]};
  // Ids in [0, id_cap) are checked with a bitmap as they stream by; any
  // other id sends the whole check to the sorting fallback below.
  const uint64_t id_cap = (opt.mem_bytes / 8) * 8;
  std::vector<uint64_t> bitmap;
  bool bitmap_ok = true;
  int64_t dup_id = 0;
  uint64_t dup_second = std::numeric_limits<uint64_t>::max();
  constexpr size_t kSlices = 16;  // fixed split of a batch or scan chunk for the parallel loops
  {
    Progress prog("import: reading " + base_of(opt.input), n, "atoms");
    // Per raw species: masked? which value?
    std::vector<int8_t> masked;
    std::vector<double> value;
    std::vector<size_t> slot;
    std::vector<uint32_t> cells;
    const size_t nsrc = hdr.scalar_names.size();
    reader->stream([&](const AtomBatch& b, uint64_t first) {
      const SpeciesTable& st = reader->species();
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
        for (size_t i = 0; i < m; ++i)
          slot[i] = masked[static_cast<size_t>(b.species[i])] ? SIZE_MAX : kept++;
      }
      masked_atoms += m - kept;
      unsigned char* out = spill.reserve(kept * R);
      cells.resize(m);
      // Packing, the histogram cell and the bounds are per atom: in
      // parallel over fixed slices. The bounds of the slices are joined in
      // slice order, so a tie (0 and -0) resolves as a file-order scan would.
      const size_t per = (m + kSlices - 1) / kSlices;
      std::array<std::array<double, 6>, kSlices> sb;
      tbb::parallel_for(size_t(0), kSlices, [&](size_t sl) {
        std::array<double, 6> bb;
        for (int a = 0; a < 3; ++a) {
          bb[a] = std::numeric_limits<double>::infinity();
          bb[3 + a] = -bb[a];
        }
        const size_t i1 = std::min(m, (sl + 1) * per);
        for (size_t i = sl * per; i < i1; ++i) {
          const size_t at = opt.mask.empty() ? i : slot[i];
          if (at == SIZE_MAX) continue;
          unsigned char* p = out + at * R;
          const double* q = &b.position[3 * i];
          const uint32_t cell = static_cast<uint32_t>(hist.cell({q[0], q[1], q[2]}));
          cells[i] = cell;
          for (int a = 0; a < 3; ++a) {
            bb[a] = std::min(bb[a], q[a]);
            bb[3 + a] = std::max(bb[3 + a], q[a]);
          }
          std::memcpy(p, q, 24);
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
      });
      for (size_t sl = 0; sl < kSlices; ++sl)
        for (int a = 0; a < 3; ++a) {
          mn[a] = std::min(mn[a], sb[sl][a]);
          mx[a] = std::max(mx[a], sb[sl][3 + a]);
        }
      // Counting and the id check are cheap and stay in file order.
      for (size_t i = 0; i < m; ++i) {
        if (!opt.mask.empty() && slot[i] == SIZE_MAX) continue;
        hist.add_cell(cells[i]);
        if (bitmap_ok) {
          const int64_t id = b.id[i];
          if (id < 0 || static_cast<uint64_t>(id) >= id_cap) {
            bitmap_ok = false;
            bitmap = {};
            continue;
          }
          const uint64_t k = static_cast<uint64_t>(id);
          if ((k >> 6) >= bitmap.size()) bitmap.resize(std::max((k >> 6) + 1, bitmap.size() * 3 / 2), 0);
          uint64_t& w = bitmap[k >> 6];
          const uint64_t bit = uint64_t{1} << (k & 63);
          if ((w & bit) && dup_second == std::numeric_limits<uint64_t>::max()) {
            dup_id = id;
            dup_second = first + i;
          }
          w |= bit;
        }
      }
      spill.append_reserved(kept * R);
      prog.update(first + m);
    });
    prog.finish();
  }
  bitmap = {};
  timing_mark("import.parse");
  const uint64_t n_in = n;
  n = spill.size() / R;
  MVIS_CHECK(n + masked_atoms <= n_in);  // atom probe readers may drop unranged ions
  if (n == 0) {  // say which option left nothing: --mask, --drop-unranged or both
    const std::string mask = fmt::format("--mask {}", fmt::join(opt.mask, ","));
    throw InputError(opt.mask.empty()
                         ? fmt::format("{}: no atoms left: every ion lies outside the ranges (--drop-unranged)", opt.input)
                         : fmt::format("{}: no atoms left after {}{}", opt.input, mask,
                                       opt.read.drop_unranged ? " and --drop-unranged" : ""));
  }
  // Final species: the reader's order, without masked species.
  SpeciesTable species;
  std::vector<int32_t> remap;
  {
    SpeciesTable all;
    remap = reader->final_species_order(all);
    std::vector<int32_t> keep(all.size(), -1);
    for (size_t i = 0; i < all.size(); ++i)
      if (std::find(opt.mask.begin(), opt.mask.end(), all[i].name) == opt.mask.end()) {
        keep[i] = static_cast<int32_t>(species.size());
        species.push_back(all[i]);
      }
    for (auto& r : remap) r = keep[static_cast<size_t>(r)];
    for (const auto& m : opt.mask)
      if (!all.find(Species::from_name(m).name)) warn(fmt::format("--mask: species '{}' does not occur in {}", m, opt.input));
    for (const auto& [sp, v] : opt.species_values)
      if (!all.find(Species::from_name(sp).name))
        warn(fmt::format("--scalar: species '{}' does not occur in {}", sp, opt.input));
  }
  const size_t scan_chunk = std::max<size_t>(1024, (16u << 20) / R);

  if (!bitmap_ok) {
    // Negative or huge ids: hash-partition into rounds that fit the budget
    // and sort each.
    const uint64_t per_round = std::max<uint64_t>(1, (opt.mem_bytes / 4) / 16);
    const uint64_t parts = (n + per_round - 1) / per_round;
    for (uint64_t part = 0; part < parts; ++part) {
      std::vector<std::pair<int64_t, uint64_t>> ids;
      spill.scan(R, scan_chunk, [&](const unsigned char* p, size_t m, uint64_t first) {
        for (size_t i = 0; i < m; ++i) {
          const Record r{p + i * R};
          const int64_t id = r.id();
          if ((static_cast<uint64_t>(id) * 0x9E3779B97F4A7C15ULL >> 32) % parts == part)
            ids.push_back({id, r.input_index(lay, first + i)});
        }
      });
      tbb::parallel_sort(ids.begin(), ids.end());
      for (size_t i = 1; i < ids.size(); ++i)
        if (ids[i].first == ids[i - 1].first && ids[i].second < dup_second) {
          dup_id = ids[i].first;
          dup_second = ids[i].second;
        }
    }
  }
  if (dup_second != std::numeric_limits<uint64_t>::max()) {
    uint64_t first_seen = 0;
    bool found = false;
    spill.scan(R, scan_chunk, [&](const unsigned char* p, size_t m, uint64_t first) {
      for (size_t i = 0; i < m && !found; ++i)
        if (Record{p + i * R}.id() == dup_id) {
          first_seen = Record{p + i * R}.input_index(lay, first + i);
          found = true;
        }
    });
    throw InputError(fmt::format("{}: duplicate atom id {} (first at {})", reader->atom_location(dup_second),
                                 dup_id, reader->atom_location(first_seen)));
  }

  // ---- layout: the k-d split of the histogram; outer faces cover every atom.
  Vec3 root_lo, root_hi;
  {
    auto [alo, ahi] = half_open_domain(mn, mx);
    for (int a = 0; a < 3; ++a) {
      root_lo[a] = std::min(alo[a], hist.lo()[a]);
      root_hi[a] = std::max(ahi[a], hist.hi()[a]);
    }
  }
  timing_mark("import.ids");
  const BrickLayout layout = BrickLayout::build(hist, opt.brick_atoms, root_lo, root_hi);
  timing_mark("import.layout");
  const size_t nb = layout.size();
  std::vector<BrickInfo> bricks(nb);
  for (size_t b = 0; b < nb; ++b) {
    bricks[b].lo = layout.regions()[b].first;
    bricks[b].hi = layout.regions()[b].second;
    bricks[b].atom_lo = {mx[0], mx[1], mx[2]};
    bricks[b].atom_hi = {mn[0], mn[1], mn[2]};
    bricks[b].count = layout.counts()[b];
  }
  uint64_t off = 0;
  for (auto& b : bricks) {
    b.offset = off;
    off += b.count;
  }
  MVIS_CHECK(off == n);

  // ---- the store
  StoreMeta meta;
  meta.box = hdr.box;
  if (!meta.box.defined) {
    meta.box = Box::orthogonal(mn, mx, {false, false, false});
    meta.box.defined = false;  // recorded as "no cell": the edges are the atoms' bounds
  }
  meta.species = species;
  meta.scalar_names = scalar_names;
  meta.atoms = n;
  meta.bounds_lo = mn;
  meta.bounds_hi = mx;
  meta.timestep = hdr.timestep;
  meta.time = hdr.time;
  meta.has_time = hdr.has_time;
  meta.units = hdr.units;
  meta.source = opt.input;
  meta.crystal = opt.crystal ? opt.crystal : hdr.crystal;  // --crystal wins over a block in the input
  meta.crystal_orientation_auto = opt.crystal_orientation_auto;
  {
    JsonWriter j;
    j.begin_object();
    j.key("input").value(opt.input);
    j.key("format").value(reader->format());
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
  }
  StoreWriter writer(opt.output, opt.force, meta, nb);

  // ---- rounds: consecutive bricks whose atoms fit the budget. A round
  // holds its records; bricks are then sorted and converted a group of
  // `threads` at a time, so only those need their sort keys and the
  // struct-of-arrays copy the store takes.
  Progress prog("import: writing bricks", n, "atoms");
  uint64_t max_count = 0;
  for (const auto& br : bricks) max_count = std::max(max_count, br.count);
  const size_t group = static_cast<size_t>(threads);
  const uint64_t group_bytes = group * max_count * (R + 24);
  if (group_bytes + max_count * R > round_budget)
    throw UsageError(fmt::format("the largest brick ({} atoms) needs {} with {} threads, more than --mem {} "
                                 "allows; lower --brick-atoms or --threads, or raise --mem",
                                 max_count, format_bytes(double(group_bytes + max_count * R)), group,
                                 format_bytes(opt.mem_bytes)));
  ImportReport rep;
  struct Scratch {
    std::vector<MortonEntry> keys, tmp;
    std::vector<unsigned char> rows;  // a brick's records, gathered (in-memory spill)
  };
  tbb::enumerable_thread_specific<Scratch> scratch;
  BrickWriter out(writer, queue_depth);
  // Sorts brick b, whose records lie at r0 in file order, along a Morton
  // curve (ties by id: ids are unique, so the order depends only on the
  // atoms, not on the scan) into a batch for the store.
  auto make_batch = [&](size_t b, const unsigned char* r0, Scratch& sc) -> AtomBatch* {
    BrickInfo& br = bricks[b];
    const size_t m = br.count;
    sc.keys.resize(m);
    MortonEntry* keys = sc.keys.data();
    for (size_t i = 0; i < m; ++i) {
      const Record r{r0 + i * R};
      const Vec3 q = r.pos();
      for (int a = 0; a < 3; ++a) {
        br.atom_lo[a] = std::min(br.atom_lo[a], q[a]);
        br.atom_hi[a] = std::max(br.atom_hi[a], q[a]);
      }
      keys[i] = {morton_key(q, br.lo, br.hi), r.id(), static_cast<uint32_t>(i)};
    }
    sort_morton(keys, m, sc.tmp);
    AtomBatch& o = *out.take().release();
    o.position.resize(3 * m);
    o.id.resize(m);
    o.species.resize(m);
    o.scalars.resize(lay.nscalars);
    for (auto& v : o.scalars) v.resize(m);
    for (size_t i = 0; i < m; ++i) {
      const Record r{r0 + size_t{keys[i].row} * R};
      std::memcpy(&o.position[3 * i], r.p, 24);
      o.id[i] = keys[i].id;
      o.species[i] = remap[static_cast<size_t>(r.species())];
      for (size_t k = 0; k < lay.nscalars; ++k) o.scalars[k][i] = r.scalar(k);
    }
    return &o;
  };
  // Bricks [b0, b1) sorted in parallel and queued in order for the store,
  // whose thread writes them while this one goes on (to the next round).
  // rows_of(b, scratch) gives brick b's records.
  auto run_bricks = [&](size_t b0, size_t b1, auto&& rows_of) {
    size_t next_brick = b0;
    tbb::parallel_pipeline(
        group + 1,
        tbb::make_filter<void, size_t>(tbb::filter_mode::serial_in_order,
                                       [&](tbb::flow_control& fc) -> size_t {
                                         if (next_brick >= b1 || out.failed()) {
                                           fc.stop();
                                           return 0;
                                         }
                                         return next_brick++;
                                       }) &
            tbb::make_filter<size_t, AtomBatch*>(tbb::filter_mode::parallel,
                                                 [&](size_t b) {
                                                   Scratch& sc = scratch.local();
                                                   return make_batch(b, rows_of(b, sc), sc);
                                                 }) &
            tbb::make_filter<AtomBatch*, void>(tbb::filter_mode::serial_in_order,
                                               [&](AtomBatch* o) { out.push(std::unique_ptr<AtomBatch>(o)); }));
  };

  if (spill.in_memory()) {
    // One round over the records in place: each record's cell field takes
    // its brick, and an index lists the records brick by brick, in file
    // order inside a brick (as the scans below place them).
    unsigned char* const recs = spill.data();
    RawBuffer index;
    index.ensure(n * sizeof(uint32_t));
    uint32_t* const order = reinterpret_cast<uint32_t*>(index.data());
    const size_t slices = std::clamp<size_t>((size_t{1} << 22) / std::max<size_t>(nb, 1), 1, 64);
    const uint64_t per = (n + slices - 1) / slices;
    std::vector<uint64_t> at(slices * nb, 0);
    tbb::parallel_for(size_t(0), slices, [&](size_t sl) {
      uint64_t* cnt = &at[sl * nb];
      for (uint64_t i = sl * per; i < std::min(n, (sl + 1) * per); ++i) {
        unsigned char* p = recs + i * R;
        const uint32_t b = layout.brick_of_cell(Record{p}.cell());
        std::memcpy(p + 36, &b, 4);
        ++cnt[b];
      }
    });
    for (size_t b = 0; b < nb; ++b) {
      uint64_t pos = bricks[b].offset;
      for (size_t sl = 0; sl < slices; ++sl) {
        const uint64_t c = at[sl * nb + b];
        at[sl * nb + b] = pos;
        pos += c;
      }
      MVIS_CHECK(pos == bricks[b].offset + bricks[b].count);
    }
    tbb::parallel_for(size_t(0), slices, [&](size_t sl) {
      uint64_t* cur = &at[sl * nb];
      for (uint64_t i = sl * per; i < std::min(n, (sl + 1) * per); ++i) {
        uint32_t b;
        std::memcpy(&b, recs + i * R + 36, 4);
        order[cur[b]++] = static_cast<uint32_t>(i);
      }
    });
    at = {};
    timing_mark("import.gather");
    rep.rounds = 1;
    run_bricks(0, nb, [&](size_t b, Scratch& sc) -> const unsigned char* {
      const uint64_t o0 = bricks[b].offset, m = bricks[b].count;
      sc.rows.resize(m * R);
      // The records lie all over the spill: fetch ahead, or every one
      // waits for memory.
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
  } else {
    // Rounds: consecutive bricks whose records fit the budget. The first
    // round scans the whole spill; on the way it deals every other
    // record, in file order and with its brick in place of its cell, into
    // its own round's region of a second spill, so each later round reads
    // just its own records and looks up no brick.
    const uint64_t queue_bytes = queue_bytes_for(max_count);
    const uint64_t room = round_budget - group_bytes - std::min(queue_bytes, (round_budget - group_bytes) / 2);
    const uint64_t stage_total = 16u << 20;  // write buffers of the later rounds, together
    const uint64_t cap = std::max<uint64_t>(1, (room - std::min(stage_total, room / 4)) / R);
    std::vector<size_t> round_first;  // first brick of each round, then nb
    for (size_t b = 0; b < nb;) {
      round_first.push_back(b);
      uint64_t atoms = 0;
      size_t e = b;
      while (e < nb && (e == b || atoms + bricks[e].count <= cap)) atoms += bricks[e++].count;
      b = e;
    }
    round_first.push_back(nb);
    const size_t nrounds = round_first.size() - 1;
    std::vector<uint32_t> round_of_brick(nb, 0);
    std::vector<uint64_t> region(nrounds + 1, 0);  // byte offset of each round in the second spill
    for (size_t k = 0; k < nrounds; ++k) {
      uint64_t atoms = 0;
      for (size_t b = round_first[k]; b < round_first[k + 1]; ++b) {
        round_of_brick[b] = static_cast<uint32_t>(k);
        atoms += bricks[b].count;
      }
      region[k + 1] = region[k] + (k == 0 ? 0 : atoms * R);
    }
    std::unique_ptr<Spill> later;
    std::vector<std::vector<unsigned char>> stage;  // per later round
    std::vector<uint64_t> staged_out;               // bytes written of each region
    const size_t stage_bytes =
        nrounds > 1 ? std::max<size_t>(64, static_cast<size_t>(std::min(stage_total, room / 4) / (nrounds - 1)) / R) * R
                    : 0;
    if (nrounds > 1) {
      later = std::make_unique<Spill>(tmpdir + "/." + base_of(opt.output) + ".rounds.tmp", false, 0);
      stage.resize(nrounds);
      staged_out.assign(nrounds, 0);
    }
    auto flush_stage = [&](size_t k) {
      later->write_at(region[k] + staged_out[k], stage[k].data(), stage[k].size());
      staged_out[k] += stage[k].size();
      stage[k].clear();
    };
    RawBuffer buf;
    std::vector<uint32_t> chunk_brick;  // brick of each record of a scan chunk
    for (size_t round = 0; round < nrounds; ++round) {
      const size_t b0 = round_first[round], b1 = round_first[round + 1];
      uint64_t atoms = 0;
      for (size_t b = b0; b < b1; ++b) atoms += bricks[b].count;
      ++rep.rounds;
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
            const uint32_t b = round == 0 ? layout.brick_of_cell(Record{p + i * R}.cell()) : Record{p + i * R}.cell();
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
            const size_t k = round_of_brick[b];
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
            MVIS_CHECK(staged_out[k] == region[k + 1] - region[k]);
            stage[k] = {};
          }
          spill.drop();  // every record is now in its round's region
          later->take_scan_buffer(spill);
        }
      } else {
        later->scan_range(region[round], region[round + 1] - region[round], R, scan_chunk, gather);
      }
      for (size_t b = b0; b < b1; ++b) MVIS_CHECK(cursor[b - b0] == bricks[b].count);
      timing_mark("import.gather");
      run_bricks(b0, b1, [&](size_t b, Scratch&) -> const unsigned char* { return rows + (bricks[b].offset - base) * R; });
      timing_mark("import.sort");
      if (out.failed()) break;  // finish() below rethrows the store's error
      prog.update(bricks[b1 - 1].offset + bricks[b1 - 1].count);
    }
  }
  out.finish();
  timing_mark("import.sort+write");
  if (const char* t = std::getenv("MVIS_TIMING"); t && *t && *t != '0')
    fmt::print(stderr, "timing: import.store-busy {:.3f} s (HDF5 writes on the writer thread, overlapped)\n",
               out.busy_seconds());
  timing_mark("import.write");
  writer.set_bricks(bricks);
  writer.commit();
  timing_mark("import.commit");
  prog.finish();

  rep.atoms = n;
  rep.masked = masked_atoms;
  rep.bricks = nb;
  rep.min_brick = std::numeric_limits<uint64_t>::max();
  for (const auto& b : bricks) {
    rep.min_brick = std::min(rep.min_brick, b.count);
    rep.max_brick = std::max(rep.max_brick, b.count);
  }
  rep.input_bytes = reader->file_size();
  rep.seconds = clock.seconds();
  return rep;
}

}  // namespace mvis
