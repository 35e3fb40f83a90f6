/// @file spill.h
/// @brief The import's spill: every parsed atom as a fixed-size binary
/// record, kept in memory when the records fit the budget, else in a
/// temporary file scanned once per round. Used by partition/import.cpp only.
#pragma once

#include <fcntl.h>
#include <fmt/format.h>
#include <sys/mman.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdint>
#include <cstring>
#include <memory>
#include <string>
#include <vector>

#include "io/box.h"
#include "io/error.h"
#include "io/progress.h"
#include "io/temp_files.h"

namespace mvis {

struct SpillLayout {
  size_t nscalars;
  bool file_index;  ///< records carry their atom's index in the input (when --mask drops some)
  size_t bytes() const { return 40 + 8 * nscalars + (file_index ? 8 : 0); }
};

/// Fixed-size binary record of one atom in the spill: position (24 bytes),
/// id (8), species (4), histogram cell (4), then the scalars (8 each).
struct SpillRecord {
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

}  // namespace mvis
