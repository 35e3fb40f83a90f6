/// @file vdb.h
/// @brief The OpenVDB side of `mvis export --to vdb`: a sparse accumulator
/// of fixed-point voxel sums that bricks add their dense blocks into, and
/// the writer that turns the sums into float grids in a `.vdb` file
/// (OpenVDB's own I/O). OpenVDB's headers stay inside io/vdb.cpp.
/// @note The sums are integers (fixed point, 2^-32 units), so adding blocks
/// in any order gives the same bits: the grids do not depend on the brick
/// layout or the thread count.
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace mvis {

/// Fixed-point unit of the sums: a value v is stored as llround(v * kVdbFixedOne).
/// An atom's weights sum to one, so a voxel's sum stays below 2^63 for any
/// sample under 2^31 atoms; the 2^-32 step is far below a float's rounding
/// of a voxel's value.
inline constexpr double kVdbFixedOne = 4294967296.0;  // 2^32

/// A dense box of voxels [origin, origin + dims), x fastest, one sum array
/// per quantity (each of dims[0] * dims[1] * dims[2] values).
struct VoxelBlock {
  std::array<int32_t, 3> origin{};
  std::array<int32_t, 3> dims{};
  std::vector<std::vector<int64_t>> sums;
  size_t voxels() const { return size_t(dims[0]) * size_t(dims[1]) * size_t(dims[2]); }
};

/// How a float grid is made from the sums. Quantity 0 is always the sum of
/// the atoms' kernel weights (a voxel is active where it is > 0).
struct VdbGridSpec {
  std::string name;
  enum class Kind {
    Density,  ///< sum[quantity] * scale
    Mean      ///< sum[quantity] / sum[0] * scale, clamped to [lo, hi]
  } kind = Kind::Density;
  size_t quantity = 0;
  double scale = 1;
  double lo = 0, hi = 0;  ///< the channel's range over the atoms (Mean); metadata for both
  std::string units;      ///< metadata "units"
  std::string source;     ///< metadata "mvis_source": the store channel it comes from
};

struct VdbFileInfo {
  std::string sample;  ///< metadata "sample" of every grid and the file
  std::string length_unit;
  std::array<double, 3> voxel{1, 1, 1};  ///< voxel edges; voxel (i, j, k) is centred at (i v0, j v1, k v2)
  double sigma = 0;   ///< Gaussian width (metadata)
  std::string creator;
};

struct VdbWriteReport {
  uint64_t active_voxels = 0;
  uint64_t bytes = 0;  ///< file size
  std::vector<std::pair<double, double>> value_range;  ///< per grid: min, max over active voxels
};

/// How the density surface is meshed from the sums (quantity 0).
struct VdbMeshRequest {
  double scale = 1;  ///< density = sum * scale
  double iso = 0;    ///< the isovalue, in density units
  std::array<double, 3> voxel{1, 1, 1};
  /// Along a periodic axis the cell's voxel count (0: not periodic): the
  /// voxels within `pad` of either end are copied past the other, so the
  /// level set runs on across the cell faces instead of closing there.
  std::array<int32_t, 3> period{};
  std::array<int32_t, 3> lo{};  ///< first voxel of the cell (periodic axes)
  int32_t pad = 3;
};

/// volumeToMesh's output: world points and triangles (quads split along
/// their first diagonal), in OpenVDB's order.
struct VdbMesh {
  std::vector<std::array<float, 3>> points;
  std::vector<std::array<uint32_t, 3>> triangles;
};

class VdbAccumulator {
 public:
  explicit VdbAccumulator(size_t quantities);
  ~VdbAccumulator();
  VdbAccumulator(const VdbAccumulator&) = delete;
  VdbAccumulator& operator=(const VdbAccumulator&) = delete;
  /// Adds a block's nonzero sums (voxels where quantity 0 is 0 are skipped).
  void add(const VoxelBlock& block);
  size_t quantities() const;
  /// Writes the grids to `path` (via path.tmp, renamed when complete) and
  /// frees the sums as it goes. @throws IoError.
  VdbWriteReport write(const std::string& path, const std::vector<VdbGridSpec>& grids, const VdbFileInfo& info);
  /// Instead of write: the isosurface of the density (io/vdb_module.h);
  /// frees the sums. @throws IoError.
  VdbMesh mesh(const VdbMeshRequest& req);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// Bytes one voxel of the sparse sums and of the float grids costs (tree
/// overhead included): the --mem estimate before any work.
inline constexpr double kVdbBytesPerSum = 8.5, kVdbBytesPerGridVoxel = 4.5;

}  // namespace mvis
