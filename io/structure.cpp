#include "io/structure.h"

#include <fmt/format.h>
#include <fmt/ranges.h>

#include <algorithm>
#include <cstdio>
#include <cstring>

#include "io/brick_file.h"
#include "io/error.h"
#include "io/h5.h"
#include "io/stage.h"
#include "io/store.h"
#include "io/temp_files.h"

namespace mvis {

const char* structure_type_name(int code) {
  switch (code) {
    case 1: return "fcc";
    case 2: return "hcp";
    case 3: return "bcc";
    case 4: return "icosahedral";
    case 5: return "other";
    case 6: return "cubic diamond";
    case 7: return "hexagonal diamond";
    default: return "?";
  }
}

std::array<float, 3> structure_type_color(int code) {
  // OVITO's defaults (StructureIdentificationModifier)
  switch (code) {
    case 1: return {0.4f, 1.0f, 0.4f};
    case 2: return {1.0f, 0.4f, 0.4f};
    case 3: return {0.4f, 0.4f, 1.0f};
    case 4: return {0.95f, 0.8f, 0.2f};
    case 6: return {19 / 255.f, 160 / 255.f, 254 / 255.f};
    case 7: return {254 / 255.f, 137 / 255.f, 0.f};
    default: return {0.95f, 0.95f, 0.95f};
  }
}

std::vector<std::string> StructureInfo::channels() const {
  std::vector<std::string> c;
  if (cna_cutoff > 0) c.push_back("cna");
  if (acna) c.push_back("acna");
  if (csp_neighbours > 0) c.push_back("csp");
  return c;
}

bool is_structure_category(const std::string& channel) { return channel == "cna" || channel == "acna"; }
bool is_structure_channel(const std::string& name) { return is_structure_category(name) || name == "csp"; }

namespace {
constexpr char kMagic[8] = {'M', 'V', 'I', 'S', 'S', 'T', 'R', '1'};
}  // namespace

void write_brick_structure(const std::string& path, const std::string& params, const BrickStructure& s) {
  using brick_file::put;
  brick_file::write(path, kMagic, params, [&](FILE* f) {
    const uint64_t sizes[3] = {s.cna.size(), s.acna.size(), s.csp.size()};
    return put(f, sizes, 3) && put(f, s.cna.data(), sizes[0]) && put(f, s.acna.data(), sizes[1]) &&
           put(f, s.csp.data(), sizes[2]);
  });
}

bool read_brick_structure(const std::string& path, const std::string& params, BrickStructure& s) {
  using brick_file::get;
  return brick_file::read(path, kMagic, params, [&](FILE* f) {
    uint64_t sizes[3] = {};
    if (!get(f, sizes, 3) || sizes[0] > (1ull << 40) || sizes[1] > (1ull << 40) || sizes[2] > (1ull << 40))
      return false;
    s.cna.resize(sizes[0]);
    s.acna.resize(sizes[1]);
    s.csp.resize(sizes[2]);
    return get(f, s.cna.data(), sizes[0]) && get(f, s.acna.data(), sizes[1]) && get(f, s.csp.data(), sizes[2]);
  });
}

void commit_structure(const Store& store, const std::vector<std::string>& files, const std::string& params,
                      StructureInfo& info) {
  const auto& bricks = store.bricks();
  if (files.size() != bricks.size()) throw InternalError("commit_structure: one file per brick expected");
  info.cna_counts.fill(0);
  info.acna_counts.fill(0);
  StageTransaction tx(store, "structure");
  {
    h5::Lock lock;
    const hid_t file = tx.file();
    h5::Id g = h5::create_group(file, "structure");
    h5::write_attr(g, "params", params);
    h5::write_attr(g, "measures", info.params);
    h5::write_attr(g, "cna_cutoff", info.cna_cutoff);
    h5::write_attr(g, "acna", int64_t{info.acna});
    h5::write_attr(g, "csp_neighbours", int64_t{info.csp_neighbours});
    const hsize_t n = store.meta().atoms, chunk = 1u << 15;
    std::unique_ptr<h5::ChunkedWriter> cna, acna, csp;
    std::vector<h5::ChunkedWriter*> all;
    if (info.cna_cutoff > 0) all.push_back((cna = std::make_unique<h5::ChunkedWriter>(g, "cna", H5T_NATIVE_UINT8, 1, n, 1, chunk)).get());
    if (info.acna) all.push_back((acna = std::make_unique<h5::ChunkedWriter>(g, "acna", H5T_NATIVE_UINT8, 1, n, 1, chunk)).get());
    if (info.csp_neighbours > 0)
      all.push_back((csp = std::make_unique<h5::ChunkedWriter>(g, "csp", H5T_NATIVE_FLOAT, 4, n, 1, chunk)).get());
    BrickStructure s;
    for (size_t k = 0; k < files.size(); ++k) {
      const uint64_t m = bricks[k].count;
      if (!read_brick_structure(files[k], params, s) || (cna && s.cna.size() != m) || (acna && s.acna.size() != m) ||
          (csp && s.csp.size() != m))
        throw IoError(fmt::format("{}: missing or damaged", files[k]));
      auto count = [](const std::vector<uint8_t>& v, std::array<uint64_t, kStructureTypes>& c) {
        for (uint8_t t : v) ++c[t < kStructureTypes ? t : 0];
      };
      if (cna) cna->append(s.cna.data(), m), count(s.cna, info.cna_counts);
      if (acna) acna->append(s.acna.data(), m), count(s.acna, info.acna_counts);
      if (csp) csp->append(s.csp.data(), m);
      if (!all.empty()) h5::ChunkedWriter::write_group(all, all.front()->ready());
    }
    for (auto* w : all) w->finish();
    if (!all.empty()) h5::ChunkedWriter::write_group(all, all.front()->ready());
    for (auto* w : all) w->close();
    h5::write_small(g, "cna_counts", H5T_NATIVE_UINT64, {kStructureTypes}, info.cna_counts.data());
    h5::write_small(g, "acna_counts", H5T_NATIVE_UINT64, {kStructureTypes}, info.acna_counts.data());
    tx.mark_done({"structure"}, bricks.size());
  }
  tx.commit();
}

namespace {

/// The stage file holding the channels, or -1.
hid_t structure_file(const Store& store) {
  const hid_t f = store.stage_file("structure");
  h5::Lock lock;
  if (f < 0 || !h5::exists(f, "/structure")) return -1;
  return f;
}

std::string no_channel(const Store& store, const std::string& name) {
  const std::string spec = name == "cna" ? "cna:CUTOFF" : name;
  return fmt::format("{}: no structure channel '{}' yet; run 'mvis prep {} --structure {}' first", store.path(), name,
                     store.path(), spec);
}

/// The dataset of channel `name`, checked to exist.
h5::Id open_channel(const Store& store, const std::string& name) {
  if (!is_structure_channel(name))
    throw InputError(fmt::format("{}: no structure channel '{}' (known: cna, acna, csp)", store.path(), name));
  const hid_t file = structure_file(store);
  h5::Lock lock;
  if (file < 0 || !h5::exists(file, "/structure/" + name)) throw InputError(no_channel(store, name));
  return h5::open_dataset(file, "/structure/" + name);
}

}  // namespace

bool read_structure_info(const Store& store, StructureInfo& info) {
  const hid_t file = structure_file(store);
  if (file < 0) return false;
  h5::Lock lock;
  h5::Id g = h5::open_group(file, "/structure");
  info = StructureInfo{};
  info.params = h5::read_attr_string(g, "measures");
  info.cna_cutoff = h5::read_attr_double(g, "cna_cutoff");
  info.acna = h5::read_attr_int(g, "acna") != 0;
  info.csp_neighbours = static_cast<int>(h5::read_attr_int(g, "csp_neighbours"));
  const auto c = h5::read_all<uint64_t>(g, "cna_counts", H5T_NATIVE_UINT64);
  const auto a = h5::read_all<uint64_t>(g, "acna_counts", H5T_NATIVE_UINT64);
  std::copy_n(c.begin(), std::min<size_t>(c.size(), kStructureTypes), info.cna_counts.begin());
  std::copy_n(a.begin(), std::min<size_t>(a.size(), kStructureTypes), info.acna_counts.begin());
  return true;
}

std::vector<std::vector<float>> read_structure_rows(const Store& store, uint64_t offset, uint64_t count,
                                                    const std::vector<std::string>& names) {
  std::vector<std::vector<float>> columns;
  for (const auto& name : names) {
    h5::Id d = open_channel(store, name);
    h5::Lock lock;
    std::vector<float> col(count);
    h5::read_rows(d, H5T_NATIVE_FLOAT, offset, count, 1, col.data(), store.path() + ": /mvis/structure/" + name);
    columns.push_back(std::move(col));
    d.reset();
  }
  return columns;
}

void visit_structure_channel(const Store& store, const std::string& name,
                             const std::function<void(const float*, size_t)>& f) {
  h5::Id d = open_channel(store, name);
  uint64_t rows = 0;
  {
    h5::Lock lock;
    h5::Id space = h5::check(H5Dget_space(d), store.path() + ": " + name);
    hsize_t n = 0;
    H5Sget_simple_extent_dims(space, &n, nullptr);
    rows = n;
  }
  constexpr uint64_t kChunk = uint64_t(1) << 20;
  std::vector<float> buf;
  for (uint64_t at = 0; at < rows; at += kChunk) {
    const uint64_t count = std::min(kChunk, rows - at);
    buf.resize(count);
    {
      h5::Lock lock;  // not held while f runs
      h5::read_rows(d, H5T_NATIVE_FLOAT, at, count, 1, buf.data(), store.path() + ": /mvis/structure/" + name);
    }
    f(buf.data(), count);
  }
  h5::Lock lock;
  d.reset();
}

}  // namespace mvis
