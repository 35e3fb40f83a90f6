/// @file mesh.h
/// @brief Where the tetra and surface stages keep their results. While
/// `mvis prep` runs, each finished brick writes a small binary file into
/// `STORE.prep/` (under a temporary name, renamed when complete), so a
/// killed run - even `kill -9` - resumes with the bricks it finished. When
/// every brick is done the results are merged, each brick file read once,
/// into the stage file `STORE.d/mesh.h5`, published by rename (io/stage.h):
/// the atoms and the other stages' data are not touched.
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "io/box.h"
#include "io/chunk_merge.h"

namespace mvis {

class Store;
struct PatternStorage;

/// The image shift of each vertex of a tet (periodic cells): the vertex
/// sits at its atom's position plus n[0] a + n[1] b + n[2] c; the first
/// vertex (the owner) has shift 0. Three int8 per vertex.
using TetImages = std::array<int8_t, 12>;
using TriImages = std::array<int8_t, 9>;

/// Shift k (0-based vertex) of a TetImages/TriImages.
template <size_t N>
ImageShift image_of(const std::array<int8_t, N>& im, size_t k) {
  return {im[3 * k], im[3 * k + 1], im[3 * k + 2]};
}

struct BrickMesh {
  std::vector<std::array<int64_t, 4>> tets;   ///< store rows, ascending per tet (by row, then image shift)
  std::vector<std::array<int64_t, 3>> faces;  ///< surface triangles, outward (counter-clockwise)
  std::vector<TetImages> tet_images;          ///< per tet; empty unless the cell is periodic
  std::vector<TriImages> face_images;         ///< per face; empty unless the cell is periodic
  std::vector<std::array<float, 3>> face_normals;    ///< unit, per face
  std::vector<std::array<float, 3>> vertex_normals;  ///< area-weighted, unit (or 0), per owned atom
  double volume = 0, area = 0;
  uint64_t dropped = 0;                       ///< duplicate atoms left out of this brick
  /// Pattern tetrahedralization (io/pattern_mesh.h): rows [first, first +
  /// count) whose pattern tets are implied, not in `tets`, and how many.
  std::vector<std::array<int64_t, 2>> anchor_runs;
  uint64_t pattern_tets = 0;
};

/// Writes `path` (via `path.tmp`); `params` identifies the settings, so a
/// file made with other settings is not reused. @throws IoError.
void write_brick_mesh(const std::string& path, const std::string& params, const BrickMesh& m);
/// False when the file is missing, incomplete or made with other params.
bool read_brick_mesh(const std::string& path, const std::string& params, BrickMesh& m);

struct MeshInfo {
  uint64_t tets = 0, triangles = 0;
  double volume = 0;  ///< Å^3, sum over kept tets
  double area = 0;    ///< Å^2, sum over surface triangles
  double alpha = 0;   ///< inf = none (convex hull)
  std::string alpha_rule;  ///< "none", "given", or how auto chose it
  double halo = 0;
  uint64_t dropped = 0;    ///< duplicate atoms left out
  std::string params;      ///< the settings the mesh was made with (prep's words)
  std::string method = "delaunay";  ///< or "pattern" (prep --tetra)
  uint64_t pattern_tets = 0;        ///< of `tets`, implied by pattern anchors (not stored)
  std::string pattern_id;           ///< the unit-cell pattern's hash (pattern only)
};

/// Merges the per-brick files (in brick order) into the stage file mesh.h5
/// as /tetra/{cells,brick_offset,brick_count}, /surface/{triangles,
/// normals,vertex_normals,brick_offset,brick_count} and stage status (the
/// store shows them as /mvis/tetra, /mvis/surface).
/// @throws IoError.
/// With `pattern` (its lattice and table; the runs come from the brick
/// files) also /tetra/pattern (io/pattern_mesh.h).
/// With `fetch` (prep's merge, over the ranks of an mpirun job or one process: stream/rank_merge.h)
/// the chunks of /tetra and /surface come packed from fetch, in the order of
/// mesh_merge_plan's plan, and only the brick files' headers and pattern
/// runs are read here: the same file bytes.
void commit_mesh(const Store& store, const std::vector<std::string>& brick_files, const std::string& params,
                 MeshInfo info, const PatternStorage* pattern = nullptr, const chunk_merge::Fetch* fetch = nullptr);
/// Where commit_mesh's datasets lie in the brick files (their headers, read
/// here), and the order in which it writes their chunks.
/// @throws IoError naming a brick file that is missing, damaged or cut short.
chunk_merge::Plan mesh_merge_plan(const Store& store, const std::vector<std::string>& brick_files,
                                  const std::string& params);

/// The mesh of a store (all of it; for export, tests and small samples).
struct Mesh {
  std::vector<std::array<int64_t, 4>> tets;
  std::vector<std::array<int64_t, 3>> triangles;
  std::vector<std::array<float, 3>> normals;         ///< per triangle
  std::vector<std::array<float, 3>> vertex_normals;  ///< per atom (zero off the surface)
  std::vector<TetImages> tet_images;       ///< per tet; empty unless the cell is periodic
  std::vector<TriImages> triangle_images;  ///< per triangle; empty unless the cell is periodic
  std::vector<uint64_t> tet_brick_offset, tet_brick_count;
  MeshInfo info;
};
/// @throws InputError when the store has no mesh (say which prep to run).
Mesh read_mesh(const Store& store);
Mesh read_mesh(const std::string& store_path);  ///< opens the store
/// Which tets a MeshReader serves: the full mesh's, or the simplify
/// stage's (io/simplified.h; the same surface, fewer tets, the same volume).
enum class MeshKind { Full, Simplified };

/// The mesh of a store piece by piece, for stores too big to read whole.
/// A pattern mesh (prep --tetra pattern) reads the same: a brick's tets are
/// its explicit ones, then its pattern tets, expanded from the anchors when
/// a range asks for them (one brick at a time; the reader keeps the last).
/// The store must outlive the reader.
class MeshReader {
 public:
  /// @throws InputError when the store has no mesh (say which prep to run),
  /// or `kind` is Simplified and there is no simplified mesh of this mesh.
  explicit MeshReader(const Store& store, MeshKind kind = MeshKind::Full);
  ~MeshReader();
  MeshReader(const MeshReader&) = delete;
  MeshReader& operator=(const MeshReader&) = delete;
  /// info().tets counts the tets served (the simplified ones for Simplified).
  const MeshInfo& info() const;
  MeshKind kind() const;
  uint64_t atoms() const;  ///< rows of vertex_normals
  void tets(uint64_t offset, uint64_t count, std::vector<std::array<int64_t, 4>>& out) const;
  void triangles(uint64_t offset, uint64_t count, std::vector<std::array<int64_t, 3>>& out) const;
  void vertex_normals(uint64_t offset, uint64_t count, std::vector<std::array<float, 3>>& out) const;
  /// Whether the tets and triangles carry image shifts (a periodic cell).
  bool has_images() const;
  /// The shifts of tets / triangles [offset, offset + count); all zero
  /// when the mesh has none.
  void tet_images(uint64_t offset, uint64_t count, std::vector<TetImages>& out) const;
  void triangle_images(uint64_t offset, uint64_t count, std::vector<TriImages>& out) const;
  /// Where each brick's tets and surface triangles lie in their datasets
  /// (a brick owns the tets and triangles whose lowest atom row it holds).
  const std::vector<uint64_t>& tet_brick_offset() const;
  const std::vector<uint64_t>& tet_brick_count() const;
  /// Of each brick's tets, how many come first from /tetra/cells (all of
  /// them, unless a pattern mesh): those are owned by the brick of their
  /// lowest row. A pattern mesh's implied tets follow, filed under the
  /// brick of their anchor (their lexicographically lowest vertex).
  const std::vector<uint64_t>& explicit_tet_brick_count() const;
  const std::vector<uint64_t>& triangle_brick_offset() const;
  const std::vector<uint64_t>& triangle_brick_count() const;
  /// A Full reader of a pattern mesh: its lattice, unit-cell pattern and
  /// anchor runs (io/pattern_mesh.h); else null.
  const PatternStorage* pattern() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// Just the summary attributes; false when there is no mesh.
bool read_mesh_info(const Store& store, MeshInfo& info);
bool read_mesh_info(const std::string& store_path, MeshInfo& info);  ///< opens the store

}  // namespace mvis
