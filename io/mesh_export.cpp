#include "io/mesh_export.h"

#include <fmt/format.h>

#include <algorithm>
#include <cstdio>
#include <deque>
#include <filesystem>
#include <map>
#include <memory>
#include <type_traits>

#include "io/defects.h"
#include "io/structure.h"
#include "io/error.h"
#include "io/h5.h"
#include "io/mesh.h"
#include "io/progress.h"
#include "io/store.h"
#include "io/temp_files.h"
#include "io/text_writer.h"

namespace mvis {

namespace {

constexpr uint64_t kRows = 1u << 20;  ///< rows read and written at a time

/// VTK cell kinds (vtkCellType.h).
constexpr uint8_t kVtkTriangle = 5, kVtkTetra = 10;

std::string xml_escape(const std::string& s) {
  std::string out;
  for (char c : s) {
    switch (c) {
      case '&': out += "&amp;"; break;
      case '<': out += "&lt;"; break;
      case '>': out += "&gt;"; break;
      case '"': out += "&quot;"; break;
      default: out += c;
    }
  }
  return out;
}

/// Species names as a VTK ascii String array: each name's bytes as numbers,
/// each name ended by 0.
std::string vtk_string_bytes(const SpeciesTable& sp) {
  std::string out;
  for (size_t s = 0; s < sp.size(); ++s) {
    for (unsigned char c : sp[s].name) out += fmt::format("{} ", static_cast<int>(c));
    out += "0 ";
  }
  return out;
}

/// Calls f(offset, count, batch) for the atoms in row order, kRows at a time.
template <class F>
void for_atom_rows(const Store& store, bool scalars, F&& f) {
  AtomBatch b;
  const uint64_t n = store.meta().atoms;
  for (uint64_t o = 0; o < n; o += kRows) {
    const uint64_t c = std::min(kRows, n - o);
    store.read_atoms(o, c, b, scalars);
    f(o, c, b);
  }
}

using Normals = std::vector<std::array<float, 3>>;
using Tets = std::vector<std::array<int64_t, 4>>;
using Tris = std::vector<std::array<int64_t, 3>>;

/// Reads rows [0, total) of a mesh array a piece at a time (read(offset,
/// count, vector)) and hands each piece to f.
template <class Vec, class Read, class F>
void for_mesh_rows(uint64_t total, Read&& read, F&& f) {
  Vec v;
  for (uint64_t o = 0; o < total; o += kRows) {
    read(o, std::min(kRows, total - o), v);
    f(v);
  }
}

template <class T>
void put_raw(TextFileWriter& out, const std::vector<T>& v) {
  out.put({reinterpret_cast<const char*>(v.data()), v.size() * sizeof(T)});
}
template <class T>
void put_raw(TextFileWriter& out, const T& v) {
  out.put({reinterpret_cast<const char*>(&v), sizeof(T)});
}

/// Puts tets in VTK's orientation: points 0, 1, 2 counter-clockwise seen
/// from point 3, so (p1 - p0) x (p2 - p0) points towards p3 and VTK's
/// signed volume is positive (the store keeps each tet's rows ascending,
/// which is either orientation). The positions come from the store a
/// chunk at a time through a small cache: a piece of tets touches the
/// rows of a few bricks (and their halos), not the whole store.
class VtkOrienter {
 public:
  explicit VtkOrienter(const Store& store) : store_(store) {}
  void operator()(std::vector<std::array<int64_t, 4>>& tets) {
    for (auto& t : tets) {
      const Vec3 p0 = at(t[0]);
      const double v = dot(cross(at(t[1]) - p0, at(t[2]) - p0), at(t[3]) - p0);
      if (v < 0) std::swap(t[2], t[3]);  // an odd permutation flips the sign
    }
  }
  /// The same with each vertex at its image position (a periodic cell);
  /// the shifts swap with their vertices.
  void operator()(std::vector<std::array<int64_t, 4>>& tets, std::vector<TetImages>& images, const Box& box) {
    for (size_t i = 0; i < tets.size(); ++i) {
      auto& t = tets[i];
      Vec3 p[4];
      for (size_t k = 0; k < 4; ++k) p[k] = at(t[k]) + image_offset(box, image_of(images[i], k));
      if (dot(cross(p[1] - p[0], p[2] - p[0]), p[3] - p[0]) < 0) {
        std::swap(t[2], t[3]);
        for (size_t a = 0; a < 3; ++a) std::swap(images[i][6 + a], images[i][9 + a]);
      }
    }
  }

 private:
  static constexpr uint64_t kChunk = kAtomChunkRows;
  static constexpr size_t kChunks = 32;  ///< cached chunks, 24 MiB at most
  Vec3 at(int64_t row) {
    const uint64_t r = static_cast<uint64_t>(row), c = r / kChunk;
    auto it = cache_.find(c);
    if (it == cache_.end()) {
      if (cache_.size() >= kChunks) {
        cache_.erase(order_.front());
        order_.pop_front();
      }
      const uint64_t lo = c * kChunk, n = std::min(kChunk, store_.meta().atoms - lo);
      store_.read_atoms(lo, n, batch_, false);
      it = cache_.emplace(c, batch_.position).first;
      order_.push_back(c);
    }
    const double* q = it->second.data() + 3 * (r - c * kChunk);
    return {q[0], q[1], q[2]};
  }
  const Store& store_;
  AtomBatch batch_;
  std::map<uint64_t, std::vector<double>> cache_;
  std::deque<uint64_t> order_;  ///< first in, first out
};

/// The defect channels of a store as point arrays (none without the stage).
struct Channel {
  std::string name;
  const void* data;
  size_t elem;
  bool is_float;
  std::string group = "defects";  ///< XDMF data file group
};
std::vector<Channel> defect_channels(const Defects& d) {
  using enum DefectChannel;
  return {{defect_column_name(Site), d.raw.site.data(), 4, false},
          {defect_column_name(Positional), d.raw.positional.data(), 4, true},
          {defect_column_name(Vacancy), d.raw.vacancy.data(), 4, true},
          {defect_column_name(Extra), d.raw.extra.data(), 4, true},
          {defect_column_name(PositionalNorm), d.positional_norm.data(), 4, true},
          {defect_column_name(VacancyNorm), d.vacancy_norm.data(), 4, true},
          {defect_column_name(ExtraNorm), d.extra_norm.data(), 4, true},
          {defect_column_name(Scalar), d.scalar.data(), 4, true}};
}

/// Every defect channel of the store, or none (read whole: 36 bytes per atom).
Defects load_defects(const Store& store) {
  DefectInfo info;
  return read_defect_info(store, info) ? read_defects(store) : Defects{};
}

/// The structure channels (cna, acna, csp) of the store as floats, or none.
struct StructureColumns {
  std::vector<std::pair<std::string, std::vector<float>>> columns;
  std::vector<Channel> channels() const {
    std::vector<Channel> c;
    for (const auto& [name, v] : columns) c.push_back({name, v.data(), 4, true, "structure"});
    return c;
  }
};
StructureColumns load_structure(const Store& store) {
  StructureColumns s;
  StructureInfo info;
  if (!read_structure_info(store, info)) return s;
  for (const auto& name : info.channels())
    s.columns.emplace_back(name, read_structure_rows(store, 0, store.meta().atoms, {name}).front());
  return s;
}

/// The defect channels (when the store has them), then the structure channels.
std::vector<Channel> point_channels(const Defects& d, const StructureColumns& s) {
  std::vector<Channel> c = d.scalar.empty() ? std::vector<Channel>{} : defect_channels(d);
  for (auto& x : s.channels()) c.push_back(std::move(x));
  return c;
}

/// A periodic mesh's vertices that are image copies (shift != 0), each once,
/// sorted, with the data of their atoms: VTU writes them as extra points
/// after the atoms, so ParaView shows tets across the faces whole.
struct ImagePoints {
  std::vector<std::pair<int64_t, ImageShift>> v;
  std::vector<int32_t> species;
  std::vector<int64_t> id;
  std::vector<std::vector<double>> scalars;
  std::vector<double> position;
  Normals normals;
  /// The point index of vertex (row, shift), n atoms first.
  int64_t index(int64_t row, const ImageShift& s, uint64_t n) const {
    if (s == ImageShift{0, 0, 0}) return row;
    const auto it = std::lower_bound(v.begin(), v.end(), std::make_pair(row, s));
    return static_cast<int64_t>(n + static_cast<uint64_t>(it - v.begin()));
  }
};

ImagePoints image_points(const Store& store, const MeshReader& mesh) {
  ImagePoints ip;
  ip.scalars.resize(store.meta().scalar_names.size());
  if (!mesh.has_images()) return ip;
  const MeshInfo& info = mesh.info();
  auto collect = [&](auto rows, auto images, uint64_t total, auto read_rows, auto read_images) {
    for (uint64_t o = 0; o < total; o += kRows) {
      const uint64_t c = std::min(kRows, total - o);
      read_rows(o, c, rows);
      read_images(o, c, images);
      for (size_t i = 0; i < rows.size(); ++i)
        for (size_t k = 0; k < rows[i].size(); ++k) {
          const ImageShift sh = image_of(images[i], k);
          if (sh != ImageShift{0, 0, 0}) ip.v.push_back({rows[i][k], sh});
        }
      std::sort(ip.v.begin(), ip.v.end());
      ip.v.erase(std::unique(ip.v.begin(), ip.v.end()), ip.v.end());
    }
  };
  collect(Tets{}, std::vector<TetImages>{}, info.tets, [&](uint64_t o, uint64_t c, Tets& r) { mesh.tets(o, c, r); },
          [&](uint64_t o, uint64_t c, std::vector<TetImages>& r) { mesh.tet_images(o, c, r); });
  collect(Tris{}, std::vector<TriImages>{}, info.triangles,
          [&](uint64_t o, uint64_t c, Tris& r) { mesh.triangles(o, c, r); },
          [&](uint64_t o, uint64_t c, std::vector<TriImages>& r) { mesh.triangle_images(o, c, r); });
  const Box& box = store.meta().box;
  size_t k = 0;
  for_atom_rows(store, true, [&](uint64_t o, uint64_t c, const AtomBatch& b) {
    for (; k < ip.v.size() && static_cast<uint64_t>(ip.v[k].first) < o + c; ++k) {
      const size_t i = static_cast<size_t>(static_cast<uint64_t>(ip.v[k].first) - o);
      ip.species.push_back(b.species[i]);
      ip.id.push_back(b.id[i]);
      for (size_t q = 0; q < ip.scalars.size(); ++q) ip.scalars[q].push_back(b.scalars[q][i]);
      const Vec3 p = b.pos(i) + image_offset(box, ip.v[k].second);
      ip.position.insert(ip.position.end(), {p[0], p[1], p[2]});
    }
  });
  k = 0;
  Normals chunk;  // the normals by row, a chunk at a time
  for (uint64_t o = 0; o < mesh.atoms() && k < ip.v.size(); o += kRows) {
    const uint64_t c = std::min(kRows, mesh.atoms() - o);
    if (static_cast<uint64_t>(ip.v[k].first) >= o + c) continue;
    mesh.vertex_normals(o, c, chunk);
    for (; k < ip.v.size() && static_cast<uint64_t>(ip.v[k].first) < o + c; ++k)
      ip.normals.push_back(chunk[static_cast<size_t>(static_cast<uint64_t>(ip.v[k].first) - o)]);
  }
  return ip;
}

/// Tets and triangles a piece at a time as the exports write them: tets in
/// VTK's orientation, and each vertex as its point index (the atom's row,
/// or for a periodic mesh an image copy after the atoms).
class ExportCells {
 public:
  ExportCells(const Store& store, const MeshReader& mesh, const ImagePoints& ip)
      : mesh_(mesh), ip_(ip), orient_(store), box_(store.meta().box), n_(store.meta().atoms) {}
  void tets(uint64_t o, uint64_t c, Tets& v) {
    mesh_.tets(o, c, v);
    if (!mesh_.has_images()) {
      orient_(v);
      return;
    }
    mesh_.tet_images(o, c, tim_);
    orient_(v, tim_, box_);
    for (size_t i = 0; i < v.size(); ++i)
      for (size_t k = 0; k < 4; ++k) v[i][k] = ip_.index(v[i][k], image_of(tim_[i], k), n_);
  }
  void triangles(uint64_t o, uint64_t c, Tris& v) {
    mesh_.triangles(o, c, v);
    if (!mesh_.has_images()) return;
    mesh_.triangle_images(o, c, fim_);
    for (size_t i = 0; i < v.size(); ++i)
      for (size_t k = 0; k < 3; ++k) v[i][k] = ip_.index(v[i][k], image_of(fim_[i], k), n_);
  }

 private:
  const MeshReader& mesh_;
  const ImagePoints& ip_;
  VtkOrienter orient_;  // ParaView reads XDMF Tetrahedron as VTK_TETRA too
  const Box& box_;
  uint64_t n_;
  std::vector<TetImages> tim_;
  std::vector<TriImages> fim_;
};

}  // namespace

void export_vtu(const Store& store, const std::string& path) {
  const StoreMeta& m = store.meta();
  MeshReader mesh(store);
  // a periodic cell: the image copies of vertices follow the atoms as points
  const ImagePoints ip = image_points(store, mesh);
  const uint64_t n = m.atoms, t = mesh.info().tets, f = mesh.info().triangles, cells = t + f;
  const uint64_t np = n + ip.v.size();
  Progress prog("export: vtu", 2 * n + cells, "rows");
  uint64_t done = 0;

  // The XML part, with the byte offset of every appended array (each one
  // preceded by its UInt64 byte count).
  struct Array {
    std::string type, name;
    int components;
    uint64_t bytes;
    uint64_t offset = 0;
  };
  std::vector<Array> point_arrays{{"Int32", "species", 1, np * 4}, {"Int64", "id", 1, np * 8}};
  for (const auto& s : m.scalar_names) point_arrays.push_back({"Float64", s, 1, np * 8});
  const Defects defects = load_defects(store);
  const StructureColumns structure = load_structure(store);
  const auto channels = point_channels(defects, structure);
  for (const auto& c : channels) point_arrays.push_back({c.is_float ? "Float32" : "Int32", c.name, 1, np * 4});
  point_arrays.push_back({"Float32", "Normals", 3, np * 12});
  Array kind{"UInt8", "surface", 1, cells};
  Array points{"Float64", "Points", 3, np * 24};
  Array conn{"Int64", "connectivity", 1, (4 * t + 3 * f) * 8}, offs{"Int64", "offsets", 1, cells * 8},
      types{"UInt8", "types", 1, cells};
  uint64_t at = 0;
  auto place = [&](Array& a) {
    a.offset = at;
    at += 8 + a.bytes;
  };
  for (auto& a : point_arrays) place(a);
  place(kind);
  place(points);
  place(conn);
  place(offs);
  place(types);
  auto decl = [](const Array& a) {
    return fmt::format("        <DataArray type=\"{}\" Name=\"{}\" NumberOfComponents=\"{}\" format=\"appended\" "
                       "offset=\"{}\"/>\n",
                       a.type, xml_escape(a.name), a.components, a.offset);
  };
  std::string x =
      "<?xml version=\"1.0\"?>\n"
      "<VTKFile type=\"UnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\">\n"
      "  <UnstructuredGrid>\n";
  x += fmt::format(
      "    <FieldData>\n      <DataArray type=\"String\" Name=\"species_names\" NumberOfTuples=\"{}\" "
      "format=\"ascii\">{}</DataArray>\n    </FieldData>\n",
      m.species.size(), vtk_string_bytes(m.species));
  x += fmt::format("    <Piece NumberOfPoints=\"{}\" NumberOfCells=\"{}\">\n", np, cells);
  x += "      <PointData Scalars=\"species\" Normals=\"Normals\">\n";
  for (const auto& a : point_arrays) x += decl(a);
  x += "      </PointData>\n      <CellData Scalars=\"surface\">\n" + decl(kind) + "      </CellData>\n";
  x += "      <Points>\n" + decl(points) + "      </Points>\n";
  x += "      <Cells>\n" + decl(conn) + decl(offs) + decl(types) + "      </Cells>\n";
  x += "    </Piece>\n  </UnstructuredGrid>\n  <AppendedData encoding=\"raw\">\n   _";

  TextFileWriter out(path);
  out.put(x);
  // point data
  put_raw(out, point_arrays[0].bytes);
  for_atom_rows(store, false, [&](uint64_t, uint64_t, const AtomBatch& b) { put_raw(out, b.species); });
  put_raw(out, ip.species);
  put_raw(out, point_arrays[1].bytes);
  for_atom_rows(store, false, [&](uint64_t, uint64_t, const AtomBatch& b) { put_raw(out, b.id); });
  put_raw(out, ip.id);
  for (size_t k = 0; k < m.scalar_names.size(); ++k) {
    put_raw(out, point_arrays[2 + k].bytes);
    for_atom_rows(store, true, [&](uint64_t, uint64_t, const AtomBatch& b) { put_raw(out, b.scalars[k]); });
    put_raw(out, ip.scalars[k]);
  }
  for (size_t k = 0; k < channels.size(); ++k) {
    put_raw(out, point_arrays[2 + m.scalar_names.size() + k].bytes);
    const char* data = static_cast<const char*>(channels[k].data);
    out.put({data, n * channels[k].elem});
    for (const auto& [row, sh] : ip.v) out.put({data + static_cast<uint64_t>(row) * channels[k].elem, channels[k].elem});
  }
  put_raw(out, point_arrays.back().bytes);
  for_mesh_rows<Normals>(
      mesh.atoms(), [&](uint64_t o, uint64_t c, auto& v) { mesh.vertex_normals(o, c, v); },
      [&](const auto& v) { put_raw(out, v); });
  put_raw(out, ip.normals);
  // cell data: 0 for a tet, 1 for a surface triangle
  put_raw(out, kind.bytes);
  for (uint64_t o = 0; o < cells; o += kRows) {
    std::vector<uint8_t> k;
    for (uint64_t c = o; c < std::min(cells, o + kRows); ++c) k.push_back(c < t ? 0 : 1);
    put_raw(out, k);
  }
  // points
  put_raw(out, points.bytes);
  for_atom_rows(store, false, [&](uint64_t, uint64_t c, const AtomBatch& b) {
    put_raw(out, b.position);
    prog.update(done += c);
  });
  put_raw(out, ip.position);
  // cells: connectivity, offsets, types
  put_raw(out, conn.bytes);
  auto put_piece = [&](const auto& v) {
    put_raw(out, v);
    prog.update(done += v.size());
  };
  ExportCells cells_of(store, mesh, ip);
  for_mesh_rows<Tets>(t, [&](uint64_t o, uint64_t c, auto& v) { cells_of.tets(o, c, v); }, put_piece);
  for_mesh_rows<Tris>(f, [&](uint64_t o, uint64_t c, auto& v) { cells_of.triangles(o, c, v); }, put_piece);
  put_raw(out, offs.bytes);
  {
    std::vector<int64_t> ov;
    for (uint64_t o = 0; o < cells; o += kRows) {
      ov.clear();
      for (uint64_t c = o; c < std::min(cells, o + kRows); ++c)
        ov.push_back(static_cast<int64_t>(c < t ? 4 * (c + 1) : 4 * t + 3 * (c - t + 1)));
      put_raw(out, ov);
    }
  }
  put_raw(out, types.bytes);
  for (uint64_t o = 0; o < cells; o += kRows) {
    std::vector<uint8_t> k;
    for (uint64_t c = o; c < std::min(cells, o + kRows); ++c) k.push_back(c < t ? kVtkTetra : kVtkTriangle);
    put_raw(out, k);
  }
  out.put("\n  </AppendedData>\n</VTKFile>\n");
  out.commit();
  prog.finish();
}

std::string xdmf_heavy_path(const std::string& path) { return path + ".h5"; }

void export_xdmf(const Store& store, const std::string& path, bool force) {
  const StoreMeta& m = store.meta();
  MeshReader mesh(store);
  // a periodic cell: the image copies of vertices follow the atoms as points
  const ImagePoints ip = image_points(store, mesh);
  const uint64_t n = m.atoms, t = mesh.info().tets, f = mesh.info().triangles;
  const uint64_t np = n + ip.v.size();
  const std::string heavy = xdmf_heavy_path(path);
  std::error_code ec;
  if (std::filesystem::exists(heavy) && std::filesystem::equivalent(heavy, store.path(), ec))
    throw UsageError(fmt::format("{}: is the store itself; choose another -o", heavy));
  if (std::filesystem::exists(heavy) && !force)
    throw UsageError(fmt::format("{}: exists (the XDMF data file); pass --force to overwrite it", heavy));
  const Defects defects = load_defects(store);
  const StructureColumns structure = load_structure(store);
  const auto channels = point_channels(defects, structure);
  Progress prog("export: xdmf", 2 * n + t + f, "rows");
  uint64_t done = 0;
  const std::string tmp = heavy + ".tmp";
  TempFileGuard guard(tmp);
  {
    h5::Lock lock;
    h5::Id file(H5Fcreate(tmp.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT));
    if (file.get() < 0) throw IoError(fmt::format("{}: cannot create", tmp));
    const hsize_t chunk = 1u << 16;
    auto column = [&](const std::string& name, hid_t type, size_t elem, hsize_t rows, hsize_t cols, auto&& fill) {
      h5::ChunkedWriter w(file, name, type, elem, rows, cols, chunk, false);
      fill(w);
      w.finish();
      h5::ChunkedWriter::write_group({&w}, w.ready());
      w.close();
    };
    auto flush = [](h5::ChunkedWriter& w) { h5::ChunkedWriter::write_group({&w}, w.ready()); };
    {
      // the per-atom arrays in one pass over the store, flushed together
      // chunk by chunk (they share the chunk size)
      if (!m.scalar_names.empty()) h5::create_group(file, "scalars");
      std::vector<std::unique_ptr<h5::ChunkedWriter>> ws;
      ws.push_back(std::make_unique<h5::ChunkedWriter>(file, "geometry", H5T_NATIVE_DOUBLE, 8, np, 3, chunk, false));
      ws.push_back(std::make_unique<h5::ChunkedWriter>(file, "species", H5T_NATIVE_INT32, 4, np, 1, chunk, false));
      ws.push_back(std::make_unique<h5::ChunkedWriter>(file, "id", H5T_NATIVE_INT64, 8, np, 1, chunk, false));
      for (const auto& name : m.scalar_names)
        ws.push_back(std::make_unique<h5::ChunkedWriter>(file, "scalars/" + name, H5T_NATIVE_DOUBLE, 8, np, 1, chunk,
                                                         false));
      std::vector<h5::ChunkedWriter*> all;
      for (auto& w : ws) all.push_back(w.get());
      for_atom_rows(store, !m.scalar_names.empty(), [&](uint64_t, uint64_t c, const AtomBatch& b) {
        ws[0]->append(b.position.data(), c);
        ws[1]->append(b.species.data(), c);
        ws[2]->append(b.id.data(), c);
        for (size_t k = 0; k < m.scalar_names.size(); ++k) ws[3 + k]->append(b.scalars[k].data(), c);
        h5::ChunkedWriter::write_group(all, ws[0]->ready());
        prog.update(done += c);
      });
      if (!ip.v.empty()) {
        const size_t e = ip.v.size();
        ws[0]->append(ip.position.data(), e);
        ws[1]->append(ip.species.data(), e);
        ws[2]->append(ip.id.data(), e);
        for (size_t k = 0; k < m.scalar_names.size(); ++k) ws[3 + k]->append(ip.scalars[k].data(), e);
      }
      for (auto* w : all) w->finish();
      h5::ChunkedWriter::write_group(all, ws[0]->ready());
      for (auto* w : all) w->close();
    }
    for (const char* group : {"defects", "structure"})
      for (const auto& c : channels) {
        if (c.group != group) continue;
        if (!h5::exists(file, group)) h5::create_group(file, group);
        column(c.group + "/" + c.name, c.is_float ? H5T_NATIVE_FLOAT : H5T_NATIVE_INT32, 4, np, 1,
               [&](h5::ChunkedWriter& w) {
                 const char* p = static_cast<const char*>(c.data);
                 for (uint64_t o = 0; o < n; o += kRows) {
                   w.append(p + o * 4, std::min(kRows, n - o));
                   flush(w);
                 }
                 for (const auto& [row, sh] : ip.v) w.append(p + static_cast<uint64_t>(row) * 4, 1);
               });
    }
    // a mesh array, read and appended a piece at a time
    auto mesh_column = [&](auto tag, const char* name, hid_t type, size_t elem, uint64_t rows, hsize_t cols,
                           auto read) {
      column(name, type, elem, rows, cols, [&](h5::ChunkedWriter& w) {
        for_mesh_rows<typename decltype(tag)::type>(rows, read, [&](const auto& v) {
          w.append(v.data(), v.size());
          flush(w);
          prog.update(done += v.size());
        });
      });
    };
    column("normals", H5T_NATIVE_FLOAT, 4, np, 3, [&](h5::ChunkedWriter& w) {
      for_mesh_rows<Normals>(
          n, [&](uint64_t o, uint64_t c, auto& v) { mesh.vertex_normals(o, c, v); },
          [&](const auto& v) {
            w.append(v.data(), v.size());
            flush(w);
            prog.update(done += v.size());
          });
      if (!ip.normals.empty()) w.append(ip.normals.data(), ip.normals.size());
    });
    ExportCells cells_of(store, mesh, ip);
    mesh_column(std::type_identity<Tets>{}, "tets", H5T_NATIVE_INT64, 8, t, 4,
                [&](uint64_t o, uint64_t c, auto& v) { cells_of.tets(o, c, v); });
    mesh_column(std::type_identity<Tris>{}, "triangles", H5T_NATIVE_INT64, 8, f, 3,
                [&](uint64_t o, uint64_t c, auto& v) { cells_of.triangles(o, c, v); });
    if (H5Fflush(file, H5F_SCOPE_GLOBAL) < 0) throw IoError(fmt::format("{}: write failed (disk full?)", tmp));
  }
  // The light XML names the heavy file relative to itself.
  const std::string h5name = std::filesystem::path(heavy).filename().string();
  auto item = [&](const std::string& dims, const char* number, int precision, const std::string& dset) {
    return fmt::format("<DataItem Dimensions=\"{}\" NumberType=\"{}\" Precision=\"{}\" Format=\"HDF\">{}:/{}</DataItem>",
                       dims, number, precision, xml_escape(h5name), xml_escape(dset));
  };
  std::string attrs;
  auto attr = [&](const std::string& name, const std::string& type, const std::string& it) {
    attrs += fmt::format("      <Attribute Name=\"{}\" AttributeType=\"{}\" Center=\"Node\">\n        {}\n      </Attribute>\n",
                         xml_escape(name), type, it);
  };
  attr("species", "Scalar", item(fmt::format("{}", np), "Int", 4, "species"));
  attr("id", "Scalar", item(fmt::format("{}", np), "Int", 8, "id"));
  for (const auto& s : m.scalar_names) attr(s, "Scalar", item(fmt::format("{}", np), "Float", 8, "scalars/" + s));
  for (const auto& c : channels)
    attr(c.name, "Scalar", item(fmt::format("{}", np), c.is_float ? "Float" : "Int", 4, c.group + "/" + c.name));
  attr("Normals", "Vector", item(fmt::format("{} 3", np), "Float", 4, "normals"));
  const std::string geometry =
      fmt::format("      <Geometry GeometryType=\"XYZ\">\n        {}\n      </Geometry>\n",
                  item(fmt::format("{} 3", np), "Float", 8, "geometry"));
  std::string species;
  for (size_t s = 0; s < m.species.size(); ++s) species += fmt::format("{}{}={}", s ? " " : "", s, m.species[s].name);
  std::string x = "<?xml version=\"1.0\" ?>\n<!DOCTYPE Xdmf SYSTEM \"Xdmf.dtd\" []>\n<Xdmf Version=\"3.0\">\n  <Domain>\n";
  x += fmt::format("    <Information Name=\"species\" Value=\"{}\"/>\n", xml_escape(species));
  x += "    <Grid Name=\"mesh\" GridType=\"Collection\" CollectionType=\"Spatial\">\n";
  x += fmt::format("    <Grid Name=\"volume\" GridType=\"Uniform\">\n      <Topology TopologyType=\"Tetrahedron\" "
                   "NumberOfElements=\"{}\">\n        {}\n      </Topology>\n",
                   t, item(fmt::format("{} 4", t), "Int", 8, "tets"));
  x += geometry + attrs + "    </Grid>\n";
  x += fmt::format("    <Grid Name=\"surface\" GridType=\"Uniform\">\n      <Topology TopologyType=\"Triangle\" "
                   "NumberOfElements=\"{}\">\n        {}\n      </Topology>\n",
                   f, item(fmt::format("{} 3", f), "Int", 8, "triangles"));
  x += geometry + attrs + "    </Grid>\n    </Grid>\n  </Domain>\n</Xdmf>\n";
  TextFileWriter out(path);
  out.put(x);
  // the heavy file first: the .xmf appearing means both are complete
  std::filesystem::rename(tmp, heavy, ec);
  if (ec) throw IoError(fmt::format("{}: cannot rename into place ({})", heavy, ec.message()));
  out.commit();
  prog.finish();
}

}  // namespace mvis
