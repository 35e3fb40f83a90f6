#include "io/defects.h"

#include <fmt/format.h>
#include <fmt/ranges.h>

#include <algorithm>
#include <cstdio>
#include <iterator>
#include <cstring>
#include <filesystem>

#include "io/brick_file.h"
#include "io/error.h"
#include "io/h5.h"
#include "io/stage.h"
#include "io/store.h"
#include "io/temp_files.h"

namespace mvis {

namespace {
constexpr char kMagic[8] = {'M', 'V', 'I', 'S', 'D', 'E', 'F', '1'};
}  // namespace

void write_brick_defects(const std::string& path, const std::string& params, const BrickDefects& d) {
  using brick_file::put;
  brick_file::write(path, kMagic, params, [&](FILE* f) {
    const uint64_t n = d.size();
    return put(f, &n, 1) && put(f, d.site.data(), n) && put(f, d.positional.data(), n) &&
           put(f, d.vacancy.data(), n) && put(f, d.extra.data(), n) && put(f, d.neighbours.data(), n);
  });
}

bool read_brick_defects(const std::string& path, const std::string& params, BrickDefects& d) {
  using brick_file::get;
  return brick_file::read(path, kMagic, params, [&](FILE* f) {
    uint64_t n = 0;
    if (!get(f, &n, 1) || n > (1ull << 40)) return false;
    d.site.resize(n);
    d.positional.resize(n);
    d.vacancy.resize(n);
    d.extra.resize(n);
    d.neighbours.resize(n);
    return get(f, d.site.data(), n) && get(f, d.positional.data(), n) && get(f, d.vacancy.data(), n) &&
           get(f, d.extra.data(), n) && get(f, d.neighbours.data(), n);
  });
}

void commit_defects(const Store& store, const std::vector<std::string>& files, const std::string& params,
                    DefectInfo& info, const DefectNormaliser& normalise) {
  info.flagged = 0;
  const auto& bricks = store.bricks();
  if (files.size() != bricks.size()) throw InternalError("commit_defects: one file per brick expected");
  if (info.from_columns) {
    // the range of each channel over the sample, for the normalisation
    BrickDefects d;
    bool first = true;
    for (size_t k = 0; k < files.size(); ++k) {
      if (!read_brick_defects(files[k], params, d) || d.size() != bricks[k].count)
        throw IoError(fmt::format("{}: missing or damaged", files[k]));
      for (size_t i = 0; i < d.size(); ++i) {
        const float v[3] = {d.positional[i], d.extra[i], d.vacancy[i]};
        for (int c = 0; c < 3; ++c) {
          info.lo[c] = first ? v[c] : std::min(info.lo[c], v[c]);
          info.hi[c] = first ? v[c] : std::max(info.hi[c], v[c]);
        }
        first = false;
      }
    }
  }
  // The stage file defects.h5: /defects and its status (see io/stage.h).
  StageTransaction tx(store, "defects");
  {
    h5::Lock lock;
    const hid_t file = tx.file();
    h5::Id g = h5::create_group(file, "defects");
    h5::write_attr(g, "params", params);
    h5::write_attr(g, "lnr", info.lnr);
    h5::write_attr(g, "tolerance", info.tolerance);
    h5::write_attr(g, "multiplier_positional", info.mult_positional);
    h5::write_attr(g, "multiplier_extra", info.mult_extra);
    h5::write_attr(g, "multiplier_vacancy", info.mult_vacancy);
    h5::write_attr(g, "crystal", info.crystal);
    h5::write_attr(g, "from_columns", int64_t{info.from_columns});
    h5::write_attr(g, "channels", std::vector<int32_t>{info.channels[0] ? 1 : 0, info.channels[1] ? 1 : 0,
                                                       info.channels[2] ? 1 : 0});
    const char* names[3] = {"positional", "extra", "vacancy"};
    for (int c = 0; c < 3; ++c) {
      h5::write_attr(g, fmt::format("range_{}_lo", names[c]), static_cast<double>(info.lo[c]));
      h5::write_attr(g, fmt::format("range_{}_hi", names[c]), static_cast<double>(info.hi[c]));
    }
    const hsize_t n = store.meta().atoms, chunk = 1u << 15;
    {
      h5::ChunkedWriter site(g, "site", H5T_NATIVE_INT32, 4, n, 1, chunk);
      h5::ChunkedWriter pos(g, "positional", H5T_NATIVE_FLOAT, 4, n, 1, chunk);
      h5::ChunkedWriter vac(g, "vacancy", H5T_NATIVE_FLOAT, 4, n, 1, chunk);
      h5::ChunkedWriter ext(g, "extra", H5T_NATIVE_FLOAT, 4, n, 1, chunk);
      h5::ChunkedWriter nbr(g, "neighbours", H5T_NATIVE_INT32, 4, n, 1, chunk);
      h5::ChunkedWriter pn(g, "positional_norm", H5T_NATIVE_FLOAT, 4, n, 1, chunk);
      h5::ChunkedWriter vn(g, "vacancy_norm", H5T_NATIVE_FLOAT, 4, n, 1, chunk);
      h5::ChunkedWriter en(g, "extra_norm", H5T_NATIVE_FLOAT, 4, n, 1, chunk);
      h5::ChunkedWriter sc(g, "scalar", H5T_NATIVE_FLOAT, 4, n, 1, chunk);
      const std::vector<h5::ChunkedWriter*> all{&site, &pos, &vac, &ext, &nbr, &pn, &vn, &en, &sc};
      BrickDefects d;
      std::vector<float> a, b, c, s;
      for (size_t k = 0; k < files.size(); ++k) {
        if (!read_brick_defects(files[k], params, d) || d.size() != bricks[k].count)
          throw IoError(fmt::format("{}: missing or damaged", files[k]));
        a.resize(d.size());
        b.resize(d.size());
        c.resize(d.size());
        s.resize(d.size());
        for (size_t i = 0; i < d.size(); ++i) {
          const NormalisedDefects r = normalise(d, i, info);
          a[i] = r.positional;
          b[i] = r.vacancy;
          c[i] = r.extra;
          s[i] = r.scalar;
          info.flagged += r.scalar > 0;
        }
        site.append(d.site.data(), d.size());
        pos.append(d.positional.data(), d.size());
        vac.append(d.vacancy.data(), d.size());
        ext.append(d.extra.data(), d.size());
        nbr.append(d.neighbours.data(), d.size());
        pn.append(a.data(), d.size());
        vn.append(b.data(), d.size());
        en.append(c.data(), d.size());
        sc.append(s.data(), d.size());
        h5::ChunkedWriter::write_group(all, site.ready());
      }
      for (auto* w : all) w->finish();
      h5::ChunkedWriter::write_group(all, site.ready());
      for (auto* w : all) w->close();
    }
    h5::write_attr(g, "flagged", static_cast<int64_t>(info.flagged));
    tx.mark_done({"defects"}, bricks.size());
  }
  tx.commit();
}

namespace {
DefectInfo read_info(hid_t g) {
  DefectInfo i;
  i.lnr = h5::read_attr_double(g, "lnr");
  i.tolerance = h5::read_attr_double(g, "tolerance");
  i.mult_positional = h5::read_attr_double(g, "multiplier_positional");
  i.mult_extra = h5::read_attr_double(g, "multiplier_extra");
  i.mult_vacancy = h5::read_attr_double(g, "multiplier_vacancy");
  i.crystal = h5::read_attr_string(g, "crystal");
  i.flagged = static_cast<uint64_t>(h5::read_attr_int(g, "flagged"));
  i.from_columns = h5::read_attr_int(g, "from_columns") != 0;
  return i;
}

/// The stage file holding the defect values, or -1.
hid_t defects_file(const Store& store) {
  const hid_t f = store.stage_file("defects");
  h5::Lock lock;
  if (f < 0 || !h5::exists(f, "/defects/scalar")) return -1;
  return f;
}

std::string no_defects(const Store& store) {
  return fmt::format("{}: no defect values yet; run 'mvis prep {} --crystal SPEC' first", store.path(), store.path());
}

// indexed by DefectChannel
constexpr std::array<const char*, kDefectChannels.size()> kDatasets = {
    "site", "positional", "vacancy", "extra", "positional_norm", "vacancy_norm", "extra_norm", "scalar"};
}  // namespace

bool DefectInfo::given(DefectChannel c) const {
  switch (c) {
    case DefectChannel::Positional: return channels[0];
    case DefectChannel::Extra: return channels[1];
    case DefectChannel::Vacancy: return channels[2];
    default: return true;
  }
}

const char* defect_dataset_name(DefectChannel c) { return kDatasets.at(size_t(c)); }

std::string defect_column_name(DefectChannel c) { return std::string("defect_") + defect_dataset_name(c); }

DefectChannel parse_defect_column(const std::string& name, const std::string& what) {
  for (DefectChannel c : kDefectChannels)
    if (name == defect_column_name(c)) return c;
  throw InputError(fmt::format("{}: no defect channel '{}' (known: {})", what, name, fmt::join(defect_column_names(), ", ")));
}

bool read_defect_info(const Store& store, DefectInfo& info) {
  const hid_t file = defects_file(store);
  if (file < 0) return false;
  h5::Lock lock;
  h5::Id g = h5::open_group(file, "/defects");
  info = read_info(g);
  return true;
}

bool read_defect_info(const std::string& path, DefectInfo& info) {
  return read_defect_info(*Store::open(path), info);
}

Defects read_defects(const Store& store) {
  const hid_t file = defects_file(store);
  if (file < 0) throw InputError(no_defects(store));
  Defects d;
  h5::Lock lock;
  h5::Id g = h5::open_group(file, "/defects");
  d.raw.site = h5::read_all<int32_t>(g, "site", H5T_NATIVE_INT32);
  d.raw.positional = h5::read_all<float>(g, "positional", H5T_NATIVE_FLOAT);
  d.raw.vacancy = h5::read_all<float>(g, "vacancy", H5T_NATIVE_FLOAT);
  d.raw.extra = h5::read_all<float>(g, "extra", H5T_NATIVE_FLOAT);
  d.raw.neighbours = h5::read_all<int32_t>(g, "neighbours", H5T_NATIVE_INT32);
  d.positional_norm = h5::read_all<float>(g, "positional_norm", H5T_NATIVE_FLOAT);
  d.vacancy_norm = h5::read_all<float>(g, "vacancy_norm", H5T_NATIVE_FLOAT);
  d.extra_norm = h5::read_all<float>(g, "extra_norm", H5T_NATIVE_FLOAT);
  d.scalar = h5::read_all<float>(g, "scalar", H5T_NATIVE_FLOAT);
  d.info = read_info(g);
  return d;
}

Defects read_defects(const std::string& path) { return read_defects(*Store::open(path)); }

void visit_defect_channel(const Store& store, DefectChannel c, const std::function<void(const float*, size_t)>& f) {
  const std::string channel = defect_dataset_name(c);
  if (c == DefectChannel::Site)
    throw InputError(fmt::format("{}: no defect channel '{}' (positional, vacancy, extra, their _norm forms, scalar)",
                                 store.path(), channel));
  const hid_t file = defects_file(store);
  if (file < 0) throw InputError(no_defects(store));
  constexpr uint64_t kChunk = uint64_t(1) << 20;
  const std::string name = "/defects/" + channel;
  h5::Id d;
  uint64_t rows = 0;
  {
    h5::Lock lock;
    d = h5::open_dataset(file, name);
    h5::Id space = h5::check(H5Dget_space(d), store.path() + ": " + channel);
    hsize_t n = 0;
    H5Sget_simple_extent_dims(space, &n, nullptr);
    rows = n;
  }
  std::vector<float> buf;
  for (uint64_t at = 0; at < rows; at += kChunk) {
    const uint64_t count = std::min(kChunk, rows - at);
    buf.resize(count);
    {
      h5::Lock lock;  // not held while f runs
      h5::read_rows(d, H5T_NATIVE_FLOAT, at, count, 1, buf.data(), store.path() + ": /mvis" + name);
    }
    f(buf.data(), count);
  }
  h5::Lock lock;
  d.reset();
}

void visit_defect_channel(const std::string& path, DefectChannel channel,
                          const std::function<void(const float*, size_t)>& f) {
  visit_defect_channel(*Store::open(path), channel, f);
}

std::vector<std::string> defect_column_names() {
  std::vector<std::string> names;
  for (DefectChannel c : kDefectChannels) names.push_back(defect_column_name(c));
  return names;
}

std::vector<std::vector<float>> read_defect_rows(const Store& store, uint64_t offset, uint64_t count,
                                                 const std::vector<DefectChannel>& which) {
  const hid_t file = defects_file(store);
  if (file < 0) throw InputError(no_defects(store));
  h5::Lock lock;
  std::vector<std::vector<float>> columns;
  for (DefectChannel c : which) {
    const std::string name = std::string("/defects/") + defect_dataset_name(c);
    h5::Id d = h5::open_dataset(file, name);
    std::vector<float> col(count);
    h5::read_rows(d, H5T_NATIVE_FLOAT, offset, count, 1, col.data(), store.path() + ": /mvis" + name);
    columns.push_back(std::move(col));
  }
  return columns;
}

}  // namespace mvis
