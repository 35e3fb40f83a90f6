#include "render/vertex_source.h"

#include <fmt/format.h>
#include <fmt/ranges.h>

#include <algorithm>
#include <limits>
#include <tuple>

#include "io/defects.h"
#include "io/error.h"
#include "io/mesh.h"
#include "io/store.h"
#include "io/structure.h"
#include "render/legend.h"
#include "render/transfer.h"

namespace mvis {

Channel resolve_channel(const Store& store, const std::string& color_by_in, bool have_defects, const std::string& key) {
  const std::string& path = store.path();
  // auto: the defect formula when the store has defect values, else species
  const std::string color_by = color_by_in == "auto" ? (have_defects ? "defects" : "species") : color_by_in;
  Channel c;
  c.name = color_by;
  if (color_by == "defects" || color_by.rfind("defect_", 0) == 0) {
    if (!have_defects)
      throw InputError(fmt::format("{}: no defect values to colour by; run 'mvis prep {} --crystal SPEC' (or "
                                   "--defect-from COLUMNS), or set {} to a scalar",
                                   path, path, key));
    if (color_by == "defects") return c;
    c.defect = parse_defect_column(color_by, key);
    c.kind = Channel::DefectColumn;
    return c;
  }
  if (color_by == "species") {
    c.kind = Channel::Species;
    return c;
  }
  if (is_structure_channel(color_by)) {
    StructureInfo si;
    const auto have = read_structure_info(store, si) ? si.channels() : std::vector<std::string>{};
    if (std::find(have.begin(), have.end(), color_by) == have.end())
      throw InputError(fmt::format("{}: no structure channel '{}' to colour by; run 'mvis prep {} --structure {}' "
                                   "first",
                                   path, color_by, path, color_by == "cna" ? "cna:CUTOFF" : color_by));
    c.kind = Channel::StructureColumn;
    return c;
  }
  const auto& names = store.meta().scalar_names;
  const auto it = std::find(names.begin(), names.end(), color_by);
  if (it == names.end())
    throw InputError(fmt::format("{}: '{}' is neither 'defects', 'species', a defect channel nor a scalar of {} (its "
                                 "scalars: {})",
                                 key, color_by, path, names.empty() ? "none" : fmt::format("{}", fmt::join(names, ", "))));
  c.kind = Channel::StoreScalar;
  c.column = int(it - names.begin());
  return c;
}

bool Channel::categorical() const { return kind == StructureColumn && is_structure_category(name); }

VertexSource::VertexSource(const Store& store, const MeshReader* mesh, const Scene& scene, const Channel& ch,
                           uint64_t budget, bool defect_scalar)
    : store_(store), mesh_(mesh), scene_(scene), ch_(ch), defect_scalar_(defect_scalar), cache_(budget) {
  for (const auto& b : store.bricks()) offsets_.push_back(b.offset);
}

std::shared_ptr<const BrickVerts> VertexSource::get(size_t brick) {
  return cache_.get(brick, [&] { return load(brick); }, BrickVerts::bytes);
}

size_t VertexSource::brick_of(uint64_t row) const {
  return size_t(std::upper_bound(offsets_.begin(), offsets_.end(), row) - offsets_.begin()) - 1;
}

std::shared_ptr<const BrickVerts> VertexSource::load(size_t brick) const {
  auto v = std::make_shared<BrickVerts>();
  AtomBatch b;
  store_.read_brick(brick, b, ch_.kind == Channel::StoreScalar);
  const size_t n = b.size();
  v->first = store_.bricks()[brick].offset;
  v->pos.resize(n);
  for (size_t i = 0; i < n; ++i) v->pos[i] = b.pos(i);
  v->id = b.id;
  v->species = b.species;
  v->value.resize(n);
  const bool defects = ch_.kind == Channel::DefectFormula || ch_.kind == Channel::DefectColumn;
  if (defects || defect_scalar_) {
    // only the channels this colouring needs
    std::vector<DefectChannel> which;
    if (ch_.kind == Channel::DefectFormula)
      which = {DefectChannel::PositionalNorm, DefectChannel::ExtraNorm, DefectChannel::VacancyNorm};
    if (ch_.kind == Channel::DefectColumn) which = {ch_.defect};
    if (defect_scalar_) which.push_back(DefectChannel::Scalar);
    const auto cols = read_defect_rows(store_, v->first, n, which);
    if (defect_scalar_) v->defect_scalar = cols.back();
    if (ch_.kind == Channel::DefectFormula)
      for (size_t i = 0; i < n; ++i) {
        v->value[i] = defect_color(scene_, cols[0][i], cols[1][i], cols[2][i]);
        v->value[i][3] = float(extinction(v->value[i][3], scene_.density));  // interpolated as extinction
      }
    if (ch_.kind == Channel::DefectColumn)
      for (size_t i = 0; i < n; ++i) v->value[i] = {cols[0][i], 0, 0, 0};
  }
  if (ch_.kind == Channel::StructureColumn) {
    const auto col = read_structure_rows(store_, v->first, n, {ch_.name}).front();
    for (size_t i = 0; i < n; ++i) v->value[i] = {col[i], 0, 0, 0};
  } else if (ch_.kind == Channel::StoreScalar) {
    for (size_t i = 0; i < n; ++i) v->value[i] = {float(b.scalars[size_t(ch_.column)][i]), 0, 0, 0};
  } else if (ch_.kind == Channel::Species) {
    for (size_t i = 0; i < n; ++i) v->value[i] = {float(b.species[i]), 0, 0, 0};
  }
  if (mesh_) mesh_->vertex_normals(v->first, n, v->normal);
  return v;
}

bool species_colours(const Scene& scene, const Channel& ch) {
  return ch.kind == Channel::Species && scene.colormap_entries.empty() && !scene.range_lo &&
         scene.colormap == Scene{}.colormap;
}

namespace {

/// A map of steps: colour k over [code_k - 0.5, code_k + 0.5), at the
/// opacity per A categorical channels are drawn with.
ColorMap step_map(const Scene& scene, const std::vector<std::pair<int, Rgb>>& steps) {
  Scene s = scene;
  for (const auto& [code, c] : steps)
    for (const double v : {code - 0.5, code + 0.499})
      s.colormap_entries.push_back({v, double(c[0]), double(c[1]), double(c[2]), 0.03});
  return ColorMap::from_scene(s, 0, 1);
}

}  // namespace

bool colormap_scans_values(const Scene& scene, const VertexSource& verts, const Channel& ch) {
  if (ch.categorical() && scene.colormap_entries.empty()) return false;
  if (species_colours(scene, ch) && verts.store().meta().species.size() > 0) return false;
  return !scene.range_lo && scene.colormap_entries.empty();
}

std::pair<double, double> channel_value_range(VertexSource& verts, size_t b0, size_t b1) {
  double lo = std::numeric_limits<double>::infinity(), hi = -lo;
  for (size_t b = b0; b < b1; ++b)
    for (const auto& x : verts.get(b)->value) {
      lo = std::min(lo, double(x[0]));
      hi = std::max(hi, double(x[0]));
    }
  return {lo, hi};
}

ColorMap channel_colormap(const Scene& scene, VertexSource& verts, size_t bricks, const Channel& ch,
                          const std::pair<double, double>* range) {
  std::vector<std::pair<int, Rgb>> steps;
  if (ch.categorical() && scene.colormap_entries.empty()) {
    for (int t = 1; t < kStructureTypes; ++t) steps.push_back({t, structure_type_color(t)});
    return step_map(scene, steps);
  }
  if (species_colours(scene, ch)) {  // each species in its own colour, as the atom balls
    const auto& sp = verts.store().meta().species;
    for (size_t i = 0; i < sp.size(); ++i) steps.push_back({int(i), sp[int32_t(i)].color});
    if (!steps.empty()) return step_map(scene, steps);
  }
  double lo = 0, hi = 1;
  if (scene.range_lo) {
    lo = *scene.range_lo;
    hi = *scene.range_hi;
  } else if (scene.colormap_entries.empty()) {
    std::tie(lo, hi) = range ? *range : channel_value_range(verts, 0, bricks);
    if (!(hi > lo)) hi = lo + 1;
  }
  return ColorMap::from_scene(scene, lo, hi);
}

LegendSpec species_legend(const Store& store) {
  LegendSpec l;
  l.title = "species";
  const StoreMeta& m = store.meta();
  for (size_t i = 0; i < m.species.size() && i < 16; ++i)
    if (m.species_count.size() > i && m.species_count[i] > 0) l.swatches.push_back({m.species[int32_t(i)].name, m.species[int32_t(i)].color});
  return l;
}

LegendSpec channel_legend(const Store& store, const Scene& scene, const Channel& ch, const ColorMap& map) {
  if (species_colours(scene, ch) && store.meta().species.size() > 0) return species_legend(store);
  if (!ch.categorical()) return colormap_legend(ch.name, map);
  LegendSpec l;
  StructureInfo si;
  read_structure_info(store, si);
  const auto& counts = ch.name == "cna" ? si.cna_counts : si.acna_counts;
  l.title = ch.name;
  for (int t = 1; t < kStructureTypes; ++t) {
    if (!counts[size_t(t)]) continue;
    const Rgba c = map.at(t);
    l.swatches.push_back({structure_type_name(t), Rgb{c[0], c[1], c[2]}});
  }
  return l;
}

}  // namespace mvis
