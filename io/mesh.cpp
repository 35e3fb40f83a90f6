#include "io/mesh.h"

#include <fmt/format.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <mutex>

#include "io/error.h"
#include "io/h5.h"
#include "io/pattern_mesh.h"
#include "io/simplified.h"
#include "io/stage.h"
#include "io/store.h"
#include "io/temp_files.h"

namespace mvis {

namespace {

constexpr char kMagic[8] = {'M', 'V', 'I', 'S', 'B', 'R', 'K', '2'};
constexpr char kEnd[8] = {'M', 'V', 'I', 'S', 'E', 'N', 'D', '1'};

struct Header {
  uint64_t tets, faces, owned, dropped;
  double volume, area;
  uint64_t images;  ///< 1: image shifts follow the tets and the faces (a periodic cell)
  uint64_t runs, pattern_tets;  ///< pattern anchor runs (after the vertex normals) and their tets
};

template <class T>
void put(FILE* f, const T* p, size_t n, const std::string& path) {
  if (n && std::fwrite(p, sizeof(T), n, f) != n) throw IoError(fmt::format("{}: write failed (disk full?)", path));
}
template <class T>
bool get(FILE* f, T* p, size_t n) {
  return n == 0 || std::fread(p, sizeof(T), n, f) == n;
}

}  // namespace

void write_brick_mesh(const std::string& path, const std::string& params, const BrickMesh& m) {
  const std::string tmp = path + ".tmp";
  TempFileGuard guard(tmp);
  FILE* f = std::fopen(tmp.c_str(), "wb");
  if (!f) throw IoError(fmt::format("{}: cannot create", tmp));
  try {
    put(f, kMagic, 8, tmp);
    const uint64_t plen = params.size();
    put(f, &plen, 1, tmp);
    put(f, params.data(), params.size(), tmp);
    const uint64_t images = m.tet_images.empty() && m.face_images.empty() ? 0 : 1;
    if (images && (m.tet_images.size() != m.tets.size() || m.face_images.size() != m.faces.size()))
      throw InternalError("write_brick_mesh: image shifts for some tets or faces only");
    const Header h{m.tets.size(), m.faces.size(), m.vertex_normals.size(), m.dropped,       m.volume,
                   m.area,        images,          m.anchor_runs.size(),     m.pattern_tets};
    put(f, &h, 1, tmp);
    put(f, m.tets.data(), m.tets.size(), tmp);
    put(f, m.faces.data(), m.faces.size(), tmp);
    put(f, m.tet_images.data(), m.tet_images.size(), tmp);
    put(f, m.face_images.data(), m.face_images.size(), tmp);
    put(f, m.face_normals.data(), m.face_normals.size(), tmp);
    put(f, m.vertex_normals.data(), m.vertex_normals.size(), tmp);
    put(f, m.anchor_runs.data(), m.anchor_runs.size(), tmp);
    put(f, kEnd, 8, tmp);
  } catch (...) {
    std::fclose(f);
    std::remove(tmp.c_str());
    throw;
  }
  if (std::fclose(f) != 0 || std::rename(tmp.c_str(), path.c_str()) != 0) {
    std::remove(tmp.c_str());
    throw IoError(fmt::format("{}: write failed (disk full?)", path));
  }
}

namespace {

/// Opens a brick file and reads its header; null when missing, not one, or
/// made with other params.
FILE* open_brick(const std::string& path, const std::string& params, Header& h) {
  FILE* f = std::fopen(path.c_str(), "rb");
  if (!f) return nullptr;
  char magic[8];
  uint64_t plen = 0;
  bool ok = get(f, magic, 8) && std::memcmp(magic, kMagic, 8) == 0 && get(f, &plen, 1) && plen <= 4096;
  if (ok) {
    std::string p(plen, '\0');
    ok = get(f, p.data(), plen) && p == params && get(f, &h, 1) && h.tets <= (1ull << 40) &&
         h.faces <= (1ull << 40) && h.owned <= (1ull << 40) && h.images <= 1 && h.runs <= (1ull << 40);
  }
  if (!ok) {
    std::fclose(f);
    return nullptr;
  }
  return f;
}

/// Where each part of a brick file starts (bytes from its beginning), for
/// a file of `params` with header h: a brick file holds, after the header,
/// tets, faces, [tet images, face images,] face normals, vertex normals,
/// pattern runs and the end mark.
struct BrickLayout {
  uint64_t tets, faces, tet_images, face_images, face_normals, vertex_normals, runs, end, size;
};
BrickLayout brick_layout(const std::string& params, const Header& h) {
  static_assert(sizeof(Header) == 72 && sizeof(std::array<int64_t, 4>) == 32 && sizeof(TetImages) == 12 &&
                sizeof(TriImages) == 9 && sizeof(std::array<float, 3>) == 12 && sizeof(std::array<int64_t, 2>) == 16);
  BrickLayout l{};
  const uint64_t im = h.images ? 1 : 0;
  l.tets = 8 + 8 + params.size() + sizeof(Header);
  l.faces = l.tets + 32 * h.tets;
  l.tet_images = l.faces + 24 * h.faces;
  l.face_images = l.tet_images + 12 * im * h.tets;
  l.face_normals = l.face_images + 9 * im * h.faces;
  l.vertex_normals = l.face_normals + 12 * h.faces;
  l.runs = l.vertex_normals + 12 * h.owned;
  l.end = l.runs + 16 * h.runs;
  l.size = l.end + 8;
  return l;
}

/// The header of every brick file, checked against the store's bricks;
/// `check_size`: each file's size too (for reading parts of it).
std::vector<Header> brick_headers(const Store& store, const std::vector<std::string>& files,
                                  const std::string& params, bool check_size) {
  const auto& bricks = store.bricks();
  if (files.size() != bricks.size()) throw InternalError("commit_mesh: one file per brick expected");
  std::vector<Header> hs(files.size());
  for (size_t b = 0; b < files.size(); ++b) {
    Header& h = hs[b];
    FILE* f = open_brick(files[b], params, h);
    if (!f) throw IoError(fmt::format("{}: missing or damaged", files[b]));
    bool whole = true;
    if (check_size) {
      whole = std::fseek(f, 0, SEEK_END) == 0 && std::ftell(f) == static_cast<long>(brick_layout(params, h).size);
      char end[8];
      whole = whole && std::fseek(f, static_cast<long>(brick_layout(params, h).end), SEEK_SET) == 0 &&
              get(f, end, 8) && std::memcmp(end, kEnd, 8) == 0;
    }
    std::fclose(f);
    if (!whole) throw IoError(fmt::format("{}: missing or damaged", files[b]));
    if (h.images != hs[0].images) throw InternalError(fmt::format("brick {}: image shifts in some bricks only", b));
    if (h.owned != bricks[b].count)
      throw InternalError(fmt::format("brick {}: {} vertex normals for {} atoms", b, h.owned, bricks[b].count));
  }
  return hs;
}

/// A brick file's pattern runs only.
void read_anchor_runs(const std::string& path, const std::string& params, const Header& h,
                      std::vector<std::array<int64_t, 2>>& runs) {
  runs.resize(h.runs);
  FILE* f = std::fopen(path.c_str(), "rb");
  const bool ok = f && std::fseek(f, static_cast<long>(brick_layout(params, h).runs), SEEK_SET) == 0 &&
                  get(f, runs.data(), h.runs);
  if (f) std::fclose(f);
  if (!ok) throw IoError(fmt::format("{}: missing or damaged", path));
}

/// The rows of commit_mesh's chunks.
constexpr hsize_t kMeshChunkRows = 1u << 14;

}  // namespace

bool read_brick_mesh(const std::string& path, const std::string& params, BrickMesh& m) {
  Header h{};
  FILE* f = open_brick(path, params, h);
  if (!f) return false;
  m.tets.resize(h.tets);
  m.faces.resize(h.faces);
  m.tet_images.resize(h.images ? h.tets : 0);
  m.face_images.resize(h.images ? h.faces : 0);
  m.face_normals.resize(h.faces);
  m.vertex_normals.resize(h.owned);
  m.volume = h.volume;
  m.area = h.area;
  m.dropped = h.dropped;
  m.anchor_runs.resize(h.runs);
  m.pattern_tets = h.pattern_tets;
  char end[8];
  const bool ok = get(f, m.tets.data(), h.tets) && get(f, m.faces.data(), h.faces) &&
                  get(f, m.tet_images.data(), m.tet_images.size()) &&
                  get(f, m.face_images.data(), m.face_images.size()) && get(f, m.face_normals.data(), h.faces) && get(f, m.vertex_normals.data(), h.owned) &&
                  get(f, m.anchor_runs.data(), h.runs) && get(f, end, 8) && std::memcmp(end, kEnd, 8) == 0;
  std::fclose(f);
  return ok;
}

chunk_merge::Plan mesh_merge_plan(const Store& store, const std::vector<std::string>& files,
                                  const std::string& params) {
  const std::vector<Header> hs = brick_headers(store, files, params, true);
  const bool images = !hs.empty() && hs[0].images;
  chunk_merge::Plan p;
  p.files = files;
  // commit_mesh's writers, in their order
  struct Part {
    const char* name;
    size_t elem, row_bytes;
    uint64_t Header::*rows;
    uint64_t BrickLayout::*at;
  };
  std::vector<Part> parts{{"/tetra/cells", 8, 32, &Header::tets, &BrickLayout::tets},
                          {"/surface/triangles", 8, 24, &Header::faces, &BrickLayout::faces},
                          {"/surface/normals", 4, 12, &Header::faces, &BrickLayout::face_normals},
                          {"/surface/vertex_normals", 4, 12, &Header::owned, &BrickLayout::vertex_normals}};
  if (images) {
    parts.push_back({"/tetra/images", 1, 12, &Header::tets, &BrickLayout::tet_images});
    parts.push_back({"/surface/images", 1, 9, &Header::faces, &BrickLayout::face_images});
  }
  for (const Part& part : parts) {
    chunk_merge::Column c;
    c.name = part.name;
    c.elem = part.elem;
    c.row_bytes = part.row_bytes;
    for (const Header& h : hs) {
      c.rows.push_back(h.*part.rows);
      c.at.push_back(brick_layout(params, h).*part.at);
    }
    c.chunk_rows = h5::ChunkedWriter::chunk_rows_for(c.total(), kMeshChunkRows);
    p.columns.push_back(std::move(c));
  }
  chunk_merge::order_by_brick(p);
  return p;
}

void commit_mesh(const Store& store, const std::vector<std::string>& files, const std::string& params,
                 MeshInfo info, const PatternStorage* pattern, const chunk_merge::Fetch* fetch) {
  const auto& bricks = store.bricks();
  // Totals from the headers; the data is read once, while writing.
  const std::vector<Header> hs = brick_headers(store, files, params, false);
  std::vector<uint64_t> tet_off, tet_cnt, tri_off, tri_cnt;
  uint64_t tets = 0, tris = 0, pattern_tets = 0;
  double volume = 0, area = 0;
  const uint64_t images = hs.empty() ? 0 : hs[0].images;  // every brick of a periodic store carries shifts
  for (size_t b = 0; b < files.size(); ++b) {
    const Header& h = hs[b];
    tet_off.push_back(tets);
    tet_cnt.push_back(h.tets);
    tri_off.push_back(tris);
    tri_cnt.push_back(h.faces);
    tets += h.tets;
    tris += h.faces;
    pattern_tets += h.pattern_tets;
    volume += h.volume;
    area += h.area;
  }
  info.tets = tets + pattern_tets;
  info.triangles = tris;
  info.volume = volume;
  info.area = area;

  // The stage file mesh.h5: /tetra, /surface and their status, published
  // whole when every brick is in (see io/stage.h).
  StageTransaction tx(store, "mesh");
  {
    h5::Lock lock;
    const hid_t file = tx.file();
    h5::Id tg = h5::create_group(file, "tetra");
    h5::Id sg = h5::create_group(file, "surface");
    for (hid_t g : {tg.get(), sg.get()}) {
      h5::write_attr(g, "params", params);
      h5::write_attr(g, "alpha", info.alpha);
      h5::write_attr(g, "alpha_rule", info.alpha_rule);
      h5::write_attr(g, "halo", info.halo);
      h5::write_attr(g, "dropped_duplicates", static_cast<int64_t>(info.dropped));
    }
    h5::write_attr(tg, "volume", volume);
    h5::write_attr(tg, "method", pattern ? std::string("pattern") : std::string("delaunay"));
    h5::write_attr(sg, "area", area);
    const hsize_t chunk = kMeshChunkRows;
    {
      h5::ChunkedWriter cells(tg, "cells", H5T_NATIVE_INT64, 8, tets, 4, chunk);
      h5::ChunkedWriter tri(sg, "triangles", H5T_NATIVE_INT64, 8, tris, 3, chunk);
      h5::ChunkedWriter nrm(sg, "normals", H5T_NATIVE_FLOAT, 4, tris, 3, chunk);
      h5::ChunkedWriter vn(sg, "vertex_normals", H5T_NATIVE_FLOAT, 4, store.meta().atoms, 3, chunk);
      // a periodic cell: the image shift of every vertex (int8 x 3 each)
      std::unique_ptr<h5::ChunkedWriter> tim, fim;
      if (images) {
        tim = std::make_unique<h5::ChunkedWriter>(tg, "images", H5T_NATIVE_INT8, 1, tets, 12, chunk);
        fim = std::make_unique<h5::ChunkedWriter>(sg, "images", H5T_NATIVE_INT8, 1, tris, 9, chunk);
      }
      std::vector<h5::ChunkedWriter*> all{&cells, &tri, &nrm, &vn};
      if (images) all.insert(all.end(), {tim.get(), fim.get()});
      if (fetch)  // in mesh_merge_plan's column order
        for (uint32_t c = 0; c < all.size(); ++c)
          all[c]->set_source([fetch, c](uint64_t k) { return (*fetch)(c, k); });
      BrickMesh m;
      PatternStorage ps;
      if (pattern) {
        ps.lattice = pattern->lattice;
        ps.pattern = pattern->pattern;
      }
      for (size_t b = 0; b < files.size(); ++b) {
        if (fetch) {
          const Header& h = hs[b];
          read_anchor_runs(files[b], params, h, m.anchor_runs);
          m.pattern_tets = h.pattern_tets;
          cells.skip(h.tets);
          tri.skip(h.faces);
          nrm.skip(h.faces);
          vn.skip(h.owned);
          if (images) {
            tim->skip(h.tets);
            fim->skip(h.faces);
          }
        } else if (!read_brick_mesh(files[b], params, m)) {
          throw IoError(fmt::format("{}: missing or damaged", files[b]));
        }
        ps.run_offset.push_back(ps.runs.size());
        ps.run_count.push_back(m.anchor_runs.size());
        ps.tets.push_back(m.pattern_tets);
        ps.runs.insert(ps.runs.end(), m.anchor_runs.begin(), m.anchor_runs.end());
        if (!fetch) {
          cells.append(m.tets.data(), m.tets.size());
          tri.append(m.faces.data(), m.faces.size());
          nrm.append(m.face_normals.data(), m.faces.size());
          vn.append(m.vertex_normals.data(), m.vertex_normals.size());
          if (images) {
            tim->append(m.tet_images.data(), m.tet_images.size());
            fim->append(m.face_images.data(), m.face_images.size());
          }
        }
        for (auto* w : all) h5::ChunkedWriter::write_group({w}, w->ready());
      }
      for (auto* w : all) {
        w->finish();
        h5::ChunkedWriter::write_group({w}, w->ready());
        w->close();
      }
      if (pattern) write_pattern_storage(tg, ps);
    }
    const hsize_t nb = bricks.size();
    h5::write_small(tg, "brick_offset", H5T_NATIVE_UINT64, {nb}, tet_off.data());
    h5::write_small(tg, "brick_count", H5T_NATIVE_UINT64, {nb}, tet_cnt.data());
    h5::write_small(sg, "brick_offset", H5T_NATIVE_UINT64, {nb}, tri_off.data());
    h5::write_small(sg, "brick_count", H5T_NATIVE_UINT64, {nb}, tri_cnt.data());
    tx.mark_done({"tetra", "surface"}, nb);
  }
  tx.commit();
}

namespace {

MeshInfo read_info(hid_t tg, hid_t sg) {
  MeshInfo i;
  i.alpha = h5::read_attr_double(tg, "alpha");
  i.alpha_rule = h5::read_attr_string(tg, "alpha_rule");
  i.halo = h5::read_attr_double(tg, "halo");
  i.volume = h5::read_attr_double(tg, "volume");
  i.area = h5::read_attr_double(sg, "area");
  i.dropped = static_cast<uint64_t>(h5::read_attr_int(tg, "dropped_duplicates"));
  i.params = h5::read_attr_string(tg, "params");
  if (h5::has_attr(tg, "method")) i.method = h5::read_attr_string(tg, "method");
  return i;
}

}  // namespace

namespace {
/// The stage file holding the mesh, or -1.
hid_t mesh_file(const Store& store) {
  const hid_t f = store.stage_file("mesh");
  h5::Lock lock;
  if (f < 0 || !h5::exists(f, "/tetra/cells") || !h5::exists(f, "/surface/triangles")) return -1;
  return f;
}
}  // namespace

bool read_mesh_info(const Store& store, MeshInfo& info) {
  const hid_t file = mesh_file(store);
  if (file < 0) return false;
  h5::Lock lock;
  h5::Id tg = h5::open_group(file, "/tetra"), sg = h5::open_group(file, "/surface");
  info = read_info(tg, sg);
  for (auto c : h5::read_all<uint64_t>(tg, "brick_count", H5T_NATIVE_UINT64)) info.tets += c;
  if (h5::exists(tg, "pattern")) {
    h5::Id pg = h5::open_group(tg, "pattern");
    for (auto c : h5::read_all<uint64_t>(pg, "brick_tets", H5T_NATIVE_UINT64)) info.pattern_tets += c;
    info.tets += info.pattern_tets;
    info.pattern_id = h5::read_attr_string(pg, "pattern_id");
  }
  for (auto c : h5::read_all<uint64_t>(sg, "brick_count", H5T_NATIVE_UINT64)) info.triangles += c;
  return true;
}

bool read_mesh_info(const std::string& path, MeshInfo& info) { return read_mesh_info(*Store::open(path), info); }

struct MeshReader::Impl {
  MeshInfo info;
  MeshKind kind = MeshKind::Full;
  h5::Id cells, tris, vnorm, tet_images, tri_images;  ///< the images: periodic cells only
  uint64_t atoms = 0;
  std::vector<uint64_t> tet_off, tet_cnt, tri_off, tri_cnt;  ///< tets: explicit and pattern ones
  // a pattern mesh: where each brick's explicit tets lie in /tetra/cells,
  // and the last brick expanded
  const Store* store = nullptr;
  std::unique_ptr<PatternStorage> pattern;
  std::vector<uint64_t> cell_off, cell_cnt;
  std::mutex mu;
  size_t cached = SIZE_MAX;
  std::vector<std::array<int64_t, 4>> expanded;
};

MeshReader::MeshReader(const Store& store, MeshKind kind) : impl_(std::make_unique<Impl>()) {
  Impl& m = *impl_;
  m.kind = kind;
  if (!read_mesh_info(store, m.info))
    throw InputError(fmt::format("{}: no mesh yet; run 'mvis prep {}' first", store.path(), store.path()));
  const hid_t file = mesh_file(store);
  // the simplified tets replace the full ones; the surface stays the mesh's
  hid_t tet_file = file;
  std::string tet_group = "/tetra";
  if (kind == MeshKind::Simplified) {
    SimplifiedInfo si;
    if (!read_simplified_info(store, si))
      throw InputError(fmt::format("{}: no simplified mesh yet; run 'mvis prep {} --simplify' first", store.path(),
                                   store.path()));
    if (si.mesh_params != m.info.params)
      throw InputError(fmt::format("{}: the simplified mesh was made from another mesh; run 'mvis prep {} "
                                   "--simplify' again",
                                   store.path(), store.path()));
    m.info.tets = si.tets;
    tet_file = store.stage_file("simplified");
    tet_group = "/simplified";
  }
  h5::Lock lock;
  m.cells = h5::open_dataset(tet_file, tet_group + "/cells");
  m.tris = h5::open_dataset(file, "/surface/triangles");
  m.vnorm = h5::open_dataset(file, "/surface/vertex_normals");
  if (h5::exists(file, "/tetra/images")) {
    m.tet_images = h5::open_dataset(tet_file, tet_group + "/images");
    m.tri_images = h5::open_dataset(file, "/surface/images");
  }
  m.tet_off = h5::read_all<uint64_t>(tet_file, tet_group + "/brick_offset", H5T_NATIVE_UINT64);
  m.tet_cnt = h5::read_all<uint64_t>(tet_file, tet_group + "/brick_count", H5T_NATIVE_UINT64);
  m.tri_off = h5::read_all<uint64_t>(file, "/surface/brick_offset", H5T_NATIVE_UINT64);
  m.tri_cnt = h5::read_all<uint64_t>(file, "/surface/brick_count", H5T_NATIVE_UINT64);
  auto ps = std::make_unique<PatternStorage>();
  h5::Id tg = h5::open_group(file, "/tetra");
  // (a simplified mesh stores every tet it keeps: no pattern cells)
  if (kind == MeshKind::Full && read_pattern_storage(tg, *ps)) {
    if (ps->tets.size() != m.tet_cnt.size()) throw InputError(fmt::format("{}: /tetra/pattern: one count per brick expected", store.path()));
    m.store = &store;
    m.cell_off = m.tet_off;
    m.cell_cnt = m.tet_cnt;
    for (size_t b = 0, at = 0; b < m.tet_cnt.size(); ++b) {
      m.tet_cnt[b] += ps->tets[b];
      m.tet_off[b] = at;
      at += m.tet_cnt[b];
    }
    m.pattern = std::move(ps);
  }
  h5::Id sp = h5::check(H5Dget_space(m.vnorm), "H5Dget_space");
  hsize_t dims[2] = {0, 0};
  H5Sget_simple_extent_dims(sp, dims, nullptr);
  m.atoms = dims[0];
}

MeshReader::~MeshReader() {
  h5::Lock lock;
  impl_.reset();
}

const MeshInfo& MeshReader::info() const { return impl_->info; }
MeshKind MeshReader::kind() const { return impl_->kind; }
const std::vector<uint64_t>& MeshReader::tet_brick_offset() const { return impl_->tet_off; }
const std::vector<uint64_t>& MeshReader::tet_brick_count() const { return impl_->tet_cnt; }
const std::vector<uint64_t>& MeshReader::explicit_tet_brick_count() const {
  return impl_->pattern ? impl_->cell_cnt : impl_->tet_cnt;
}
const std::vector<uint64_t>& MeshReader::triangle_brick_offset() const { return impl_->tri_off; }
const std::vector<uint64_t>& MeshReader::triangle_brick_count() const { return impl_->tri_cnt; }
uint64_t MeshReader::atoms() const { return impl_->atoms; }
const PatternStorage* MeshReader::pattern() const { return impl_->pattern.get(); }

namespace {
template <class T, size_t N>
void read_piece(hid_t d, hid_t type, uint64_t offset, uint64_t count, std::vector<std::array<T, N>>& out,
                const std::string& name) {
  out.resize(count);
  h5::Lock lock;
  if (count) h5::read_rows(d, type, offset, count, N, out.data(), name);
}
}  // namespace

void MeshReader::tets(uint64_t offset, uint64_t count, std::vector<std::array<int64_t, 4>>& out) const {
  Impl& m = *impl_;
  if (!m.pattern) {
    read_piece(m.cells, H5T_NATIVE_INT64, offset, count, out, "/tetra/cells");
    return;
  }
  // brick by brick: its explicit tets from /tetra/cells, then its pattern
  // tets expanded
  out.clear();
  out.reserve(count);
  std::vector<std::array<int64_t, 4>> piece;
  const uint64_t end = offset + count;
  size_t b = static_cast<size_t>(std::upper_bound(m.tet_off.begin(), m.tet_off.end(), offset) - m.tet_off.begin());
  for (b = b ? b - 1 : 0; b < m.tet_off.size() && m.tet_off[b] < end; ++b) {
    const uint64_t lo = std::max(offset, m.tet_off[b]) - m.tet_off[b];
    const uint64_t hi = std::min(end, m.tet_off[b] + m.tet_cnt[b]) - m.tet_off[b];
    if (lo >= hi) continue;
    if (lo < m.cell_cnt[b]) {
      const uint64_t n = std::min(hi, m.cell_cnt[b]) - lo;
      read_piece(m.cells, H5T_NATIVE_INT64, m.cell_off[b] + lo, n, piece, "/tetra/cells");
      out.insert(out.end(), piece.begin(), piece.end());
    }
    if (hi > m.cell_cnt[b]) {
      std::lock_guard<std::mutex> l(m.mu);
      if (m.cached != b) {
        m.cached = SIZE_MAX;
        expand_pattern_brick(*m.store, *m.pattern, b, m.expanded);
        m.cached = b;
      }
      const uint64_t from = std::max(lo, m.cell_cnt[b]) - m.cell_cnt[b], to = hi - m.cell_cnt[b];
      out.insert(out.end(), m.expanded.begin() + static_cast<std::ptrdiff_t>(from),
                 m.expanded.begin() + static_cast<std::ptrdiff_t>(to));
    }
  }
  if (out.size() != count) throw InputError(fmt::format("mesh: tets {}..{} lie beyond the mesh", offset, end));
}
void MeshReader::triangles(uint64_t offset, uint64_t count, std::vector<std::array<int64_t, 3>>& out) const {
  read_piece(impl_->tris, H5T_NATIVE_INT64, offset, count, out, "/surface/triangles");
}
bool MeshReader::has_images() const { return impl_->tet_images.valid(); }
void MeshReader::tet_images(uint64_t offset, uint64_t count, std::vector<TetImages>& out) const {
  if (!has_images()) {
    out.assign(count, TetImages{});
    return;
  }
  read_piece(impl_->tet_images, H5T_NATIVE_INT8, offset, count, out, "/tetra/images");
}
void MeshReader::triangle_images(uint64_t offset, uint64_t count, std::vector<TriImages>& out) const {
  if (!has_images()) {
    out.assign(count, TriImages{});
    return;
  }
  read_piece(impl_->tri_images, H5T_NATIVE_INT8, offset, count, out, "/surface/images");
}
void MeshReader::vertex_normals(uint64_t offset, uint64_t count, std::vector<std::array<float, 3>>& out) const {
  read_piece(impl_->vnorm, H5T_NATIVE_FLOAT, offset, count, out, "/surface/vertex_normals");
}

Mesh read_mesh(const Store& store) {
  Mesh m;
  if (!read_mesh_info(store, m.info))
    throw InputError(fmt::format("{}: no mesh yet; run 'mvis prep {}' first", store.path(), store.path()));
  const hid_t file = mesh_file(store);
  h5::Lock lock;
  auto rows = [&](const char* name, hid_t type, auto& out, size_t cols) {
    using T = typename std::decay_t<decltype(out)>::value_type::value_type;
    std::vector<hsize_t> dims;
    auto flat = h5::read_all<T>(file, name, type, &dims);
    out.resize(flat.size() / cols);
    std::memcpy(out.data(), flat.data(), flat.size() * sizeof(T));
  };
  rows("/tetra/cells", H5T_NATIVE_INT64, m.tets, 4);
  const bool pattern = h5::exists(file, "/tetra/pattern");
  rows("/surface/triangles", H5T_NATIVE_INT64, m.triangles, 3);
  rows("/surface/normals", H5T_NATIVE_FLOAT, m.normals, 3);
  rows("/surface/vertex_normals", H5T_NATIVE_FLOAT, m.vertex_normals, 3);
  if (h5::exists(file, "/tetra/images")) {
    rows("/tetra/images", H5T_NATIVE_INT8, m.tet_images, 12);
    rows("/surface/images", H5T_NATIVE_INT8, m.triangle_images, 9);
  }
  m.tet_brick_offset = h5::read_all<uint64_t>(file, "/tetra/brick_offset", H5T_NATIVE_UINT64);
  m.tet_brick_count = h5::read_all<uint64_t>(file, "/tetra/brick_count", H5T_NATIVE_UINT64);
  if (pattern) {
    // explicit and pattern tets, brick by brick, as the reader gives them
    MeshReader r(store);
    m.tet_brick_offset = r.tet_brick_offset();
    m.tet_brick_count = r.tet_brick_count();
    r.tets(0, m.info.tets, m.tets);
  }
  return m;
}

Mesh read_mesh(const std::string& path) { return read_mesh(*Store::open(path)); }

}  // namespace mvis
