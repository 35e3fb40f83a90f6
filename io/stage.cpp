#include "io/stage.h"

#include <fcntl.h>
#include <fmt/format.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>

#include "io/error.h"
#include "io/h5.h"
#include "io/store.h"
#include "io/temp_files.h"

namespace mvis {

const std::vector<StageLink>& stage_links() {
  static const std::vector<StageLink> links = {
      {"/mvis/tetra", "mesh", "/tetra"},
      {"/mvis/surface", "mesh", "/surface"},
      {"/mvis/stages/tetra", "mesh", "/stages/tetra"},
      {"/mvis/stages/surface", "mesh", "/stages/surface"},
      {"/mvis/defects", "defects", "/defects"},
      {"/mvis/stages/defects", "defects", "/stages/defects"},
      {"/mvis/structure", "structure", "/structure"},
      {"/mvis/stages/structure", "structure", "/stages/structure"},
      {"/mvis/simplified", "simplified", "/simplified"},
      {"/mvis/stages/simplify", "simplified", "/stages/simplify"},
      {"/mvis/density_surface", "density_surface", "/density_surface"},
      {"/mvis/stages/density_surface", "density_surface", "/stages/density_surface"},
  };
  return links;
}

std::string stage_dir(const std::string& store_path) { return store_path + ".d"; }
std::string stage_path(const std::string& store_path, const std::string& file) {
  return fmt::format("{}/{}.h5", stage_dir(store_path), file);
}

namespace {

/// fsync of a file or folder by path; false when it cannot be opened or synced.
bool sync_path(const std::string& p, bool directory) {
  const int fd = ::open(p.c_str(), directory ? O_RDONLY | O_DIRECTORY : O_RDONLY);
  if (fd < 0) return false;
  const bool ok = ::fsync(fd) == 0;
  ::close(fd);
  return ok;
}

}  // namespace

struct StageTransaction::Impl {
  const Store* store = nullptr;
  std::string name, path, tmp;
  std::unique_ptr<TempFileGuard> guard;
  h5::Id file;
  bool committed = false;
};

StageTransaction::StageTransaction(const Store& store, const std::string& file) : impl_(std::make_unique<Impl>()) {
  Impl& t = *impl_;
  t.store = &store;
  t.name = file;
  t.path = stage_path(store.path(), file);
  t.tmp = t.path + ".tmp";
  std::error_code ec;
  std::filesystem::create_directories(stage_dir(store.path()), ec);
  if (ec) throw IoError(fmt::format("{}: cannot create ({})", stage_dir(store.path()), ec.message()));
  t.guard = std::make_unique<TempFileGuard>(t.tmp);
  h5::Lock lock;
  hid_t f = H5Fcreate(t.tmp.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
  if (f < 0) throw IoError(fmt::format("{}: cannot create (folder not writable?)", t.tmp));
  t.file = h5::Id(f);
  h5::write_attr(t.file, "format", std::string("mvis-stage"));
  h5::write_attr(t.file, "store_id", store.id());
  h5::write_attr(t.file, "stage", file);
}

StageTransaction::~StageTransaction() {
  if (impl_->committed) return;
  h5::Lock lock;
  impl_->file.reset();
  std::remove(impl_->tmp.c_str());
}

hid_t StageTransaction::file() const { return impl_->file; }

void StageTransaction::mark_done(std::initializer_list<const char*> stages, size_t bricks) {
  h5::Lock lock;
  h5::Id st = h5::create_group(impl_->file, "stages");
  const std::vector<uint8_t> done(bricks, 1);
  for (const char* s : stages) {
    h5::Id g = h5::create_group(st, s);
    h5::write_small(g, "status", H5T_NATIVE_UINT8, {hsize_t(bricks)}, done.data());
  }
}

void StageTransaction::commit() {
  Impl& t = *impl_;
  {
    h5::Lock lock;
    if (H5Fflush(t.file, H5F_SCOPE_GLOBAL) < 0) throw IoError(fmt::format("{}: flush failed (disk full?)", t.tmp));
    const hid_t f = t.file.release();
    if (H5Fclose(f) < 0) throw IoError(fmt::format("{}: close failed (disk full?)", t.tmp));
  }
  // The data reach the disk before the name does: a crash after the rename
  // cannot leave a published file with holes.
  if (!sync_path(t.tmp, false)) throw IoError(fmt::format("{}: sync failed: {}", t.tmp, std::strerror(errno)));
  t.store->forget_stage_file(t.name);
  if (std::rename(t.tmp.c_str(), t.path.c_str()) != 0)
    throw IoError(fmt::format("{}: cannot rename into place: {}", t.path, std::strerror(errno)));
  t.committed = true;
  sync_path(stage_dir(t.store->path()), true);
}

}  // namespace mvis
