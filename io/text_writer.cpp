#include "io/text_writer.h"

#include <fmt/format.h>
#include <zlib.h>

#include <cstdio>

#include "io/error.h"
#include "io/temp_files.h"

namespace mvis {

struct TextFileWriter::Impl {
  std::string path, tmp;
  std::unique_ptr<TempFileGuard> guard;
  FILE* f = nullptr;
  gzFile gz = nullptr;
  bool committed = false;
};

TextFileWriter::TextFileWriter(const std::string& path) : impl_(std::make_unique<Impl>()) {
  impl_->path = path;
  impl_->tmp = path + ".tmp";
  impl_->guard = std::make_unique<TempFileGuard>(impl_->tmp);
  if (path.size() > 3 && path.compare(path.size() - 3, 3, ".gz") == 0) {
    impl_->gz = gzopen(impl_->tmp.c_str(), "wb1");
    if (!impl_->gz) throw IoError(fmt::format("{}: cannot create", impl_->tmp));
    gzbuffer(impl_->gz, 1u << 20);
  } else {
    impl_->f = std::fopen(impl_->tmp.c_str(), "wb");
    if (!impl_->f) throw IoError(fmt::format("{}: cannot create", impl_->tmp));
    std::setvbuf(impl_->f, nullptr, _IOFBF, 1u << 20);
  }
}

TextFileWriter::~TextFileWriter() {
  if (impl_->committed) return;
  if (impl_->gz) gzclose(impl_->gz);
  if (impl_->f) std::fclose(impl_->f);
  std::remove(impl_->tmp.c_str());
}

const std::string& TextFileWriter::path() const { return impl_->path; }

void TextFileWriter::put(std::string_view s) {
  if (s.empty()) return;
  const bool ok = impl_->gz ? gzwrite(impl_->gz, s.data(), static_cast<unsigned>(s.size())) > 0
                            : std::fwrite(s.data(), 1, s.size(), impl_->f) == s.size();
  if (!ok) throw IoError(fmt::format("{}: write failed (disk full?)", impl_->path));
}

void TextFileWriter::commit() {
  bool ok = true;
  if (impl_->gz) ok = gzclose(impl_->gz) == Z_OK;
  if (impl_->f) ok = std::fclose(impl_->f) == 0;
  impl_->gz = nullptr;
  impl_->f = nullptr;
  impl_->committed = true;
  if (!ok) {
    std::remove(impl_->tmp.c_str());
    throw IoError(fmt::format("{}: write failed (disk full?)", impl_->path));
  }
  if (std::rename(impl_->tmp.c_str(), impl_->path.c_str()) != 0) {
    std::remove(impl_->tmp.c_str());
    throw IoError(fmt::format("{}: cannot rename into place", impl_->path));
  }
}

}  // namespace mvis
