/// @file vdb.cpp
/// @brief The .vdb writer's side without OpenVDB: loads the OpenVDB module
/// (io/vdb_module.h) on first use, writes via path.tmp, makes the file's
/// UUID deterministic and renames it into place.
#include "io/vdb.h"

#include <dlfcn.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <limits>

#include "io/error.h"
#include "io/temp_files.h"
#include "io/vdb_module.h"

namespace mvis {

namespace {

/// OpenVDB's header (io/Archive.cc, writeHeader): magic (8 bytes), file
/// version, library major and minor (4 each), has-offsets flag (1), then a
/// random UUID as 36 characters.
constexpr std::streamoff kUuidOffset = 21, kUuidLength = 36;

/// OpenVDB writes a random UUID into every file; mvis writes one derived
/// from the rest of the file, so equal grids give equal bytes.
void make_uuid_deterministic(const std::string& path) {
  std::fstream f(path, std::ios::in | std::ios::out | std::ios::binary);
  if (!f) throw IoError(fmt::format("{}: cannot reopen the written file", path));
  std::string head(static_cast<size_t>(kUuidOffset + kUuidLength), '\0');
  f.read(head.data(), static_cast<std::streamsize>(head.size()));
  const std::string uuid = head.substr(static_cast<size_t>(kUuidOffset));
  const bool looks = f && uuid.size() == 36 && uuid[8] == '-' && uuid[13] == '-' && uuid[18] == '-' && uuid[23] == '-';
  if (!looks) throw InternalError(fmt::format("{}: unexpected OpenVDB header layout", path));
  // two FNV-1a hashes (different offsets) of everything after the header
  uint64_t h1 = 14695981039346656037ull, h2 = 0x84222325cbf29ce4ull;
  char buf[1 << 16];
  while (f.read(buf, sizeof buf) || f.gcount() > 0) {
    for (std::streamsize i = 0; i < f.gcount(); ++i) {
      const auto c = static_cast<unsigned char>(buf[i]);
      h1 = (h1 ^ c) * 1099511628211ull;
      h2 = (h2 ^ c) * 1099511628211ull;
    }
    if (!f) break;
  }
  f.clear();
  const std::string hex = fmt::format("{:016x}{:016x}", h1, h2);
  const std::string id = hex.substr(0, 8) + "-" + hex.substr(8, 4) + "-" + hex.substr(12, 4) + "-" +
                         hex.substr(16, 4) + "-" + hex.substr(20, 12);
  f.seekp(kUuidOffset);
  f.write(id.data(), static_cast<std::streamsize>(id.size()));
  f.flush();
  if (!f) throw IoError(fmt::format("{}: write failed (disk full?)", path));
}

/// The module beside the executable (mvis and libmvis_openvdb.so are built
/// into the same folder), loaded once and kept.
VdbModuleCreate load_module() {
  static VdbModuleCreate create = nullptr;
  static std::string error;
  static bool tried = false;
  if (!tried) {
    tried = true;
    char exe[4096];
    const ssize_t n = ::readlink("/proc/self/exe", exe, sizeof exe - 1);
    const std::string dir = n > 0 ? std::filesystem::path(std::string(exe, size_t(n))).parent_path().string() : ".";
    const std::string file = dir + "/" + kVdbModuleFile;
    void* h = ::dlopen(file.c_str(), RTLD_NOW | RTLD_LOCAL);
    if (h) create = reinterpret_cast<VdbModuleCreate>(::dlsym(h, kVdbModuleCreate));
    if (!create) {
      const char* e = ::dlerror();
      error = fmt::format("cannot load the OpenVDB module {} ({})", file, e ? e : "no entry point");
    }
  }
  if (!create) throw IoError(error);
  return create;
}

}  // namespace

struct VdbAccumulator::Impl {
  std::unique_ptr<VdbModule> module;
  size_t quantities = 0;
};

VdbAccumulator::VdbAccumulator(size_t quantities) : impl_(std::make_unique<Impl>()) {
  impl_->quantities = std::max<size_t>(quantities, 1);
  impl_->module.reset(load_module()(impl_->quantities));
  if (!impl_->module) throw IoError("the OpenVDB module failed to start (out of memory?)");
}

VdbAccumulator::~VdbAccumulator() = default;

size_t VdbAccumulator::quantities() const { return impl_->quantities; }

void VdbAccumulator::add(const VoxelBlock& b) {
  MVIS_CHECK(b.sums.size() == impl_->quantities);
  for (const auto& s : b.sums) MVIS_CHECK(s.size() == b.voxels());
  std::string error;
  if (!impl_->module->add(b, error)) throw IoError(fmt::format("OpenVDB: cannot add a block ({})", error));
}

VdbWriteReport VdbAccumulator::write(const std::string& path, const std::vector<VdbGridSpec>& specs,
                                     const VdbFileInfo& info) {
  for (const VdbGridSpec& s : specs) MVIS_CHECK(s.quantity < impl_->quantities);
  VdbWriteReport rep;
  const std::string tmp = path + ".tmp";
  TempFileGuard guard(tmp);
  std::string error;
  if (!impl_->module->write(tmp, specs, info, rep, error)) {
    std::remove(tmp.c_str());
    throw IoError(fmt::format("{}: cannot write ({})", path, error));
  }
  impl_->module.reset();
  try {
    make_uuid_deterministic(tmp);
  } catch (...) {
    std::remove(tmp.c_str());
    throw;
  }
  std::error_code ec;
  rep.bytes = std::filesystem::file_size(tmp, ec);
  std::filesystem::rename(tmp, path, ec);
  if (ec) {
    std::remove(tmp.c_str());
    throw IoError(fmt::format("{}: cannot rename into place ({})", path, ec.message()));
  }
  return rep;
}

VdbMesh VdbAccumulator::mesh(const VdbMeshRequest& req) {
  VdbMesh out;
  std::string error;
  if (!impl_->module->mesh(req, out, error)) throw IoError(fmt::format("OpenVDB: cannot mesh the density ({})", error));
  impl_->module.reset();
  return out;
}

}  // namespace mvis
