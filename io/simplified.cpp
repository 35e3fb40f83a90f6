#include "io/simplified.h"

#include <fmt/format.h>

#include <algorithm>
#include <memory>

#include "io/brick_file.h"
#include "io/defects.h"
#include "io/error.h"
#include "io/h5.h"
#include "io/stage.h"
#include "io/store.h"
#include "io/structure.h"


namespace mvis {

namespace {
constexpr char kMagic[8] = {'M', 'V', 'I', 'S', 'S', 'I', 'M', '1'};
}  // namespace

void write_brick_simplified(const std::string& path, const std::string& params, const BrickSimplified& s) {
  using brick_file::put;
  if (!s.tet_images.empty() && s.tet_images.size() != s.tets.size())
    throw InternalError("write_brick_simplified: image shifts for some tets only");
  brick_file::write(path, kMagic, params, [&](FILE* f) {
    const uint64_t sizes[3] = {s.tets.size(), s.tet_images.size(), s.full_tets};
    return put(f, sizes, 3) && put(f, &s.volume, 1) && put(f, s.tets.data(), s.tets.size()) &&
           put(f, s.tet_images.data(), s.tet_images.size());
  });
}

bool read_brick_simplified(const std::string& path, const std::string& params, BrickSimplified& s) {
  using brick_file::get;
  return brick_file::read(path, kMagic, params, [&](FILE* f) {
    uint64_t sizes[3] = {};
    if (!get(f, sizes, 3) || sizes[0] > (1ull << 40) || (sizes[1] != 0 && sizes[1] != sizes[0])) return false;
    s.full_tets = sizes[2];
    s.tets.resize(sizes[0]);
    s.tet_images.resize(sizes[1]);
    return get(f, &s.volume, 1) && get(f, s.tets.data(), s.tets.size()) &&
           get(f, s.tet_images.data(), s.tet_images.size());
  });
}

void commit_simplified(const Store& store, const std::vector<std::string>& files, SimplifiedInfo& info) {
  const auto& bricks = store.bricks();
  if (files.size() != bricks.size()) throw InternalError("commit_simplified: one file per brick expected");
  info.tets = info.full_tets = 0;
  info.volume = 0;
  std::vector<uint64_t> off, cnt;
  bool images = false;
  BrickSimplified s;
  for (size_t b = 0; b < files.size(); ++b) {
    if (!read_brick_simplified(files[b], info.params, s)) throw IoError(fmt::format("{}: missing or damaged", files[b]));
    off.push_back(info.tets);
    cnt.push_back(s.tets.size());
    info.tets += s.tets.size();
    info.full_tets += s.full_tets;
    info.volume += s.volume;
    images = images || !s.tet_images.empty();
  }
  StageTransaction tx(store, "simplified");
  {
    h5::Lock lock;
    const hid_t file = tx.file();
    h5::Id g = h5::create_group(file, "simplified");
    h5::write_attr(g, "params", info.params);
    h5::write_attr(g, "channel", info.channel);
    h5::write_attr(g, "mesh_params", info.mesh_params);
    h5::write_attr(g, "values", info.values);
    h5::write_attr(g, "volume", info.volume);
    h5::write_attr(g, "full_tets", static_cast<int64_t>(info.full_tets));
    if (info.flat) {
      h5::write_attr(g, "flat_lo", info.flat->first);
      h5::write_attr(g, "flat_hi", info.flat->second);
    }
    const hsize_t chunk = 1u << 14;
    {
      h5::ChunkedWriter cells(g, "cells", H5T_NATIVE_INT64, 8, info.tets, 4, chunk);
      std::unique_ptr<h5::ChunkedWriter> im;
      if (images) im = std::make_unique<h5::ChunkedWriter>(g, "images", H5T_NATIVE_INT8, 1, info.tets, 12, chunk);
      std::vector<h5::ChunkedWriter*> all{&cells};
      if (im) all.push_back(im.get());
      for (size_t b = 0; b < files.size(); ++b) {
        if (!read_brick_simplified(files[b], info.params, s))
          throw IoError(fmt::format("{}: missing or damaged", files[b]));
        if (images && s.tet_images.size() != s.tets.size())
          throw InternalError(fmt::format("brick {}: image shifts in some bricks only", b));
        cells.append(s.tets.data(), s.tets.size());
        if (im) im->append(s.tet_images.data(), s.tet_images.size());
        h5::ChunkedWriter::write_group(all, cells.ready());
      }
      for (auto* w : all) w->finish();
      h5::ChunkedWriter::write_group(all, cells.ready());
      for (auto* w : all) w->close();
    }
    const hsize_t nb = bricks.size();
    h5::write_small(g, "brick_offset", H5T_NATIVE_UINT64, {nb}, off.data());
    h5::write_small(g, "brick_count", H5T_NATIVE_UINT64, {nb}, cnt.data());
    tx.mark_done({"simplify"}, nb);
  }
  tx.commit();
}

std::string flat_text(const std::pair<double, double>& flat) {
  return fmt::format("[{}, {}]", flat.first, flat.second);  // shortest round trip
}

bool read_simplified_info(const Store& store, SimplifiedInfo& info) {
  const hid_t file = store.stage_file("simplified");
  h5::Lock lock;
  if (file < 0 || !h5::exists(file, "/simplified/cells")) return false;
  h5::Id g = h5::open_group(file, "/simplified");
  info = SimplifiedInfo{};
  info.params = h5::read_attr_string(g, "params");
  info.channel = h5::read_attr_string(g, "channel");
  info.mesh_params = h5::read_attr_string(g, "mesh_params");
  info.values = h5::read_attr_string(g, "values");
  info.volume = h5::read_attr_double(g, "volume");
  info.full_tets = static_cast<uint64_t>(h5::read_attr_int(g, "full_tets"));
  if (h5::has_attr(g, "flat_lo"))
    info.flat = std::pair{h5::read_attr_double(g, "flat_lo"), h5::read_attr_double(g, "flat_hi")};
  for (auto c : h5::read_all<uint64_t>(g, "brick_count", H5T_NATIVE_UINT64)) info.tets += c;
  return true;
}

}  // namespace mvis

namespace mvis {

std::string simplify_channel(const Store& store, const std::string& name_in) {
  const std::string& path = store.path();
  DefectInfo di;
  const bool have_defects = read_defect_info(store, di);
  const std::string name = name_in == "auto" ? (have_defects ? "defects" : "species") : name_in;
  if (name == "defects" || name.rfind("defect_", 0) == 0) {
    if (name != "defects") parse_defect_column(name, "--simplify-for");
    if (!have_defects)
      throw InputError(fmt::format("{}: no defect values to simplify by; run 'mvis prep {} --crystal SPEC' (or "
                                   "--defect-from COLUMNS) first, or pass --simplify-for CHANNEL",
                                   path, path));
    return name;
  }
  if (name == "species") return name;
  if (is_structure_channel(name)) {
    StructureInfo si;
    const auto have = read_structure_info(store, si) ? si.channels() : std::vector<std::string>{};
    if (std::find(have.begin(), have.end(), name) == have.end())
      throw InputError(fmt::format("{}: no structure channel '{}' to simplify by; run 'mvis prep {} --structure {}' "
                                   "first",
                                   path, name, path, name == "cna" ? "cna:CUTOFF" : name));
    return name;
  }
  const auto& names = store.meta().scalar_names;
  if (std::find(names.begin(), names.end(), name) == names.end())
    throw InputError(fmt::format("--simplify-for: '{}' is neither 'defects', 'species', a defect channel, a "
                                 "structure channel nor a scalar of {}",
                                 name, path));
  return name;
}

std::string channel_values_signature(const Store& store, const std::string& channel) {
  if (channel == "defects" || channel.rfind("defect_", 0) == 0) {
    DefectInfo d;
    if (!read_defect_info(store, d)) return "no defects";
    return fmt::format("defects {} lnr={:.17g} tol={:.17g} mult={:.17g},{:.17g},{:.17g} flagged={} cols={}", d.crystal,
                       d.lnr, d.tolerance, d.mult_positional, d.mult_extra, d.mult_vacancy, d.flagged,
                       d.from_columns);
  }
  if (is_structure_channel(channel)) {
    StructureInfo s;
    if (!read_structure_info(store, s)) return "no structure";
    return fmt::format("structure {} cna={:.17g}", s.params, s.cna_cutoff);
  }
  return "";
}

bool simplified_serves(const Store& store, const std::string& channel, std::string* why) {
  auto no = [&](std::string w) {
    if (why) *why = std::move(w);
    return false;
  };
  SimplifiedInfo si;
  MeshInfo mi;
  if (!read_simplified_info(store, si)) return no("no simplified mesh");
  if (!read_mesh_info(store, mi) || mi.params != si.mesh_params) return no("simplified from another mesh");
  if (channel.empty()) return true;  // the geometry is the full mesh's
  if (channel != si.channel) return no(fmt::format("simplified for '{}', not '{}'", si.channel, channel));
  if (channel_values_signature(store, channel) != si.values)
    return no(fmt::format("the values of '{}' changed since simplify", channel));
  return true;
}

}  // namespace mvis
