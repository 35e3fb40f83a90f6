#include "io/density_surface.h"

#include <fmt/format.h>

#include <cstdio>
#include <filesystem>
#include <memory>

#include "io/brick_file.h"
#include "io/error.h"
#include "io/h5.h"
#include "io/stage.h"
#include "io/store.h"

namespace mvis {

namespace {

constexpr const char* kFile = "density_surface";
constexpr const char* kGroup = "/density_surface";
constexpr char kMagic[8] = {'M', 'V', 'I', 'S', 'D', 'E', 'N', '1'};

template <class T>
void write_rows(hid_t g, const char* name, hid_t type, const std::vector<T>& rows, hsize_t cols) {
  const hsize_t chunk = 1u << 14;
  h5::ChunkedWriter w(g, name, type, sizeof(T) / cols, rows.size(), cols, chunk);
  std::vector<h5::ChunkedWriter*> all{&w};
  w.append(rows.data(), rows.size());
  w.finish();
  h5::ChunkedWriter::write_group(all, w.ready());
  w.close();
}

template <class T, size_t N>
std::vector<std::array<T, N>> read_rows_of(hid_t g, const char* name, hid_t type) {
  std::vector<hsize_t> dims;
  const auto flat = h5::read_all<T>(g, name, type, &dims);
  if (flat.size() % N != 0 || (!flat.empty() && (dims.size() != 2 || dims[1] != N)))
    throw InputError(fmt::format("density_surface.h5: dataset '{}' is not {} columns wide", name, N));
  std::vector<std::array<T, N>> out(flat.size() / N);
  for (size_t i = 0; i < out.size(); ++i)
    for (size_t k = 0; k < N; ++k) out[i][k] = flat[N * i + k];
  return out;
}

}  // namespace

void commit_density_surface(const Store& store, const DensitySurface& s) {
  StageTransaction tx(store, kFile);
  {
    h5::Lock lock;
    const hid_t file = tx.file();
    h5::Id g = h5::create_group(file, "density_surface");
    h5::write_attr(g, "params", s.info.params);
    h5::write_attr(g, "iso", s.info.iso);
    h5::write_attr(g, "sigma", s.info.sigma);
    h5::write_attr(g, "nearest", s.info.nearest);
    h5::write_attr(g, "voxel_x", s.info.voxel[0]);
    h5::write_attr(g, "voxel_y", s.info.voxel[1]);
    h5::write_attr(g, "voxel_z", s.info.voxel[2]);
    write_rows(g, "vertices", H5T_NATIVE_FLOAT, s.vertices, 3);
    write_rows(g, "normals", H5T_NATIVE_FLOAT, s.normals, 3);
    write_rows(g, "triangles", H5T_NATIVE_UINT32, s.triangles, 3);
    write_rows(g, "brick_triangles", H5T_NATIVE_UINT32, s.brick_triangles, 1);
    const hsize_t nb = s.brick_offset.size();
    h5::write_small(g, "brick_offset", H5T_NATIVE_UINT64, {nb}, s.brick_offset.data());
    h5::write_small(g, "brick_count", H5T_NATIVE_UINT64, {nb}, s.brick_count.data());
    tx.mark_done({"density_surface"}, nb);
  }
  tx.commit();
}

bool read_density_surface_info(const Store& store, DensitySurfaceInfo& info) {
  const hid_t file = store.stage_file(kFile);
  h5::Lock lock;
  if (file < 0 || !h5::exists(file, "/stages/density_surface/status")) return false;
  h5::Id g = h5::open_group(file, kGroup);
  info = DensitySurfaceInfo{};
  info.params = h5::read_attr_string(g, "params");
  info.iso = h5::read_attr_double(g, "iso");
  info.sigma = h5::read_attr_double(g, "sigma");
  info.nearest = h5::has_attr(g, "nearest") ? h5::read_attr_double(g, "nearest") : 0;
  info.voxel = {h5::read_attr_double(g, "voxel_x"), h5::read_attr_double(g, "voxel_y"),
                h5::read_attr_double(g, "voxel_z")};
  h5::Id v = h5::open_dataset(g, "vertices"), t = h5::open_dataset(g, "triangles");
  hsize_t dims[2] = {0, 0};
  h5::Id vs = h5::check(H5Dget_space(v), "H5Dget_space"), ts = h5::check(H5Dget_space(t), "H5Dget_space");
  H5Sget_simple_extent_dims(vs, dims, nullptr);
  info.vertices = dims[0];
  H5Sget_simple_extent_dims(ts, dims, nullptr);
  info.triangles = dims[0];
  return true;
}

DensitySurface read_density_surface(const Store& store) {
  DensitySurface s;
  if (!read_density_surface_info(store, s.info))
    throw InputError(fmt::format("{}: no density surface; run mvis prep {} --surface density", store.path(),
                                 store.path()));
  const hid_t file = store.stage_file(kFile);
  h5::Lock lock;
  h5::Id g = h5::open_group(file, kGroup);
  s.vertices = read_rows_of<float, 3>(g, "vertices", H5T_NATIVE_FLOAT);
  s.normals = read_rows_of<float, 3>(g, "normals", H5T_NATIVE_FLOAT);
  s.triangles = read_rows_of<uint32_t, 3>(g, "triangles", H5T_NATIVE_UINT32);
  s.brick_triangles = h5::read_all<uint32_t>(g, "brick_triangles", H5T_NATIVE_UINT32);
  s.brick_offset = h5::read_all<uint64_t>(g, "brick_offset", H5T_NATIVE_UINT64);
  s.brick_count = h5::read_all<uint64_t>(g, "brick_count", H5T_NATIVE_UINT64);
  const std::string path = stage_path(store.path(), kFile);
  if (s.normals.size() != s.vertices.size() || s.brick_triangles.size() != s.triangles.size() ||
      s.brick_offset.size() != store.bricks().size() || s.brick_count.size() != s.brick_offset.size())
    throw InputError(fmt::format("{}: the density surface's datasets disagree in length (damaged?)", path));
  for (const auto& t : s.triangles)
    for (const uint32_t i : t)
      if (i >= s.vertices.size())
        throw InputError(fmt::format("{}: triangle vertex {} beyond the {} vertices (damaged?)", path, i,
                                     s.vertices.size()));
  for (size_t b = 0; b < s.brick_offset.size(); ++b)
    if (s.brick_offset[b] + s.brick_count[b] > s.brick_triangles.size())
      throw InputError(fmt::format("{}: brick {}'s triangles run past the list (damaged?)", path, b));
  for (const uint32_t i : s.brick_triangles)
    if (i >= s.triangles.size()) throw InputError(fmt::format("{}: brick_triangles names triangle {} (damaged?)", path, i));
  return s;
}

void write_brick_density(const std::string& path, const std::string& params, const std::vector<VoxelBlock>& blocks) {
  using brick_file::put;
  brick_file::write(path, kMagic, params, [&](FILE* f) {
    const uint64_t n = blocks.size();
    if (!put(f, &n, 1)) return false;
    for (const VoxelBlock& b : blocks) {
      const uint64_t q = b.sums.size();
      if (!put(f, b.origin.data(), 3) || !put(f, b.dims.data(), 3) || !put(f, &q, 1)) return false;
      for (const auto& s : b.sums)
        if (s.size() != b.voxels() || !put(f, s.data(), s.size())) return false;
    }
    return true;
  });
}

bool read_brick_density(const std::string& path, const std::string& params, std::vector<VoxelBlock>& blocks) {
  using brick_file::get;
  blocks.clear();
  const bool ok = brick_file::read(path, kMagic, params, [&](FILE* f) {
    uint64_t n = 0;
    if (!get(f, &n, 1) || n > (1u << 20)) return false;
    blocks.resize(n);
    for (VoxelBlock& b : blocks) {
      uint64_t q = 0;
      if (!get(f, b.origin.data(), 3) || !get(f, b.dims.data(), 3) || !get(f, &q, 1) || q == 0 || q > 1024)
        return false;
      // sizes from a damaged file must not allocate more than the file holds
      double voxels = 1;
      for (const int32_t d : b.dims) voxels *= d >= 0 ? double(d) : -1;
      const long at = std::ftell(f);
      if (at < 0 || std::fseek(f, 0, SEEK_END) != 0) return false;
      const long end = std::ftell(f);
      if (std::fseek(f, at, SEEK_SET) != 0 || !(voxels >= 0) || voxels * double(q) * 8 > double(end - at)) return false;
      b.sums.assign(q, std::vector<int64_t>(b.voxels()));
      for (auto& s : b.sums)
        if (!get(f, s.data(), s.size())) return false;
    }
    return true;
  });
  if (!ok) blocks.clear();
  return ok;
}

void remove_density_surface(const Store& store) {
  store.forget_stage_file(kFile);
  std::error_code ec;
  std::filesystem::remove(stage_path(store.path(), kFile), ec);
}

}  // namespace mvis
