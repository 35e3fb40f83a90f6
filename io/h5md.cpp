#include "io/h5md.h"

#include <fmt/format.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <numeric>

#include "io/error.h"
#include "io/h5.h"
#include "io/species.h"
#include "io/text_numbers.h"

namespace mvis {

using h5::Id;

bool is_h5md(const std::string& path) {
  if (!Store::is_hdf5(path)) return false;
  h5::Lock lock;
  hid_t f = h5::fopen_contained(path);
  if (f < 0) return false;
  Id file(f);
  return h5::exists(file, "/h5md") && h5::exists(file, "/particles");
}

namespace {

/// One H5MD element: a dataset [N, k] (time-independent) or a group with
/// value [T, N, k].
struct Element {
  std::string name;
  Id dset;
  bool timed = false;
  hsize_t frames = 1, n = 0, comps = 1;
};

bool open_element(hid_t group, const std::string& name, Element& e) {
  if (H5Lexists(group, name.c_str(), H5P_DEFAULT) <= 0) return false;
  H5O_info_t info{};
  if (H5Oget_info_by_name(group, name.c_str(), &info, H5P_DEFAULT) < 0) return false;
  e.name = name;
  if (info.type == H5O_TYPE_GROUP) {
    const std::string v = name + "/value";
    if (H5Lexists(group, v.c_str(), H5P_DEFAULT) <= 0) return false;
    e.dset = h5::open_dataset(group, v);
    e.timed = true;
  } else if (info.type == H5O_TYPE_DATASET) {
    e.dset = h5::open_dataset(group, name);
  } else {
    return false;
  }
  Id s = h5::check(H5Dget_space(e.dset), "H5Dget_space");
  const int nd = H5Sget_simple_extent_ndims(s);
  hsize_t d[3] = {0, 0, 0};
  if (nd < 1 || nd > 3) return false;
  H5Sget_simple_extent_dims(s, d, nullptr);
  if (e.timed) {
    if (nd < 2) return false;
    e.frames = d[0];
    e.n = d[1];
    e.comps = nd == 3 ? d[2] : 1;
  } else {
    if (nd > 2) return false;
    e.n = d[0];
    e.comps = nd == 2 ? d[1] : 1;
  }
  return true;
}

/// Rows [start, start+count) of frame f, as doubles or int64.
void read_rows(const Element& e, hsize_t f, hsize_t start, hsize_t count, hid_t memtype, void* out,
               const std::string& path) {
  Id fs = h5::check(H5Dget_space(e.dset), "H5Dget_space");
  hsize_t off[3], cnt[3];
  int nd = 0;
  if (e.timed) {
    off[nd] = f;
    cnt[nd++] = 1;
  }
  off[nd] = start;
  cnt[nd++] = count;
  if (H5Sget_simple_extent_ndims(fs) > nd) {
    off[nd] = 0;
    cnt[nd++] = e.comps;
  }
  h5::check(H5Sselect_hyperslab(fs, H5S_SELECT_SET, off, nullptr, cnt, nullptr), "select");
  hsize_t mdim = count * e.comps;
  Id ms = h5::check(H5Screate_simple(1, &mdim, nullptr), "H5Screate_simple");
  h5::check_readable(e.dset, fs, e.name);
  herr_t err = -1;
  h5::contain(path, e.name, [&] { err = H5Dread(e.dset, memtype, ms, fs, H5P_DEFAULT, out); });
  if (err < 0)
    throw InputError(fmt::format("{}: element '{}': read of atoms {}..{} failed (corrupt file?)", path, e.name, start,
                                 start + count));
}

}  // namespace

struct H5mdReader::Impl {
  std::string path;
  Id file, group;
  SampleHeader header;
  SpeciesTable species;
  std::vector<std::string> species_names;  ///< from /mvis/species/name when present
  Element pos, spec, id;
  bool has_species = false, has_id = false;
  std::vector<Element> scalars;  ///< each with its component count
  hsize_t frame = 0;
  uint64_t chunk = 1u << 20, size = 0;
  std::vector<std::string> type_names;
  bool atomic_numbers = false;  ///< species are atomic numbers (ZnH5MD, as ASE's Atoms.numbers)
  double radius_scale = 1;      ///< covalent radii (Å) into the position unit
};

H5mdReader::H5mdReader(const std::string& path, const ReadOptions& opt, uint64_t chunk_atoms)
    : impl_(std::make_unique<Impl>()) {
  Impl& s = *impl_;
  s.path = path;
  s.chunk = std::max<uint64_t>(1, chunk_atoms);
  s.type_names = opt.type_names;
  h5::Lock lock;
  hid_t f = h5::fopen_contained(path);
  if (f < 0) throw InputError(fmt::format("{}: cannot open as HDF5 (corrupt or truncated?)", path));
  s.file = Id(f);
  {
    FILE* fp = std::fopen(path.c_str(), "rb");
    if (fp) {
      std::fseek(fp, 0, SEEK_END);
      s.size = static_cast<uint64_t>(std::ftell(fp));
      std::fclose(fp);
    }
  }
  if (!h5::exists(s.file, "/particles")) throw InputError(fmt::format("{}: no /particles group (not H5MD)", path));
  Id particles = h5::open_group(s.file, "particles");
  std::string gname = "all";
  if (H5Lexists(particles, "all", H5P_DEFAULT) <= 0) {
    char name[256] = {};
    if (H5Lget_name_by_idx(particles, ".", H5_INDEX_NAME, H5_ITER_INC, 0, name, sizeof name, H5P_DEFAULT) < 0)
      throw InputError(fmt::format("{}: /particles holds no group", path));
    gname = name;
  }
  s.group = h5::open_group(particles, gname);
  const std::string where = fmt::format("{}: /particles/{}", path, gname);
  if (!open_element(s.group, "position", s.pos) || s.pos.comps != 3)
    throw InputError(fmt::format("{}/position is missing or not [N, 3]", where));
  const hsize_t n = s.pos.n;
  if (s.pos.timed) {
    const int64_t fr = opt.frame < 0 ? static_cast<int64_t>(s.pos.frames) - 1 : opt.frame;
    if (fr < 0 || static_cast<hsize_t>(fr) >= s.pos.frames)
      throw InputError(fmt::format("{}: has {} frame(s); frame {} does not exist", path, s.pos.frames, opt.frame));
    s.frame = static_cast<hsize_t>(fr);
    // step/time of the frame
    if (H5Lexists(s.group, "position/step", H5P_DEFAULT) > 0) {
      auto steps = h5::read_all<int64_t>(s.group, "position/step", H5T_NATIVE_INT64);
      if (s.frame < steps.size()) s.header.timestep = steps[s.frame];
    }
    if (H5Lexists(s.group, "position/time", H5P_DEFAULT) > 0) {
      auto times = h5::read_all<double>(s.group, "position/time", H5T_NATIVE_DOUBLE);
      if (s.frame < times.size()) {
        s.header.time = times[s.frame];
        s.header.has_time = true;
      }
    }
  } else if (opt.frame > 0) {
    throw InputError(fmt::format("{}: has 1 frame; frame {} does not exist", path, opt.frame));
  }
  // H5MD's unit attribute on the position data: nm is kept and recorded
  // (units "nm"), so every length mvis reports says nm.
  if (h5::has_attr(s.pos.dset, "unit")) {
    const std::string u(trim(h5::read_attr_string(s.pos.dset, "unit")));
    if (u == "nm") {
      s.header.units = "nm";
      s.radius_scale = 1 / angstrom_per_unit("nm");
    } else if (u != "A" && u != "Angstrom" && u != "angstrom" && u != "\u00c5" && !u.empty()) {
      throw InputError(fmt::format("{}/position: unit '{}' is not a length mvis knows (nm, A, Angstrom)", where, u));
    }
  }
  auto same_shape = [&](Element& e) {
    if (e.n != n) throw InputError(fmt::format("{}/{} has {} atoms, position has {}", where, e.name, e.n, n));
    if (e.timed && s.frame >= e.frames)
      throw InputError(fmt::format("{}/{} has no frame {}", where, e.name, s.frame));
  };
  s.has_species = open_element(s.group, "species", s.spec);
  if (s.has_species) same_shape(s.spec);
  s.has_id = open_element(s.group, "id", s.id);
  if (s.has_id) same_shape(s.id);
  // Other per-atom elements become scalars.
  {
    H5G_info_t gi{};
    H5Gget_info(s.group, &gi);
    for (hsize_t i = 0; i < gi.nlinks; ++i) {
      char name[256] = {};
      H5Lget_name_by_idx(s.group, ".", H5_INDEX_NAME, H5_ITER_INC, i, name, sizeof name, H5P_DEFAULT);
      const std::string nm = name;
      if (nm == "position" || nm == "species" || nm == "id" || nm == "box") continue;
      Element e;
      if (!open_element(s.group, nm, e) || e.n != n || (e.timed && s.frame >= e.frames)) continue;
      Id t = h5::check(H5Dget_type(e.dset), "H5Dget_type");
      const H5T_class_t c = H5Tget_class(t);
      if (c != H5T_INTEGER && c != H5T_FLOAT) continue;
      static const char* const kAxes[] = {"x", "y", "z"};
      for (hsize_t k = 0; k < e.comps; ++k)
        s.header.scalar_names.push_back(e.comps == 1 ? nm
                                        : e.comps == 3 ? fmt::format("{}_{}", nm, kAxes[k])
                                                       : fmt::format("{}_{}", nm, k));
      s.scalars.push_back(std::move(e));
    }
  }
  // mvis stores and exports keep their scalars and species names under /mvis
  if (h5::exists(s.file, "/mvis/scalar_names")) {
    Id mv = h5::open_group(s.file, "mvis");
    for (const auto& nm : h5::read_strings(mv, "scalar_names")) {
      Element e;
      Id sc = h5::open_group(mv, "scalars");
      if (!open_element(sc, nm, e) || e.n != n) continue;
      s.header.scalar_names.push_back(nm);
      s.scalars.push_back(std::move(e));
    }
  }
  if (h5::exists(s.file, "/mvis/species/name")) s.species_names = h5::read_strings(s.file, "/mvis/species/name");
  // What the species numbers mean: names in /mvis (mvis files), atomic
  // numbers (ZnH5MD writes ASE's Atoms.numbers), else LAMMPS-like types
  // that --types names. --types applies only to the last.
  if (h5::exists(s.file, "/h5md/creator")) {
    Id cr = h5::open_group(s.file, "/h5md/creator");
    if (h5::has_attr(cr, "name")) {
      std::string c = h5::read_attr_string(cr, "name");
      std::transform(c.begin(), c.end(), c.begin(), [](unsigned char ch) { return static_cast<char>(std::tolower(ch)); });
      s.atomic_numbers = c == "znh5md" && s.species_names.empty();
    }
  }
  if (!s.type_names.empty() && s.has_species && !s.species_names.empty())
    throw InputError(fmt::format("{}: the file names its species (/mvis/species/name); --types does not apply", path));
  if (!s.type_names.empty() && s.has_species && s.atomic_numbers)
    throw InputError(fmt::format("{}: {}/species holds atomic numbers (written by ZnH5MD), which name the elements; "
                                 "--types does not apply",
                                 path, where.substr(path.size() + 2)));
  if (!s.type_names.empty() && !s.has_species)
    throw InputError(fmt::format("{}/species is missing: --types has no types to name", where));
  // Box: edges as [3] (orthogonal), [3, 3], or timed; boundary attribute.
  Box box;
  if (h5::exists(s.group, "box")) {
    Id bg = h5::open_group(s.group, "box");
    if (h5::has_attr(bg, "boundary")) {
      // Fixed-length strings (mvis, LAMMPS) or variable-length UTF-8 ones
      // (h5py: MDAnalysis, ZnH5MD); a boundary that cannot be read is an
      // error, not a silent "none".
      hid_t ah = H5Aopen(bg, "boundary", H5P_DEFAULT);
      Id a(ah);
      Id t = h5::check(H5Aget_type(a), "H5Aget_type");
      Id sp = h5::check(H5Aget_space(a), "H5Aget_space");
      hsize_t cnt = 0;
      const bool one_dim = H5Sget_simple_extent_ndims(sp) == 1;
      if (one_dim) H5Sget_simple_extent_dims(sp, &cnt, nullptr);
      if (H5Tget_class(t) != H5T_STRING || !one_dim || cnt != 3)
        throw InputError(fmt::format("{}/box: attribute 'boundary' is not 3 strings", where));
      std::string v[3];
      bool ok = false;
      if (H5Tis_variable_str(t) > 0) {
        char* c[3] = {};
        Id mt = h5::check(H5Tcopy(H5T_C_S1), "H5Tcopy");
        H5Tset_size(mt, H5T_VARIABLE);
        H5Tset_cset(mt, H5Tget_cset(t));  // HDF5 converts no character sets
        ok = H5Aread(a, mt, c) >= 0;
        for (int k = 0; ok && k < 3; ++k) v[k] = c[k] ? c[k] : "";
        if (ok) H5Dvlen_reclaim(mt, sp, H5P_DEFAULT, c);
      } else {
        const size_t len = H5Tget_size(t);
        std::string buf(len * 3, '\0');
        ok = H5Aread(a, t, buf.data()) >= 0;
        for (int k = 0; ok && k < 3; ++k) v[k] = std::string(buf.data() + k * len, len).c_str();
      }
      if (!ok) throw InputError(fmt::format("{}/box: attribute 'boundary' cannot be read", where));
      for (int k = 0; k < 3; ++k) {
        const std::string b(trim(v[k]));
        if (b != "periodic" && b != "none")
          throw InputError(fmt::format("{}/box: boundary '{}' along {} is neither 'periodic' nor 'none'", where, v[k],
                                       "xyz"[k]));
        box.periodic[k] = b == "periodic";
      }
    }
    Element edges;
    if (open_element(bg, "edges", edges)) {
      const hsize_t fr = edges.timed ? std::min(s.frame, edges.frames - 1) : 0;
      std::vector<double> v(edges.n * edges.comps);
      read_rows(edges, fr, 0, edges.n, H5T_NATIVE_DOUBLE, v.data(), path);
      if (v.size() == 3) box.edges = {{{v[0], 0, 0}, {0, v[1], 0}, {0, 0, v[2]}}};
      else if (v.size() == 9) box.edges = {{{v[0], v[1], v[2]}, {v[3], v[4], v[5]}, {v[6], v[7], v[8]}}};
      else throw InputError(fmt::format("{}/box/edges is neither [3] nor [3, 3]", where));
      box.defined = box.volume() > 0;
    }
  }
  if (h5::exists(s.file, "/mvis/box/origin")) {
    auto o = h5::read_all<double>(s.file, "/mvis/box/origin", H5T_NATIVE_DOUBLE);
    if (o.size() == 3) box.origin = {o[0], o[1], o[2]};
  }
  s.header.box = box;
  s.header.atoms = n;
}

H5mdReader::~H5mdReader() {
  h5::Lock lock;
  impl_.reset();
}

const std::string& H5mdReader::path() const { return impl_->path; }
const SampleHeader& H5mdReader::header() const { return impl_->header; }
const SpeciesTable& H5mdReader::species() const { return impl_->species; }
uint64_t H5mdReader::disk_offset() const { return impl_->size; }
uint64_t H5mdReader::file_size() const { return impl_->size; }
std::string H5mdReader::atom_location(uint64_t i) const {
  return fmt::format("{}: /particles atom {} (0-based)", impl_->path, i);
}

void H5mdReader::stream(const AtomSink& sink) {
  Impl& s = *impl_;
  const uint64_t n = s.header.atoms;
  AtomBatch b;
  b.scalar_names = s.header.scalar_names;
  std::vector<int64_t> raw_species;
  std::vector<double> tmp;
  std::vector<int32_t> key_of;  // raw species value -> index (dense for small values)
  for (uint64_t start = 0; start < n; start += s.chunk) {
    const uint64_t m = std::min<uint64_t>(s.chunk, n - start);
    {
      h5::Lock lock;
      b.position.resize(3 * m);
      read_rows(s.pos, s.frame, start, m, H5T_NATIVE_DOUBLE, b.position.data(), s.path);
      b.id.resize(m);
      if (s.has_id) read_rows(s.id, s.id.timed ? s.frame : 0, start, m, H5T_NATIVE_INT64, b.id.data(), s.path);
      else std::iota(b.id.begin(), b.id.end(), static_cast<int64_t>(start) + 1);
      raw_species.assign(m, 1);
      if (s.has_species)
        read_rows(s.spec, s.spec.timed ? s.frame : 0, start, m, H5T_NATIVE_INT64, raw_species.data(), s.path);
      b.scalars.clear();
      for (const auto& e : s.scalars) {
        tmp.resize(m * e.comps);
        read_rows(e, e.timed ? s.frame : 0, start, m, H5T_NATIVE_DOUBLE, tmp.data(), s.path);
        for (hsize_t k = 0; k < e.comps; ++k) {
          std::vector<double> col(m);
          for (uint64_t i = 0; i < m; ++i) col[i] = tmp[i * e.comps + k];
          b.scalars.push_back(std::move(col));
        }
      }
    }
    for (size_t i = 0; i < 3 * m; ++i)
      if (!std::isfinite(b.position[i]))
        throw InputError(fmt::format("{}: position of atom {} is not finite", s.path, start + i / 3));
    b.species.resize(m);
    for (uint64_t i = 0; i < m; ++i) {
      const int64_t v = raw_species[i];
      std::string name;
      if (!s.species_names.empty()) {
        // mvis files: species are indices into /mvis/species/name
        if (v < 0 || static_cast<size_t>(v) >= s.species_names.size())
          throw InputError(fmt::format("{}: species {} of atom {} is not in /mvis/species", s.path, v, start + i));
        name = s.species_names[static_cast<size_t>(v)];
      } else if (s.atomic_numbers) {
        const auto& el = elements();
        if (v < 1 || static_cast<size_t>(v) > el.size())
          throw InputError(fmt::format("{}: species {} of atom {} is not an atomic number mvis knows (1-{})", s.path, v,
                                       start + i, el.size()));
        name = el[static_cast<size_t>(v) - 1].symbol;
      } else if (!s.type_names.empty()) {
        if (v < 1 || static_cast<size_t>(v) > s.type_names.size())
          throw InputError(fmt::format("{}: species {} of atom {} has no name in --types ({} given)", s.path, v,
                                       start + i, s.type_names.size()));
        name = s.type_names[static_cast<size_t>(v) - 1];
      } else {
        name = fmt::format("type{}", v);
      }
      // mvis files hold names as they were made ("CO" is an ion, not cobalt)
      const size_t before = s.species.size();
      b.species[i] = s.species_names.empty() ? s.species.intern(name) : s.species.intern_exact(name);
      if (s.species.size() > before) s.species.at(s.species.size() - 1).radius *= s.radius_scale;
    }
    sink(b, start);
  }
}

std::vector<int32_t> H5mdReader::final_species_order(SpeciesTable& final_table) const {
  return identity_species_order(impl_->species, final_table);
}

}  // namespace mvis
