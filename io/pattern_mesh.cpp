#include "io/pattern_mesh.h"

#include <fmt/format.h>

#include <algorithm>
#include <unordered_map>

#include "io/atoms.h"
#include "io/error.h"
#include "io/h5.h"
#include "io/store.h"

namespace mvis {

uint64_t CellPattern::id() const {
  uint64_t h = 1469598103934665603ull;  // FNV-1a over the table
  auto mix = [&](int64_t v) {
    for (int k = 0; k < 8; ++k) {
      h ^= static_cast<uint64_t>(v >> (8 * k)) & 0xff;
      h *= 1099511628211ull;
    }
  };
  for (uint32_t s : site_begin) mix(s);
  for (const auto& t : tets)
    for (const SiteKey& k : t) {
      for (int32_t c : k.cell) mix(c);
      mix(k.site);
    }
  return h;
}

std::vector<AnchorRun> anchor_runs(const std::vector<int64_t>& rows) {
  std::vector<AnchorRun> runs;
  for (int64_t r : rows) {
    if (!runs.empty() && runs.back()[0] + runs.back()[1] == r)
      ++runs.back()[1];
    else
      runs.push_back({r, 1});
  }
  return runs;
}

void atoms_in_box(const Store& store, const Bounds3& box, std::vector<Vec3>& pos, std::vector<int64_t>& row,
                  size_t whole, const BrickAtoms& atoms) {
  const auto& bricks = store.bricks();
  AtomBatch read;
  for (size_t i = 0; i < bricks.size(); ++i) {
    const BrickInfo& bi = bricks[i];
    bool overlap = bi.count > 0;
    for (size_t k = 0; k < 3 && overlap; ++k) overlap = bi.atoms.lo[k] <= box.hi[k] && bi.atoms.hi[k] >= box.lo[k];
    if (!overlap && i != whole) continue;
    std::shared_ptr<const AtomBatch> cached;
    if (atoms) cached = atoms(i);
    else store.read_brick(i, read, false);
    const AtomBatch& batch = cached ? *cached : read;
    for (size_t a = 0; a < batch.size(); ++a) {
      const Vec3 p = batch.pos(a);
      if (i != whole && !box.contains(p)) continue;
      pos.push_back(p);
      row.push_back(static_cast<int64_t>(bi.offset + a));
    }
  }
}

namespace {

IoError anchor_lost(const Store& store, int64_t r) {
  return IoError(fmt::format("{}: pattern anchor row {} no longer sits alone at its lattice site; the atoms changed "
                             "after prep (run mvis prep again)",
                             store.path(), r));
}

}  // namespace

PatternSites pattern_sites(const Store& store, const PatternStorage& ps, size_t b, const BrickAtoms& atoms) {
  const auto& bricks = store.bricks();
  const LatticeSites& lat = ps.lattice;
  // the anchors' vertices lie within reach (ideal) of their sites, their
  // atoms within tolerance of those, and a rival atom at a site within
  // another tolerance: the bricks whose atoms come that close
  const double reach = ps.pattern.reach + 4 * lat.tolerance();
  std::vector<Vec3> pos;
  std::vector<int64_t> row;
  atoms_in_box(store, bricks[b].atoms.grown(reach), pos, row, b, atoms);
  const auto sites = match_sites(lat, pos);
  PatternSites out;
  std::unordered_map<int64_t, SiteKey> of_row;
  out.row_of.reserve(pos.size());
  for (size_t i = 0; i < pos.size(); ++i)
    if (sites[i]) {
      out.row_of.emplace(*sites[i], row[i]);
      if (static_cast<uint64_t>(row[i]) >= bricks[b].offset &&
          static_cast<uint64_t>(row[i]) < bricks[b].offset + bricks[b].count)
        of_row.emplace(row[i], *sites[i]);
    }
  for (uint64_t k = ps.run_offset[b]; k < ps.run_offset[b] + ps.run_count[b]; ++k)
    for (int64_t r = ps.runs[k][0]; r < ps.runs[k][0] + ps.runs[k][1]; ++r) {
      auto s = of_row.find(r);
      if (s == of_row.end()) throw anchor_lost(store, r);
      out.anchors.push_back({r, s->second});
    }
  return out;
}

void expand_pattern_brick(const Store& store, const PatternStorage& ps, size_t b,
                          std::vector<std::array<int64_t, 4>>& out) {
  out.clear();
  if (ps.run_count[b] == 0) return;
  const PatternSites sites = pattern_sites(store, ps, b);
  out.reserve(ps.tets[b]);
  for (const auto& [r, anchor] : sites.anchors) {
    const auto& sb = ps.pattern.site_begin;
    for (uint32_t t = sb[static_cast<size_t>(anchor.site)]; t < sb[static_cast<size_t>(anchor.site) + 1]; ++t) {
      std::array<int64_t, 4> q{};
      for (size_t v = 0; v < 4; ++v) {
        auto it = sites.row_of.find(ps.pattern.tets[t][v].shifted(anchor.cell));
        if (it == sites.row_of.end()) throw anchor_lost(store, r);
        q[v] = it->second;
      }
      std::sort(q.begin(), q.end());
      out.push_back(q);
    }
  }
  if (out.size() != ps.tets[b])
    throw IoError(fmt::format("{}: brick {} expands to {} pattern tets, {} were stored", store.path(), b, out.size(),
                              ps.tets[b]));
}

}  // namespace mvis

namespace mvis {

void write_pattern_storage(int64_t tetra, const PatternStorage& ps) {
  h5::Id g = h5::create_group(tetra, "pattern");
  const LatticeSites& lat = ps.lattice;
  h5::write_attr(g, "tolerance", lat.tolerance());
  h5::write_attr(g, "scale", lat.scale());
  h5::write_attr(g, "reach", ps.pattern.reach);
  h5::write_attr(g, "pattern_id", fmt::format("{:016x}", ps.pattern.id()));
  double v[9];
  for (size_t i = 0; i < 3; ++i)
    for (size_t j = 0; j < 3; ++j) v[3 * i + j] = lat.vectors()[i][j];
  h5::write_small(g, "vectors", H5T_NATIVE_DOUBLE, {3, 3}, v);
  h5::write_small(g, "origin", H5T_NATIVE_DOUBLE, {3}, lat.origin().data());
  h5::write_small(g, "offsets", H5T_NATIVE_DOUBLE, {lat.basis(), 3}, lat.offsets().data());
  std::vector<int32_t> t;
  for (const auto& tet : ps.pattern.tets)
    for (const SiteKey& k : tet) t.insert(t.end(), {k.cell[0], k.cell[1], k.cell[2], k.site});
  h5::write_small(g, "tets", H5T_NATIVE_INT32, {ps.pattern.tets.size(), 16}, t.data());
  h5::write_small(g, "site_begin", H5T_NATIVE_UINT32, {ps.pattern.site_begin.size()}, ps.pattern.site_begin.data());
  // one extra run (0, 0) so the dataset is never empty
  std::vector<AnchorRun> runs = ps.runs;
  runs.push_back({0, 0});
  h5::write_small(g, "anchor_runs", H5T_NATIVE_INT64, {runs.size(), 2}, runs.data());
  const hsize_t nb = ps.run_offset.size();
  h5::write_small(g, "run_offset", H5T_NATIVE_UINT64, {nb}, ps.run_offset.data());
  h5::write_small(g, "run_count", H5T_NATIVE_UINT64, {nb}, ps.run_count.data());
  h5::write_small(g, "brick_tets", H5T_NATIVE_UINT64, {nb}, ps.tets.data());
}

bool read_pattern_storage(int64_t tetra, PatternStorage& ps) {
  if (!h5::exists(tetra, "pattern")) return false;
  h5::Id g = h5::open_group(tetra, "pattern");
  auto v = h5::read_all<double>(g, "vectors", H5T_NATIVE_DOUBLE);
  auto o = h5::read_all<double>(g, "origin", H5T_NATIVE_DOUBLE);
  auto off = h5::read_all<double>(g, "offsets", H5T_NATIVE_DOUBLE);
  auto t = h5::read_all<int32_t>(g, "tets", H5T_NATIVE_INT32);
  ps.pattern.site_begin.clear();
  for (int32_t x : h5::read_all<int32_t>(g, "site_begin", H5T_NATIVE_INT32))
    ps.pattern.site_begin.push_back(static_cast<uint32_t>(std::max(0, x)));
  auto runs = h5::read_all<int64_t>(g, "anchor_runs", H5T_NATIVE_INT64);
  ps.run_offset = h5::read_all<uint64_t>(g, "run_offset", H5T_NATIVE_UINT64);
  ps.run_count = h5::read_all<uint64_t>(g, "run_count", H5T_NATIVE_UINT64);
  ps.tets = h5::read_all<uint64_t>(g, "brick_tets", H5T_NATIVE_UINT64);
  const size_t nbasis = off.size() / 3;
  const bool ok = v.size() == 9 && o.size() == 3 && off.size() % 3 == 0 && nbasis > 0 && t.size() % 16 == 0 &&
                  ps.pattern.site_begin.size() == nbasis + 1 && ps.pattern.site_begin.back() == t.size() / 16 &&
                  runs.size() % 2 == 0 && runs.size() >= 2 && ps.run_count.size() == ps.run_offset.size() &&
                  ps.tets.size() == ps.run_offset.size();
  if (!ok) throw InputError("datasets under '/tetra/pattern' of the mesh are malformed");
  Mat3 a{};
  for (size_t i = 0; i < 3; ++i)
    for (size_t j = 0; j < 3; ++j) a[i][j] = v[3 * i + j];
  std::vector<Vec3> basis(nbasis);
  for (size_t s = 0; s < nbasis; ++s) basis[s] = {off[3 * s], off[3 * s + 1], off[3 * s + 2]};
  ps.lattice = LatticeSites(a, {o[0], o[1], o[2]}, basis, h5::read_attr_double(g, "tolerance"),
                            h5::read_attr_double(g, "scale"));
  ps.pattern.reach = h5::read_attr_double(g, "reach");
  ps.pattern.tets.resize(t.size() / 16);
  for (size_t i = 0; i < ps.pattern.tets.size(); ++i)
    for (size_t k = 0; k < 4; ++k) {
      const int32_t* q = &t[16 * i + 4 * k];
      if (q[3] < 0 || static_cast<size_t>(q[3]) >= nbasis)
        throw InputError("datasets under '/tetra/pattern' of the mesh are malformed (basis site)");
      ps.pattern.tets[i][k] = {{q[0], q[1], q[2]}, q[3]};
    }
  ps.runs.resize(runs.size() / 2 - 1);
  for (size_t i = 0; i < ps.runs.size(); ++i) ps.runs[i] = {runs[2 * i], runs[2 * i + 1]};
  for (size_t b = 0; b < ps.run_offset.size(); ++b)
    if (ps.run_offset[b] + ps.run_count[b] > ps.runs.size())
      throw InputError("datasets under '/tetra/pattern' of the mesh are malformed (runs)");
  return true;
}

}  // namespace mvis
