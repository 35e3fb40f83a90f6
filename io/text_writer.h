/// @file text_writer.h
/// @brief A text output written under `PATH.tmp` and renamed into place on
/// commit(), plain or gzip (by a `.gz` suffix). Until then the temporary
/// file is removed by the destructor or by a SIGINT/SIGTERM/SIGHUP, so a
/// half-written output never looks complete.
#pragma once

#include <memory>
#include <string>
#include <string_view>

namespace mvis {

class TextFileWriter {
 public:
  /// @throws IoError when the temporary file cannot be created.
  explicit TextFileWriter(const std::string& path);
  ~TextFileWriter();
  TextFileWriter(const TextFileWriter&) = delete;
  TextFileWriter& operator=(const TextFileWriter&) = delete;

  /// @throws IoError naming the file (disk full, quota).
  void put(std::string_view text);
  /// Flushes, closes and renames into place. @throws IoError.
  void commit();
  const std::string& path() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace mvis
