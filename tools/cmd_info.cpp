/// @file cmd_info.cpp
/// @brief `mvis info FILE`: what a store holds (stages, mesh, defect value
/// histograms) or what an input file holds (read once, streamed), as text or
/// JSON.
#include <CLI/CLI.hpp>
#include <fmt/format.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "io/crystal.h"
#include "io/defects.h"
#include "io/error.h"
#include "io/json.h"
#include "io/mesh.h"
#include "prep/surface_measures.h"
#include "io/simplified.h"
#include "io/structure.h"
#include "io/progress.h"
#include "io/reader.h"
#include "io/store.h"
#include "io/text_numbers.h"
#include "tools/cli_common.h"
#include "tools/commands.h"

namespace mvis {

namespace {

struct InfoArgs {
  std::string file, frame = "first", types, format = "auto", style, ranges, block;
  bool json = false, drop_unranged = false;
};

double box_volume(const Box& b) { return std::abs(det(b.edges)); }

void json_vec(JsonWriter& j, const Vec3& v) {
  j.begin_array();
  for (double x : v) j.value(x);
  j.end_array();
}

void json_box(JsonWriter& j, const Box& b) {
  j.begin_object();
  j.key("origin");
  json_vec(j, b.origin);
  j.key("edges").begin_array();
  for (const auto& e : b.edges) json_vec(j, e);
  j.end_array();
  j.key("periodic").begin_array();
  for (bool p : b.periodic) j.value(p);
  j.end_array();
  j.key("triclinic").value(!b.is_orthogonal());
  j.key("defined").value(b.defined);
  j.end_object();
}

std::string box_text(const Box& b) {
  if (!b.defined) return "none in the input (non-periodic; the atoms' bounds are used)";
  std::string s = fmt::format("origin ({:g}, {:g}, {:g}), ", b.origin[0], b.origin[1], b.origin[2]);
  if (b.is_orthogonal())
    s += fmt::format("orthogonal {:g} x {:g} x {:g}", b.edges[0][0], b.edges[1][1], b.edges[2][2]);
  else
    s += fmt::format("triclinic a=({:g},{:g},{:g}) b=({:g},{:g},{:g}) c=({:g},{:g},{:g})", b.edges[0][0],
                     b.edges[0][1], b.edges[0][2], b.edges[1][0], b.edges[1][1], b.edges[1][2], b.edges[2][0],
                     b.edges[2][1], b.edges[2][2]);
  s += fmt::format(", periodic {}{}{}", b.periodic[0] ? 'p' : 'f', b.periodic[1] ? 'p' : 'f',
                   b.periodic[2] ? 'p' : 'f');
  return s;
}

struct InfoData {
  std::string file, kind;
  uint64_t atoms = 0;
  size_t bricks = 0;
  Vec3 lo{}, hi{};
  Box box;
  std::vector<std::pair<std::string, uint64_t>> species;
  std::vector<std::string> scalars;
  std::map<std::string, StageStatus> stages;
  std::optional<CrystalSpec> crystal;
  int64_t timestep = 0;
  std::string units;
  std::string params;
  std::optional<MeshInfo> mesh;
  std::optional<SimplifiedInfo> simplified;  ///< the simplify stage's mesh
  SurfaceMeasures surface;                   ///< of the stored surface (density or alpha)
  std::optional<DefectInfo> defects;
  /// per channel: atoms at exactly 0, then 10 bins over (0, 1] of the
  /// normalised value
  std::vector<std::pair<std::string, std::array<uint64_t, 11>>> defect_hist;
  std::optional<StructureInfo> structure;
  double csp_min = 0, csp_max = 0, csp_mean = 0;  ///< with a csp channel
};

/// "fcc 4000, other 12": the structure types present in `counts`.
std::string structure_counts_text(const std::array<uint64_t, kStructureTypes>& counts) {
  std::string s;
  for (int t = 1; t < kStructureTypes; ++t)
    if (counts[static_cast<size_t>(t)])
      s += fmt::format("{}{} {}", s.empty() ? "" : ", ", structure_type_name(t), counts[static_cast<size_t>(t)]);
  return s.empty() ? "no atoms" : s;
}

/// Adds to the histogram of a normalised channel: [0] = exactly zero, [1..10] = (0,0.1], ..., (0.9,1].
void histogram01(const float* v, size_t n, std::array<uint64_t, 11>& h) {
  for (size_t i = 0; i < n; ++i) {
    const float x = v[i];
    if (x <= 0) {
      ++h[0];
      continue;
    }
    const int bin = std::clamp(static_cast<int>(std::ceil(x * 10.0f)), 1, 10);
    ++h[static_cast<size_t>(bin)];
  }
}

void print_info(const InfoData& d, bool json) {
  if (json) {
    JsonWriter j;
    j.begin_object();
    j.key("file").value(d.file);
    j.key("kind").value(d.kind);
    j.key("atoms").value(d.atoms);
    j.key("bricks").value(static_cast<uint64_t>(d.bricks));
    j.key("bounds").begin_array();
    json_vec(j, d.lo);
    json_vec(j, d.hi);
    j.end_array();
    j.key("box");
    json_box(j, d.box);
    j.key("species").begin_object();
    for (const auto& [n, c] : d.species) j.key(n).value(c);
    j.end_object();
    j.key("scalars").begin_array();
    for (const auto& s : d.scalars) j.value(s);
    j.end_array();
    j.key("stages").begin_object();
    for (const auto& [n, s] : d.stages) j.key(n).value(to_string(s));
    j.end_object();
    j.key("timestep").value(d.timestep);
    j.key("units").value(d.units);
    j.key("length_unit").value(length_unit(d.units));
    if (d.mesh) {
      const MeshInfo& m = *d.mesh;
      j.key("mesh").begin_object();
      j.key("tets").value(m.tets);
      j.key("surface_triangles").value(m.triangles);
      j.key("volume").value(m.volume);
      j.key("surface").value(d.surface.surface);
      j.key("surface_area").value(d.surface.area);
      j.key("alpha_surface_area").value(m.area);
      // null where it is not defined (periodic along every axis, with a surface)
      j.key("surface_volume").value(d.surface.volume_defined ? d.surface.volume : std::nan(""));
      j.key("surface_stored_triangles").value(uint64_t(d.surface.triangles));
      j.key("volume_fraction").value(m.volume / box_volume(d.box));
      j.key("alpha").value(std::isfinite(m.alpha) ? fmt::format("{}", m.alpha) : std::string("none"));
      j.key("alpha_rule").value(m.alpha_rule);
      j.key("halo").value(m.halo);
      j.key("dropped_duplicates").value(m.dropped);
      j.key("method").value(m.method);
      j.key("pattern_tets").value(m.pattern_tets);
      if (!m.pattern_id.empty()) j.key("pattern_id").value(m.pattern_id);
      if (d.simplified) {
        j.key("simplified_tets").value(d.simplified->tets);
        j.key("simplified_for").value(d.simplified->channel);
        if (d.simplified->flat)
          j.key("simplified_flat").begin_array().value(d.simplified->flat->first).value(d.simplified->flat->second).end_array();
        j.key("simplified_current").value(d.simplified->mesh_params == m.params);
      }
      j.end_object();
    }
    if (d.defects) {
      const DefectInfo& x = *d.defects;
      j.key("defects").begin_object();
      j.key("crystal").value(x.crystal);
      j.key("lnr").value(x.lnr);
      j.key("tolerance").value(x.tolerance);
      j.key("multipliers").begin_array();
      for (double v : {x.mult_positional, x.mult_extra, x.mult_vacancy}) j.value(v);
      j.end_array();
      j.key("nonzero").value(x.flagged);
      j.key("histograms").begin_object();
      for (const auto& [name, h] : d.defect_hist) {
        j.key(name).begin_array();
        for (uint64_t c : h) j.value(c);
        j.end_array();
      }
      j.end_object();
      j.end_object();
    }
    if (d.structure) {
      const StructureInfo& x = *d.structure;
      j.key("structure").begin_object();
      j.key("measures").value(x.params);
      auto counts = [&](const char* name, const std::array<uint64_t, kStructureTypes>& c) {
        j.key(name).begin_object();
        for (int t = 1; t < kStructureTypes; ++t)
          if (c[static_cast<size_t>(t)]) j.key(structure_type_name(t)).value(c[static_cast<size_t>(t)]);
        j.end_object();
      };
      if (x.cna_cutoff > 0) {
        j.key("cna_cutoff").value(x.cna_cutoff);
        counts("cna", x.cna_counts);
      }
      if (x.acna) counts("acna", x.acna_counts);
      if (x.csp_neighbours > 0) {
        j.key("csp").begin_object();
        j.key("neighbours").value(static_cast<int64_t>(x.csp_neighbours));
        j.key("min").value(d.csp_min);
        j.key("max").value(d.csp_max);
        j.key("mean").value(d.csp_mean);
        j.end_object();
      }
      j.end_object();
    }
    if (d.crystal) {
      j.key("crystal").begin_object();
      j.key("name").value(d.crystal->name);
      j.key("sites").value(static_cast<uint64_t>(d.crystal->basis.size()));
      j.key("primitive").begin_array();
      for (const auto& e : d.crystal->primitive) json_vec(j, e);
      j.end_array();
      j.key("origin");
      json_vec(j, d.crystal->origin);
      j.end_object();
    }
    j.end_object();
    fmt::print("{}\n", j.str());
    return;
  }
  fmt::print("file:      {} ({})\n", d.file, d.kind);
  fmt::print("atoms:     {}\n", d.atoms);
  if (d.kind == "store") fmt::print("bricks:    {}\n", d.bricks);
  fmt::print("bounds:    [{:g}, {:g}, {:g}] .. [{:g}, {:g}, {:g}]\n", d.lo[0], d.lo[1], d.lo[2], d.hi[0], d.hi[1],
             d.hi[2]);
  fmt::print("box:       {}\n", box_text(d.box));
  std::string sp;
  for (const auto& [n, c] : d.species) sp += fmt::format("{}{} {}", sp.empty() ? "" : ", ", n, c);
  fmt::print("species:   {}\n", sp);
  fmt::print("scalars:   {}\n", d.scalars.empty() ? "(none)" : fmt::format("{}", fmt::join(d.scalars, ", ")));
  fmt::print("timestep:  {}{}; lengths in {}\n", d.timestep, d.units.empty() ? "" : ", units " + d.units,
             length_unit(d.units));
  if (d.crystal)
    fmt::print("crystal:   {} ({} basis sites, a = {:g} {:g} {:g})\n", d.crystal->name, d.crystal->basis.size(),
               norm(d.crystal->primitive[0]), norm(d.crystal->primitive[1]), norm(d.crystal->primitive[2]));
  if (d.kind == "store") {
    std::string st;
    for (const auto& [n, s] : d.stages) st += fmt::format("{}{} {}", st.empty() ? "" : ", ", n, to_string(s));
    fmt::print("stages:    {}\n", st);
  }
  const std::string L = length_unit(d.units);  // every length below is in the coordinates' unit
  if (d.mesh) {
    const MeshInfo& m = *d.mesh;
    // prep words the auto rule's distance in A: it is in the coordinates' unit
    std::string rule = m.alpha_rule;
    if (L != "A" && rule.size() > 2 && rule.compare(rule.size() - 2, 2, " A") == 0) rule.replace(rule.size() - 1, 1, L);
    fmt::print("mesh:      {} tets, {} surface triangles\n", m.tets, m.triangles);
    if (m.method == "pattern")
      fmt::print("tetra:     pattern {}: {} tets implied by the unit-cell pattern, {} stored\n", m.pattern_id,
                 m.pattern_tets, m.tets - m.pattern_tets);
    fmt::print("volume:    {:.6g} {}^3 ({:.4g} of the box; porosity {:.4g})\n", m.volume, L, m.volume / box_volume(d.box),
               1 - m.volume / box_volume(d.box));
    fmt::print("surface:   {:.6g} {}^2 ({:.4g} {}^-1 per solid volume)\n", m.area, L, m.area / m.volume, L);
    fmt::print("{:<10} {} triangles, area {:.6g} {}^2, encloses {}\n", d.surface.surface + ":",
               d.surface.triangles, d.surface.area, L,
               d.surface.volume_defined ? fmt::format("{:.6g} {}^3", d.surface.volume, L)
                                        : std::string("no defined volume (periodic along every axis)"));
    fmt::print("alpha:     {} ({}), halo {:.4g} {}\n",
               std::isfinite(m.alpha) ? fmt::format("{:.6g} {}", m.alpha, L) : "none", rule, m.halo, L);
    if (m.dropped) fmt::print("dropped:   {} coincident atoms (--merge-duplicates)\n", m.dropped);
    if (d.simplified)
      fmt::print("simplified: {} tets ({:.1f} % of {}), lossless for colouring by {}{}{}\n", d.simplified->tets,
                 100.0 * double(d.simplified->tets) / double(std::max<uint64_t>(d.simplified->full_tets, 1)),
                 d.simplified->full_tets, d.simplified->channel,
                 d.simplified->flat ? fmt::format(" flat over {}", flat_text(*d.simplified->flat)) : std::string(),
                 d.simplified->mesh_params == m.params ? "" : " (stale: made from another mesh)");
  }
  if (d.defects) {
    const DefectInfo& x = *d.defects;
    fmt::print("defects:   against {}, LNR {:.4g} {}, tolerance {:.4g} {}, multipliers {:g},{:g},{:g}; {} atoms non-zero\n",
               x.crystal, x.lnr, L, x.tolerance, L, x.mult_positional, x.mult_extra, x.mult_vacancy, x.flagged);
    fmt::print("           normalised value histograms: =0 | (0,.1] (.1,.2] ... (.9,1]\n");
    for (const auto& [name, h] : d.defect_hist) {
      std::string row = fmt::format("  {:<12} {} |", name, h[0]);
      for (size_t b = 1; b < h.size(); ++b) row += fmt::format(" {}", h[b]);
      fmt::print("{}\n", row);
    }
  }
  if (d.structure) {
    const StructureInfo& x = *d.structure;
    const char* head = "structure: ";
    if (x.cna_cutoff > 0) {
      fmt::print("{}cna (cutoff {:g} {}): {}\n", head, x.cna_cutoff, L, structure_counts_text(x.cna_counts));
      head = "           ";
    }
    if (x.acna) {
      fmt::print("{}acna: {}\n", head, structure_counts_text(x.acna_counts));
      head = "           ";
    }
    if (x.csp_neighbours > 0)
      fmt::print("{}csp over {} neighbours ({}^2): min {:.5g}, max {:.5g}, mean {:.5g}\n", head, x.csp_neighbours, L,
                 d.csp_min, d.csp_max, d.csp_mean);
  }
}

InfoData info_store(const std::string& path) {
  auto store = Store::open(path);
  const StoreMeta& m = store->meta();
  InfoData d;
  d.file = path;
  d.kind = "store";
  d.atoms = m.atoms;
  d.bricks = store->bricks().size();
  d.lo = m.bounds.lo;
  d.hi = m.bounds.hi;
  d.box = m.box;
  for (size_t i = 0; i < m.species.size(); ++i) d.species.push_back({m.species[i].name, m.species_count.at(i)});
  d.scalars = m.scalar_names;
  d.stages = store->stages();
  d.crystal = m.crystal;
  d.timestep = m.timestep;
  d.units = m.units;
  d.params = m.params_json;
  MeshInfo mi;
  if (read_mesh_info(*store, mi)) {
    d.mesh = mi;
    d.surface = measure_surface(*store);
  }
  SimplifiedInfo simp;
  if (read_simplified_info(*store, simp)) d.simplified = simp;
  DefectInfo di;
  if (read_defect_info(*store, di)) {
    d.defects = di;
    // the normalised channels, under the raw ones' names
    for (const auto& [label, c] : {std::pair<const char*, DefectChannel>{"positional", DefectChannel::PositionalNorm},
                                   {"vacancy", DefectChannel::VacancyNorm},
                                   {"extra", DefectChannel::ExtraNorm},
                                   {"scalar", DefectChannel::Scalar}}) {
      std::array<uint64_t, 11> h{};
      visit_defect_channel(*store, c, [&](const float* v, size_t n) { histogram01(v, n, h); });
      d.defect_hist.push_back({label, h});
    }
  }
  StructureInfo si;
  if (read_structure_info(*store, si)) {
    d.structure = si;
    if (si.csp_neighbours > 0) {
      double lo = std::numeric_limits<double>::infinity(), hi = -lo, sum = 0;
      uint64_t n_all = 0;
      visit_structure_channel(*store, "csp", [&](const float* v, size_t n) {
        for (size_t i = 0; i < n; ++i) {
          lo = std::min(lo, double(v[i]));
          hi = std::max(hi, double(v[i]));
          sum += v[i];
        }
        n_all += n;
      });
      if (n_all) {
        d.csp_min = lo;
        d.csp_max = hi;
        d.csp_mean = sum / double(n_all);
      }
    }
  }
  return d;
}

InfoData info_input(const std::string& path, const ReadOptions& ro) {
  auto r = open_reader(path, ro);
  InfoData d;
  d.file = path;
  d.kind = r->format();
  const double inf = std::numeric_limits<double>::infinity();
  d.lo = {inf, inf, inf};
  d.hi = {-inf, -inf, -inf};
  std::vector<uint64_t> counts;
  Progress prog("info: reading", r->header().atoms, "atoms");
  r->stream([&](const AtomBatch& b, uint64_t) {
    for (size_t i = 0; i < b.size(); ++i) {
      const size_t s = static_cast<size_t>(b.species[i]);
      if (s >= counts.size()) counts.resize(s + 1, 0);
      ++counts[s];
      for (int a = 0; a < 3; ++a) {
        d.lo[a] = std::min(d.lo[a], b.position[3 * i + a]);
        d.hi[a] = std::max(d.hi[a], b.position[3 * i + a]);
      }
    }
    d.atoms += b.size();
    prog.update(d.atoms);
  });
  prog.finish();
  SpeciesTable final_table;
  auto remap = r->final_species_order(final_table);
  std::vector<uint64_t> fc(final_table.size(), 0);
  for (size_t i = 0; i < counts.size(); ++i) fc[remap[i]] += counts[i];
  for (size_t i = 0; i < final_table.size(); ++i) d.species.push_back({final_table[i].name, fc[i]});
  d.box = r->header().box;
  d.scalars = r->header().scalar_names;
  d.timestep = r->header().timestep;
  d.units = r->header().units;
  return d;
}


void execute(const InfoArgs& a) {
  InfoData d;
  if (Store::is_store(a.file)) {
    // the reading options were applied at import; ignoring them here would
    // let a user think they changed something
    if (!a.types.empty()) throw UsageError(fmt::format("{}: --types applies to input files; a store names its species", a.file));
    if (!a.block.empty()) throw UsageError(fmt::format("{}: --block applies to CIF input files, not to a store", a.file));
    d = info_store(a.file);
  } else {
    ReadOptions ro;
    ro.format = a.format;
    ro.frame = parse_frame(a.frame);
    ro.type_names = split_commas(a.types);
    ro.atom_style = a.style;
    ro.ranges = a.ranges;
    ro.block = a.block;
    ro.drop_unranged = a.drop_unranged;
    d = info_input(a.file, ro);
  }
  print_info(d, a.json);
}

}  // namespace

Command add_info(CLI::App& app, const GlobalOptions&) {
  auto a = std::make_shared<InfoArgs>();
  auto* sub = app.add_subcommand("info", "Describe a store or an input file");
  sub->add_option("file", a->file, "Store (.h5) or input atom file")->required();
  sub->add_flag("--json", a->json, "Machine-readable output");
  sub->add_option("--frame", a->frame, "Frame of a multi-frame input")->capture_default_str();
  sub->add_option("--types", a->types, "Element names of LAMMPS types 1,2,...");
  sub->add_option("--block", a->block, "CIF: the data block to read, by name or 0-based index");
  sub->add_option("--format", a->format, kInputFormatHelp)->capture_default_str();
  sub->add_option("--atom-style", a->style, "LAMMPS data file atom style when its Atoms line names none");
  sub->add_option("--ranges", a->ranges, "Atom probe: .rng or .rrng range file");
  sub->add_flag("--drop-unranged", a->drop_unranged, "Atom probe: leave out unranged ions");
  return {sub, [a] { execute(*a); }};
}

}  // namespace mvis
