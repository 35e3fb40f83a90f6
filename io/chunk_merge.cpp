#include "io/chunk_merge.h"

#include <fcntl.h>
#include <fmt/format.h>
#include <unistd.h>

#include <algorithm>
#include <cstring>

#include "io/error.h"
#include "io/h5.h"

namespace mvis::chunk_merge {

uint64_t Column::total() const {
  uint64_t n = 0;
  for (uint64_t r : rows) n += r;
  return n;
}

uint64_t Column::chunks() const { return (total() + chunk_rows - 1) / chunk_rows; }

int Plan::owner(uint32_t c, uint64_t k, int ranks) const {
  const uint64_t n = columns.at(c).chunks();
  if (n == 0) return 0;
  // from 3 ranks on, rank 0 only writes: its time is the merge's serial part
  if (ranks >= 3) return 1 + static_cast<int>(k * static_cast<uint64_t>(ranks - 1) / n);
  return static_cast<int>(k * static_cast<uint64_t>(ranks) / n);
}

void order_by_brick(Plan& p) {
  p.order.clear();
  const size_t nc = p.columns.size();
  std::vector<uint64_t> rows(nc, 0), out(nc, 0);
  for (size_t b = 0; b < p.files.size(); ++b)
    for (uint32_t c = 0; c < nc; ++c) {
      const Column& col = p.columns[c];
      rows[c] += col.rows[b];
      for (; (out[c] + 1) * col.chunk_rows <= rows[c]; ++out[c]) p.order.emplace_back(c, out[c]);
    }
  for (uint32_t c = 0; c < nc; ++c)
    for (const uint64_t n = p.columns[c].chunks(); out[c] < n; ++out[c]) p.order.emplace_back(c, out[c]);
}

namespace {
/// `n` bytes at `offset` of `path`. @throws IoError when it is shorter.
void read_at(const std::string& path, uint64_t offset, size_t n, unsigned char* out) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) throw IoError(fmt::format("{}: missing or damaged (cannot open it: {})", path, std::strerror(errno)));
  size_t got = 0;
  while (got < n) {
    const ssize_t r = ::pread(fd, out + got, n - got, static_cast<off_t>(offset + got));
    if (r < 0 && errno == EINTR) continue;
    if (r <= 0) break;
    got += static_cast<size_t>(r);
  }
  ::close(fd);
  if (got != n) throw IoError(fmt::format("{}: missing or damaged (cut short)", path));
}
}  // namespace

std::string pack(const Plan& p, uint32_t c, uint64_t k) {
  const Column& col = p.columns.at(c);
  const uint64_t lo = k * col.chunk_rows, hi = std::min(col.total(), lo + col.chunk_rows);
  // the rows of a partial last chunk padded with zeros, as finish() does;
  // 8 bytes for pack_in_place's header before, 4 for the checksum after
  const size_t bytes = col.chunk_rows * col.row_bytes;
  std::string buf(8 + bytes + 4, '\0');
  unsigned char* raw = reinterpret_cast<unsigned char*>(buf.data()) + 8;
  uint64_t first = 0;  // the brick's first row in the dataset
  for (size_t b = 0; b < col.rows.size() && first < hi; first += col.rows[b], ++b) {
    const uint64_t from = std::max(lo, first), to = std::min(hi, first + col.rows[b]);
    if (from >= to) continue;
    read_at(p.files[b], col.at[b] + (from - first) * col.row_bytes, (to - from) * col.row_bytes,
            raw + (from - lo) * col.row_bytes);
  }
  h5::ChunkedWriter::pack_in_place(buf, bytes, col.elem, col.compress, col.name);
  return buf;
}

std::string encode(const std::vector<std::string>& chunks) {
  size_t bytes = 8;
  for (const auto& s : chunks) bytes += 8 + s.size();
  std::string m;
  m.reserve(bytes);
  const uint64_t n = chunks.size();
  m.append(reinterpret_cast<const char*>(&n), 8);
  for (const auto& s : chunks) {
    const uint64_t len = s.size();
    m.append(reinterpret_cast<const char*>(&len), 8);
    m += s;
  }
  return m;
}

std::vector<std::pair<size_t, size_t>> decode(const std::string& m, size_t from) {
  std::vector<std::pair<size_t, size_t>> out;
  uint64_t n = 0;
  size_t at = from + 8;
  if (m.size() < at) throw InternalError("chunk_merge: a message without its count");
  std::memcpy(&n, m.data() + from, 8);
  for (uint64_t i = 0; i < n; ++i) {
    uint64_t len = 0;
    if (m.size() < at + 8) throw InternalError("chunk_merge: a message cut short");
    std::memcpy(&len, m.data() + at, 8);
    at += 8;
    if (m.size() - at < len) throw InternalError("chunk_merge: a message cut short");
    out.emplace_back(at, len);
    at += len;
  }
  return out;
}

}  // namespace mvis::chunk_merge
