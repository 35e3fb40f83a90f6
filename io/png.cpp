#include "io/png.h"

#include <png.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>

#include "io/error.h"
#include "io/temp_files.h"

namespace mvis {
namespace {

// libpng reports errors through a callback that must not return: it keeps
// the message and long-jumps back to the setjmp in the calling function
// (never unwinding C++ frames through libpng's C ones), which throws.
[[noreturn]] void png_error_fn(png_structp png, png_const_charp msg) {
  auto* what = static_cast<std::string*>(png_get_error_ptr(png));
  if (what) *what = msg;
  png_longjmp(png, 1);
}
void png_warning_fn(png_structp, png_const_charp) {}

// The libpng calls, each behind its own setjmp in a function with only
// trivial locals (so nothing can be clobbered by the long jump); false
// when libpng reported an error.
bool png_start(png_structp png, png_infop info, FILE* file, int width, int height, png_text* text, int ntext) {
  if (setjmp(png_jmpbuf(png))) return false;
  png_init_io(png, file);
  png_set_compression_level(png, 6);
  png_set_IHDR(png, info, uint32_t(width), uint32_t(height), 8, PNG_COLOR_TYPE_RGBA, PNG_INTERLACE_NONE,
               PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
  if (ntext > 0) png_set_text(png, info, text, ntext);
  png_write_info(png, info);
  return true;
}

bool png_rows(png_structp png, const uint8_t* rgba, int rows, size_t stride) {
  if (setjmp(png_jmpbuf(png))) return false;
  for (int r = 0; r < rows; ++r) png_write_row(png, const_cast<png_bytep>(rgba + size_t(r) * stride));
  return true;
}

bool png_end(png_structp png) {
  if (setjmp(png_jmpbuf(png))) return false;
  png_write_end(png, nullptr);
  return true;
}

}  // namespace

struct PngWriter::Impl {
  std::string tmp;
  FILE* file = nullptr;
  png_structp png = nullptr;
  png_infop info = nullptr;
  std::unique_ptr<TempFileGuard> guard;
  std::string error;  ///< libpng's last message
  bool finished = false;
  ~Impl() {
    if (png) png_destroy_write_struct(&png, info ? &info : nullptr);
    if (file) std::fclose(file);
    if (!finished && !tmp.empty()) std::remove(tmp.c_str());
  }
};

PngWriter::PngWriter(const std::string& path, int width, int height,
                     const std::vector<std::pair<std::string, std::string>>& text)
    : impl_(std::make_unique<Impl>()), path_(path), width_(width), height_(height) {
  if (width <= 0 || height <= 0 || width > (1 << 20) || height > (1 << 20))
    throw UsageError(fmt::format("{}: image size {}x{} is out of range (1..1048576)", path, width, height));
  impl_->tmp = path + ".tmp";
  impl_->file = std::fopen(impl_->tmp.c_str(), "wb");
  if (!impl_->file) throw IoError(fmt::format("{}: cannot create: {}", impl_->tmp, std::strerror(errno)));
  impl_->guard = std::make_unique<TempFileGuard>(impl_->tmp);
  impl_->png = png_create_write_struct(PNG_LIBPNG_VER_STRING, &impl_->error, png_error_fn, png_warning_fn);
  if (!impl_->png) throw IoError(fmt::format("{}: cannot start libpng", path));
  impl_->info = png_create_info_struct(impl_->png);
  if (!impl_->info) throw IoError(fmt::format("{}: cannot start libpng", path));
  std::vector<png_text> chunks(text.size());
  for (size_t i = 0; i < text.size(); ++i) {
    std::memset(&chunks[i], 0, sizeof(png_text));
    chunks[i].compression = PNG_TEXT_COMPRESSION_NONE;
    chunks[i].key = const_cast<char*>(text[i].first.c_str());
    chunks[i].text = const_cast<char*>(text[i].second.c_str());
    chunks[i].text_length = text[i].second.size();
  }
  if (!png_start(impl_->png, impl_->info, impl_->file, width, height, chunks.data(), int(chunks.size())))
    throw IoError(fmt::format("{}: PNG error: {}", impl_->tmp, impl_->error));
}

PngWriter::~PngWriter() = default;

void PngWriter::write_rows(const uint8_t* rgba, int rows) {
  if (rows < 0 || rows_written_ + rows > height_)
    throw UsageError(fmt::format("{}: {} rows written to an image of height {}", path_, rows_written_ + rows, height_));
  if (!png_rows(impl_->png, rgba, rows, size_t(width_) * 4))
    throw IoError(fmt::format("{}: PNG error: {}", impl_->tmp, impl_->error));
  rows_written_ += rows;
}

void PngWriter::finish() {
  if (rows_written_ != height_)
    throw UsageError(fmt::format("{}: only {} of {} rows written", path_, rows_written_, height_));
  if (!png_end(impl_->png)) throw IoError(fmt::format("{}: PNG error: {}", impl_->tmp, impl_->error));
  png_destroy_write_struct(&impl_->png, &impl_->info);
  impl_->png = nullptr;
  const bool flushed = std::fflush(impl_->file) == 0;
  const bool closed = std::fclose(impl_->file) == 0;
  impl_->file = nullptr;
  if (!flushed || !closed) throw IoError(fmt::format("{}: write failed: {}", impl_->tmp, std::strerror(errno)));
  std::error_code ec;
  std::filesystem::rename(impl_->tmp, path_, ec);
  if (ec) throw IoError(fmt::format("{}: cannot rename into place: {}", path_, ec.message()));
  impl_->finished = true;
}

void write_png(const std::string& path, const RgbaImage& img,
               const std::vector<std::pair<std::string, std::string>>& text) {
  PngWriter w(path, img.width, img.height, text);
  w.write_rows(img.rgba.data(), img.height);
  w.finish();
}

RgbaImage read_png(const std::string& path) {
  png_image image;
  std::memset(&image, 0, sizeof image);
  image.version = PNG_IMAGE_VERSION;
  if (!std::filesystem::exists(path)) throw IoError(fmt::format("{}: no such file", path));
  if (!png_image_begin_read_from_file(&image, path.c_str()))
    throw InputError(fmt::format("{}: not a readable PNG: {}", path, image.message));
  image.format = PNG_FORMAT_RGBA;
  RgbaImage out;
  out.width = int(image.width);
  out.height = int(image.height);
  out.rgba.resize(PNG_IMAGE_SIZE(image));
  if (!png_image_finish_read(&image, nullptr, out.rgba.data(), 0, nullptr)) {
    const std::string msg = image.message;
    png_image_free(&image);
    throw InputError(fmt::format("{}: not a readable PNG: {}", path, msg));
  }
  return out;
}

}  // namespace mvis
