#include "io/poscar.h"

#include <fmt/format.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <numeric>

#include "io/column_text.h"
#include "io/error.h"
#include "io/text_numbers.h"
#include "io/text_reader.h"

namespace mvis {

bool looks_like_poscar_name(const std::string& path) {
  std::string base = path.substr(path.find_last_of('/') == std::string::npos ? 0 : path.find_last_of('/') + 1);
  std::string up = base;
  for (auto& c : up) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
  auto ends = [&](const std::string& s) { return up.size() >= s.size() && up.compare(up.size() - s.size(), s.size(), s) == 0; };
  return up.find("POSCAR") != std::string::npos || up.find("CONTCAR") != std::string::npos || ends(".VASP") ||
         ends(".POSCAR");
}

PoscarReader::PoscarReader(const std::string& path, const ReadOptions& opt) : WholeFileReader(path) {
  LineReader in(path);
  size_ = in.source().file_size();
  std::string_view line;
  auto next = [&](const char* what) -> std::string {
    if (!in.next_line(line))
      throw InputError(fmt::format("{}:{}: truncated: expected {}", path, in.line_number() + 1, what));
    return std::string(line);
  };
  // The numbers a line starts with (comments may follow them).
  auto leading_numbers = [](const std::string& l) {
    std::vector<double> v;
    for (auto x : split_ws(l)) {
      double d;
      if (!parse_double(x, d)) break;
      v.push_back(d);
    }
    return v;
  };
  auto numbers = [&](const std::string& l, size_t want, const char* what) {
    std::vector<double> v = leading_numbers(l);
    if (v.size() < want || !std::all_of(v.begin(), v.begin() + static_cast<long>(want), [](double d) { return std::isfinite(d); }))
      throw InputError(fmt::format("{}:{}: expected {} numbers for {}", path, in.line_number(), want, what));
    v.resize(want);
    return v;
  };
  const std::string comment = next("the comment line");
  std::vector<double> scale = leading_numbers(next("the scale factor"));
  if (scale.size() != 1 && scale.size() != 3)
    throw InputError(fmt::format("{}:{}: the scale line needs 1 or 3 numbers", path, in.line_number()));
  Mat3 cell;
  for (int i = 0; i < 3; ++i) {
    auto v = numbers(next("a lattice vector"), 3, "a lattice vector");
    cell[i] = {v[0], v[1], v[2]};
  }
  if (scale.size() == 3) {
    if (std::any_of(scale.begin(), scale.end(), [](double d) { return d <= 0; }))
      throw InputError(fmt::format("{}:2: three scale factors must be positive", path));
    for (int i = 0; i < 3; ++i)
      for (int a = 0; a < 3; ++a) cell[i][a] *= scale[a];
  } else if (scale[0] < 0) {
    // a negative scale is the wanted cell volume
    const double v0 = std::abs(det(cell));
    if (!(v0 > 0)) throw InputError(fmt::format("{}: the lattice vectors have zero volume", path));
    const double f = std::cbrt(-scale[0] / v0);
    for (auto& r : cell) r = f * r;
    scale = {f};
  } else if (scale[0] == 0) {
    throw InputError(fmt::format("{}:2: the scale factor is zero", path));
  } else {
    for (auto& r : cell) r = scale[0] * r;
  }
  if (!(std::abs(det(cell)) > 0)) throw InputError(fmt::format("{}: the lattice vectors have zero volume", path));
  // VASP 5: a line of names, then counts; VASP 4: counts only.
  std::string l = next("the species or counts line");
  std::vector<std::string> names;
  auto toks = split_ws(l);
  uint64_t dummy;
  // Names wrap over as many lines as they need: up to the first line that
  // starts with a count.
  while (!toks.empty() && !parse_uint(toks[0], dummy)) {
    for (auto t : toks) {
      std::string n(t);
      if (n[0] == '!' || n[0] == '#') break;
      // "Si_pv/12345" (POTCAR labels) -> "Si"
      n = n.substr(0, n.find_first_of("_/"));
      names.push_back(n);
    }
    l = next("the counts line");
    toks = split_ws(l);
  }
  std::vector<uint64_t> counts;
  auto take_counts = [&] {
    for (auto t : toks) {
      uint64_t c;
      if (!parse_uint(t, c)) break;
      counts.push_back(c);
    }
  };
  take_counts();
  if (counts.empty()) throw InputError(fmt::format("{}:{}: expected the atom counts per species", path, in.line_number()));
  // Many species: the counts may wrap over several lines (as the names may, above).
  while (!names.empty() && counts.size() < names.size()) {
    l = next("the rest of the counts line");
    toks = split_ws(l);
    const size_t before = counts.size();
    take_counts();
    if (counts.size() == before)
      throw InputError(fmt::format("{}:{}: {} species names but {} counts", path, in.line_number() - 1, names.size(),
                                   before));
  }
  if (names.empty()) {
    if (opt.type_names.size() >= counts.size()) names.assign(opt.type_names.begin(), opt.type_names.begin() + static_cast<long>(counts.size()));
    else
      for (size_t i = 0; i < counts.size(); ++i) names.push_back(fmt::format("type{}", i + 1));
  }
  if (names.size() != counts.size())
    throw InputError(fmt::format("{}:{}: {} species names but {} counts", path, in.line_number(), names.size(), counts.size()));
  // iFit and others indent these lines: only the first letter after the blanks counts
  l = std::string(trim(next("the coordinate mode")));
  bool selective = false;
  if (!l.empty() && (l[0] == 'S' || l[0] == 's')) {
    selective = true;
    l = std::string(trim(next("the coordinate mode")));
  }
  const char mode = l.empty() ? ' ' : static_cast<char>(std::toupper(static_cast<unsigned char>(l[0])));
  if (mode != 'D' && mode != 'C' && mode != 'K')
    throw InputError(fmt::format("{}:{}: expected 'Direct' or 'Cartesian', found '{}'", path, in.line_number(), l));
  const bool cartesian = mode != 'D';

  Box box;
  box.edges = cell;
  box.periodic = {true, true, true};
  box.defined = true;
  header_.box = box;
  for (const auto& n : names) header_.species.intern(n);
  const uint64_t total = std::accumulate(counts.begin(), counts.end(), uint64_t{0});
  header_.atoms = total;
  first_line_ = in.line_number() + 1;
  if (selective) header_.scalar_names = {"selective_x", "selective_y", "selective_z"};
  atoms_.scalar_names = header_.scalar_names;
  atoms_.scalars.assign(header_.scalar_names.size(), {});
  atoms_.reserve(total);
  uint64_t i = 0;
  for (size_t s = 0; s < counts.size(); ++s) {
    const int32_t sp = header_.species.find(Species::from_name(names[s]).name).value();
    for (uint64_t k = 0; k < counts[s]; ++k, ++i) {
      const std::string ln = next("an atom line");
      auto t = split_ws(ln);
      if (t.size() < (selective ? 6u : 3u))
        throw InputError(fmt::format("{}:{}: expected {} columns, found {}", path, in.line_number(), selective ? 6 : 3, t.size()));
      Vec3 r;
      for (int a = 0; a < 3; ++a)
        if (!parse_double(t[a], r[a]) || !std::isfinite(r[a]))
          throw InputError(fmt::format("{}:{}: coordinate '{}' is not a finite number", path, in.line_number(), t[a]));
      if (cartesian) r = (scale.size() == 3) ? Vec3{r[0] * scale[0], r[1] * scale[1], r[2] * scale[2]} : scale[0] * r;
      else r = box.to_cartesian(r);
      atoms_.position.insert(atoms_.position.end(), {r[0], r[1], r[2]});
      atoms_.species.push_back(sp);
      atoms_.id.push_back(static_cast<int64_t>(i + 1));
      if (selective)
        for (int a = 0; a < 3; ++a) {
          const std::string_view f = t[3 + a];
          if (f != "T" && f != "F")
            throw InputError(fmt::format("{}:{}: selective dynamics flag '{}' is not T or F", path, in.line_number(), f));
          atoms_.scalars[a].push_back(f == "T" ? 1.0 : 0.0);
        }
    }
  }
}

std::string PoscarReader::atom_location(uint64_t i) const { return fmt::format("{}:{}", path_, first_line_ + i); }

}  // namespace mvis
