/// @file chunk_read.h
/// @brief Row reads of the store's chunked datasets with the decoding
/// (Fletcher32 check, inflate, unshuffle) outside the HDF5 lock: under the
/// lock only the chunks' stored bytes are read (H5Dread_chunk), so threads
/// reading different bricks decode side by side instead of one at a time
/// inside H5Dread. Same rows, same bits as h5::read_rows.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "io/h5.h"

namespace mvis::h5 {

/// Rows offset..offset+count of a dataset of `cols` columns of elem_size
/// bytes (memtype, which must equal the file type for the fast path).
/// fetch() runs with the HDF5 lock held (h5::Lock, the caller's); decode()
/// without it. Where the dataset is not one mvis writes (another filter,
/// another type or layout, a chunk not allocated) or a chunk fails a check
/// (its checksum, its size, its inflate), decode() falls back to
/// read_rows under the lock, which gives HDF5's value or its error.
class ChunkRead {
 public:
  ChunkRead(hid_t dset, hid_t memtype, size_t elem_size, uint64_t offset, uint64_t count, hsize_t cols, void* out,
            std::string name);
  /// The stored bytes of the chunks the rows touch (the lock held).
  void fetch();
  /// Checks, inflates and unshuffles them into `out` (the lock not held;
  /// takes it for the fallback).
  void decode();
  const std::string& name() const { return name_; }

 private:
  struct Chunk {
    uint64_t row0 = 0;                 ///< first row of the chunk
    uint32_t mask = 0;                 ///< HDF5's filter mask
    bool in_place = false;             ///< stored bytes read straight into out
    uint32_t sum = 0;                  ///< in place: the checksum read after it
    std::vector<unsigned char> bytes;  ///< otherwise: the stored bytes
  };
  bool decode_chunk(Chunk& c) const;
  void fallback();
  hid_t dset_, memtype_;
  size_t elem_;
  uint64_t offset_, count_;
  hsize_t cols_;
  unsigned char* out_;
  std::string name_;
  bool fast_ = false;
  int shuffle_ = -1, deflate_ = -1, fletcher_ = -1;  ///< pipeline index of each filter, -1 absent
  uint64_t chunk_rows_ = 0;
  std::vector<Chunk> chunks_;
};

}  // namespace mvis::h5
