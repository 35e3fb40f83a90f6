/// @file h5.h
/// @brief Small RAII layer over the HDF5 C API, used only inside io/.
/// @note Debian's HDF5 is not thread-safe: every call goes through h5_lock().
#pragma once

#include <hdf5.h>

#include <cstdint>
#include <mutex>
#include <functional>
#include <string>
#include <string_view>
#include <vector>

namespace mvis::h5 {

std::recursive_mutex& h5_mutex();
/// Silences HDF5's own error printing (we report errors) and disables its
/// exit handler. Debian's HDF5 keeps error settings per thread, so this
/// runs once per thread that calls HDF5.
void init();

/// Held around every HDF5 call: serialises them and makes sure the calling
/// thread (a TBB worker, say) is initialised.
class Lock {
 public:
  Lock() : lock_(h5_mutex()) { init(); }

 private:
  std::lock_guard<std::recursive_mutex> lock_;
};

class Id {
 public:
  Id() = default;
  explicit Id(hid_t id) : id_(id) {}
  Id(const Id&) = delete;
  Id& operator=(const Id&) = delete;
  Id(Id&& o) noexcept : id_(o.id_) { o.id_ = -1; }
  Id& operator=(Id&& o) noexcept;
  ~Id();
  hid_t get() const { return id_; }
  operator hid_t() const { return id_; }
  bool valid() const { return id_ >= 0; }
  void reset();
  /// Gives up ownership without closing.
  hid_t release() {
    hid_t i = id_;
    id_ = -1;
    return i;
  }

 private:
  hid_t id_ = -1;
};

/// Throws IoError("<file>: <what> failed (<dataset>)") when id < 0.
Id check(hid_t id, const std::string& what);
void check(herr_t e, const std::string& what);

bool exists(hid_t loc, const std::string& path);
Id create_group(hid_t loc, const std::string& name);
Id open_group(hid_t loc, const std::string& name);
Id open_dataset(hid_t loc, const std::string& name);

void write_attr(hid_t obj, const std::string& name, const std::string& value);
void write_attr(hid_t obj, const std::string& name, int64_t value);
void write_attr(hid_t obj, const std::string& name, double value);
void write_attr(hid_t obj, const std::string& name, const std::vector<int32_t>& value);
void write_attr(hid_t obj, const std::string& name, const std::vector<std::string>& value);
bool has_attr(hid_t obj, const std::string& name);
std::string read_attr_string(hid_t obj, const std::string& name);
int64_t read_attr_int(hid_t obj, const std::string& name);
double read_attr_double(hid_t obj, const std::string& name);

/// Small dataset written in one call, as one checksummed chunk (contiguous
/// when empty). dims.size() is 1 or 2.
void write_small(hid_t loc, const std::string& name, hid_t type, const std::vector<hsize_t>& dims,
                 const void* data);
template <class T>
std::vector<T> read_all(hid_t loc, const std::string& name, hid_t memtype, std::vector<hsize_t>* dims = nullptr);
/// Rows [offset, offset+count) of a dataset with `cols` columns (1 = a
/// 1-d dataset) into `out`. @throws InputError naming the dataset.
void read_rows(hid_t dset, hid_t memtype, uint64_t offset, uint64_t count, hsize_t cols, void* out,
               const std::string& name);
void write_strings(hid_t loc, const std::string& name, const std::vector<std::string>& v);
std::vector<std::string> read_strings(hid_t loc, const std::string& name);

/// Creation property list without timestamps, so the same content gives
/// the same file bytes.
Id dataset_create_plist();
/// The same, chunked, with shuffle + deflate when `compress`, and always
/// HDF5's Fletcher32 checksum last: a damaged chunk fails its read instead
/// of giving wrong data. Every dataset of the store and the stage files is
/// made through this (or write_small / ChunkedWriter, which use it).
Id chunked_plist(int rank, const hsize_t* chunk, bool compress);
/// False only when the environment sets MVIS_NO_CHECKSUM=1: then stores are
/// written without the Fletcher32 filter (read back unchecked). For
/// measuring what the checksums cost (bench/checksum_bench.sh), never for
/// real stores. Read once per process.
bool checksums_on();
/// HDF5's Fletcher32 of `bytes` bytes (the sum its filter appends).
uint32_t fletcher32(const unsigned char* data, size_t bytes);
/// The innermost message of the calling thread's HDF5 error stack.
std::string error_detail();
/// After a failed HDF5 call: the operating system's cause ("Input/output
/// error") when a read, write or seek of the file failed, else empty (the
/// object is missing or malformed). exists(), has_attr() and the open_*
/// calls throw IoError naming the file in the first case, so an unreadable
/// store is never taken for one without the object.
std::string os_failure();
/// When e < 0 (a failed H5Dread of `dset`): throws IoError("FILE: dataset
/// 'PATH' ROWS cannot be read: <HDF5's cause> ...").
void check_read(herr_t e, hid_t dset, const std::string& rows);
Id group_create_plist();

/// Runs `f`, HDF5 calls on `object` of `file`, so that a fault inside the
/// library (SIGFPE, SIGSEGV, SIGBUS on the calling thread: HDF5 1.10.8
/// divides by a zero chunk dimension of a damaged layout message inside
/// H5Dopen2, before mvis could look at it) becomes InputError("FILE:
/// malformed HDF5 dataset 'OBJECT' (the HDF5 library faulted on it: SIGFPE;
/// the file is damaged)", exit 2 as for every malformed file) instead of
/// killing mvis. The jump out of the library leaks what HDF5 had allocated
/// for the call; the caller only reports the error and gives up the file. Faults on other threads, or outside
/// every contain(), go to the handler that was there before (ASan's,
/// libFuzzer's, or the default action). Used around every H5Fopen, H5Dopen2
/// and H5Dread of a file mvis did not just write.
void contain(const std::string& file, const std::string& object, const std::function<void()>& f);
/// The file name of an open HDF5 object (for contain()).
std::string file_name(hid_t obj);
/// H5Dopen2 under contain().
hid_t open_contained(hid_t loc, const std::string& name);
/// H5Fopen read-only under contain().
hid_t fopen_contained(const std::string& path);
/// What HDF5 1.10.8 does not check before H5Dread of `dset` (selection
/// `fs`, or the whole extent when fs is H5S_ALL): a numeric element of
/// 1, 2, 4 or 8 bytes, chunk dimensions > 0, and, for every chunk the read
/// touches of a pipeline that does not compress (shuffle, Fletcher32 only),
/// the bytes stored equal to the chunk's elements times the element size
/// (+4 with the checksum). Otherwise HDF5 copies the chunk out of a buffer
/// shorter than it assumes (a heap overflow; tests/data/fuzz/regress/store/
/// read_heap_overflow.h5 has an 8-byte float whose size says 2048). A
/// deflated chunk (shuffle, deflate, Fletcher32) is read raw, its sum
/// checked and inflated into a buffer of exactly its bytes: a stream that
/// inflates short of or beyond them is refused (HDF5 would return heap
/// garbage or cut it; regress/h5md/inflate_*.h5); a bad sum or stream is
/// left to the read's own error. Returns true when every chunk touched is
/// deflated and passed every check HDF5's read makes (sum, stream, size):
/// then a read only for checking (mvis verify) can be skipped.
/// @throws InputError naming the file and the dataset.
bool check_readable(hid_t dset, hid_t fs, const std::string& object);

/// A chunked dataset of known size filled row by row. Only whole chunks
/// reach the file, written with H5Dwrite_chunk after shuffle + deflate done
/// in parallel by TBB. Several writers over the same rows flush together
/// (write_group), chunk k of every dataset before chunk k+1, so the file
/// bytes do not depend on how the caller split its appends.
class ChunkedWriter {
 public:
  /// @param compress shuffle + deflate; off for data deflate cannot shrink
  /// much (float64 coordinates: about 85 % at 60 MB/s per core).
  ChunkedWriter(hid_t loc, const std::string& name, hid_t type, size_t elem_size, hsize_t rows,
                hsize_t cols, hsize_t chunk_rows, bool compress = true);
  ~ChunkedWriter();
  /// Copies rows into the pending buffer.
  void append(const void* data, size_t rows);
  /// Whole chunks waiting to be written.
  size_t ready() const { return ready_; }
  /// Pads the last chunk (HDF5 stores edge chunks whole); checks the count.
  void finish();
  /// Writes the first `count` ready chunks of every writer, chunk-major.
  static void write_group(const std::vector<ChunkedWriter*>& writers, size_t count);
  size_t chunk_bytes() const { return chunk_rows_ * row_bytes_; }
  /// The rows of each chunk of a writer of `rows` rows asked for
  /// `chunk_rows` (a dataset smaller than a chunk is one chunk).
  static hsize_t chunk_rows_for(hsize_t rows, hsize_t chunk_rows);
  /// `buf` holds 8 spare bytes, then a raw chunk of `bytes` bytes (of
  /// `elem`-byte elements, padding included), then 4 spare bytes; on return
  /// it holds the chunk filtered exactly as write_group does it (shuffle +
  /// deflate or stored, the checksum), encoded for another process to
  /// write: [filter mask, u32][CRC-32 of the raw chunk, u32][the bytes as
  /// stored]. What a merge spread over ranks sends to the rank that writes
  /// (io/chunk_merge.h).
  static void pack_in_place(std::string& buf, size_t bytes, size_t elem, bool compress, const std::string& name);
  /// From now on chunk k comes from `source(k)` (a pack_in_place of it,
  /// valid until the next call of any source) and skip() counts rows in
  /// place of append(): the file gets the same bytes as if the rows had
  /// been appended, without this process holding or filtering them.
  void set_source(std::function<std::string_view(uint64_t)> source);
  void skip(size_t rows);
  void close() { dset_.reset(); }
  /// CRC-32 of every chunk written so far, unfiltered and in row order
  /// (the padding of the last chunk included): the store's identity is
  /// made of these.
  uint32_t crc() const { return crc_; }

 private:
  struct Packed {
    std::vector<unsigned char> filtered;  ///< the chunk as it goes to disk, checksum included
    const unsigned char* raw = nullptr;   ///< the chunk in pending_
    /// Stored (shuffle and deflate skipped): the chunk goes out from
    /// pending_ itself, uncopied, followed by `sum` when `summed`.
    bool raw_out = false;
    bool summed = false;
    uint32_t sum = 0;          ///< Fletcher32 of the raw chunk
    uint32_t filter_mask = 0;  ///< HDF5's per-chunk mask: bit i set = filter i not applied
    uint32_t crc = 0;          ///< of the unfiltered chunk
    /// The raw chunk of `bytes` bytes goes out as it is (raw_out), with its
    /// checksum unless checksums are off (checksums_on()).
    void stored(size_t bytes);
    void append_checksum();
  };
  Packed pack(size_t k) const;  ///< pending chunk k, filtered
  /// `raw`, `cb` bytes, filtered (the chunk stays in place when stored).
  static Packed pack_raw(const unsigned char* raw, size_t cb, size_t elem, bool compress, const std::string& name);
  std::function<std::string_view(uint64_t)> source_;  ///< set: chunks packed elsewhere

  std::string name_;
  Id dset_;
  size_t elem_, row_bytes_;
  bool compress_;
  hsize_t rows_, cols_, chunk_rows_;
  hsize_t written_rows_ = 0;  ///< rows handed to append so far
  hsize_t chunks_out_ = 0;    ///< chunks written to the file
  std::vector<unsigned char> pending_;  ///< ready chunks, then the partial one
  size_t ready_ = 0;
  bool finished_ = false;
  uint32_t crc_ = 0;
};

}  // namespace mvis::h5
