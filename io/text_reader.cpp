#include "io/text_reader.h"

#include <fcntl.h>
#include <fmt/format.h>
#include <sys/stat.h>
#include <unistd.h>
#include <zlib.h>

#include <algorithm>
#include <cerrno>
#include <cstring>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

#include "io/error.h"

namespace mvis {

namespace {

/// Finds up to n newlines in [p, e) and returns one past the last one
/// found (p when none); `found` says how many. Bulk atom lines are short,
/// so a memchr call per line costs more than comparing 16 bytes at once.
const char* find_newlines(const char* p, const char* e, size_t n, size_t& found) {
  found = 0;
  const char* last = p;
#if defined(__SSE2__)
  const __m128i nl = _mm_set1_epi8('\n');
  while (found < n && e - p >= 16) {
    unsigned mask = static_cast<unsigned>(
        _mm_movemask_epi8(_mm_cmpeq_epi8(_mm_loadu_si128(reinterpret_cast<const __m128i*>(p)), nl)));
    // A line is tens of bytes: visit the set bits one by one (a popcount
    // would be a library call without -mpopcnt).
    while (mask) {
      last = p + __builtin_ctz(mask) + 1;
      if (++found == n) return last;
      mask &= mask - 1;
    }
    p += 16;
  }
#endif
  while (found < n && p < e) {
    const char* q = static_cast<const char*>(std::memchr(p, '\n', static_cast<size_t>(e - p)));
    if (!q) break;
    p = last = q + 1;
    ++found;
  }
  return last;
}

class PlainSource final : public ByteSource {
 public:
  PlainSource(int fd, std::string path, uint64_t size) : fd_(fd), path_(std::move(path)), size_(size) {}
  ~PlainSource() override { ::close(fd_); }
  size_t read(char* buf, size_t n) override {
    for (;;) {
      ssize_t r = ::read(fd_, buf, n);
      if (r >= 0) {
        offset_ += static_cast<uint64_t>(r);
        return static_cast<size_t>(r);
      }
      if (errno == EINTR) continue;
      throw IoError(fmt::format("{}: read failed: {}", path_, std::strerror(errno)));
    }
  }
  bool compressed() const override { return false; }
  uint64_t file_size() const override { return size_; }
  uint64_t disk_offset() const override { return offset_; }
  void seek(uint64_t offset) override {
    if (::lseek(fd_, static_cast<off_t>(offset), SEEK_SET) < 0)
      throw IoError(fmt::format("{}: seek failed: {}", path_, std::strerror(errno)));
    offset_ = offset;
  }

 private:
  int fd_;
  std::string path_;
  uint64_t size_;
  uint64_t offset_ = 0;
};

class GzSource final : public ByteSource {
 public:
  GzSource(gzFile f, std::string path, uint64_t size) : f_(f), path_(std::move(path)), size_(size) {
    gzbuffer(f_, 1u << 20);
  }
  ~GzSource() override { gzclose(f_); }
  size_t read(char* buf, size_t n) override {
    const unsigned chunk = static_cast<unsigned>(std::min<size_t>(n, 1u << 30));
    int r = gzread(f_, buf, chunk);
    if (r < 0) {
      int err = 0;
      const char* msg = gzerror(f_, &err);
      throw InputError(fmt::format("{}: corrupt gzip data: {}", path_, msg ? msg : "unknown"));
    }
    if (r == 0) {
      int err = 0;
      gzerror(f_, &err);
      if (err != Z_OK && err != Z_STREAM_END)
        throw InputError(fmt::format("{}: truncated or corrupt gzip stream", path_));
    }
    return static_cast<size_t>(r);
  }
  bool compressed() const override { return true; }
  void seek(uint64_t) override { throw InternalError(fmt::format("{}: a gzip stream is read from the start", path_)); }
  uint64_t file_size() const override { return size_; }
  uint64_t disk_offset() const override {
    z_off_t o = gzoffset(f_);
    return o < 0 ? 0 : static_cast<uint64_t>(o);
  }

 private:
  gzFile f_;
  std::string path_;
  uint64_t size_;
};

}  // namespace

std::unique_ptr<ByteSource> ByteSource::open(const std::string& path) {
  int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) throw IoError(fmt::format("{}: cannot open: {}", path, std::strerror(errno)));
  struct stat st {};
  if (::fstat(fd, &st) != 0 || S_ISDIR(st.st_mode)) {
    ::close(fd);
    throw IoError(fmt::format("{}: not a regular file", path));
  }
  unsigned char magic[2] = {0, 0};
  ssize_t got = ::pread(fd, magic, 2, 0);
  if (got == 2 && magic[0] == 0x1f && magic[1] == 0x8b) {
    gzFile g = gzdopen(fd, "rb");
    if (!g) {
      ::close(fd);
      throw IoError(fmt::format("{}: cannot open gzip stream", path));
    }
    return std::make_unique<GzSource>(g, path, static_cast<uint64_t>(st.st_size));
  }
  return std::make_unique<PlainSource>(fd, path, static_cast<uint64_t>(st.st_size));
}

LineReader::LineReader(const std::string& path, size_t buffer_bytes)
    : path_(path), src_(ByteSource::open(path)), buf_(std::max<size_t>(buffer_bytes, 4096)) {}

bool LineReader::fill() {
  if (eof_) return false;
  if (begin_ > 0) {  // keep the unread tail at the front
    std::memmove(buf_.data(), buf_.data() + begin_, end_ - begin_);
    end_ -= begin_;
    begin_ = 0;
  }
  if (end_ == buf_.size()) buf_.resize(buf_.size() * 2);  // a line longer than the buffer
  size_t r = src_->read(buf_.data() + end_, buf_.size() - end_);
  if (r == 0) {
    eof_ = true;
    return false;
  }
  end_ += r;
  return true;
}

void LineReader::seek(uint64_t offset, uint64_t line) {
  src_->seek(offset);
  begin_ = end_ = 0;
  eof_ = unterminated_ = false;
  carry_.clear();
  line_ = line;
}

bool LineReader::at_eof() {
  if (begin_ < end_) return false;
  return !fill();
}

bool LineReader::next_line(std::string_view& line) {
  for (;;) {
    const char* b = buf_.data() + begin_;
    const char* nl = static_cast<const char*>(std::memchr(b, '\n', end_ - begin_));
    if (nl) {
      size_t len = static_cast<size_t>(nl - b);
      begin_ += len + 1;
      if (len > 0 && b[len - 1] == '\r') --len;
      line = std::string_view(b, len);
      ++line_;
      return true;
    }
    if (!fill()) {
      if (begin_ == end_) return false;
      // last line without a newline
      carry_.assign(buf_.data() + begin_, end_ - begin_);
      begin_ = end_;
      if (!carry_.empty() && carry_.back() == '\r') carry_.pop_back();
      line = carry_;
      ++line_;
      return true;
    }
  }
}

size_t LineReader::take_lines(size_t max_lines, size_t max_bytes, std::string& out) {
  out.clear();
  unterminated_ = false;
  size_t lines = 0;
  while (lines < max_lines && out.size() < max_bytes) {
    if (begin_ == end_ && !fill()) break;
    const char* b = buf_.data() + begin_;
    const char* e = buf_.data() + end_;
    // Whole lines while the block stays under max_bytes, then the line
    // that crosses it.
    const size_t room = max_bytes - out.size();
    const char* cut = static_cast<size_t>(e - b) > room - 1 ? b + (room - 1) : e;
    size_t got = 0;
    const char* last_end = find_newlines(b, cut, max_lines - lines, got);
    lines += got;
    bool full = false;
    if (lines < max_lines && cut < e) {
      size_t one = 0;
      const char* q = find_newlines(std::max(last_end, cut), e, 1, one);
      if (one) {
        last_end = q;
        ++lines;
        full = true;
      }
    }
    out.append(b, last_end);
    begin_ += static_cast<size_t>(last_end - b);
    if (lines == max_lines || full || out.size() >= max_bytes) break;
    if (begin_ < end_) {
      // a partial line remains: refill; at EOF it is the final unterminated line
      if (!fill()) {
        out.append(buf_.data() + begin_, end_ - begin_);
        out.push_back('\n');
        begin_ = end_;
        ++lines;
        unterminated_ = true;
        break;
      }
    }
  }
  line_ += lines;
  return lines;
}

uint64_t LineReader::skip_lines(uint64_t n) {
  uint64_t skipped = 0;
  while (skipped < n) {
    if (begin_ == end_ && !fill()) break;
    const char* b = buf_.data() + begin_;
    const char* e = buf_.data() + end_;
    size_t got = 0;
    const char* p = find_newlines(b, e, static_cast<size_t>(std::min<uint64_t>(n - skipped, SIZE_MAX)), got);
    skipped += got;
    begin_ += static_cast<size_t>(p - b);
    if (skipped < n && begin_ < end_) {
      if (!fill()) {  // unterminated last line
        begin_ = end_;
        ++skipped;
        break;
      }
    }
  }
  line_ += skipped;
  return skipped;
}

}  // namespace mvis
