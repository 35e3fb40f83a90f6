/// @file text_reader.h
/// @brief Streaming line access to plain or gzip-compressed text files.
/// Headers are read line by line; bulk atom lines are handed out in large
/// blocks of whole lines so they can be parsed in parallel.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

namespace mvis {

/// A file opened for sequential reading; gzip is detected by its magic bytes.
class ByteSource {
 public:
  virtual ~ByteSource() = default;
  /// Reads up to n bytes; returns 0 at end of file. @throws IoError.
  virtual size_t read(char* buf, size_t n) = 0;
  virtual bool compressed() const = 0;
  /// Total size on disk in bytes (compressed size for gzip).
  virtual uint64_t file_size() const = 0;
  /// Bytes consumed from disk so far (for progress).
  virtual uint64_t disk_offset() const = 0;
  /// Goes on reading at byte `offset` (plain files only). @throws IoError.
  virtual void seek(uint64_t offset) = 0;
  static std::unique_ptr<ByteSource> open(const std::string& path);
};

class LineReader {
 public:
  explicit LineReader(const std::string& path, size_t buffer_bytes = 8u << 20);
  const std::string& path() const { return path_; }

  /// Next line without its newline (and without a trailing '\r'); false at EOF.
  /// The view is valid until the next call.
  bool next_line(std::string_view& line);
  /// Peeks whether any byte remains.
  bool at_eof();
  /// 1-based number of the line last returned by next_line (0 before any).
  uint64_t line_number() const { return line_; }
  /// The byte offset of the next line to be read (plain files).
  uint64_t offset() const { return src_->disk_offset() - (end_ - begin_); }
  /// Goes on at byte `offset`, a line start, counting it as line `line` + 1
  /// (plain files). @throws IoError.
  void seek(uint64_t offset, uint64_t line);

  /// Moves up to max_lines whole lines (at most about max_bytes) into out,
  /// each terminated by '\n'. Returns the number of lines moved; fewer than
  /// max_lines only at EOF or when max_bytes is reached.
  size_t take_lines(size_t max_lines, size_t max_bytes, std::string& out);
  /// True when the last line take_lines moved had no newline in the file
  /// (a file cut in the middle of a line).
  bool last_take_unterminated() const { return unterminated_; }
  /// Skips n lines; returns how many were skipped (fewer only at EOF).
  uint64_t skip_lines(uint64_t n);

  const ByteSource& source() const { return *src_; }

 private:
  bool fill();  ///< Reads more bytes; false when nothing more came.

  std::string path_;
  std::unique_ptr<ByteSource> src_;
  std::vector<char> buf_;
  size_t begin_ = 0, end_ = 0;
  bool eof_ = false;
  bool unterminated_ = false;
  uint64_t line_ = 0;
  std::string carry_;  ///< a line that spans a buffer refill
};

}  // namespace mvis
