#include "io/export.h"

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <sys/stat.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iterator>

#include "io/defects.h"
#include "io/error.h"
#include "io/h5.h"
#include "io/lammps_dump.h"
#include "io/mesh_export.h"
#include "io/progress.h"
#include "io/structure.h"
#include "io/text_writer.h"

namespace mvis {

std::vector<std::string> export_formats() { return {"lammps-dump", "extxyz", "h5md", "vtu", "xdmf"}; }

namespace {

/// Text line of atom i: "id type element x y z s1 s2 ..." or the extxyz
/// order "element x y z id s1 ...". Shortest round-trip number format.
void atom_line(fmt::memory_buffer& out, const AtomBatch& b, size_t i, const SpeciesTable& sp, bool xyz,
               bool type_column) {
  const auto ins = std::back_inserter(out);
  const int32_t s = b.species[i];
  if (xyz)
    fmt::format_to(ins, "{} {} {} {} {}", sp[s].name, b.position[3 * i], b.position[3 * i + 1], b.position[3 * i + 2],
                   b.id[i]);
  else if (type_column)
    fmt::format_to(ins, "{} {} {} {} {} {}", b.id[i], s + 1, sp[s].name, b.position[3 * i], b.position[3 * i + 1],
                   b.position[3 * i + 2]);
  else
    fmt::format_to(ins, "{} {} {} {} {}", b.id[i], sp[s].name, b.position[3 * i], b.position[3 * i + 1],
                   b.position[3 * i + 2]);
  for (const auto& col : b.scalars) fmt::format_to(ins, " {}", col[i]);
  out.push_back('\n');
}

std::string vec3(const Vec3& v) { return fmt::format("{} {} {}", v[0], v[1], v[2]); }

}  // namespace

void export_atoms(const Store& store, const std::string& format, const std::string& path, bool force) {
  const auto formats = export_formats();
  if (std::find(formats.begin(), formats.end(), format) == formats.end())
    throw UsageError(fmt::format("--to: unknown format '{}' (known: {})", format, fmt::join(formats, ", ")));
  struct stat st {};
  if (::stat(path.c_str(), &st) == 0 && !force)
    throw UsageError(fmt::format("{}: exists; pass --force to overwrite it", path));
  if (format == "vtu") return export_vtu(store, path);
  if (format == "xdmf") return export_xdmf(store, path, force);
  // every defect channel travels as per-atom columns after the store's scalars
  DefectInfo defect_info;
  const bool defects = read_defect_info(store, defect_info);
  StoreMeta m = store.meta();
  const std::vector<DefectChannel> all_defects(kDefectChannels.begin(), kDefectChannels.end());
  if (defects)
    for (const auto& name : defect_column_names()) m.scalar_names.push_back(name);
  // then the structure channels (cna, acna, csp), under their own names
  StructureInfo structure_info;
  const std::vector<std::string> structure =
      read_structure_info(store, structure_info) ? structure_info.channels() : std::vector<std::string>{};
  for (const auto& name : structure) m.scalar_names.push_back(name);
  auto read_brick = [&](size_t i, AtomBatch& batch) {
    store.read_brick(i, batch);
    // each float as the double nearest its shortest decimal form, so text
    // exports print "0.0359253", not the float's binary expansion, and
    // read back as the same float
    auto append = [&](const std::vector<std::vector<float>>& columns) {
      char text[32];
      for (const auto& raw : columns) {
        std::vector<double> col(raw.size());
        for (size_t k = 0; k < raw.size(); ++k) {
          *fmt::format_to_n(text, sizeof text - 1, "{}", raw[k]).out = 0;
          col[k] = std::strtod(text, nullptr);
        }
        batch.scalars.push_back(std::move(col));
      }
    };
    const uint64_t offset = store.bricks()[i].offset;
    if (defects) append(read_defect_rows(store, offset, batch.size(), all_defects));
    if (!structure.empty()) append(read_structure_rows(store, offset, batch.size(), structure));
    batch.scalar_names = m.scalar_names;
  };
  Progress prog("export: " + format, m.atoms, "atoms");
  uint64_t done = 0;
  AtomBatch b;
  if (format == "h5md") {
    // The time-independent H5MD layout; a store minus its /mvis group.
    StoreMeta meta = m;  // with the defect columns as scalars
    meta.species_count.clear();  // the writer counts the atoms it is given
    meta.params_json = fmt::format("{{\"exported_from\": \"{}\"}}", store.path());
    StoreWriter w(path, force, meta, store.bricks().size());
    for (size_t i = 0; i < store.bricks().size(); ++i) {
      read_brick(i, b);
      w.append_atoms(b, 0, b.size());
      prog.update(done += b.size());
    }
    w.set_bricks(store.bricks());
    w.commit();
    prog.finish();
    return;
  }
  const bool xyz = format == "extxyz";
  const bool type_column =
      std::find(m.scalar_names.begin(), m.scalar_names.end(), "type") == m.scalar_names.end();
  TextFileWriter out(path);
  if (xyz) {
    std::string props = "species:S:1:pos:R:3:id:I:1";
    for (const auto& s : m.scalar_names) props += ":" + s + ":R:1";
    std::string head = fmt::format("{}\n", m.atoms);
    if (m.box.defined) {
      head += fmt::format("Lattice=\"{} {} {}\" Origin=\"{}\" ", vec3(m.box.edges[0]), vec3(m.box.edges[1]),
                          vec3(m.box.edges[2]), vec3(m.box.origin));
      head += fmt::format("pbc=\"{} {} {}\" ", m.box.periodic[0] ? 'T' : 'F', m.box.periodic[1] ? 'T' : 'F',
                          m.box.periodic[2] ? 'T' : 'F');
    }
    head += fmt::format("Properties={}", props);
    if (m.has_time) head += fmt::format(" Time={}", m.time);
    out.put(head + "\n");
  } else {
    std::string h = fmt::format("ITEM: TIMESTEP\n{}\n", m.timestep);
    if (!m.units.empty()) h = fmt::format("ITEM: UNITS\n{}\n", m.units) + h;
    h += fmt::format("ITEM: NUMBER OF ATOMS\n{}\n", m.atoms);
    out.put(h);
    std::string bounds = lammps_box_bounds(m.box);
    out.put(bounds);
    // a scalar named "type" (kept from the input) is the type column
    std::string cols = type_column ? "ITEM: ATOMS id type element x y z" : "ITEM: ATOMS id element x y z";
    for (const auto& s : m.scalar_names) cols += " " + s;
    out.put(cols + "\n");
  }
  fmt::memory_buffer buf;
  for (size_t i = 0; i < store.bricks().size(); ++i) {
    read_brick(i, b);
    buf.clear();
    for (size_t k = 0; k < b.size(); ++k) atom_line(buf, b, k, m.species, xyz, type_column);
    out.put({buf.data(), buf.size()});
    prog.update(done += b.size());
  }
  out.commit();
  prog.finish();
}

}  // namespace mvis
