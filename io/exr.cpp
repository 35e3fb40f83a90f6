#include "io/exr.h"

#include <OpenEXR/ImfChannelList.h>
#include <OpenEXR/ImfFrameBuffer.h>
#include <OpenEXR/ImfHeader.h>
#include <OpenEXR/ImfOutputFile.h>
#include <fmt/format.h>

#include <cstdio>
#include <exception>
#include <filesystem>

#include "io/error.h"
#include "io/temp_files.h"

namespace mvis {

struct ExrWriter::Impl {
  std::string path, tmp;
  int width = 0, height = 0, written = 0;
  std::unique_ptr<Imf::OutputFile> file;
  std::unique_ptr<TempFileGuard> guard;
  bool finished = false;
  ~Impl() {
    file.reset();
    if (!finished && !tmp.empty()) std::remove(tmp.c_str());
  }
};

ExrWriter::ExrWriter(const std::string& path, int width, int height) : impl_(std::make_unique<Impl>()) {
  if (width <= 0 || height <= 0) throw UsageError(fmt::format("{}: image size {}x{}", path, width, height));
  impl_->path = path;
  impl_->tmp = path + ".tmp";
  impl_->width = width;
  impl_->height = height;
  impl_->guard = std::make_unique<TempFileGuard>(impl_->tmp);
  try {
    Imf::Header header(width, height);
    for (const char* c : {"R", "G", "B", "A", "Z"}) header.channels().insert(c, Imf::Channel(Imf::FLOAT));
    impl_->file = std::make_unique<Imf::OutputFile>(impl_->tmp.c_str(), header);
  } catch (const std::exception& e) {
    throw IoError(fmt::format("{}: cannot create the EXR file: {}", impl_->tmp, e.what()));
  }
}

ExrWriter::~ExrWriter() = default;

void ExrWriter::write_rows(const float* rgba, const float* depth, int rows) {
  Impl& m = *impl_;
  if (rows < 0 || m.written + rows > m.height)
    throw UsageError(fmt::format("{}: {} rows written to an image of height {}", m.path, m.written + rows, m.height));
  // slices address pixel (x, y) of the whole image: shift the bases by the first row
  const size_t w = size_t(m.width);
  const ptrdiff_t y0 = m.written;
  Imf::FrameBuffer fb;
  const char* names[4] = {"R", "G", "B", "A"};
  for (int k = 0; k < 4; ++k)
    fb.insert(names[k], Imf::Slice(Imf::FLOAT, const_cast<char*>(reinterpret_cast<const char*>(rgba + k) - y0 * ptrdiff_t(w * 4 * sizeof(float))),
                                   4 * sizeof(float), w * 4 * sizeof(float)));
  fb.insert("Z", Imf::Slice(Imf::FLOAT, const_cast<char*>(reinterpret_cast<const char*>(depth) - y0 * ptrdiff_t(w * sizeof(float))),
                            sizeof(float), w * sizeof(float)));
  try {
    m.file->setFrameBuffer(fb);
    m.file->writePixels(rows);
  } catch (const std::exception& e) {
    throw IoError(fmt::format("{}: EXR write failed: {}", m.tmp, e.what()));
  }
  m.written += rows;
}

void ExrWriter::finish() {
  Impl& m = *impl_;
  if (m.written != m.height) throw UsageError(fmt::format("{}: only {} of {} rows written", m.path, m.written, m.height));
  try {
    m.file.reset();  // closes the file
  } catch (const std::exception& e) {
    throw IoError(fmt::format("{}: EXR write failed: {}", m.tmp, e.what()));
  }
  std::error_code ec;
  std::filesystem::rename(m.tmp, m.path, ec);
  if (ec) throw IoError(fmt::format("{}: cannot rename into place: {}", m.path, ec.message()));
  m.finished = true;
}

}  // namespace mvis
