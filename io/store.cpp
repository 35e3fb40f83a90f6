#include "io/store.h"

#include <fmt/format.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <fstream>

#include "io/error.h"
#include "io/chunk_read.h"
#include "io/h5.h"
#include "io/lock.h"
#include "io/stage.h"
#include "io/temp_files.h"

#include <libdeflate.h>
#include <zlib.h>

#include <filesystem>

namespace mvis {

using h5::Id;

const char* to_string(StageStatus s) {
  switch (s) {
    case StageStatus::Absent: return "absent";
    case StageStatus::Partial: return "partial";
    case StageStatus::Done: return "done";
  }
  return "absent";
}

namespace {
constexpr const char* kFormat = "mvis-store";
/// 2: stage results in STORE.d/ stage files behind external links, and a
/// store id (version 1 kept them inside the store).
constexpr int64_t kFormatVersion = 2;

bool file_exists(const std::string& p) {
  struct stat st {};
  return ::stat(p.c_str(), &st) == 0;
}
}  // namespace

// ------------------------------------------------------------------ writer

struct StoreWriter::Impl {
  std::string path, tmp, store_id;
  std::unique_ptr<FileLock> tmp_lock, lock;  ///< held until the store is renamed into place
  std::unique_ptr<TempFileGuard> guard;
  Id file;
  StoreMeta meta;
  size_t nbricks = 0;
  std::unique_ptr<h5::ChunkedWriter> pos, species, id;
  std::vector<std::unique_ptr<h5::ChunkedWriter>> scalars;
  std::vector<BrickInfo> bricks;
  bool committed = false;
  std::vector<h5::ChunkedWriter*> writers() const {
    std::vector<h5::ChunkedWriter*> w{pos.get(), species.get(), id.get()};
    for (const auto& x : scalars) w.push_back(x.get());
    return w;
  }
};

StoreWriter::StoreWriter(const std::string& path, bool force, const StoreMeta& meta, size_t nbricks)
    : impl_(std::make_unique<Impl>()) {
  h5::Lock lock;
  Impl& s = *impl_;
  s.path = path;
  s.tmp = path + ".tmp";
  s.meta = meta;
  s.nbricks = nbricks;
  if (file_exists(path) && !force)
    throw UsageError(fmt::format("{}: exists; pass --force to overwrite it", path));
  // Before the temporary file is touched: a second import of the same
  // store must not truncate the first one's.
  s.tmp_lock = std::make_unique<FileLock>(s.tmp, FileLock::Mode::Exclusive, "import", true);
  s.guard = std::make_unique<TempFileGuard>(s.tmp);
  if (file_exists(path)) s.lock = std::make_unique<FileLock>(path, FileLock::Mode::Exclusive, "import --force");
  hid_t f = H5Fcreate(s.tmp.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
  if (f < 0)
    throw IoError(fmt::format("{}: cannot create the store (directory missing or not writable?)", s.tmp));
  s.file = Id(f);
  try {
    create_layout();
  } catch (const IoError& e) {
    s.file.reset();
    std::remove(s.tmp.c_str());
    throw IoError(fmt::format("{}: {}", s.tmp, e.what()));
  }
}

void StoreWriter::create_layout() {
  Impl& s = *impl_;
  const StoreMeta& meta = s.meta;

  // H5MD header so other tools can read the atoms.
  {
    Id g = h5::create_group(s.file, "h5md");
    h5::write_attr(g, "version", std::vector<int32_t>{1, 1});
    Id a = h5::create_group(g, "author");
    h5::write_attr(a, "name", std::string("mvis"));
    Id c = h5::create_group(g, "creator");
    h5::write_attr(c, "name", std::string("mvis"));
    h5::write_attr(c, "version", std::string(MVIS_VERSION));
  }
  Id particles = h5::create_group(s.file, "particles");
  Id all = h5::create_group(particles, "all");
  {
    Id box = h5::create_group(all, "box");
    h5::write_attr(box, "dimension", int64_t{3});
    std::vector<std::string> boundary;
    for (int a = 0; a < 3; ++a) boundary.push_back(meta.box.periodic[a] ? "periodic" : "none");
    h5::write_attr(box, "boundary", boundary);
    double e[9];
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) e[3 * i + j] = meta.box.edges[i][j];
    h5::write_small(box, "edges", H5T_NATIVE_DOUBLE, {3, 3}, e);
  }
  const hsize_t n = meta.atoms;
  s.pos = std::make_unique<h5::ChunkedWriter>(all, "position", H5T_NATIVE_DOUBLE, 8, n, 3, kAtomChunkRows,
                                              meta.compress_positions);
  s.species = std::make_unique<h5::ChunkedWriter>(all, "species", H5T_NATIVE_INT32, 4, n, 1, kAtomChunkRows);
  s.id = std::make_unique<h5::ChunkedWriter>(all, "id", H5T_NATIVE_INT64, 8, n, 1, kAtomChunkRows);

  Id mv = h5::create_group(s.file, "mvis");
  h5::write_attr(mv, "format", std::string(kFormat));
  h5::write_attr(mv, "format_version", kFormatVersion);
  h5::write_attr(mv, "source", meta.source);
  h5::write_attr(mv, "params", meta.params_json);
  h5::write_attr(mv, "timestep", meta.timestep);
  h5::write_attr(mv, "time", meta.time);
  h5::write_attr(mv, "has_time", int64_t{meta.has_time});
  h5::write_attr(mv, "units", meta.units);
  h5::write_attr(mv, "atoms", static_cast<int64_t>(meta.atoms));
  {
    Id box = h5::create_group(mv, "box");
    h5::write_small(box, "origin", H5T_NATIVE_DOUBLE, {3}, meta.box.origin.data());
    double e[9];
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) e[3 * i + j] = meta.box.edges[i][j];
    h5::write_small(box, "edges", H5T_NATIVE_DOUBLE, {3, 3}, e);
    int32_t p[3] = {meta.box.periodic[0], meta.box.periodic[1], meta.box.periodic[2]};
    h5::write_small(box, "periodic", H5T_NATIVE_INT32, {3}, p);
    h5::write_attr(box, "defined", int64_t{meta.box.defined});
  }
  {
    Id sp = h5::create_group(mv, "species");
    std::vector<std::string> names;
    std::vector<double> radius;
    std::vector<float> color;
    std::vector<int32_t> z;
    for (const auto& x : meta.species.all()) {
      names.push_back(x.name);
      radius.push_back(x.radius);
      color.insert(color.end(), x.color.begin(), x.color.end());
      z.push_back(x.z);
    }
    const hsize_t k = names.size();
    h5::write_strings(sp, "name", names);
    h5::write_small(sp, "radius", H5T_NATIVE_DOUBLE, {k}, radius.data());
    h5::write_small(sp, "color", H5T_NATIVE_FLOAT, {k, 3}, color.data());
    h5::write_small(sp, "z", H5T_NATIVE_INT32, {k}, z.data());
  }
  if (meta.crystal) {
    const CrystalSpec& c = *meta.crystal;
    Id cg = h5::create_group(mv, "crystal");
    h5::write_attr(cg, "name", c.name);
    h5::write_attr(cg, "orientation_auto", int64_t{meta.crystal_orientation_auto});
    double p[9], o[9];
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) {
        p[3 * i + j] = c.primitive[i][j];
        o[3 * i + j] = c.orientation[i][j];
      }
    h5::write_small(cg, "primitive", H5T_NATIVE_DOUBLE, {3, 3}, p);
    h5::write_small(cg, "orientation", H5T_NATIVE_DOUBLE, {3, 3}, o);
    h5::write_small(cg, "origin", H5T_NATIVE_DOUBLE, {3}, c.origin.data());
    std::vector<std::string> sp;
    std::vector<double> fr;
    for (const auto& b : c.basis) {
      sp.push_back(b.species);
      fr.insert(fr.end(), b.fractional.begin(), b.fractional.end());
    }
    h5::write_strings(cg, "basis_species", sp);
    h5::write_small(cg, "basis_fractional", H5T_NATIVE_DOUBLE, {static_cast<hsize_t>(sp.size()), 3}, fr.data());
  }
  Id sc = h5::create_group(mv, "scalars");
  h5::write_strings(mv, "scalar_names", meta.scalar_names);  // keeps the input's column order
  for (const auto& name : meta.scalar_names)
    s.scalars.push_back(
        std::make_unique<h5::ChunkedWriter>(sc, name, H5T_NATIVE_DOUBLE, 8, n, 1, kAtomChunkRows));
}

StoreWriter::~StoreWriter() {
  if (!impl_->committed) {
    h5::Lock lock;
    impl_->pos.reset();
    impl_->species.reset();
    impl_->id.reset();
    impl_->scalars.clear();
    impl_->file.reset();
    std::remove(impl_->tmp.c_str());
  }
}

const std::string& StoreWriter::temp_path() const { return impl_->tmp; }

void StoreWriter::append_atoms(const AtomBatch& b, size_t begin, size_t n) {
  try {
    append_atoms_unchecked(b, begin, n);
  } catch (const IoError& e) {
    throw IoError(fmt::format("{}: {}", impl_->tmp, e.what()));
  }
}

void StoreWriter::append_atoms_unchecked(const AtomBatch& b, size_t begin, size_t n) {
  h5::Lock lock;
  Impl& s = *impl_;
  s.meta.species_count.resize(s.meta.species.size(), 0);
  for (size_t i = begin; i < begin + n; ++i) {
    const int32_t sp = b.species[i];
    if (sp < 0 || static_cast<size_t>(sp) >= s.meta.species_count.size())
      throw InternalError(fmt::format("store: species index {} out of range", sp));
    ++s.meta.species_count[sp];
  }
  // Feed the writers a few chunks at a time so the pending copies stay small.
  const size_t step = 8 * kAtomChunkRows;
  for (size_t done = 0; done < n; done += step) {
    const size_t m = std::min(step, n - done), at = begin + done;
    s.pos->append(b.position.data() + 3 * at, m);
    s.species->append(b.species.data() + at, m);
    s.id->append(b.id.data() + at, m);
    for (size_t k = 0; k < s.scalars.size(); ++k) s.scalars[k]->append(b.scalars[k].data() + at, m);
    h5::ChunkedWriter::write_group(s.writers(), s.pos->ready());
  }
}

void StoreWriter::set_bounds(const Bounds3& bounds) { impl_->meta.bounds = bounds; }

void StoreWriter::set_bricks(const std::vector<BrickInfo>& bricks) {
  if (bricks.size() != impl_->nbricks)
    throw InternalError(fmt::format("store: {} bricks announced, {} given", impl_->nbricks, bricks.size()));
  impl_->bricks = bricks;
}

void StoreWriter::commit() {
  try {
    commit_unchecked();
  } catch (const IoError& e) {
    const std::string msg = e.what();
    if (msg.rfind(impl_->tmp, 0) == 0 || msg.rfind(impl_->path, 0) == 0) throw;
    throw IoError(fmt::format("{}: {}", impl_->tmp, msg));
  }
}

void StoreWriter::commit_unchecked() {
  h5::Lock lock;
  Impl& s = *impl_;
  for (auto* w : s.writers()) w->finish();
  h5::ChunkedWriter::write_group(s.writers(), s.pos->ready());
  for (auto* w : s.writers()) w->close();
  const hsize_t nb = s.bricks.size();
  {
    Id mv = h5::open_group(s.file, "mvis");
    Id g = h5::create_group(mv, "bricks");
    std::vector<double> lo, hi, alo, ahi;
    std::vector<uint64_t> off, cnt;
    for (const auto& b : s.bricks) {
      lo.insert(lo.end(), b.region.lo.begin(), b.region.lo.end());
      hi.insert(hi.end(), b.region.hi.begin(), b.region.hi.end());
      alo.insert(alo.end(), b.atoms.lo.begin(), b.atoms.lo.end());
      ahi.insert(ahi.end(), b.atoms.hi.begin(), b.atoms.hi.end());
      off.push_back(b.offset);
      cnt.push_back(b.count);
    }
    h5::write_small(g, "lo", H5T_NATIVE_DOUBLE, {nb, 3}, lo.data());
    h5::write_small(g, "hi", H5T_NATIVE_DOUBLE, {nb, 3}, hi.data());
    h5::write_small(g, "atom_lo", H5T_NATIVE_DOUBLE, {nb, 3}, alo.data());
    h5::write_small(g, "atom_hi", H5T_NATIVE_DOUBLE, {nb, 3}, ahi.data());
    h5::write_small(g, "offset", H5T_NATIVE_UINT64, {nb}, off.data());
    h5::write_small(g, "count", H5T_NATIVE_UINT64, {nb}, cnt.data());
    const double bd[6] = {s.meta.bounds.lo[0], s.meta.bounds.lo[1], s.meta.bounds.lo[2],
                          s.meta.bounds.hi[0], s.meta.bounds.hi[1], s.meta.bounds.hi[2]};
    h5::write_small(mv, "bounds", H5T_NATIVE_DOUBLE, {2, 3}, bd);
    s.meta.species_count.resize(s.meta.species.size(), 0);
    Id sp = h5::open_group(mv, "species");
    h5::write_small(sp, "count", H5T_NATIVE_UINT64, {s.meta.species_count.size()},
                    s.meta.species_count.data());
    Id st = h5::create_group(mv, "stages");
    Id imp = h5::create_group(st, "import");
    std::vector<uint8_t> done(nb, 1);
    h5::write_small(imp, "status", H5T_NATIVE_UINT8, {nb}, done.data());
    // The stage files, by external link (dangling until a stage runs),
    // named relative to the store's folder, where HDF5 looks first.
    const std::string base = std::filesystem::path(s.path).filename().string();
    for (const StageLink& l : stage_links())
      h5::check(H5Lcreate_external(fmt::format("{}.d/{}.h5", base, l.file).c_str(), l.object, s.file, l.link,
                                   H5P_DEFAULT, H5P_DEFAULT),
                std::string("link ") + l.link);
    // The id: checksums of the atom datasets (as written, chunk by chunk)
    // and of the brick table and the import parameters.
    std::string sums;
    for (auto* w : s.writers()) sums += fmt::format("{:08x}", w->crc());
    uint32_t table = libdeflate_crc32(0, s.meta.params_json.data(), s.meta.params_json.size());
    for (const auto* v : {&lo, &hi, &alo, &ahi}) table = libdeflate_crc32(table, v->data(), v->size() * sizeof(double));
    for (const auto* v : {&off, &cnt}) table = libdeflate_crc32(table, v->data(), v->size() * sizeof(uint64_t));
    s.store_id = fmt::format("{}-{:08x}-{:08x}", s.meta.atoms, libdeflate_crc32(0, sums.data(), sums.size()), table);
    h5::write_attr(mv, "store_id", s.store_id);
  }
  s.pos.reset();
  s.species.reset();
  s.id.reset();
  s.scalars.clear();
  if (H5Fflush(s.file, H5F_SCOPE_GLOBAL) < 0)
    throw IoError(fmt::format("{}: flushing the store failed (disk full?)", s.tmp));
  const hid_t f = s.file.release();
  if (H5Fclose(f) < 0) {
    std::remove(s.tmp.c_str());
    throw IoError(fmt::format("{}: closing the store failed (disk full?)", s.tmp));
  }
  if (std::rename(s.tmp.c_str(), s.path.c_str()) != 0)
    throw IoError(fmt::format("{}: cannot rename {} into place: {}", s.path, s.tmp, std::strerror(errno)));
  s.committed = true;
  remove_stale_stage_files(s.path, s.store_id);
}

namespace {
/// A stage file made for the store with this id (a file left by a store
/// imported over at the same path is not).
bool stage_file_of(hid_t file, const std::string& id) {
  return h5::has_attr(file, "store_id") && h5::read_attr_string(file, "store_id") == id;
}
}  // namespace

void remove_stale_stage_files(const std::string& store_path, const std::string& id) {
  std::error_code ec;
  const std::string dir = stage_dir(store_path);
  if (!std::filesystem::is_directory(dir, ec)) return;
  std::vector<std::string> stale;
  for (const auto& e : std::filesystem::directory_iterator(dir, ec)) {
    const std::string p = e.path().string();
    if (e.path().extension() != ".h5") {
      if (e.path().extension() == ".tmp") stale.push_back(p);
      continue;
    }
    h5::Lock lock;
    hid_t f = h5::fopen_contained(p);
    // a file the disk cannot read now is not stale: it may be the user's
    // only copy of a stage, and the next run reports the read error
    if (f < 0 && !h5::os_failure().empty()) continue;
    try {
      if (f < 0 || !stage_file_of(Id(f), id)) stale.push_back(p);
    } catch (const IoError&) {
    }
  }
  for (const auto& p : stale) std::filesystem::remove(p, ec);
}

// ------------------------------------------------------------------ reader

struct Store::Impl {
  std::string path, store_id;
  Id file;
  mutable std::map<std::string, Id> stage_files;  ///< opened on first use
  StoreMeta meta;
  std::vector<BrickInfo> bricks;
  Id pos, species, id;
  std::vector<Id> scalars;
};

Store::Store() : impl_(std::make_unique<Impl>()) {}
Store::~Store() {
  h5::Lock lock;
  impl_->stage_files.clear();
  impl_.reset();
}

bool Store::is_hdf5(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  char sig[8] = {};
  f.read(sig, 8);
  return f.gcount() == 8 && std::memcmp(sig, "\x89HDF\r\n\x1a\n", 8) == 0;
}

namespace {
/// H5Fopen read-only: IoError when the disk failed the read, InputError
/// when the file is no HDF5 file HDF5 can open.
Id open_read_only(const std::string& path) {
  const hid_t f = h5::fopen_contained(path);
  if (f >= 0) return Id(f);
  if (const std::string cause = h5::os_failure(); !cause.empty())
    throw IoError(fmt::format("{}: cannot be read: {}", path, cause));
  throw InputError(fmt::format("{}: cannot open as HDF5 (corrupt or truncated?)", path));
}
}  // namespace

bool Store::is_store(const std::string& path) {
  if (!is_hdf5(path)) return false;
  h5::Lock lock;
  hid_t f = h5::fopen_contained(path);
  if (f < 0) return true;  // let open() report what is wrong with it
  Id file(f);
  return h5::exists(file, "/mvis");
}

std::unique_ptr<Store> Store::open(const std::string& path) {
  h5::init();
  if (!file_exists(path)) throw IoError(fmt::format("{}: no such file", path));
  if (::access(path.c_str(), R_OK) != 0) throw IoError(fmt::format("{}: not readable", path));
  if (!is_hdf5(path)) throw InputError(fmt::format("{}: not an HDF5 file (not an mvis store)", path));
  h5::Lock lock;
  std::unique_ptr<Store> st(new Store);
  Impl& s = *st->impl_;
  s.path = path;
  s.file = open_read_only(path);
  try {
    if (!h5::exists(s.file, "/mvis")) throw InputError("group '/mvis' is missing");
    Id mv = h5::open_group(s.file, "mvis");
    if (h5::read_attr_string(mv, "format") != kFormat) throw InputError("attribute 'format' is not mvis-store");
    const int64_t ver = h5::read_attr_int(mv, "format_version");
    if (ver != kFormatVersion)
      throw InputError(fmt::format("store format version {} (this mvis reads {}; import the input again)", ver,
                                   kFormatVersion));
    StoreMeta& m = s.meta;
    s.store_id = h5::read_attr_string(mv, "store_id");
    m.source = h5::read_attr_string(mv, "source");
    m.params_json = h5::read_attr_string(mv, "params");
    m.timestep = h5::read_attr_int(mv, "timestep");
    m.time = h5::read_attr_double(mv, "time");
    m.has_time = h5::read_attr_int(mv, "has_time") != 0;
    m.units = h5::read_attr_string(mv, "units");
    m.atoms = static_cast<uint64_t>(h5::read_attr_int(mv, "atoms"));
    {
      Id box = h5::open_group(mv, "box");
      auto o = h5::read_all<double>(box, "origin", H5T_NATIVE_DOUBLE);
      auto e = h5::read_all<double>(box, "edges", H5T_NATIVE_DOUBLE);
      auto p = h5::read_all<int32_t>(box, "periodic", H5T_NATIVE_INT32);
      if (o.size() != 3 || e.size() != 9 || p.size() != 3) throw InputError("dataset '/mvis/box' is malformed");
      for (int i = 0; i < 3; ++i) {
        m.box.origin[i] = o[i];
        m.box.periodic[i] = p[i] != 0;
        for (int j = 0; j < 3; ++j) m.box.edges[i][j] = e[3 * i + j];
      }
      m.box.defined = h5::read_attr_int(box, "defined") != 0;
      auto b = h5::read_all<double>(mv, "bounds", H5T_NATIVE_DOUBLE);
      if (b.size() != 6) throw InputError("dataset '/mvis/bounds' is malformed");
      m.bounds.lo = {b[0], b[1], b[2]};
      m.bounds.hi = {b[3], b[4], b[5]};
    }
    {
      Id sp = h5::open_group(mv, "species");
      auto names = h5::read_strings(sp, "name");
      auto radius = h5::read_all<double>(sp, "radius", H5T_NATIVE_DOUBLE);
      auto color = h5::read_all<float>(sp, "color", H5T_NATIVE_FLOAT);
      auto z = h5::read_all<int32_t>(sp, "z", H5T_NATIVE_INT32);
      m.species_count = h5::read_all<uint64_t>(sp, "count", H5T_NATIVE_UINT64);
      if (radius.size() != names.size() || color.size() != 3 * names.size() || z.size() != names.size() ||
          m.species_count.size() != names.size())
        throw InputError("datasets under '/mvis/species' disagree in length");
      for (size_t i = 0; i < names.size(); ++i) {
        Species x;
        x.name = names[i];
        x.radius = radius[i];
        x.color = {color[3 * i], color[3 * i + 1], color[3 * i + 2]};
        x.z = z[i];
        m.species.push_back(x);
      }
    }
    {
      Id sc = h5::open_group(mv, "scalars");
      m.scalar_names = h5::read_strings(mv, "scalar_names");
      for (const auto& n : m.scalar_names) s.scalars.push_back(h5::open_dataset(sc, n));
    }
    if (h5::exists(mv, "crystal")) {
      Id cg = h5::open_group(mv, "crystal");
      CrystalSpec c;
      c.name = h5::read_attr_string(cg, "name");
      m.crystal_orientation_auto = h5::read_attr_int(cg, "orientation_auto") != 0;
      auto p = h5::read_all<double>(cg, "primitive", H5T_NATIVE_DOUBLE);
      auto o = h5::read_all<double>(cg, "orientation", H5T_NATIVE_DOUBLE);
      auto org = h5::read_all<double>(cg, "origin", H5T_NATIVE_DOUBLE);
      auto sp = h5::read_strings(cg, "basis_species");
      auto fr = h5::read_all<double>(cg, "basis_fractional", H5T_NATIVE_DOUBLE);
      if (p.size() != 9 || o.size() != 9 || org.size() != 3 || fr.size() != 3 * sp.size())
        throw InputError("datasets under '/mvis/crystal' are malformed");
      for (int i = 0; i < 3; ++i) {
        c.origin[i] = org[i];
        for (int j = 0; j < 3; ++j) {
          c.primitive[i][j] = p[3 * i + j];
          c.orientation[i][j] = o[3 * i + j];
        }
      }
      for (size_t i = 0; i < sp.size(); ++i) c.basis.push_back({sp[i], {fr[3 * i], fr[3 * i + 1], fr[3 * i + 2]}});
      m.crystal = c;
    }
    {
      if (!h5::exists(mv, "bricks")) throw InputError("group '/mvis/bricks' is missing (import did not finish)");
      Id g = h5::open_group(mv, "bricks");
      auto lo = h5::read_all<double>(g, "lo", H5T_NATIVE_DOUBLE);
      auto hi = h5::read_all<double>(g, "hi", H5T_NATIVE_DOUBLE);
      auto alo = h5::read_all<double>(g, "atom_lo", H5T_NATIVE_DOUBLE);
      auto ahi = h5::read_all<double>(g, "atom_hi", H5T_NATIVE_DOUBLE);
      auto off = h5::read_all<uint64_t>(g, "offset", H5T_NATIVE_UINT64);
      auto cnt = h5::read_all<uint64_t>(g, "count", H5T_NATIVE_UINT64);
      const size_t nb = off.size();
      if (cnt.size() != nb || lo.size() != 3 * nb || hi.size() != 3 * nb || alo.size() != 3 * nb ||
          ahi.size() != 3 * nb)
        throw InputError("datasets under '/mvis/bricks' disagree in length");
      uint64_t expect = 0;
      for (size_t i = 0; i < nb; ++i) {
        BrickInfo b;
        for (int a = 0; a < 3; ++a) {
          b.region.lo[a] = lo[3 * i + a];
          b.region.hi[a] = hi[3 * i + a];
          b.atoms.lo[a] = alo[3 * i + a];
          b.atoms.hi[a] = ahi[3 * i + a];
        }
        b.offset = off[i];
        b.count = cnt[i];
        if (b.offset != expect) throw InputError(fmt::format("brick {}: offset {} breaks the atom order", i, b.offset));
        expect += b.count;
        s.bricks.push_back(b);
      }
      if (expect != m.atoms)
        throw InputError(fmt::format("brick table counts {} atoms, the store holds {}", expect, m.atoms));
    }
    Id all = h5::open_group(s.file, "particles/all");
    s.pos = h5::open_dataset(all, "position");
    s.species = h5::open_dataset(all, "species");
    s.id = h5::open_dataset(all, "id");
  } catch (const InputError& e) {
    throw InputError(fmt::format("{}: not a valid mvis store: {}", path, e.what()));
  }
  return st;
}

const std::string& Store::path() const { return impl_->path; }
const std::string& Store::id() const { return impl_->store_id; }

int64_t Store::stage_file(const std::string& file) const {
  h5::Lock lock;
  auto& files = impl_->stage_files;
  auto it = files.find(file);
  if (it != files.end()) return it->second.get();
  Id handle;
  const std::string p = stage_path(impl_->path, file);
  struct stat st {};
  if (::stat(p.c_str(), &st) == 0) {
    Id opened = open_read_only(p);
    if (stage_file_of(opened, impl_->store_id)) handle = std::move(opened);
  }
  const int64_t h = handle.get();
  files[file] = std::move(handle);
  return h;
}

void Store::forget_stage_file(const std::string& file) const {
  h5::Lock lock;
  impl_->stage_files.erase(file);
}
const StoreMeta& Store::meta() const { return impl_->meta; }
const std::vector<BrickInfo>& Store::bricks() const { return impl_->bricks; }

std::map<std::string, StageStatus> Store::stages() const {
  // import's status is in the store; the others' in their stage files
  std::vector<std::pair<std::string, std::pair<int64_t, std::string>>> where = {
      {"import", {impl_->file.get(), "/mvis/stages/import/status"}}};
  for (const StageLink& l : stage_links()) {
    const std::string link = l.link;
    const std::string prefix = "/mvis/stages/";
    if (link.rfind(prefix, 0) == 0)
      where.push_back({link.substr(prefix.size()), {stage_file(l.file), std::string(l.object) + "/status"}});
  }
  h5::Lock lock;
  std::map<std::string, StageStatus> out;
  for (const auto& [name, at] : where) {
    const auto& [file, p] = at;
    if (file < 0 || !h5::exists(file, p)) {
      out[name] = StageStatus::Absent;
      continue;
    }
    auto st = h5::read_all<uint8_t>(file, p, H5T_NATIVE_UINT8);
    size_t done = 0;
    for (auto v : st) done += v != 0;
    out[name] = done == st.size() && !st.empty() ? StageStatus::Done
                : done == 0                      ? StageStatus::Absent
                                                 : StageStatus::Partial;
  }
  return out;
}

void Store::read_atoms(uint64_t offset, uint64_t count, AtomBatch& out, bool scalars) const {
  const Impl& s = *impl_;
  if (offset + count > s.meta.atoms)
    throw InternalError(fmt::format("read_atoms past the end ({}+{} > {})", offset, count, s.meta.atoms));
  out.position.resize(3 * count);
  out.species.resize(count);
  out.id.resize(count);
  out.scalar_names = scalars ? s.meta.scalar_names : std::vector<std::string>{};
  out.scalars.assign(out.scalar_names.size(), std::vector<double>(count));
  if (count == 0) return;
  try {
    // the chunks' stored bytes under the HDF5 lock, their decoding after it
    // (io/chunk_read.h): threads reading different bricks decode at once
    std::vector<h5::ChunkRead> reads;
    reads.emplace_back(s.pos, H5T_NATIVE_DOUBLE, 8, offset, count, 3, out.position.data(), "/particles/all/position");
    reads.emplace_back(s.species, H5T_NATIVE_INT32, 4, offset, count, 1, out.species.data(), "/particles/all/species");
    reads.emplace_back(s.id, H5T_NATIVE_INT64, 8, offset, count, 1, out.id.data(), "/particles/all/id");
    for (size_t k = 0; k < out.scalars.size(); ++k)
      reads.emplace_back(s.scalars[k], H5T_NATIVE_DOUBLE, 8, offset, count, 1, out.scalars[k].data(),
                         "/mvis/scalars/" + out.scalar_names[k]);
    {
      h5::Lock lock;
      for (auto& r : reads) h5::contain(s.path, r.name(), [&] { r.fetch(); });
    }
    for (auto& r : reads) r.decode();
  } catch (const IoError&) {
    throw;  // names the file and dataset already
  } catch (const Error& e) {
    throw InputError(with_file(s.path, e.what()));
  }
}

void Store::read_brick(size_t brick, AtomBatch& out, bool scalars) const {
  const BrickInfo& b = impl_->bricks.at(brick);
  read_atoms(b.offset, b.count, out, scalars);
}

}  // namespace mvis
