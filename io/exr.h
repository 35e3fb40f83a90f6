/// @file exr.h
/// @brief OpenEXR output of the CPU renderer (`mvis render --exr`): float
/// R, G, B, A (colour premultiplied by alpha, no background) and Z (the
/// distance from the eye to the first material along each pixel's ray,
/// +inf where the ray meets none), written band by band like the PNG.
#pragma once

#include <memory>
#include <string>

namespace mvis {

/// Writes `path.tmp` and renames it over `path` on finish().
class ExrWriter {
 public:
  /// @throws IoError (cannot create), UsageError (bad size).
  ExrWriter(const std::string& path, int width, int height);
  ~ExrWriter();  ///< removes the temporary file unless finished
  ExrWriter(const ExrWriter&) = delete;
  ExrWriter& operator=(const ExrWriter&) = delete;
  /// `rows` rows: rgba (4 floats a pixel) and depth (1 float a pixel), top row first.
  void write_rows(const float* rgba, const float* depth, int rows);
  void finish();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace mvis
