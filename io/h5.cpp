#include "io/h5.h"

#include <fmt/format.h>
#include <libdeflate.h>
#include <zlib.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <csetjmp>
#include <csignal>
#include <cstdlib>
#include <cstring>
#include <cstdio>
#include <filesystem>
#include <iterator>
#include <new>
#include <unordered_set>

#include "io/error.h"
#include "io/temp_files.h"

namespace mvis::h5 {

std::recursive_mutex& h5_mutex() {
  static std::recursive_mutex m;
  return m;
}

void init() {
  static std::once_flag once;
  std::call_once(once, [] {
    // No library shutdown at exit: after a failed write (full disk) HDF5
    // would try to flush the abandoned file again and crash on the way out.
    H5dont_atexit();
    // mvis locks its stores itself (io/lock.h); HDF5's flock would make
    // the store's own FileLock conflict with HDF5 in the same process.
    setenv("HDF5_USE_FILE_LOCKING", "FALSE", 1);
  });
  thread_local bool quiet = false;
  if (!quiet) {
    H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
    quiet = true;
  }
}

Id& Id::operator=(Id&& o) noexcept {
  if (this != &o) {
    reset();
    id_ = o.id_;
    o.id_ = -1;
  }
  return *this;
}
Id::~Id() { reset(); }
void Id::reset() {
  if (id_ >= 0) H5Idec_ref(id_);
  id_ = -1;
}

std::string error_detail() {
  // The innermost entry names the cause ("data error detected by Fletcher32
  // checksum", "addr overflow"); the outer ones only repeat "read failed".
  std::string out;
  H5Ewalk2(
      H5E_DEFAULT, H5E_WALK_UPWARD,
      [](unsigned, const H5E_error2_t* e, void* data) -> herr_t {
        auto* o = static_cast<std::string*>(data);
        if (o->empty() && e->desc) *o = e->desc;
        return 0;
      },
      &out);
  return out.empty() ? "HDF5 reports no cause" : out;
}

std::string os_failure() {
  // The sec2 driver's entry reads "file read failed: time = ..., filename =
  // ..., errno = 5, error message = 'Input/output error', ..."; only the
  // last part says anything to a user.
  std::string out;
  H5Ewalk2(
      H5E_DEFAULT, H5E_WALK_UPWARD,
      [](unsigned, const H5E_error2_t* e, void* data) -> herr_t {
        auto* o = static_cast<std::string*>(data);
        // only the file driver's own entries are the system's: a bad
        // metadata checksum says "read failed" too, one level up
        if (!o->empty() || e->maj_num != H5E_IO) return 0;
        const std::string desc = e->desc ? e->desc : "read failed";
        const std::string key = "error message = '";
        const size_t at = desc.find(key);
        const size_t end = at == std::string::npos ? at : desc.find('\'', at + key.size());
        *o = end == std::string::npos ? desc : desc.substr(at + key.size(), end - at - key.size());
        return 0;
      },
      &out);
  return out;
}

namespace {
std::string name_of(ssize_t (*get)(hid_t, char*, size_t), hid_t obj) {
  std::string s(512, '\0');
  const ssize_t n = get(obj, s.data(), s.size());
  s.resize(n > 0 ? std::min<size_t>(static_cast<size_t>(n), s.size() - 1) : 0);
  return s;
}

/// After a failed lookup of `what` under `loc`: an IoError naming the file
/// when the operating system failed the read (EIO, ...); a missing object
/// is the caller's to report.
void throw_if_os_failure(hid_t loc, const std::string& what) {
  const std::string cause = os_failure();
  if (!cause.empty())
    throw IoError(fmt::format("{}: reading '{}' failed: {}", name_of(H5Fget_name, loc), what, cause));
}
}  // namespace

void check_read(herr_t e, hid_t dset, const std::string& rows) {
  if (e >= 0) return;
  const std::string cause = error_detail();
  const std::string file = name_of(H5Fget_name, dset), object = name_of(H5Iget_name, dset);
  throw IoError(fmt::format("{}: dataset '{}'{} cannot be read: {} (damaged file? 'mvis verify' checks every chunk)",
                            file, object, rows.empty() ? "" : " " + rows, cause));
}

// ------------------------------------------------------- fault containment

namespace {
/// One contain() in progress on this thread; the innermost is jumped to.
struct FaultScope {
  sigjmp_buf env;
  FaultScope* outer = nullptr;
};
thread_local FaultScope* t_scope = nullptr;

constexpr int kFaultSignals[] = {SIGFPE, SIGSEGV, SIGBUS};
struct sigaction g_previous[std::size(kFaultSignals)];

void on_fault(int sig, siginfo_t* info, void* context) {
  if (FaultScope* s = t_scope) siglongjmp(s->env, sig);
  // Not inside HDF5 on this thread: what would have happened without mvis.
  for (size_t i = 0; i < std::size(kFaultSignals); ++i) {
    if (kFaultSignals[i] != sig) continue;
    const struct sigaction& p = g_previous[i];
    if ((p.sa_flags & SA_SIGINFO) && p.sa_sigaction) {
      p.sa_sigaction(sig, info, context);
    } else if (p.sa_handler != SIG_DFL && p.sa_handler != SIG_IGN) {
      p.sa_handler(sig);
    } else {
      // the default action: the process dies of the signal as it would
      // have (raised, it is delivered when the handler returns; a fault
      // would also recur when the instruction runs again)
      signal(sig, SIG_DFL);
      raise(sig);
    }
    return;
  }
}

void install_fault_handlers() {
  static std::once_flag once;
  std::call_once(once, [] {
    for (size_t i = 0; i < std::size(kFaultSignals); ++i) {
      struct sigaction a {};
      a.sa_sigaction = on_fault;
      a.sa_flags = SA_SIGINFO | SA_ONSTACK;
      sigemptyset(&a.sa_mask);
      sigaction(kFaultSignals[i], &a, &g_previous[i]);
    }
  });
}

const char* signal_name(int sig) {
  return sig == SIGFPE ? "SIGFPE" : sig == SIGSEGV ? "SIGSEGV" : sig == SIGBUS ? "SIGBUS" : "a signal";
}
}  // namespace

void contain(const std::string& file, const std::string& object, const std::function<void()>& f) {
  install_fault_handlers();
  FaultScope scope;
  scope.outer = t_scope;
  // Only the library's C frames (and f's call, which owns nothing) lie
  // between here and a fault; the jump skips no destructor of mvis.
  if (const int sig = sigsetjmp(scope.env, 1); sig != 0) {
    t_scope = scope.outer;
    throw InputError(fmt::format("{}: malformed HDF5 dataset '{}' (the HDF5 library faulted on it: {}; the file "
                                 "is damaged)",
                                 file, object, signal_name(sig)));
  }
  t_scope = &scope;
  try {
    f();
  } catch (...) {
    t_scope = scope.outer;
    throw;
  }
  t_scope = scope.outer;
}

std::string file_name(hid_t obj) { return name_of(H5Fget_name, obj); }

hid_t open_contained(hid_t loc, const std::string& name) {
  hid_t d = -1;
  contain(file_name(loc), name, [&] { d = H5Dopen2(loc, name.c_str(), H5P_DEFAULT); });
  return d;
}

hid_t fopen_contained(const std::string& path) {
  hid_t f = -1;
  contain(path, "/", [&] { f = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT); });
  return f;
}

namespace {
/// Deflated chunks whose inflated size was found right, by the process-wide
/// serial number of their open file (H5O_info_t::fileno: never reused while the
/// process runs), file address and stored size: a read of part of a chunk
/// (a brick's rows) does not inflate it again. Bounded: cleared when full.
std::mutex g_seen_mutex;
std::unordered_set<std::string> g_seen_chunks;
std::string seen_key(unsigned long fileno, haddr_t addr, hsize_t size) {
  return fmt::format("{}:{}:{}", fileno, addr, size);
}
bool deflated_chunk_seen(unsigned long fileno, haddr_t addr, hsize_t size) {
  std::lock_guard<std::mutex> lock(g_seen_mutex);
  return g_seen_chunks.count(seen_key(fileno, addr, size)) > 0;
}
void remember_deflated_chunk(unsigned long fileno, haddr_t addr, hsize_t size) {
  std::lock_guard<std::mutex> lock(g_seen_mutex);
  if (g_seen_chunks.size() >= (1u << 20)) g_seen_chunks.clear();
  g_seen_chunks.insert(seen_key(fileno, addr, size));
}

/// The deflated chunk of `dset` at `at`, `stored` bytes in the file, read
/// raw (H5Dread_chunk) and inflated into a buffer of exactly the bytes it
/// must give: `chunk_bytes` (elements x element size), +4 when the checksum
/// was applied before deflate (`sum_inside`). HDF5 1.10.8 does not compare
/// what its deflate filter returns with the chunk's size: a stream that
/// inflates short leaves the rest of the chunk buffer uninitialised (heap
/// bytes read as atoms), one that inflates long is cut silently. Returns
/// what is wrong ("inflates to N bytes, ...") or empty when the size is
/// right, or when the chunk is damaged otherwise (its checksum or its zlib
/// stream fails): that is HDF5's read to report (exit 3, naming the
/// checksum), as for every damaged chunk. `complete`: the chunk passed every
/// check HDF5's read makes (its sum, its stream, its size).
std::string check_inflated_size(hid_t dset, const std::vector<hsize_t>& at, hsize_t stored, uint64_t chunk_bytes,
                                bool summed, bool sum_inside, const std::string& object, bool* complete) {
  *complete = false;
  const uint64_t want = chunk_bytes + (sum_inside ? 4 : 0);
  // deflate's worst case (stored blocks: 5 bytes per 64 KiB and the zlib
  // header and trailer) with room for other encoders
  const uint64_t most = want + want / 64 + 1024 + (summed && !sum_inside ? 4 : 0);
  if (stored > most)
    return fmt::format("holds {} bytes, more than deflate makes of the {} its layout and type say", stored, want);
  thread_local std::vector<unsigned char> raw, inflated;
  raw.resize(stored);
  uint32_t filters = 0;
  herr_t e = -1;
  contain(file_name(dset), object, [&] { e = H5Dread_chunk(dset, H5P_DEFAULT, at.data(), &filters, raw.data()); });
  if (e < 0) return {};  // unreadable: the read says why
  size_t body = stored;
  if (summed && !sum_inside) {
    if (body < 4) return {};
    body -= 4;
    const uint32_t sum = fletcher32(raw.data(), body);
    uint32_t kept = 0;
    for (int b = 0; b < 4; ++b) kept |= static_cast<uint32_t>(raw[body + b]) << (8 * b);
    if (kept != sum) return {};  // HDF5's Fletcher32 fails the read
  }
  thread_local struct Holder {
    libdeflate_decompressor* z = libdeflate_alloc_decompressor();
    ~Holder() { libdeflate_free_decompressor(z); }
  } holder;
  if (!holder.z) throw std::bad_alloc();
  inflated.resize(want);
  size_t in = 0, out = 0;
  const libdeflate_result r =
      libdeflate_zlib_decompress_ex(holder.z, raw.data(), body, inflated.data(), want, &in, &out);
  // a big chunk's buffers are not kept for the rest of the process
  const auto release = [] {
    if (inflated.capacity() > (64u << 20)) std::vector<unsigned char>().swap(inflated);
    if (raw.capacity() > (64u << 20)) std::vector<unsigned char>().swap(raw);
  };
  release();
  if (r == LIBDEFLATE_INSUFFICIENT_SPACE)
    return fmt::format("inflates to more than the {} bytes its layout and type say", want);
  if (r != LIBDEFLATE_SUCCESS) return {};  // a damaged stream: HDF5's inflate fails the read
  if (out != want) return fmt::format("inflates to {} bytes, its layout and type say {}", out, want);
  // every check HDF5's read of it would make: the sum, the stream (its
  // Adler-32 included) and now the size
  *complete = !sum_inside;
  return {};
}
}  // namespace

bool check_readable(hid_t dset, hid_t fs, const std::string& object) {
  const auto refuse = [&](const std::string& why) {
    const std::string path = name_of(H5Iget_name, dset);
    throw InputError(fmt::format("{}: malformed HDF5 dataset '{}': {} (damaged file)", file_name(dset),
                                 path.empty() ? object : path, why));
  };
  Id type = check(H5Dget_type(dset), "H5Dget_type " + object);
  const H5T_class_t cls = H5Tget_class(type);
  const size_t elem = H5Tget_size(type);
  if ((cls == H5T_INTEGER || cls == H5T_FLOAT) && elem != 1 && elem != 2 && elem != 4 && elem != 8)
    refuse(fmt::format("a number of {} bytes", elem));
  Id dcpl = check(H5Dget_create_plist(dset), "H5Dget_create_plist " + object);
  if (H5Pget_layout(dcpl) != H5D_CHUNKED) return false;
  Id space = check(H5Dget_space(dset), "H5Dget_space " + object);
  const int rank = H5Sget_simple_extent_ndims(space);
  if (rank <= 0 || rank > H5S_MAX_RANK) return false;
  std::vector<hsize_t> chunk(rank), dims(rank);
  if (H5Pget_chunk(dcpl, rank, chunk.data()) != rank) refuse("its chunk rank differs from its rank");
  H5Sget_simple_extent_dims(space, dims.data(), nullptr);
  uint64_t chunk_bytes = elem;
  for (int i = 0; i < rank; ++i) {
    if (chunk[i] == 0) refuse(fmt::format("chunk dimension {} is 0", i));
    chunk_bytes *= chunk[i];
    if (chunk_bytes > (uint64_t{1} << 32)) refuse("a chunk over 4 GiB");
  }
  if (H5Tis_variable_str(type) > 0 || H5Tdetect_class(type, H5T_VLEN) > 0) return false;
  // Which filters may change a chunk's size: shuffle never does, the
  // checksum adds 4 bytes, deflate is checked by inflating the chunk (below);
  // with any other filter (szip, n-bit, scale-offset, a plugin) the stored
  // size says nothing and the chunk is left to HDF5.
  int sum_filter = -1, deflate_filter = -1;
  const int nfilters = H5Pget_nfilters(dcpl);
  for (int i = 0; i < nfilters; ++i) {
    unsigned flags = 0;
    size_t nelem = 0;
    const H5Z_filter_t id =
        H5Pget_filter2(dcpl, static_cast<unsigned>(i), &flags, &nelem, nullptr, 0, nullptr, nullptr);
    if (id == H5Z_FILTER_FLETCHER32 && sum_filter < 0) sum_filter = i;
    else if (id == H5Z_FILTER_DEFLATE && deflate_filter < 0) deflate_filter = i;
    else if (id != H5Z_FILTER_SHUFFLE) return false;
  }
  // The chunks the selection touches.
  std::vector<hsize_t> lo(rank, 0), hi(rank);
  if (fs == H5S_ALL || H5Sget_select_npoints(fs) <= 0 || H5Sget_select_bounds(fs, lo.data(), hi.data()) < 0) {
    if (fs != H5S_ALL) return false;  // nothing selected
    for (int i = 0; i < rank; ++i) {
      if (dims[i] == 0) return false;
      hi[i] = dims[i] - 1;
    }
  }
  unsigned long fileno = 0;  // 0: not known, every chunk inflated
  if (deflate_filter >= 0) {
    H5O_info_t oi{};
    if (H5Oget_info2(dset, &oi, H5O_INFO_BASIC) >= 0) fileno = oi.fileno;
  }
  std::vector<hsize_t> at(rank);
  for (int i = 0; i < rank; ++i) at[i] = lo[i] / chunk[i] * chunk[i];
  bool all_checked = deflate_filter >= 0;
  while (true) {
    unsigned mask = 0;
    haddr_t addr = HADDR_UNDEF;
    hsize_t size = 0;
    if (H5Dget_chunk_info_by_coord(dset, at.data(), &mask, &addr, &size) < 0 || addr == HADDR_UNDEF) {
      all_checked = false;  // no chunk (fill values) or no index entry: HDF5's to read
    } else {
      const bool summed = sum_filter >= 0 && !(mask & (1u << sum_filter));
      if (deflate_filter < 0 || (mask & (1u << deflate_filter))) {
        all_checked = false;  // its sum is HDF5's read to check
        const uint64_t want = chunk_bytes + (summed ? 4 : 0);
        if (size != want)
          refuse(fmt::format("the chunk at row {} holds {} bytes, its layout and type say {}", at[0], size, want));
      } else if (fileno == 0 || !deflated_chunk_seen(fileno, addr, size)) {
        bool complete = false;
        const std::string bad = check_inflated_size(dset, at, size, chunk_bytes, summed,
                                                    summed && sum_filter < deflate_filter, object, &complete);
        if (!bad.empty()) refuse(fmt::format("the chunk at row {} {}", at[0], bad));
        if (!complete) all_checked = false;
        else if (fileno != 0) remember_deflated_chunk(fileno, addr, size);
      }
    }
    int i = rank - 1;
    for (; i >= 0; --i) {
      at[i] += chunk[i];
      if (at[i] <= hi[i]) break;
      at[i] = lo[i] / chunk[i] * chunk[i];
    }
    if (i < 0) break;
  }
  return all_checked;
}

Id check(hid_t id, const std::string& what) {
  if (id < 0) throw IoError(fmt::format("HDF5: {} failed", what));
  return Id(id);
}
void check(herr_t e, const std::string& what) {
  if (e < 0) throw IoError(fmt::format("HDF5: {} failed", what));
}

bool exists(hid_t loc, const std::string& path) {
  // Walk each component: H5Lexists fails on a missing intermediate group.
  size_t pos = 0;
  while (true) {
    size_t next = path.find('/', pos + 1);
    std::string part = path.substr(0, next);
    if (!part.empty() && part != "/") {
      const htri_t e = H5Lexists(loc, part.c_str(), H5P_DEFAULT);
      if (e < 0) throw_if_os_failure(loc, part);
      if (e <= 0) return false;
    }
    if (next == std::string::npos) return true;
    pos = next;
  }
}

Id group_create_plist() {
  Id p = check(H5Pcreate(H5P_GROUP_CREATE), "H5Pcreate");
  check(H5Pset_obj_track_times(p, false), "H5Pset_obj_track_times");
  return p;
}

Id dataset_create_plist() {
  Id p = check(H5Pcreate(H5P_DATASET_CREATE), "H5Pcreate");
  check(H5Pset_obj_track_times(p, false), "H5Pset_obj_track_times");
  return p;
}

Id chunked_plist(int rank, const hsize_t* chunk, bool compress) {
  Id p = dataset_create_plist();
  check(H5Pset_chunk(p, rank, chunk), "H5Pset_chunk");
  if (compress) {
    check(H5Pset_shuffle(p), "H5Pset_shuffle");
    check(H5Pset_deflate(p, 1), "H5Pset_deflate");
  }
  // Last in the pipeline: the checksum covers the bytes on disk.
  if (checksums_on()) check(H5Pset_fletcher32(p), "H5Pset_fletcher32");
  return p;
}

bool checksums_on() {
  static const bool on = [] {
    const char* v = std::getenv("MVIS_NO_CHECKSUM");
    return v == nullptr || std::strcmp(v, "1") != 0;
  }();
  return on;
}

uint32_t fletcher32(const unsigned char* data, size_t bytes) {
  // HDF5's H5_checksum_fletcher32 (H5checksum.c): big-endian 16-bit words,
  // sums folded every 360 words so they cannot overflow. (A closed form per
  // 360-word block, sum2 += n * sum1 + sum_i (n - i) w_i, gives the same
  // bits but measured 1.2-1.4 GB/s against this loop's 1.5-1.6 at -O2: GCC
  // vectorizes it only at -O3, 2.0 GB/s; bench/RESULTS.md, 2026-12-23.)
  uint32_t sum1 = 0, sum2 = 0;
  size_t words = bytes / 2;
  while (words) {
    size_t n = std::min<size_t>(words, 360);
    words -= n;
    do {
      sum1 += static_cast<uint32_t>((data[0] << 8) | data[1]);
      data += 2;
      sum2 += sum1;
    } while (--n);
    sum1 = (sum1 & 0xffff) + (sum1 >> 16);
    sum2 = (sum2 & 0xffff) + (sum2 >> 16);
  }
  if (bytes % 2) {
    sum1 += static_cast<uint32_t>(*data << 8);
    sum2 += sum1;
    sum1 = (sum1 & 0xffff) + (sum1 >> 16);
    sum2 = (sum2 & 0xffff) + (sum2 >> 16);
  }
  sum1 = (sum1 & 0xffff) + (sum1 >> 16);
  sum2 = (sum2 & 0xffff) + (sum2 >> 16);
  return (sum2 << 16) | sum1;
}

Id create_group(hid_t loc, const std::string& name) {
  Id gcpl = group_create_plist();
  return check(H5Gcreate2(loc, name.c_str(), H5P_DEFAULT, gcpl, H5P_DEFAULT),
               "create group " + name);
}

Id open_group(hid_t loc, const std::string& name) {
  hid_t g = H5Gopen2(loc, name.c_str(), H5P_DEFAULT);
  if (g < 0) throw_if_os_failure(loc, name);
  // there but not to be opened (HDF5 could not read its header: a damaged
  // file) is not "missing": say which file, and HDF5's own reason
  if (g < 0) {
    const std::string why = error_detail();  // before H5Lexists clears the stack
    if (H5Lexists(loc, name.c_str(), H5P_DEFAULT) > 0)
      throw InputError(fmt::format("{}: group '{}' cannot be opened: {} (damaged file)", file_name(loc), name, why));
  }
  if (g < 0) throw InputError(fmt::format("group '{}' is missing", name));
  return Id(g);
}

Id open_dataset(hid_t loc, const std::string& name) {
  hid_t d = open_contained(loc, name);
  if (d < 0) throw_if_os_failure(loc, name);
  if (d < 0) throw InputError(fmt::format("dataset '{}' is missing", name));
  return Id(d);
}

namespace {
void write_attr_raw(hid_t obj, const std::string& name, hid_t type, hid_t space, const void* data) {
  if (H5Aexists(obj, name.c_str()) > 0) H5Adelete(obj, name.c_str());
  Id a = check(H5Acreate2(obj, name.c_str(), type, space, H5P_DEFAULT, H5P_DEFAULT),
               "create attribute " + name);
  check(H5Awrite(a, type, data), "write attribute " + name);
}
}  // namespace

void write_attr(hid_t obj, const std::string& name, const std::string& value) {
  Id t = check(H5Tcopy(H5T_C_S1), "H5Tcopy");
  H5Tset_size(t, value.empty() ? 1 : value.size());
  H5Tset_strpad(t, H5T_STR_NULLPAD);
  Id s = check(H5Screate(H5S_SCALAR), "H5Screate");
  std::string v = value.empty() ? std::string(1, '\0') : value;
  write_attr_raw(obj, name, t, s, v.data());
}

void write_attr(hid_t obj, const std::string& name, int64_t value) {
  Id s = check(H5Screate(H5S_SCALAR), "H5Screate");
  write_attr_raw(obj, name, H5T_NATIVE_INT64, s, &value);
}

void write_attr(hid_t obj, const std::string& name, double value) {
  Id s = check(H5Screate(H5S_SCALAR), "H5Screate");
  write_attr_raw(obj, name, H5T_NATIVE_DOUBLE, s, &value);
}

void write_attr(hid_t obj, const std::string& name, const std::vector<int32_t>& value) {
  hsize_t n = value.size();
  Id s = check(H5Screate_simple(1, &n, nullptr), "H5Screate_simple");
  write_attr_raw(obj, name, H5T_NATIVE_INT32, s, value.data());
}

void write_attr(hid_t obj, const std::string& name, const std::vector<std::string>& value) {
  size_t len = 1;
  for (const auto& v : value) len = std::max(len, v.size());
  std::vector<char> buf(len * value.size(), '\0');
  for (size_t i = 0; i < value.size(); ++i) std::memcpy(&buf[i * len], value[i].data(), value[i].size());
  Id t = check(H5Tcopy(H5T_C_S1), "H5Tcopy");
  H5Tset_size(t, len);
  H5Tset_strpad(t, H5T_STR_NULLPAD);
  hsize_t n = value.size();
  Id s = check(H5Screate_simple(1, &n, nullptr), "H5Screate_simple");
  write_attr_raw(obj, name, t, s, buf.data());
}

bool has_attr(hid_t obj, const std::string& name) {
  const htri_t e = H5Aexists(obj, name.c_str());
  if (e < 0) throw_if_os_failure(obj, "attribute " + name);
  return e > 0;
}

std::string read_attr_string(hid_t obj, const std::string& name) {
  hid_t ah = H5Aopen(obj, name.c_str(), H5P_DEFAULT);
  if (ah < 0) throw_if_os_failure(obj, "attribute " + name);
  if (ah < 0) throw InputError(fmt::format("attribute '{}' is missing", name));
  Id a(ah);
  Id t = check(H5Aget_type(a), "H5Aget_type");
  if (H5Tget_class(t) != H5T_STRING) throw InputError(fmt::format("attribute '{}' is not a string", name));
  if (H5Tis_variable_str(t) > 0) {
    char* s = nullptr;
    Id mt = check(H5Tcopy(H5T_C_S1), "H5Tcopy");
    H5Tset_size(mt, H5T_VARIABLE);
    H5Tset_cset(mt, H5Tget_cset(t));  // h5py writes UTF-8: HDF5 converts no character sets
    check(H5Aread(a, mt, &s), "read attribute " + name);
    std::string out = s ? s : "";
    H5free_memory(s);
    return out;
  }
  size_t n = H5Tget_size(t);
  std::string out(n, '\0');
  check(H5Aread(a, t, out.data()), "read attribute " + name);
  out.resize(std::strlen(out.c_str()));
  return out;
}

namespace {
template <class T>
T read_scalar_attr(hid_t obj, const std::string& name, hid_t memtype) {
  hid_t ah = H5Aopen(obj, name.c_str(), H5P_DEFAULT);
  if (ah < 0) throw_if_os_failure(obj, "attribute " + name);
  if (ah < 0) throw InputError(fmt::format("attribute '{}' is missing", name));
  Id a(ah);
  T v{};
  check(H5Aread(a, memtype, &v), "read attribute " + name);
  return v;
}
}  // namespace

int64_t read_attr_int(hid_t obj, const std::string& name) {
  return read_scalar_attr<int64_t>(obj, name, H5T_NATIVE_INT64);
}

double read_attr_double(hid_t obj, const std::string& name) {
  return read_scalar_attr<double>(obj, name, H5T_NATIVE_DOUBLE);
}

void read_rows(hid_t dset, hid_t memtype, uint64_t offset, uint64_t count, hsize_t cols, void* out,
               const std::string& name) {
  Id fs = check(H5Dget_space(dset), "H5Dget_space " + name);
  hsize_t start[2] = {offset, 0}, cnt[2] = {count, cols};
  const int nd = cols == 1 ? 1 : 2;
  check(H5Sselect_hyperslab(fs, H5S_SELECT_SET, start, nullptr, cnt, nullptr), "select " + name);
  Id ms = check(H5Screate_simple(nd, cnt, nullptr), "H5Screate_simple");
  check_readable(dset, fs, name);
  herr_t e = -1;
  contain(file_name(dset), name, [&] { e = H5Dread(dset, memtype, ms, fs, H5P_DEFAULT, out); });
  check_read(e, dset, fmt::format("rows {}..{}", offset, offset + count));
}

void write_small(hid_t loc, const std::string& name, hid_t type, const std::vector<hsize_t>& dims,
                 const void* data) {
  Id s = check(H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr), "H5Screate_simple");
  hsize_t total = 1;
  for (auto x : dims) total *= x;
  // One chunk holding it all, so the checksum covers small datasets (the
  // brick table) too; HDF5 cannot chunk an empty fixed-size dataset.
  Id dcpl = total > 0 ? chunked_plist(static_cast<int>(dims.size()), dims.data(), false) : dataset_create_plist();
  Id d = check(H5Dcreate2(loc, name.c_str(), type, s, H5P_DEFAULT, dcpl, H5P_DEFAULT),
               "create dataset " + name);
  if (total > 0) check(H5Dwrite(d, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, data), "write dataset " + name);
}

namespace {
/// The whole of `d` into `out`: checked (check_readable), contained.
void read_whole(hid_t d, hid_t memtype, void* out, const std::string& name) {
  check_readable(d, H5S_ALL, name);
  herr_t e = -1;
  contain(file_name(d), name, [&] { e = H5Dread(d, memtype, H5S_ALL, H5S_ALL, H5P_DEFAULT, out); });
  check_read(e, d, "");
}
}  // namespace

template <class T>
std::vector<T> read_all(hid_t loc, const std::string& name, hid_t memtype, std::vector<hsize_t>* dims) {
  Id d = open_dataset(loc, name);
  Id s = check(H5Dget_space(d), "H5Dget_space");
  int nd = H5Sget_simple_extent_ndims(s);
  std::vector<hsize_t> dd(std::max(nd, 0));
  H5Sget_simple_extent_dims(s, dd.data(), nullptr);
  // what the dataset claims against what the file stores, before any
  // allocation: deflate packs at most ~1032:1, so a claim far above its
  // stored bytes (a damaged extent: 2^58 elements in one fuzzed store) is
  // refused naming the dataset, not met with an out-of-memory error
  long double claimed = sizeof(T);
  for (auto x : dd) claimed *= static_cast<long double>(x);
  const long double stored = static_cast<long double>(H5Dget_storage_size(d));
  if (claimed > std::max<long double>(1 << 20, stored * 1100))
    throw InputError(fmt::format("{}: malformed HDF5 dataset '{}': its extent claims {:.0f} bytes but the file stores "
                                 "{:.0f} (damaged file)",
                                 file_name(d), name, static_cast<double>(claimed), static_cast<double>(stored)));
  hsize_t total = 1;
  for (auto x : dd) total *= x;
  std::vector<T> out(total);
  if (total > 0) read_whole(d, memtype, out.data(), name);
  if (dims) *dims = dd;
  return out;
}
template std::vector<double> read_all<double>(hid_t, const std::string&, hid_t, std::vector<hsize_t>*);
template std::vector<float> read_all<float>(hid_t, const std::string&, hid_t, std::vector<hsize_t>*);
template std::vector<int32_t> read_all<int32_t>(hid_t, const std::string&, hid_t, std::vector<hsize_t>*);
template std::vector<uint64_t> read_all<uint64_t>(hid_t, const std::string&, hid_t, std::vector<hsize_t>*);
template std::vector<uint32_t> read_all<uint32_t>(hid_t, const std::string&, hid_t, std::vector<hsize_t>*);
template std::vector<uint8_t> read_all<uint8_t>(hid_t, const std::string&, hid_t, std::vector<hsize_t>*);
template std::vector<int64_t> read_all<int64_t>(hid_t, const std::string&, hid_t, std::vector<hsize_t>*);
template std::vector<int8_t> read_all<int8_t>(hid_t, const std::string&, hid_t, std::vector<hsize_t>*);

void write_strings(hid_t loc, const std::string& name, const std::vector<std::string>& v) {
  size_t len = 1;
  for (const auto& s : v) len = std::max(len, s.size());
  std::vector<char> buf(len * std::max<size_t>(v.size(), 1), '\0');
  for (size_t i = 0; i < v.size(); ++i) std::memcpy(&buf[i * len], v[i].data(), v[i].size());
  Id t = check(H5Tcopy(H5T_C_S1), "H5Tcopy");
  H5Tset_size(t, len);
  H5Tset_strpad(t, H5T_STR_NULLPAD);
  write_small(loc, name, t, {static_cast<hsize_t>(v.size())}, buf.data());
}

std::vector<std::string> read_strings(hid_t loc, const std::string& name) {
  Id d = open_dataset(loc, name);
  Id t = check(H5Dget_type(d), "H5Dget_type");
  Id s = check(H5Dget_space(d), "H5Dget_space");
  hsize_t n = 0;
  H5Sget_simple_extent_dims(s, &n, nullptr);
  std::vector<std::string> out;
  if (H5Tis_variable_str(t) > 0) {
    std::vector<char*> ptrs(n);
    Id mt = check(H5Tcopy(H5T_C_S1), "H5Tcopy");
    H5Tset_size(mt, H5T_VARIABLE);
    if (n) read_whole(d, mt, ptrs.data(), name);
    for (auto* p : ptrs) out.emplace_back(p ? p : "");
    if (n) H5Dvlen_reclaim(mt, s, H5P_DEFAULT, ptrs.data());
    return out;
  }
  size_t len = H5Tget_size(t);
  std::vector<char> buf(len * n + 1, '\0');
  if (n) read_whole(d, t, buf.data(), name);
  for (hsize_t i = 0; i < n; ++i) {
    std::string sv(&buf[i * len], len);
    sv.resize(std::strlen(sv.c_str()));
    out.push_back(sv);
  }
  return out;
}

// ------------------------------------------------------------ ChunkedWriter

ChunkedWriter::ChunkedWriter(hid_t loc, const std::string& name, hid_t type, size_t elem_size,
                             hsize_t rows, hsize_t cols, hsize_t chunk_rows, bool compress)
    : name_(name), elem_(elem_size), row_bytes_(elem_size * cols), compress_(compress), rows_(rows), cols_(cols),
      chunk_rows_(chunk_rows_for(rows, chunk_rows)) {
  hsize_t dims[2] = {rows, cols};
  hsize_t chunk[2] = {chunk_rows_, cols};
  const int nd = cols == 1 ? 1 : 2;
  Id s = check(H5Screate_simple(nd, dims, nullptr), "H5Screate_simple");
  Id dcpl = chunked_plist(nd, chunk, compress_);
  // Allocate chunks as they come: early allocation would write fill values.
  check(H5Pset_alloc_time(dcpl, H5D_ALLOC_TIME_INCR), "H5Pset_alloc_time");
  check(H5Pset_fill_time(dcpl, H5D_FILL_TIME_NEVER), "H5Pset_fill_time");
  dset_ = check(H5Dcreate2(loc, name.c_str(), type, s, H5P_DEFAULT, dcpl, H5P_DEFAULT),
                "create dataset " + name);
}

ChunkedWriter::~ChunkedWriter() = default;

hsize_t ChunkedWriter::chunk_rows_for(hsize_t rows, hsize_t chunk_rows) {
  return std::max<hsize_t>(1, std::min(chunk_rows, std::max<hsize_t>(rows, 1)));
}

void ChunkedWriter::set_source(std::function<std::string_view(uint64_t)> source) {
  if (written_rows_ != 0) throw InternalError(fmt::format("{}: a chunk source set after rows", name_));
  source_ = std::move(source);
}

void ChunkedWriter::skip(size_t rows) {
  if (!source_) throw InternalError(fmt::format("{}: rows skipped without a chunk source", name_));
  if (written_rows_ + rows > rows_)
    throw InternalError(fmt::format("{}: appending past the dataset end", name_));
  written_rows_ += rows;
  ready_ = static_cast<size_t>(written_rows_ / chunk_rows_ - chunks_out_);
}

void ChunkedWriter::append(const void* data, size_t rows) {
  if (written_rows_ + rows > rows_)
    throw InternalError(fmt::format("{}: appending past the dataset end", name_));
  written_rows_ += rows;
  const unsigned char* p = static_cast<const unsigned char*>(data);
  pending_.insert(pending_.end(), p, p + rows * row_bytes_);
  ready_ = pending_.size() / chunk_bytes();
}

void ChunkedWriter::finish() {
  if (finished_) return;
  finished_ = true;
  if (written_rows_ != rows_)
    throw InternalError(fmt::format("{}: {} of {} rows written", name_, written_rows_, rows_));
  if (source_) {  // the last, partial chunk too (padded where it was packed)
    ready_ = static_cast<size_t>((rows_ + chunk_rows_ - 1) / chunk_rows_ - chunks_out_);
    return;
  }
  const size_t cb = chunk_bytes();
  if (pending_.size() % cb != 0) pending_.resize((pending_.size() / cb + 1) * cb, 0);
  ready_ = pending_.size() / cb;
}

namespace {
/// One deflate compressor per thread, made once: allocating one per chunk
/// cost more than compressing a small chunk.
libdeflate_compressor* thread_compressor() {
  struct Holder {
    libdeflate_compressor* z = libdeflate_alloc_compressor(1);
    ~Holder() { libdeflate_free_compressor(z); }
  };
  thread_local Holder h;
  return h.z;
}
}  // namespace

void ChunkedWriter::Packed::stored(size_t bytes) {
  raw_out = true;
  summed = checksums_on();
  if (summed) sum = fletcher32(raw, bytes);
}

void ChunkedWriter::Packed::append_checksum() {
  if (!checksums_on()) return;
  // What HDF5's Fletcher32 filter appends: the sum, little-endian.
  const uint32_t f = fletcher32(filtered.data(), filtered.size());
  for (int b = 0; b < 4; ++b) filtered.push_back(static_cast<unsigned char>(f >> (8 * b)));
}

ChunkedWriter::Packed ChunkedWriter::pack(size_t k) const {
  return pack_raw(pending_.data() + k * chunk_bytes(), chunk_bytes(), elem_, compress_, name_);
}

void ChunkedWriter::pack_in_place(std::string& buf, size_t bytes, size_t elem, bool compress,
                                  const std::string& name) {
  if (buf.size() != 8 + bytes + 4) throw InternalError(fmt::format("{}: a chunk buffer of the wrong size", name));
  unsigned char* raw = reinterpret_cast<unsigned char*>(buf.data()) + 8;
  Packed p = pack_raw(raw, bytes, elem, compress, name);
  std::memcpy(buf.data(), &p.filter_mask, 4);
  std::memcpy(buf.data() + 4, &p.crc, 4);
  if (!p.raw_out) {
    buf.resize(8 + p.filtered.size());
    std::memcpy(buf.data() + 8, p.filtered.data(), p.filtered.size());
  } else if (p.summed) {
    // the checksum after the chunk, little-endian, as HDF5's filter has it
    for (int b = 0; b < 4; ++b) buf[8 + bytes + b] = static_cast<char>(p.sum >> (8 * b));
  } else {
    buf.resize(8 + bytes);
  }
}

ChunkedWriter::Packed ChunkedWriter::pack_raw(const unsigned char* raw, size_t cb, size_t elem, bool compress,
                                              const std::string& name) {
  Packed p;
  p.raw = raw;
  p.crc = libdeflate_crc32(0, p.raw, cb);
  if (!compress) {
    p.stored(cb);
    return p;
  }
  // HDF5's shuffle filter: byte b of every element, then byte b+1, ...
  std::vector<unsigned char> shuf(cb);
  const size_t n = cb / elem;
  for (size_t b = 0; b < elem; ++b) {
    unsigned char* dst = shuf.data() + b * n;
    const unsigned char* s = p.raw + b;
    for (size_t e = 0; e < n; ++e) dst[e] = s[e * elem];
  }
  libdeflate_compressor* z = thread_compressor();
  if (!z) throw std::bad_alloc();
  // Random doubles and ids barely shrink and deflate is slowest on them:
  // try a slice first and store such a chunk unfiltered (the chunk's filter
  // mask tells readers), which every HDF5 reader understands.
  const size_t probe = std::min<size_t>(cb, 1u << 16);
  std::vector<unsigned char> out(libdeflate_zlib_compress_bound(z, cb));
  const size_t tried = libdeflate_zlib_compress(z, shuf.data(), probe, out.data(), out.size());
  if (tried == 0 || tried > probe * 9 / 10) {
    p.filter_mask = 0x3;  // neither shuffled nor deflated, but checksummed
    p.stored(cb);
    return p;
  }
  const size_t got = libdeflate_zlib_compress(z, shuf.data(), shuf.size(), out.data(), out.size());
  if (got == 0) throw InternalError(fmt::format("{}: chunk compression failed", name));
  out.resize(got);
  p.filtered = std::move(out);
  p.append_checksum();
  return p;
}

void ChunkedWriter::write_group(const std::vector<ChunkedWriter*>& ws, size_t count) {
  if (count == 0 || ws.empty()) return;
  for (auto* w : ws) MVIS_CHECK(w->ready_ >= count);
  const size_t nw = ws.size();
  std::vector<Packed> packed(count * nw);
  // chunks packed elsewhere come from their sources, each written as it
  // comes, in the write order (a source may wait for another rank's
  // message: on this thread only)
  bool local = false;
  for (auto* w : ws) local = local || !w->source_;
  if (local)
    tbb::parallel_for(size_t(0), count * nw, [&](size_t t) {
      if (!ws[t % nw]->source_) packed[t] = ws[t % nw]->pack(t / nw);
    });
  for (size_t t = 0; t < count * nw; ++t) {
    ChunkedWriter& w = *ws[t % nw];
    hsize_t offset[2] = {w.chunks_out_ * w.chunk_rows_, 0};
    const Packed& p = packed[t];
    herr_t e;
    if (w.source_) {
      const std::string_view c = w.source_(w.chunks_out_);
      if (c.size() < 8) throw InternalError(fmt::format("{}: a sourced chunk without its header", w.name_));
      uint32_t mask = 0, crc = 0;
      std::memcpy(&mask, c.data(), 4);
      std::memcpy(&crc, c.data() + 4, 4);
      e = H5Dwrite_chunk(w.dset_, H5P_DEFAULT, mask, offset, c.size() - 8, c.data() + 8);
      check(e, "writing dataset '" + w.name_ + "' (disk full?)");
      ++w.chunks_out_;
      w.crc_ = static_cast<uint32_t>(crc32_combine(w.crc_, crc, static_cast<z_off_t>(w.chunk_bytes())));
      continue;
    }
    if (!p.raw_out) {
      e = H5Dwrite_chunk(w.dset_, H5P_DEFAULT, p.filter_mask, offset, p.filtered.size(), p.filtered.data());
    } else {
      // A stored chunk goes out from pending_ with its checksum in the 4
      // bytes after it (the next chunk's first, put back after the write,
      // or 4 bytes of slack): no copy of the chunk.
      const size_t cb = w.chunk_bytes(), at = (t / nw) * cb, size = w.pending_.size();
      unsigned char saved[4] = {};
      size_t bytes = cb;
      if (p.summed) {
        if (size < at + cb + 4) w.pending_.resize(at + cb + 4);
        unsigned char* tail = w.pending_.data() + at + cb;
        std::memcpy(saved, tail, 4);
        for (int b = 0; b < 4; ++b) tail[b] = static_cast<unsigned char>(p.sum >> (8 * b));  // little-endian, as HDF5
        bytes += 4;
      }
      e = H5Dwrite_chunk(w.dset_, H5P_DEFAULT, p.filter_mask, offset, bytes, w.pending_.data() + at);
      if (p.summed) {
        std::memcpy(w.pending_.data() + at + cb, saved, 4);
        w.pending_.resize(size);
      }
    }
    check(e, "writing dataset '" + w.name_ + "' (disk full?)");
    ++w.chunks_out_;
    w.crc_ = static_cast<uint32_t>(crc32_combine(w.crc_, packed[t].crc, static_cast<z_off_t>(w.chunk_bytes())));
  }
  for (auto* w : ws) {
    if (!w->source_) w->pending_.erase(w->pending_.begin(), w->pending_.begin() + count * w->chunk_bytes());
    w->ready_ -= count;
  }
}

}  // namespace mvis::h5
