#include "io/verify.h"

#include <fmt/format.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <filesystem>
#include <functional>
#include <set>

#include "io/defects.h"
#include "io/density_surface.h"
#include "io/error.h"
#include "io/h5.h"
#include "io/mesh.h"
#include "io/stage.h"

namespace mvis {

namespace {

using h5::Id;

/// Reads every chunk of every dataset reachable by hard links in `file`
/// (external links lead to stage files, which are walked on their own).
void check_chunks(hid_t file, VerifyFile& vf, std::vector<std::string>& problems) {
  std::vector<std::string> names;
  H5Lvisit(
      file, H5_INDEX_NAME, H5_ITER_INC,
      [](hid_t g, const char* name, const H5L_info_t* info, void* data) -> herr_t {
        if (info->type != H5L_TYPE_HARD) return 0;
        H5O_info_t oi;
        if (H5Oget_info_by_name(g, name, &oi, H5P_DEFAULT) >= 0 && oi.type == H5O_TYPE_DATASET)
          static_cast<std::vector<std::string>*>(data)->push_back(std::string("/") + name);
        return 0;
      },
      &names);
  for (const std::string& name : names) {
    hid_t dh = -1;
    try {
      dh = h5::open_contained(file, name);
    } catch (const IoError& e) {
      problems.push_back(e.what());
      continue;
    }
    if (dh < 0) {
      problems.push_back(fmt::format("{}: dataset '{}' cannot be opened: {}", vf.path, name, h5::error_detail()));
      continue;
    }
    Id d(dh);
    ++vf.datasets;
    Id type = h5::check(H5Dget_type(d), "H5Dget_type");
    Id space = h5::check(H5Dget_space(d), "H5Dget_space");
    Id dcpl = h5::check(H5Dget_create_plist(d), "H5Dget_create_plist");
    const int rank = H5Sget_simple_extent_ndims(space);
    std::vector<hsize_t> dims(std::max(rank, 0)), chunk(std::max(rank, 0));
    H5Sget_simple_extent_dims(space, dims.data(), nullptr);
    bool summed = false;
    for (int i = 0; i < H5Pget_nfilters(dcpl); ++i) {
      unsigned flags = 0;
      size_t nelem = 0;
      summed |= H5Pget_filter2(dcpl, static_cast<unsigned>(i), &flags, &nelem, nullptr, 0, nullptr, nullptr) ==
                H5Z_FILTER_FLETCHER32;
    }
    if (!summed) ++vf.unchecked;
    if (H5Tis_variable_str(type) > 0 || H5Tdetect_class(type, H5T_VLEN) > 0) continue;  // mvis writes none
    const size_t elem = H5Tget_size(type);
    // One read per chunk: a damaged chunk is named, the others still read.
    std::vector<std::vector<hsize_t>> starts;
    if (H5Pget_layout(dcpl) == H5D_CHUNKED) {
      H5Pget_chunk(dcpl, rank, chunk.data());
      hsize_t n = 0;
      H5Dget_num_chunks(d, space, &n);
      for (hsize_t k = 0; k < n; ++k) {
        std::vector<hsize_t> off(rank);
        unsigned mask = 0;
        haddr_t addr = 0;
        hsize_t size = 0;
        if (H5Dget_chunk_info(d, space, k, off.data(), &mask, &addr, &size) < 0) {
          problems.push_back(fmt::format("{}: dataset '{}': chunk {} has no index entry: {}", vf.path, name, k,
                                         h5::error_detail()));
          continue;
        }
        vf.bytes += size;
        starts.push_back(off);
      }
    } else {
      chunk = dims;
      starts.push_back(std::vector<hsize_t>(rank, 0));
      vf.bytes += H5Dget_storage_size(d);
    }
    std::vector<unsigned char> buf;
    for (const auto& st : starts) {
      std::vector<hsize_t> cnt(rank);
      size_t total = elem;
      for (int i = 0; i < rank; ++i) {
        cnt[i] = st[i] < dims[i] ? std::min(chunk[i], dims[i] - st[i]) : 0;
        total *= cnt[i];
      }
      ++vf.chunks;
      if (total == 0) continue;
      buf.resize(total);
      Id fs = h5::check(H5Dget_space(d), "H5Dget_space");
      H5Sselect_hyperslab(fs, H5S_SELECT_SET, st.data(), nullptr, cnt.data(), nullptr);
      Id ms = h5::check(H5Screate_simple(rank, cnt.data(), nullptr), "H5Screate_simple");
      herr_t err = -1;
      try {
        // a deflated chunk that check_readable read raw, summed, inflated
        // and found the right size needs no second read by HDF5
        if (h5::check_readable(d, fs, name)) err = 0;
        else h5::contain(vf.path, name, [&] { err = H5Dread(d, type, ms, fs, H5P_DEFAULT, buf.data()); });
      } catch (const Error& e) {
        problems.push_back(e.what());
        continue;
      }
      if (err < 0)
        problems.push_back(fmt::format("{}: dataset '{}' chunk at row {}: {}", vf.path, name, rank ? st[0] : 0,
                                       h5::error_detail()));
    }
  }
}

/// Runs `f`, turning what it throws into one problem line.
void guarded(std::vector<std::string>& problems, const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& e) {
    // (a damaged chunk the chunk pass reported already fails the
    // invariant that reads it the same way: listed once)
    if (std::find(problems.begin(), problems.end(), e.what()) == problems.end()) problems.push_back(e.what());
  }
}

void check_atoms(const Store& store, std::vector<std::string>& problems) {
  const auto& bricks = store.bricks();
  const StoreMeta& m = store.meta();
  std::vector<int64_t> ids;
  ids.reserve(m.atoms);
  std::vector<uint64_t> per_species(m.species.size(), 0);
  AtomBatch b;
  size_t reported = 0;
  auto problem = [&](std::string s) {
    if (reported++ < 20) problems.push_back(std::move(s));
  };
  for (size_t k = 0; k < bricks.size(); ++k) {
    const BrickInfo& bi = bricks[k];
    store.read_brick(k, b, false);
    Bounds3 tight;
    for (size_t i = 0; i < bi.count; ++i) {
      const Vec3 p = b.pos(i);
      if (!bi.owns(p))
        problem(fmt::format("{}: brick {}: atom row {} at ({}, {}, {}) lies outside the brick's region", store.path(),
                            k, bi.offset + i, p[0], p[1], p[2]));
      tight.extend(p);
      const int32_t s = b.species[i];
      if (s < 0 || static_cast<size_t>(s) >= per_species.size())
        problem(fmt::format("{}: atom row {}: species {} is not in the species table ({} species)", store.path(),
                            bi.offset + i, s, per_species.size()));
      else
        ++per_species[s];
      ids.push_back(b.id[i]);
    }
    if (bi.count && (tight.lo != bi.atoms.lo || tight.hi != bi.atoms.hi))
      problem(fmt::format("{}: brick {}: the brick table's atom bounds are not those of its {} atoms", store.path(), k,
                          bi.count));
  }
  if (per_species != m.species_count)
    problem(fmt::format("{}: '/mvis/species/count' disagrees with the species of the atoms", store.path()));
  std::sort(ids.begin(), ids.end());
  auto dup = std::adjacent_find(ids.begin(), ids.end());
  if (dup != ids.end()) problem(fmt::format("{}: atom id {} occurs more than once", store.path(), *dup));
}

void check_mesh(const Store& store, std::vector<std::string>& problems) {
  MeshReader r(store);
  const auto& bricks = store.bricks();
  const uint64_t atoms = store.meta().atoms;
  auto check_table = [&](const char* what, const std::vector<uint64_t>& off, const std::vector<uint64_t>& cnt,
                         uint64_t rows) {
    uint64_t at = 0;
    bool ok = off.size() == bricks.size() && cnt.size() == bricks.size();
    for (size_t k = 0; ok && k < off.size(); ++k) {
      ok = off[k] == at;
      at += cnt[k];
    }
    if (!ok || at != rows)
      problems.push_back(fmt::format("{}: the {} brick table does not cover its {} rows brick by brick", store.path(),
                                     what, rows));
    return ok && at == rows;
  };
  // Tets are ascending rows owned by the brick of their first; a surface
  // triangle (outward order) only has rows in range.
  // (owned: how many of each brick's come first and are owned; a pattern
  // mesh's implied tets after them are filed under their anchor's brick)
  auto check_cells = [&](const char* what, const std::vector<uint64_t>* owned, auto read,
                         const std::vector<uint64_t>& off, const std::vector<uint64_t>& cnt) {
    for (size_t k = 0; k < off.size(); ++k) {
      auto cells = read(off[k], cnt[k]);
      for (size_t t = 0; t < cells.size(); ++t) {
        const auto& c = cells[t];
        const int64_t lo = *std::min_element(c.begin(), c.end()), hi = *std::max_element(c.begin(), c.end());
        const BrickInfo& b = bricks[k];
        if (lo < 0 || static_cast<uint64_t>(hi) >= atoms) {
          problems.push_back(fmt::format("{}: {} {}: vertex row out of range 0..{}", store.path(), what, off[k] + t,
                                         atoms));
          return;
        }
        const uint64_t first = static_cast<uint64_t>(c[0]);
        if (owned && (c[0] != lo || (t < (*owned)[k] && (first < b.offset || first >= b.offset + b.count)))) {
          problems.push_back(fmt::format("{}: {} {} (under brick {}): its first vertex row {} is not its lowest or "
                                         "not in that brick",
                                         store.path(), what, off[k] + t, k, c[0]));
          return;
        }
      }
    }
  };
  const MeshInfo& info = r.info();
  if (check_table("tet", r.tet_brick_offset(), r.tet_brick_count(), info.tets))
    check_cells(
        "tet", &r.explicit_tet_brick_count(),
        [&](uint64_t o, uint64_t n) {
          std::vector<std::array<int64_t, 4>> v;
          r.tets(o, n, v);
          return v;
        },
        r.tet_brick_offset(), r.tet_brick_count());
  if (check_table("surface triangle", r.triangle_brick_offset(), r.triangle_brick_count(), info.triangles))
    check_cells(
        "surface triangle", nullptr,
        [&](uint64_t o, uint64_t n) {
          std::vector<std::array<int64_t, 3>> v;
          r.triangles(o, n, v);
          return v;
        },
        r.triangle_brick_offset(), r.triangle_brick_count());
  if (r.atoms() != atoms)
    problems.push_back(fmt::format("{}: /surface/vertex_normals has {} rows for {} atoms", store.path(), r.atoms(), atoms));
}

/// Every dataset directly under `group` of a per-atom stage file has one
/// row per atom.
void check_per_atom(const Store& store, const std::string& file, const std::string& group,
                    std::vector<std::string>& problems) {
  const hid_t f = store.stage_file(file);
  h5::Lock lock;
  Id g = h5::open_group(f, group);
  hsize_t n = 0;
  H5Gget_num_objs(g, &n);
  for (hsize_t i = 0; i < n; ++i) {
    char name[256] = {};
    H5Gget_objname_by_idx(g, i, name, sizeof name);
    if (H5Gget_objtype_by_idx(g, i) != H5G_DATASET) continue;
    Id d = h5::open_dataset(g, name);
    Id s = h5::check(H5Dget_space(d), "H5Dget_space");
    hsize_t dims[2] = {0, 0};
    if (H5Sget_simple_extent_ndims(s) < 1 || H5Sget_simple_extent_ndims(s) > 2) continue;
    H5Sget_simple_extent_dims(s, dims, nullptr);
    if (dims[0] != store.meta().atoms)
      problems.push_back(fmt::format("{}: dataset '{}/{}' has {} rows for {} atoms", stage_path(store.path(), file),
                                     group, name, dims[0], store.meta().atoms));
  }
}

/// The density surface (io/density_surface.h): its datasets agree in
/// length and index range (read_density_surface checks those), it was made
/// of this store's atoms, its vertices are finite, its normals unit (or
/// zero), no triangle repeats a vertex and each is filed under one brick.
void check_density_surface(const Store& store, std::vector<std::string>& problems) {
  const DensitySurface s = read_density_surface(store);
  const std::string path = stage_path(store.path(), "density_surface");
  auto problem = [&](const std::string& what) { problems.push_back(fmt::format("{}: {}", path, what)); };
  const std::string atoms = fmt::format(" atoms={}", store.meta().atoms);
  if (s.info.params.size() < atoms.size() ||
      s.info.params.compare(s.info.params.size() - atoms.size(), atoms.size(), atoms) != 0)
    problem(fmt::format("made with '{}', not of this store's {} atoms", s.info.params, store.meta().atoms));
  for (size_t i = 0; i < s.vertices.size(); ++i) {
    const auto& p = s.vertices[i];
    const auto& n = s.normals[i];
    if (!std::isfinite(p[0]) || !std::isfinite(p[1]) || !std::isfinite(p[2])) {
      problem(fmt::format("vertex {} is not finite", i));
      return;
    }
    const double l = std::sqrt(double(n[0]) * n[0] + double(n[1]) * n[1] + double(n[2]) * n[2]);
    if (!(std::abs(l - 1) < 1e-3 || l == 0)) {
      problem(fmt::format("the normal of vertex {} has length {:.6g}, not 1", i, l));
      return;
    }
  }
  for (size_t i = 0; i < s.triangles.size(); ++i) {
    const auto& t = s.triangles[i];
    if (t[0] == t[1] || t[1] == t[2] || t[0] == t[2]) {
      problem(fmt::format("triangle {} repeats a vertex", i));
      return;
    }
  }
  std::vector<uint8_t> filed(s.triangles.size(), 0);
  for (const uint32_t i : s.brick_triangles)
    if (filed[i]++) {
      problem(fmt::format("triangle {} is filed under two bricks", i));
      return;
    }
  for (size_t b = 0, at = 0; b < s.brick_offset.size(); at += s.brick_count[b], ++b)
    if (s.brick_offset[b] != at) {
      problem(fmt::format("brick {}'s triangles do not follow the brick before's", b));
      return;
    }
}

}  // namespace

VerifyReport verify_store(const std::string& path) {
  VerifyReport r;
  r.store = path;
  const auto store = Store::open(path);
  r.atoms = store->meta().atoms;
  r.bricks = store->bricks().size();
  {
    h5::Lock lock;
    std::vector<std::pair<std::string, hid_t>> files;
    Id own = h5::check(h5::fopen_contained(path), "open " + path);
    files.push_back({path, own});
    std::set<std::string> seen;
    for (const StageLink& l : stage_links()) {
      if (!seen.insert(l.file).second) continue;
      guarded(r.problems, [&] {
        const hid_t f = store->stage_file(l.file);
        if (f >= 0) files.push_back({stage_path(path, l.file), f});
      });
    }
    for (const auto& file : files) {  // (clang 14 cannot capture a structured binding)
      VerifyFile vf;
      vf.path = file.first;
      guarded(r.problems, [&] { check_chunks(file.second, vf, r.problems); });
      r.files.push_back(vf);
    }
  }
  guarded(r.problems, [&] { r.stages = store->stages(); });
  guarded(r.problems, [&] { check_atoms(*store, r.problems); });
  const auto done = [&](const char* s) {
    auto it = r.stages.find(s);
    return it != r.stages.end() && it->second == StageStatus::Done;
  };
  for (const auto& [name, st] : r.stages)
    if (st == StageStatus::Partial)
      r.problems.push_back(fmt::format("{}: stage '{}' is marked done for some bricks only", path, name));
  if (done("tetra") != done("surface"))
    r.problems.push_back(fmt::format("{}: stages tetra and surface disagree (one done, one not)", path));
  if (done("tetra")) guarded(r.problems, [&] { check_mesh(*store, r.problems); });
  if (done("defects")) guarded(r.problems, [&] { check_per_atom(*store, "defects", "/defects", r.problems); });
  if (done("density_surface")) guarded(r.problems, [&] { check_density_surface(*store, r.problems); });
  return r;
}

}  // namespace mvis
