/// @file png.h
/// @brief PNG images (libpng): a writer that takes the image band by band,
/// so a 16384x16384 render never holds the whole image, and a reader for
/// tests and image comparison. 8-bit RGBA, non-interlaced.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace mvis {

/// Writes `path.tmp` and renames it over `path` on finish(), so a killed
/// or failed render never leaves a truncated PNG that looks complete.
class PngWriter {
 public:
  /// @throws IoError (cannot create the file), UsageError (bad size).
  /// `text` pairs are stored as tEXt chunks (e.g. "Software", "mvis").
  PngWriter(const std::string& path, int width, int height,
            const std::vector<std::pair<std::string, std::string>>& text = {});
  ~PngWriter();  ///< removes the temporary file unless finished
  PngWriter(const PngWriter&) = delete;
  PngWriter& operator=(const PngWriter&) = delete;

  /// Appends `rows` rows of width*4 bytes (RGBA, top row first).
  /// @throws IoError (disk full), UsageError (more rows than the height).
  void write_rows(const uint8_t* rgba, int rows);
  int rows_written() const { return rows_written_; }
  /// Writes the end of the image and renames it into place. @throws IoError,
  /// UsageError when rows are missing.
  void finish();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  std::string path_;
  int width_, height_, rows_written_ = 0;
};

struct RgbaImage {
  int width = 0, height = 0;
  std::vector<uint8_t> rgba;  ///< width*height*4, top row first
  uint8_t* pixel(int x, int y) { return &rgba[(size_t(y) * width + x) * 4]; }
  const uint8_t* pixel(int x, int y) const { return &rgba[(size_t(y) * width + x) * 4]; }
};

/// Writes a whole image. @throws IoError.
void write_png(const std::string& path, const RgbaImage& img,
               const std::vector<std::pair<std::string, std::string>>& text = {});
/// Reads any PNG as 8-bit RGBA. @throws IoError (missing), InputError (not a PNG).
RgbaImage read_png(const std::string& path);

}  // namespace mvis
