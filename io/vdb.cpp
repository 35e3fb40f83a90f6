/// @file vdb.cpp
/// @brief The only translation unit that includes OpenVDB (its headers are
/// slow to compile): the sparse fixed-point sums and the .vdb writer.
#include "io/vdb.h"

#include <openvdb/io/File.h>
#include <openvdb/openvdb.h>
#include <openvdb/tree/ValueAccessor.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <limits>

#include "io/error.h"
#include "io/temp_files.h"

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

}  // namespace

struct VdbAccumulator::Impl {
  std::vector<openvdb::Int64Tree::Ptr> sums;
};

VdbAccumulator::VdbAccumulator(size_t quantities) : impl_(std::make_unique<Impl>()) {
  openvdb::initialize();
  for (size_t q = 0; q < std::max<size_t>(quantities, 1); ++q)
    impl_->sums.push_back(std::make_shared<openvdb::Int64Tree>(int64_t(0)));
}

VdbAccumulator::~VdbAccumulator() = default;

size_t VdbAccumulator::quantities() const { return impl_->sums.size(); }

void VdbAccumulator::add(const VoxelBlock& b) {
  MVIS_CHECK(b.sums.size() == impl_->sums.size());
  std::vector<openvdb::tree::ValueAccessor<openvdb::Int64Tree>> acc;
  for (auto& t : impl_->sums) acc.emplace_back(*t);
  const size_t nx = size_t(b.dims[0]), ny = size_t(b.dims[1]), nz = size_t(b.dims[2]);
  for (size_t z = 0; z < nz; ++z)
    for (size_t y = 0; y < ny; ++y)
      for (size_t x = 0; x < nx; ++x) {
        const size_t i = (z * ny + y) * nx + x;
        if (b.sums[0][i] == 0) continue;
        const openvdb::Coord c(b.origin[0] + int32_t(x), b.origin[1] + int32_t(y), b.origin[2] + int32_t(z));
        for (size_t q = 0; q < acc.size(); ++q) {
          const int64_t v = b.sums[q][i];
          if (v != 0 || q == 0) acc[q].modifyValue(c, [v](int64_t& t) { t += v; });
        }
      }
}

VdbWriteReport VdbAccumulator::write(const std::string& path, const std::vector<VdbGridSpec>& specs,
                                     const VdbFileInfo& info) {
  VdbWriteReport rep;
  openvdb::GridPtrVec grids;
  const openvdb::Int64Tree& weight = *impl_->sums[0];
  rep.active_voxels = weight.activeVoxelCount();
  const auto transform = openvdb::math::Transform::createLinearTransform(1.0);
  transform->preScale(openvdb::Vec3d(info.voxel[0], info.voxel[1], info.voxel[2]));
  for (const VdbGridSpec& s : specs) {
    MVIS_CHECK(s.quantity < impl_->sums.size());
    auto grid = openvdb::FloatGrid::create(0.f);
    grid->setName(s.name);
    grid->setTransform(transform->copy());
    grid->setGridClass(s.kind == VdbGridSpec::Kind::Density ? openvdb::GRID_FOG_VOLUME : openvdb::GRID_UNKNOWN);
    grid->setSaveFloatAsHalf(false);
    openvdb::tree::ValueAccessor<openvdb::FloatTree> out(grid->tree());
    openvdb::tree::ValueAccessor<const openvdb::Int64Tree> in(*impl_->sums[s.quantity]);
    float lo = std::numeric_limits<float>::infinity(), hi = -lo;
    for (auto it = weight.cbeginValueOn(); it; ++it) {
      const int64_t w = *it;
      if (w <= 0) continue;
      const openvdb::Coord c = it.getCoord();
      const int64_t q = s.quantity == 0 ? w : in.getValue(c);
      double v = s.kind == VdbGridSpec::Kind::Density ? double(q) * s.scale : double(q) / double(w) * s.scale;
      // a weighted mean lies in the channel's range; the fixed-point
      // rounding of tiny tail weights must not push it out
      if (s.kind == VdbGridSpec::Kind::Mean) v = std::clamp(v, s.lo, s.hi);
      const auto f = static_cast<float>(v);
      out.setValue(c, f);
      lo = std::min(lo, f);
      hi = std::max(hi, f);
    }
    if (!(lo <= hi)) lo = hi = 0;
    rep.value_range.push_back({lo, hi});
    const bool mean = s.kind == VdbGridSpec::Kind::Mean;
    grid->insertMeta("units", openvdb::StringMetadata(s.units));
    grid->insertMeta("sample", openvdb::StringMetadata(info.sample));
    grid->insertMeta("mvis_source", openvdb::StringMetadata(s.source));
    grid->insertMeta("range_min", openvdb::DoubleMetadata(mean ? s.lo : double(lo)));
    grid->insertMeta("range_max", openvdb::DoubleMetadata(mean ? s.hi : double(hi)));
    grid->insertMeta("mvis_sigma", openvdb::DoubleMetadata(info.sigma));
    grids.push_back(grid);
  }
  // the sums are not needed any more: free them before the file is written
  impl_->sums.clear();
  openvdb::MetaMap meta;
  meta.insertMeta("sample", openvdb::StringMetadata(info.sample));
  meta.insertMeta("creator", openvdb::StringMetadata(info.creator));
  meta.insertMeta("length_unit", openvdb::StringMetadata(info.length_unit));
  meta.insertMeta("voxel_size", openvdb::Vec3DMetadata(openvdb::Vec3d(info.voxel[0], info.voxel[1], info.voxel[2])));
  meta.insertMeta("mvis_sigma", openvdb::DoubleMetadata(info.sigma));
  const std::string tmp = path + ".tmp";
  TempFileGuard guard(tmp);
  try {
    openvdb::io::File file(tmp);
    file.write(grids, meta);
    file.close();
  } catch (const openvdb::Exception& e) {
    std::remove(tmp.c_str());
    throw IoError(fmt::format("{}: cannot write ({})", path, e.what()));
  }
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

}  // namespace mvis
