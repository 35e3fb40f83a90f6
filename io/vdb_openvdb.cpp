/// @file vdb_openvdb.cpp
/// @brief The only translation unit that includes OpenVDB (its headers are
/// slow to compile, its library heavy to load): the sparse fixed-point sums
/// and the float grids, written with OpenVDB's io::File. Built as the
/// module libmvis_openvdb.so, loaded by io/vdb.cpp (see io/vdb_module.h).
#include <openvdb/io/File.h>
#include <openvdb/openvdb.h>
#include <openvdb/tools/VolumeToMesh.h>
#include <openvdb/tree/ValueAccessor.h>

#include <algorithm>
#include <limits>

#include "io/vdb_module.h"

namespace mvis {

namespace {

class OpenVdbModule final : public VdbModule {
 public:
  explicit OpenVdbModule(size_t quantities) {
    openvdb::initialize();
    for (size_t q = 0; q < quantities; ++q) sums_.push_back(std::make_shared<openvdb::Int64Tree>(int64_t(0)));
  }

  bool add(const VoxelBlock& b, std::string& error) override {
    try {
      add_block(b);
      return true;
    } catch (const std::exception& e) {
      error = e.what();
      return false;
    }
  }

  bool write(const std::string& path, const std::vector<VdbGridSpec>& specs, const VdbFileInfo& info,
             VdbWriteReport& rep, std::string& error) override {
    try {
      write_grids(path, specs, info, rep);
      return true;
    } catch (const std::exception& e) {
      error = e.what();
      return false;
    }
  }

  bool mesh(const VdbMeshRequest& req, VdbMesh& out, std::string& error) override {
    try {
      mesh_density(req, out);
      return true;
    } catch (const std::exception& e) {
      error = e.what();
      return false;
    }
  }

 private:
  void add_block(const VoxelBlock& b) {
    std::vector<openvdb::tree::ValueAccessor<openvdb::Int64Tree>> acc;
    for (auto& t : sums_) acc.emplace_back(*t);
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

  void write_grids(const std::string& path, const std::vector<VdbGridSpec>& specs, const VdbFileInfo& info,
                   VdbWriteReport& rep) {
    openvdb::GridPtrVec grids;
    const openvdb::Int64Tree& weight = *sums_[0];
    rep.active_voxels = weight.activeVoxelCount();
    const auto transform = openvdb::math::Transform::createLinearTransform(1.0);
    transform->preScale(openvdb::Vec3d(info.voxel[0], info.voxel[1], info.voxel[2]));
    for (const VdbGridSpec& s : specs) {
      auto grid = openvdb::FloatGrid::create(0.f);
      grid->setName(s.name);
      grid->setTransform(transform->copy());
      grid->setGridClass(s.kind == VdbGridSpec::Kind::Density ? openvdb::GRID_FOG_VOLUME : openvdb::GRID_UNKNOWN);
      grid->setSaveFloatAsHalf(false);
      openvdb::tree::ValueAccessor<openvdb::FloatTree> out(grid->tree());
      openvdb::tree::ValueAccessor<const openvdb::Int64Tree> in(*sums_[s.quantity]);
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
    sums_.clear();
    openvdb::MetaMap meta;
    meta.insertMeta("sample", openvdb::StringMetadata(info.sample));
    meta.insertMeta("creator", openvdb::StringMetadata(info.creator));
    meta.insertMeta("length_unit", openvdb::StringMetadata(info.length_unit));
    meta.insertMeta("voxel_size", openvdb::Vec3DMetadata(openvdb::Vec3d(info.voxel[0], info.voxel[1], info.voxel[2])));
    meta.insertMeta("mvis_sigma", openvdb::DoubleMetadata(info.sigma));
    openvdb::io::File file(path);
    file.write(grids, meta);
    file.close();
  }

  void mesh_density(const VdbMeshRequest& req, VdbMesh& out) {
    auto grid = openvdb::FloatGrid::create(0.f);
    const auto transform = openvdb::math::Transform::createLinearTransform(1.0);
    transform->preScale(openvdb::Vec3d(req.voxel[0], req.voxel[1], req.voxel[2]));
    grid->setTransform(transform);
    {
      openvdb::tree::ValueAccessor<openvdb::FloatTree> acc(grid->tree());
      for (auto it = sums_[0]->cbeginValueOn(); it; ++it) {
        if (*it <= 0) continue;
        const auto v = static_cast<float>(double(*it) * req.scale);
        const openvdb::Coord c = it.getCoord();
        // the copies of a voxel within `pad` past a periodic cell's faces
        std::array<std::vector<int32_t>, 3> shifts;
        for (size_t k = 0; k < 3; ++k) {
          shifts[k] = {0};
          if (req.period[k] <= 0) continue;
          const int32_t i = c[int(k)] - req.lo[k];
          if (i < req.pad) shifts[k].push_back(req.period[k]);
          if (i >= req.period[k] - req.pad) shifts[k].push_back(-req.period[k]);
        }
        for (const int32_t x : shifts[0])
          for (const int32_t y : shifts[1])
            for (const int32_t z : shifts[2]) acc.setValue(c.offsetBy(x, y, z), v);
      }
    }
    sums_.clear();
    std::vector<openvdb::Vec3s> points;
    std::vector<openvdb::Vec4I> quads;
    openvdb::tools::volumeToMesh(*grid, points, quads, req.iso);
    grid.reset();
    out.points.resize(points.size());
    for (size_t i = 0; i < points.size(); ++i) out.points[i] = {points[i][0], points[i][1], points[i][2]};
    out.triangles.reserve(2 * quads.size());
    for (const openvdb::Vec4I& q : quads) {
      out.triangles.push_back({q[0], q[1], q[2]});
      out.triangles.push_back({q[0], q[2], q[3]});
    }
  }

  std::vector<openvdb::Int64Tree::Ptr> sums_;
};

}  // namespace

}  // namespace mvis

extern "C" __attribute__((visibility("default"))) mvis::VdbModule* mvis_vdb_module_create(size_t quantities) {
  try {
    return new mvis::OpenVdbModule(quantities);
  } catch (...) {
    return nullptr;
  }
}
