#include "io/apt.h"

#include <fmt/format.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <cmath>
#include <cstring>
#include <fstream>
#include <map>
#include <numeric>
#include <sstream>

#include "io/column_text.h"
#include "io/error.h"
#include "io/progress.h"
#include "io/text_numbers.h"
#include "io/text_reader.h"

namespace mvis {

namespace {

/// "27,5" -> 27.5 (IVAS files written under some locales).
bool parse_decimal(std::string_view t, double& v) {
  std::string s(t);
  std::replace(s.begin(), s.end(), ',', '.');
  return parse_double(s, v) && std::isfinite(v);
}

std::string ion_name(const std::vector<std::pair<std::string, int>>& parts) {
  std::string n;
  for (const auto& [el, c] : parts) n += c == 1 ? el : fmt::format("{}{}", el, c);
  return n;
}

float big_float(const unsigned char* p) {
  uint32_t u = (uint32_t{p[0]} << 24) | (uint32_t{p[1]} << 16) | (uint32_t{p[2]} << 8) | uint32_t{p[3]};
  float f;
  std::memcpy(&f, &u, 4);
  return f;
}
uint32_t big_u32(const unsigned char* p) {
  return (uint32_t{p[0]} << 24) | (uint32_t{p[1]} << 16) | (uint32_t{p[2]} << 8) | uint32_t{p[3]};
}

bool iequal(std::string_view a, std::string_view b) {
  return a.size() == b.size() && std::equal(a.begin(), a.end(), b.begin(), [](char x, char y) {
           return std::tolower(static_cast<unsigned char>(x)) == std::tolower(static_cast<unsigned char>(y));
         });
}

RangeTable read_rrng(const std::string& path) {
  LineReader in(path);
  std::string_view line;
  std::string section;
  RangeTable t, outside;  // ranges in [Ranges], and RangeN lines found elsewhere
  int64_t number = -1;    // [Ranges] Number=
  uint64_t outside_line = 0;
  while (in.next_line(line)) {
    const std::string_view s = trim(line);
    if (s.empty() || s[0] == '#') continue;
    if (s.front() == '[') {
      section = std::string(s);
      continue;
    }
    const size_t eq = s.find('=');
    if (eq == std::string_view::npos) continue;
    const std::string key(trim(s.substr(0, eq)));
    if (section == "[Ranges]" && key == "Number") {
      if (!parse_int(trim(s.substr(eq + 1)), number) || number < 0)
        throw InputError(fmt::format("{}:{}: [Ranges] Number= '{}' is not a count", path, in.line_number(),
                                     trim(s.substr(eq + 1))));
      continue;
    }
    if (key == "Number" || key.rfind("Range", 0) != 0) continue;
    if (section != "[Ranges]" && outside_line == 0) outside_line = in.line_number();
    RangeTable& into = section == "[Ranges]" ? t : outside;
    auto tok = split_ws(s.substr(eq + 1));
    IonRange r;
    if (tok.size() < 2 || !parse_decimal(tok[0], r.lo) || !parse_decimal(tok[1], r.hi))
      throw InputError(fmt::format("{}:{}: a range needs 'low high' m/n values", path, in.line_number()));
    std::vector<std::pair<std::string, int>> parts;
    std::string name;
    for (size_t i = 2; i < tok.size(); ++i) {
      const size_t c = tok[i].find(':');
      if (c == std::string_view::npos) continue;
      const std::string k(tok[i].substr(0, c));
      const std::string v(tok[i].substr(c + 1));
      // IVAS writes "Vol:", others "vol:"; element symbols stay case-sensitive
      if (iequal(k, "Vol")) continue;
      if (iequal(k, "Name")) {
        name = v;
      } else if (iequal(k, "Color")) {
        if (v.size() == 6) {
          const unsigned long rgb = std::strtoul(v.c_str(), nullptr, 16);
          r.color = {((rgb >> 16) & 255) / 255.0f, ((rgb >> 8) & 255) / 255.0f, (rgb & 255) / 255.0f};
          r.has_color = true;
        }
      } else {
        int64_t count = 0;
        if (!parse_int(v, count) || count < 0)
          throw InputError(fmt::format("{}:{}: element count '{}' of {} is not a count", path, in.line_number(), v, k));
        if (count > 0) parts.push_back({k, static_cast<int>(count)});
      }
    }
    if (parts.empty() && name.empty())
      throw InputError(fmt::format("{}:{}: a range names no ion", path, in.line_number()));
    r.ion = parts.empty() ? name : ion_name(parts);
    into.add(r);
  }
  const size_t stray = outside.ranges().size();
  if (stray > 0 && t.ranges().empty()) {
    // the only ranges are listed before [Ranges] (whose Number= is 0 or
    // missing): what they mean is plain, so read them, but say so
    warn(fmt::format("{}:{}: {} range lines stand outside [Ranges] (which lists {}); they are read as the ranges",
                     path, outside_line, stray, number < 0 ? std::string("none") : fmt::format("Number={}", number)));
    t = std::move(outside);
  } else if (stray > 0) {
    warn(fmt::format("{}:{}: {} range lines outside [Ranges] are ignored ([Ranges] lists its own)", path,
                     outside_line, stray));
  } else if (number >= 0 && static_cast<uint64_t>(number) != t.ranges().size()) {
    warn(fmt::format("{}: [Ranges] says Number={} but lists {} ranges", path, number, t.ranges().size()));
  }
  t.finish(path);
  return t;
}

RangeTable read_rng(const std::string& path) {
  LineReader in(path);
  std::string_view line;
  auto next = [&](const char* what) {
    do {
      if (!in.next_line(line)) throw InputError(fmt::format("{}:{}: truncated: expected {}", path, in.line_number() + 1, what));
    } while (trim(line).empty());
    return std::string(trim(line));
  };
  const std::string counts = next("'ions ranges' counts");
  auto c = split_ws(counts);
  uint64_t nions = 0, nranges = 0;
  if (c.size() < 2 || !parse_uint(c[0], nions) || !parse_uint(c[1], nranges))
    throw InputError(fmt::format("{}:{}: the first line must be 'number_of_ions number_of_ranges'", path, in.line_number()));
  std::vector<std::string> ions;
  std::vector<std::array<float, 3>> colors;
  for (uint64_t i = 0; i < nions; ++i) {
    const std::string name = next("an ion name");
    const std::string l2 = next("an ion's 'name r g b' line");
    auto t = split_ws(l2);
    std::array<float, 3> col{0.5f, 0.5f, 0.5f};
    if (t.size() >= 4)
      for (int k = 0; k < 3; ++k) {
        double v = 0.5;
        parse_decimal(t[t.size() - 3 + static_cast<size_t>(k)], v);
        col[k] = static_cast<float>(v);
      }
    ions.push_back(split_ws(name).empty() ? name : std::string(split_ws(name)[0]));
    colors.push_back(col);
  }
  std::string header = next("the '-----' line naming the ions");
  if (header[0] != '-') throw InputError(fmt::format("{}:{}: expected the '-----' line naming the ions", path, in.line_number()));
  auto names = split_ws(header);
  names.erase(names.begin());
  std::vector<std::string> cols(names.begin(), names.end());
  if (cols.empty()) cols = ions;
  RangeTable t;
  for (uint64_t r = 0; r < nranges; ++r) {
    const std::string l = next("a range line");
    auto tok = split_ws(l);
    // ". low high counts..."; 3Depict's own files leave the '.' out
    double first = 0;
    if (!tok.empty() && tok[0] == ".") tok.erase(tok.begin());
    else if (tok.empty() || !parse_decimal(tok[0], first))
      throw InputError(fmt::format("{}:{}: a range line must start with '.' or its low m/n, found '{}'", path,
                                   in.line_number(), tok.empty() ? std::string() : std::string(tok[0])));
    IonRange ir;
    if (tok.size() < 2 + cols.size() || !parse_decimal(tok[0], ir.lo) || !parse_decimal(tok[1], ir.hi))
      throw InputError(fmt::format("{}:{}: a range line needs '. low high' and {} ion columns", path, in.line_number(),
                                   cols.size()));
    std::vector<std::pair<std::string, int>> parts;
    int first_ion = -1;
    for (size_t k = 0; k < cols.size(); ++k) {
      int64_t n = 0;
      const std::string_view f = tok[tok.size() - cols.size() + k];
      if (!parse_int(f, n) || n < 0)
        throw InputError(fmt::format("{}:{}: ion column '{}' is not a count", path, in.line_number(), f));
      if (n > 0) {
        parts.push_back({cols[k], static_cast<int>(n)});
        if (first_ion < 0) first_ion = static_cast<int>(k);
      }
    }
    if (parts.empty()) throw InputError(fmt::format("{}:{}: the range names no ion", path, in.line_number()));
    ir.ion = ion_name(parts);
    if (parts.size() == 1 && parts[0].second == 1 && static_cast<size_t>(first_ion) < colors.size()) {
      ir.color = colors[static_cast<size_t>(first_ion)];
      ir.has_color = true;
    }
    t.add(ir);
  }
  t.finish(path);
  return t;
}

}  // namespace

void RangeTable::finish(const std::string& path) {
  for (const auto& r : ranges_)
    if (!(r.hi > r.lo))
      throw InputError(fmt::format("{}: range {}..{} of {} is empty or reversed", path, r.lo, r.hi, r.ion));
  std::stable_sort(ranges_.begin(), ranges_.end(), [](const IonRange& a, const IonRange& b) {
    return a.lo != b.lo ? a.lo < b.lo : a.hi != b.hi ? a.hi < b.hi : a.ion < b.ion;
  });
  // Real files repeat a range of the same ion thousands of times: one of
  // them is kept. A range of another ion, or other bounds, still overlaps.
  size_t dup = 0;
  std::vector<IonRange> kept;
  for (auto& r : ranges_) {
    if (!kept.empty() && kept.back().lo == r.lo && kept.back().hi == r.hi && kept.back().ion == r.ion) {
      ++dup;
      continue;
    }
    kept.push_back(std::move(r));
  }
  ranges_ = std::move(kept);
  if (dup > 0)
    warn(fmt::format("{}: {} duplicate range{} (the same ion and bounds as another) merged", path, dup,
                     dup == 1 ? "" : "s"));
  if (ranges_.empty()) warn(fmt::format("{}: the range file holds no ranges: every ion is unranged", path));
  for (size_t i = 1; i < ranges_.size(); ++i)
    if (ranges_[i].lo < ranges_[i - 1].hi)
      throw InputError(fmt::format("{}: ranges overlap: {} [{}, {}) and {} [{}, {})", path, ranges_[i - 1].ion,
                                   ranges_[i - 1].lo, ranges_[i - 1].hi, ranges_[i].ion, ranges_[i].lo, ranges_[i].hi));
}

int RangeTable::find(double m) const {
  auto it = std::upper_bound(ranges_.begin(), ranges_.end(), m, [](double v, const IonRange& r) { return v < r.lo; });
  if (it == ranges_.begin()) return -1;
  --it;
  return m < it->hi ? static_cast<int>(it - ranges_.begin()) : -1;
}

RangeTable RangeTable::read(const std::string& path) {
  const bool rrng = path.size() > 5 && (path.substr(path.size() - 5) == ".rrng" || path.substr(path.size() - 5) == ".RRNG");
  if (rrng) return read_rrng(path);
  LineReader in(path, 1u << 16);
  std::string_view line;
  while (in.next_line(line))
    if (!trim(line).empty()) return trim(line).front() == '[' ? read_rrng(path) : read_rng(path);
  throw InputError(fmt::format("{}: empty range file", path));
}

PosReader::PosReader(const std::string& path, const ReadOptions& opt, bool epos) : path_(path), epos_(epos) {
  std::ifstream f(path, std::ios::binary | std::ios::ate);
  if (!f) throw IoError(fmt::format("{}: cannot open", path));
  size_ = static_cast<uint64_t>(f.tellg());
  const uint64_t rec = epos ? 44 : 16;
  if (size_ % rec != 0)
    throw InputError(fmt::format("{}: size {} is not a multiple of {} ({} records of {} big-endian fields): truncated?",
                                 path, size_, rec, epos ? "epos" : "pos", epos ? 11 : 4));
  records_ = size_ / rec;
  header_.atoms = records_;
  header_.units = "nm";
  header_.scalar_names = {"mass_to_charge"};
  if (epos)
    for (const char* s : {"tof", "vdc", "vpulse", "det_x", "det_y", "pulse_delta", "multiplicity"})
      header_.scalar_names.push_back(s);
  ranging_.setup(opt, header_.species);
}

void IonRanging::setup(const ReadOptions& opt, SpeciesTable& species) {
  if (!opt.ranges.empty()) table_ = RangeTable::read(opt.ranges);
  // One species per distinct ion, in range-file order of m/n.
  // The first range of an ion that gives a colour colours its species.
  std::vector<bool> coloured;
  for (const auto& r : table_.ranges()) {
    // "CO" is carbon monoxide, "PA" no protactinium: symbols match exactly
    const size_t s = static_cast<size_t>(species.intern_exact(r.ion));
    coloured.resize(species.size(), false);
    if (r.has_color && !coloured[s]) {
      species.at(s).color = r.color;
      coloured[s] = true;
    }
    range_species_.push_back(static_cast<int32_t>(s));
  }
  unranged_ = opt.drop_unranged ? -1 : species.intern_exact("unranged");
  // Coordinates stay in nm: the covalent radii (Å) go to nm with them, or
  // atom balls would be ten times too big.
  for (size_t i = 0; i < species.size(); ++i) species.at(i).radius /= angstrom_per_unit("nm");
}

PosReader::~PosReader() = default;

void PosReader::stream(const AtomSink& sink) {
  std::ifstream f(path_, std::ios::binary);
  if (!f) throw IoError(fmt::format("{}: cannot open", path_));
  const size_t rec = epos_ ? 44 : 16;
  const uint64_t chunk = 1u << 18;
  std::vector<unsigned char> buf;
  AtomBatch b;
  b.scalar_names = header_.scalar_names;
  const size_t ns = header_.scalar_names.size();
  uint64_t delivered = 0;
  for (uint64_t start = 0; start < records_; start += chunk) {
    const uint64_t m = std::min(chunk, records_ - start);
    buf.resize(m * rec);
    f.read(reinterpret_cast<char*>(buf.data()), static_cast<std::streamsize>(buf.size()));
    if (static_cast<uint64_t>(f.gcount()) != buf.size()) throw IoError(fmt::format("{}: read failed", path_));
    offset_ += buf.size();
    // Decode straight into the batch, in parallel; unranged ions to drop
    // get species -1 and are squeezed out afterwards.
    b.position.resize(3 * m);
    b.id.resize(m);
    b.species.resize(m);
    b.scalars.resize(ns);
    for (auto& c : b.scalars) c.resize(m);
    std::atomic<uint64_t> bad{UINT64_MAX};
    tbb::parallel_for(tbb::blocked_range<uint64_t>(0, m, 4096), [&](const tbb::blocked_range<uint64_t>& rg) {
      for (uint64_t i = rg.begin(); i < rg.end(); ++i) {
        const unsigned char* p = buf.data() + i * rec;
        for (int a = 0; a < 3; ++a) b.position[3 * i + a] = big_float(p + 4 * a);
        const double mn = big_float(p + 12);
        b.scalars[0][i] = mn;
        if (epos_) {
          for (int k = 0; k < 5; ++k) b.scalars[1 + k][i] = big_float(p + 16 + 4 * k);
          b.scalars[6][i] = big_u32(p + 36);
          b.scalars[7][i] = big_u32(p + 40);
        }
        if (!std::isfinite(b.position[3 * i]) || !std::isfinite(b.position[3 * i + 1]) ||
            !std::isfinite(b.position[3 * i + 2]) || !std::isfinite(mn)) {
          uint64_t cur = bad.load();
          while (i < cur && !bad.compare_exchange_weak(cur, i)) {
          }
        }
        b.species[i] = ranging_.species_of(mn);
        b.id[i] = static_cast<int64_t>(start + i + 1);
      }
    });
    if (bad.load() != UINT64_MAX)
      throw InputError(fmt::format("{}: record {} (byte {}) holds a NaN or infinite value", path_, start + bad.load(),
                                   (start + bad.load()) * rec));
    if (ranging_.drops()) {
      size_t k = 0;
      for (uint64_t i = 0; i < m; ++i) {
        if (b.species[i] < 0) continue;
        for (int a = 0; a < 3; ++a) b.position[3 * k + a] = b.position[3 * i + a];
        b.id[k] = b.id[i];
        b.species[k] = b.species[i];
        for (auto& c : b.scalars) c[k] = c[i];
        ++k;
      }
      b.position.resize(3 * k);
      b.id.resize(k);
      b.species.resize(k);
      for (auto& c : b.scalars) c.resize(k);
    }
    sink(b, delivered);
    delivered += b.size();
  }
}

std::vector<int32_t> PosReader::final_species_order(SpeciesTable& final_table) const {
  return identity_species_order(header_.species, final_table);
}

namespace {

std::string utf16(const unsigned char* p, size_t chars) {
  std::string s;
  for (size_t i = 0; i < chars; ++i) {
    const unsigned v = p[2 * i] | (p[2 * i + 1] << 8);
    if (v == 0) break;
    s.push_back(v < 128 ? static_cast<char>(v) : '?');
  }
  return s;
}
uint32_t le32(const unsigned char* p) { return uint32_t{p[0]} | uint32_t{p[1]} << 8 | uint32_t{p[2]} << 16 | uint32_t{p[3]} << 24; }
uint64_t le64(const unsigned char* p) { return le32(p) | uint64_t{le32(p + 4)} << 32; }

constexpr size_t kFileHeader = 4 + 4 + 4 + 512 + 8 + 8;                      // 540
constexpr size_t kSectionHeader = 4 + 4 + 4 + 64 + 4 + 4 + 4 + 4 + 4 + 4 + 32 + 8 + 8;  // 148

void pread_all(std::ifstream& f, uint64_t off, void* dst, size_t n, const std::string& path) {
  f.clear();
  f.seekg(static_cast<std::streamoff>(off));
  f.read(static_cast<char*>(dst), static_cast<std::streamsize>(n));
  if (static_cast<size_t>(f.gcount()) != n)
    throw InputError(fmt::format("{}: truncated at byte {} (wanted {} bytes)", path, off, n));
}

double read_value(const unsigned char* p, uint32_t type, uint32_t bits) {
  if (type == 3 && bits == 32) {
    float v;
    std::memcpy(&v, p, 4);
    return v;
  }
  if (type == 3 && bits == 64) {
    double v;
    std::memcpy(&v, p, 8);
    return v;
  }
  const uint64_t u = bits == 8 ? p[0] : bits == 16 ? (p[0] | p[1] << 8) : bits == 32 ? le32(p) : le64(p);
  if (type == 1) {
    const int64_t s = bits == 8 ? static_cast<int8_t>(u) : bits == 16 ? static_cast<int16_t>(u)
                    : bits == 32 ? static_cast<int32_t>(u) : static_cast<int64_t>(u);
    return static_cast<double>(s);
  }
  return static_cast<double>(u);
}

}  // namespace

AptSuiteReader::AptSuiteReader(const std::string& path, const ReadOptions& opt) : path_(path) {
  std::ifstream f(path, std::ios::binary | std::ios::ate);
  if (!f) throw IoError(fmt::format("{}: cannot open", path));
  size_ = static_cast<uint64_t>(f.tellg());
  unsigned char fh[kFileHeader];
  if (size_ < kFileHeader) throw InputError(fmt::format("{}: {} bytes, too short for an APT file header", path, size_));
  pread_all(f, 0, fh, kFileHeader, path);
  if (std::memcmp(fh, "APT\0", 4) != 0) throw InputError(fmt::format("{}: no 'APT' signature (not an AP Suite .apt file)", path));
  const uint32_t header_size = le32(fh + 4);
  if (header_size < kFileHeader || header_size > size_)
    throw InputError(fmt::format("{}: file header size {} is out of range", path, header_size));
  ions_ = le64(fh + 532);
  uint64_t off = header_size;
  std::vector<unsigned char> sh(kSectionHeader);
  bool have_pos = false;
  while (off < size_) {
    if (size_ - off < kSectionHeader)
      throw InputError(fmt::format("{}: byte {}: truncated section header", path, off));
    pread_all(f, off, sh.data(), kSectionHeader, path);
    if (std::memcmp(sh.data(), "SEC\0", 4) != 0)
      throw InputError(fmt::format("{}: byte {}: corrupt section header (no 'SEC' signature)", path, off));
    const uint32_t hs = le32(sh.data() + 4);
    Section s;
    s.type = utf16(sh.data() + 12, 32);
    const uint32_t relation = le32(sh.data() + 80);
    const uint32_t record_type = le32(sh.data() + 84);
    s.data_type = le32(sh.data() + 88);
    s.bits = le32(sh.data() + 92);
    s.record_size = le32(sh.data() + 96);
    s.records = le64(sh.data() + 132);
    const uint64_t bytes = le64(sh.data() + 140);
    if (hs < kSectionHeader || off + hs > size_)
      throw InputError(fmt::format("{}: byte {}: section '{}' header size {} is out of range", path, off, s.type, hs));
    s.offset = off + hs;
    if (bytes > size_ - s.offset)
      throw InputError(fmt::format("{}: byte {}: section '{}' claims {} bytes, the file ends after {}", path, off, s.type,
                                   bytes, size_ - s.offset));
    const bool numeric = record_type == 1 && relation == 1 && (s.data_type >= 1 && s.data_type <= 3) &&
                         (s.bits == 8 || s.bits == 16 || s.bits == 32 || s.bits == 64) && s.record_size > 0 &&
                         s.record_size % (s.bits / 8) == 0;
    if (numeric && s.records * s.record_size != bytes)
      throw InputError(fmt::format("{}: byte {}: section '{}': {} records of {} bytes are not {} bytes", path, off, s.type,
                                   s.records, s.record_size, bytes));
    if (numeric && s.records == ions_) {
      const uint32_t comps = s.record_size / (s.bits / 8);
      if (s.type == "Position") {
        if (comps != 3 || s.data_type != 3 || s.bits != 32)
          throw InputError(fmt::format("{}: byte {}: section 'Position' is not 3 x float32", path, off));
        position_ = s;
        have_pos = true;
      } else {
        for (uint32_t k = 0; k < comps; ++k) {
          if (s.type == "Mass" && comps == 1) mass_ = static_cast<int>(scalars_.size());
          header_.scalar_names.push_back(s.type == "Mass" ? "mass_to_charge"
                                         : comps == 1    ? s.type
                                                         : fmt::format("{}_{}", s.type, k));
          scalars_.push_back(s);
          component_.push_back(k);
        }
      }
    }
    off = s.offset + bytes;  // seek past the data
  }
  if (!have_pos) throw InputError(fmt::format("{}: no 'Position' section with {} records", path, ions_));
  header_.atoms = ions_;
  header_.units = "nm";
  if (!opt.ranges.empty() && mass_ < 0) throw InputError(fmt::format("{}: --ranges needs a 'Mass' section", path));
  ranging_.setup(opt, header_.species);
}

AptSuiteReader::~AptSuiteReader() = default;

void AptSuiteReader::stream(const AtomSink& sink) {
  std::ifstream f(path_, std::ios::binary);
  if (!f) throw IoError(fmt::format("{}: cannot open", path_));
  const uint64_t chunk = 1u << 18;
  std::vector<unsigned char> buf;
  AtomBatch b;
  b.scalar_names = header_.scalar_names;
  uint64_t delivered = 0;
  for (uint64_t start = 0; start < ions_; start += chunk) {
    const uint64_t m = std::min(chunk, ions_ - start);
    b.clear();
    b.scalars.assign(scalars_.size(), std::vector<double>(m));
    buf.resize(m * 12);
    pread_all(f, position_.offset + start * 12, buf.data(), buf.size(), path_);
    std::vector<double> pos(3 * m);
    for (uint64_t i = 0; i < 3 * m; ++i) {
      float v;
      std::memcpy(&v, buf.data() + 4 * i, 4);
      pos[i] = v;
      if (!std::isfinite(pos[i]))
        throw InputError(fmt::format("{}: ion {} has a NaN or infinite position", path_, start + i / 3));
    }
    for (size_t k = 0; k < scalars_.size(); ++k) {
      const Section& s = scalars_[k];
      buf.resize(m * s.record_size);
      pread_all(f, s.offset + start * s.record_size, buf.data(), buf.size(), path_);
      const size_t bytes = s.bits / 8;
      for (uint64_t i = 0; i < m; ++i)
        b.scalars[k][i] = read_value(buf.data() + i * s.record_size + component_[k] * bytes, s.data_type, s.bits);
    }
    std::vector<std::vector<double>> cols = std::move(b.scalars);
    b.scalars.assign(cols.size(), {});
    for (uint64_t i = 0; i < m; ++i) {
      // without a Mass section (and so without ranges) every ion is unranged
      const int32_t sp = ranging_.species_of(mass_ >= 0 ? cols[static_cast<size_t>(mass_)][i] : -1.0);
      if (sp < 0) continue;
      b.position.insert(b.position.end(), {pos[3 * i], pos[3 * i + 1], pos[3 * i + 2]});
      b.id.push_back(static_cast<int64_t>(start + i + 1));
      b.species.push_back(sp);
      for (size_t k = 0; k < cols.size(); ++k) b.scalars[k].push_back(cols[k][i]);
    }
    sink(b, delivered);
    delivered += b.size();
  }
}

std::vector<int32_t> AptSuiteReader::final_species_order(SpeciesTable& final_table) const {
  return identity_species_order(header_.species, final_table);
}

std::string AptSuiteReader::atom_location(uint64_t i) const { return fmt::format("{}: ion {}", path_, i); }

std::string PosReader::atom_location(uint64_t i) const {
  return fmt::format("{}: record {}", path_, i);
}

}  // namespace mvis
