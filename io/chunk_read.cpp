#include "io/chunk_read.h"

#include <libdeflate.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <atomic>
#include <cstring>

namespace mvis::h5 {

ChunkRead::ChunkRead(hid_t dset, hid_t memtype, size_t elem_size, uint64_t offset, uint64_t count, hsize_t cols,
                     void* out, std::string name)
    : dset_(dset),
      memtype_(memtype),
      elem_(elem_size),
      offset_(offset),
      count_(count),
      cols_(cols),
      out_(static_cast<unsigned char*>(out)),
      name_(std::move(name)) {}

namespace {
libdeflate_decompressor* thread_decompressor() {
  struct Holder {
    libdeflate_decompressor* z = libdeflate_alloc_decompressor();
    ~Holder() { libdeflate_free_decompressor(z); }
  };
  thread_local Holder h;
  return h.z;
}
}  // namespace

void ChunkRead::fetch() {
  fast_ = false;
  chunks_.clear();
  if (count_ == 0) return;
  // Only the layouts and pipelines mvis writes (chunked_plist): rows of
  // `cols` whole, shuffle + deflate and/or Fletcher32, the file's type the
  // memory's; anything else goes through H5Dread.
  Id type(H5Dget_type(dset_));
  if (type.get() < 0 || H5Tequal(type.get(), memtype_) <= 0 || H5Tget_size(type.get()) != elem_) return;
  Id dcpl(H5Dget_create_plist(dset_));
  if (dcpl.get() < 0 || H5Pget_layout(dcpl.get()) != H5D_CHUNKED) return;
  Id fs(H5Dget_space(dset_));
  if (fs.get() < 0) return;
  const int rank = H5Sget_simple_extent_ndims(fs.get());
  if (rank != (cols_ == 1 ? 1 : 2)) return;
  hsize_t dims[2] = {0, 0}, chunk[2] = {0, 0};
  if (H5Sget_simple_extent_dims(fs.get(), dims, nullptr) != rank || H5Pget_chunk(dcpl.get(), rank, chunk) != rank)
    return;
  if (chunk[0] == 0 || (rank == 2 && (chunk[1] != cols_ || dims[1] != cols_)) || offset_ + count_ > dims[0]) return;
  const int nf = H5Pget_nfilters(dcpl.get());
  if (nf < 0 || nf > 3) return;
  for (int f = 0; f < nf; ++f) {
    unsigned flags = 0;
    size_t nvals = 0;
    const H5Z_filter_t id = H5Pget_filter2(dcpl.get(), static_cast<unsigned>(f), &flags, &nvals, nullptr, 0, nullptr,
                                           nullptr);
    int* slot = id == H5Z_FILTER_SHUFFLE ? &shuffle_ : id == H5Z_FILTER_DEFLATE ? &deflate_
                                                     : id == H5Z_FILTER_FLETCHER32 ? &fletcher_
                                                                                    : nullptr;
    if (!slot || *slot >= 0) return;
    *slot = f;
  }
  // the order chunked_plist gives: shuffle, deflate, then the checksum
  if ((shuffle_ >= 0) != (deflate_ >= 0) || (shuffle_ >= 0 && shuffle_ > deflate_) ||
      (fletcher_ >= 0 && fletcher_ != nf - 1))
    return;
  // chunks of at most 64 MiB (the store's are 0.75 MiB): a damaged layout
  // with huge ones goes to HDF5, which refuses it, rather than to a buffer
  if (chunk[0] > (uint64_t{64} << 20) / (elem_ * cols_)) return;
  chunk_rows_ = chunk[0];
  const size_t row_bytes = elem_ * cols_, chunk_bytes = chunk_rows_ * row_bytes;
  const uint64_t end = offset_ + count_;
  for (uint64_t c0 = offset_ / chunk_rows_ * chunk_rows_; c0 < end; c0 += chunk_rows_) {
    Chunk c;
    c.row0 = c0;
    hsize_t at[2] = {c0, 0};
    haddr_t addr = HADDR_UNDEF;
    hsize_t size = 0;
    unsigned mask = 0;
    if (H5Dget_chunk_info_by_coord(dset_, at, &mask, &addr, &size) < 0 || addr == HADDR_UNDEF || size == 0) {
      chunks_.clear();
      return;
    }
    c.mask = mask;
    auto on = [&](int f) { return f >= 0 && !(mask & (1u << f)); };
    const bool coded = on(shuffle_) || on(deflate_), summed = on(fletcher_);
    const size_t raw = chunk_bytes + (summed ? 4 : 0);
    // a stored chunk must be its rows (+ the sum), a coded one no larger
    // than deflate's worst case
    if ((!coded && size != raw) || size > raw + raw / 8 + 4096) {
      chunks_.clear();
      return;
    }
    uint32_t filters = 0;
    // a stored chunk wholly inside the rows is read where it goes, when its
    // sum (4 bytes) lands on the rows after it (read after it, here or in
    // decode) or there is none
    const uint64_t c_end = c0 + chunk_rows_;
    c.in_place = !coded && c0 >= offset_ && c_end <= end && (!summed || (end - c_end) * row_bytes >= 4);
    herr_t e;
    if (c.in_place) {
      unsigned char* dst = out_ + (c0 - offset_) * row_bytes;
      e = H5Dread_chunk(dset_, H5P_DEFAULT, at, &filters, dst);
      if (summed) std::memcpy(&c.sum, dst + chunk_bytes, 4);
    } else {
      c.bytes.resize(size);
      e = H5Dread_chunk(dset_, H5P_DEFAULT, at, &filters, c.bytes.data());
    }
    if (e < 0 || filters != mask) {
      chunks_.clear();
      return;
    }
    chunks_.push_back(std::move(c));
  }
  fast_ = true;
}

bool ChunkRead::decode_chunk(Chunk& c) const {
  const size_t row_bytes = elem_ * cols_, chunk_bytes = chunk_rows_ * row_bytes;
  auto on = [&](int f) { return f >= 0 && !(c.mask & (1u << f)); };
  const bool summed = on(fletcher_);
  if (c.in_place) {
    // (HDF5's filter stores the sum little-endian)
    return !summed || fletcher32(out_ + (c.row0 - offset_) * row_bytes, chunk_bytes) == c.sum;
  }
  size_t n = c.bytes.size();
  if (summed) {
    if (n < 4) return false;
    n -= 4;
    uint32_t sum = 0;
    std::memcpy(&sum, c.bytes.data() + n, 4);
    if (fletcher32(c.bytes.data(), n) != sum) return false;
  }
  thread_local std::vector<unsigned char> inflated, unshuffled;
  const unsigned char* data = c.bytes.data();
  if (on(deflate_)) {
    libdeflate_decompressor* z = thread_decompressor();
    if (!z) return false;
    inflated.resize(chunk_bytes);
    size_t got = 0;
    if (libdeflate_zlib_decompress(z, data, n, inflated.data(), chunk_bytes, &got) != LIBDEFLATE_SUCCESS ||
        got != chunk_bytes)
      return false;
    data = inflated.data();
    n = got;
  }
  if (n != chunk_bytes) return false;
  if (on(shuffle_) && elem_ > 1) {
    // byte b of element e at b * elements + e (HDF5's shuffle)
    unshuffled.resize(chunk_bytes);
    const size_t elems = chunk_bytes / elem_;
    for (size_t b = 0; b < elem_; ++b) {
      const unsigned char* s = data + b * elems;
      unsigned char* d = unshuffled.data() + b;
      for (size_t e = 0; e < elems; ++e) d[e * elem_] = s[e];
    }
    data = unshuffled.data();
  }
  const uint64_t r0 = std::max(c.row0, offset_), r1 = std::min(c.row0 + chunk_rows_, offset_ + count_);
  std::memcpy(out_ + (r0 - offset_) * row_bytes, data + (r0 - c.row0) * row_bytes, (r1 - r0) * row_bytes);
  return true;
}

void ChunkRead::fallback() {
  Lock lock;
  read_rows(dset_, memtype_, offset_, count_, cols_, out_, name_);
}

void ChunkRead::decode() {
  if (count_ == 0) return;
  if (!fast_) return fallback();
  std::atomic<bool> ok{true};
  // isolated: a thread waiting here must not take up another brick's task,
  // which could wait on this very read (stream/lru_cache.h)
  tbb::this_task_arena::isolate([&] {
    tbb::parallel_for(size_t(0), chunks_.size(), [&](size_t k) {
      if (!decode_chunk(chunks_[k])) ok = false;
    });
  });
  chunks_.clear();
  chunks_.shrink_to_fit();
  if (!ok) fallback();  // HDF5's own read: its value, or its error
}

}  // namespace mvis::h5
