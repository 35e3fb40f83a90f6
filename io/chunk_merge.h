/// @file chunk_merge.h
/// @brief A stage merge spread over the ranks of an `mpirun` job. The
/// single-process merge reads every brick's scratch file (STORE.prep/) and
/// appends its rows to the stage file's ChunkedWriters, which filter each
/// chunk (shuffle + deflate, Fletcher32) before writing it. Spread over
/// ranks, a Plan says where each dataset's rows lie in the brick files and
/// in which order the one process writes its chunks; every rank packs its
/// share of the chunks (Packer: the same filters, so the same bytes) and
/// rank 0 writes them raw (ChunkedWriter::set_source), in that order: the
/// same stage file, byte for byte, with the deflate, the checksums and
/// most of the reading off rank 0. For io/ and the rank driver
/// (stream/rank_merge.h); no HDF5 type appears here.
#pragma once

#include <cstddef>
#include <cstdint>
#include <functional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace mvis::chunk_merge {

/// One dataset of the stage file: brick b's rows are rows[b] rows of
/// row_bytes bytes at byte at[b] of the plan's files[b], in brick order.
struct Column {
  std::string name;  ///< the dataset, for messages
  size_t elem = 0;   ///< bytes per element (the shuffle's unit)
  size_t row_bytes = 0;
  bool compress = true;     ///< as the dataset's ChunkedWriter
  uint64_t chunk_rows = 0;  ///< rows per chunk, as the writer has them
  std::vector<uint64_t> rows, at;
  uint64_t total() const;
  uint64_t chunks() const;
};

struct Plan {
  std::vector<std::string> files;
  std::vector<Column> columns;
  /// (column, chunk) in the order the single-process merge writes them.
  std::vector<std::pair<uint32_t, uint64_t>> order;
  /// The rank that packs chunk k of column c: each rank a contiguous run
  /// of every column's chunks, the runs of equal length (±1); from 3 ranks
  /// on rank 0 packs none (it writes every chunk).
  int owner(uint32_t c, uint64_t k, int ranks) const;
};

/// `order` for a merge that, after each brick's rows, writes every column's
/// whole chunks (write_group({w}, w->ready()) column by column), then at the
/// end each column's last one: the mesh merge's order.
void order_by_brick(Plan& p);

/// Chunk k of a column, from its rows in the files, as
/// ChunkedWriter::pack_in_place encodes it. Thread-safe.
/// @throws IoError naming the brick file when it is cut short.
std::string pack(const Plan& p, uint32_t c, uint64_t k);

/// The packed chunk of (column, chunk), the next in the plan's order; the
/// bytes stay valid until the next call.
using Fetch = std::function<std::string_view(uint32_t column, uint64_t chunk)>;

/// Packed chunks in one message, and back: where each lies in the message
/// (offset, length), from byte `from` on.
std::string encode(const std::vector<std::string>& chunks);
std::vector<std::pair<size_t, size_t>> decode(const std::string& message, size_t from = 0);

}  // namespace mvis::chunk_merge
