#include "io/native.h"

#include <fmt/format.h>

#include <cmath>

#include "io/error.h"
#include "io/text_numbers.h"

namespace mvis {

namespace {
std::vector<double> numbers(const std::vector<std::string_view>& t, size_t from, size_t count, const std::string& where,
                            const char* what) {
  if (t.size() < from + count) throw InputError(fmt::format("{}: {} needs {} numbers", where, what, count));
  std::vector<double> v(count);
  for (size_t i = 0; i < count; ++i)
    if (!parse_double(t[from + i], v[i]) || !std::isfinite(v[i]))
      throw InputError(fmt::format("{}: {}: '{}' is not a finite number", where, what, t[from + i]));
  return v;
}
}  // namespace

NativeReader::NativeReader(const std::string& path, const ReadOptions& opt, size_t block_lines)
    : ColumnTextReader(path) {
  std::string_view line;
  auto where = [&] { return fmt::format("{}:{}", path, in_->line_number()); };
  bool magic = false;
  for (;;) {
    if (!in_->next_line(line)) throw InputError(fmt::format("{}:{}: truncated: no 'atoms N' line", path, in_->line_number() + 1));
    const std::string_view s = trim(line);
    if (s.empty() || s[0] == '#') continue;
    const auto t = split_ws(s);
    if (!magic) {
      if (t[0] != kNativeMagic || t.size() < 2 || t[1] != "1")
        throw InputError(fmt::format("{}: expected '{} 1' as the first line", where(), kNativeMagic));
      magic = true;
      continue;
    }
    if (t[0] == "species") {
      // species NAME [radius R] [color r g b]
      if (t.size() < 2) throw InputError(fmt::format("{}: 'species' needs a name", where()));
      Species sp = Species::from_name(std::string(t[1]));
      for (size_t i = 2; i < t.size();) {
        if (t[i] == "radius") {
          sp.radius = numbers(t, i + 1, 1, where(), "radius")[0];
          if (!(sp.radius > 0)) throw InputError(fmt::format("{}: radius must be positive", where()));
          i += 2;
        } else if (t[i] == "color") {
          auto c = numbers(t, i + 1, 3, where(), "color");
          for (int k = 0; k < 3; ++k) {
            if (c[k] < 0 || c[k] > 1) throw InputError(fmt::format("{}: color components lie in [0, 1]", where()));
            sp.color[k] = static_cast<float>(c[k]);
          }
          i += 4;
        } else {
          throw InputError(fmt::format("{}: unknown species key '{}' (radius, color)", where(), t[i]));
        }
      }
      declared_.push_back(sp);
    } else if (t[0] == "box") {
      // box ax ay az bx by bz cx cy cz [origin x y z] [pbc T T T]
      auto e = numbers(t, 1, 9, where(), "box");
      Box b;
      for (int i = 0; i < 3; ++i) b.edges[i] = {e[3 * i], e[3 * i + 1], e[3 * i + 2]};
      for (size_t i = 10; i < t.size();) {
        if (t[i] == "origin") {
          auto o = numbers(t, i + 1, 3, where(), "origin");
          b.origin = {o[0], o[1], o[2]};
          i += 4;
        } else if (t[i] == "pbc") {
          if (t.size() < i + 4) throw InputError(fmt::format("{}: pbc needs 3 values (T/F)", where()));
          for (int k = 0; k < 3; ++k) {
            const auto v = t[i + 1 + static_cast<size_t>(k)];
            if (v != "T" && v != "F") throw InputError(fmt::format("{}: pbc value '{}' is not T or F", where(), v));
            b.periodic[k] = v == "T";
          }
          i += 4;
        } else {
          throw InputError(fmt::format("{}: unknown box key '{}' (origin, pbc)", where(), t[i]));
        }
      }
      if (!(b.volume() > 0)) throw InputError(fmt::format("{}: the box has zero volume", where()));
      b.defined = true;
      header_.box = b;
    } else if (t[0] == "crystal") {
      CrystalSpec c;
      c.name = t.size() > 1 ? std::string(s.substr(s.find(t[1]))) : "crystal";
      bool have_prim = false;
      for (;;) {
        if (!in_->next_line(line)) throw InputError(fmt::format("{}: truncated crystal block (no 'end')", where()));
        const auto u = split_ws(trim(line));
        if (u.empty() || u[0][0] == '#') continue;
        if (u[0] == "end") break;
        if (u[0] == "primitive") {
          auto p = numbers(u, 1, 9, where(), "primitive");
          for (int i = 0; i < 3; ++i) c.primitive[i] = {p[3 * i], p[3 * i + 1], p[3 * i + 2]};
          have_prim = true;
        } else if (u[0] == "basis") {
          if (u.size() < 5) throw InputError(fmt::format("{}: 'basis' needs a species and 3 fractional coordinates", where()));
          auto f = numbers(u, 2, 3, where(), "basis");
          c.basis.push_back({Species::from_name(std::string(u[1])).name, {f[0], f[1], f[2]}});
        } else {
          throw InputError(fmt::format("{}: unknown crystal key '{}' (primitive, basis, end)", where(), u[0]));
        }
      }
      if (!have_prim || c.basis.empty())
        throw InputError(fmt::format("{}: the crystal block needs 'primitive' and at least one 'basis'", where()));
      if (std::abs(det(c.primitive)) < 1e-12) throw InputError(fmt::format("{}: primitive vectors are degenerate", where()));
      crystal_ = c;
      header_.crystal = c;
    } else if (t[0] == "atoms") {
      if (t.size() != 2 || !parse_uint(t[1], header_.atoms))
        throw InputError(fmt::format("{}: expected 'atoms N'", where()));
      break;
    } else {
      throw InputError(fmt::format("{}: unknown line '{}' (species, box, crystal, atoms)", where(), std::string(t[0])));
    }
  }
  body_.path = path;
  body_.atoms = header_.atoms;
  body_.first_line = in_->line_number() + 1;
  body_.columns = {{"species", ColumnRole::Element, -1},
                   {"x", ColumnRole::Pos, 0},
                   {"y", ColumnRole::Pos, 1},
                   {"z", ColumnRole::Pos, 2}};
  body_.box = header_.box;
  body_.block_lines = block_lines;
  body_.type_names = opt.type_names;
  body_.count_what = "'atoms'";
}

NativeReader::~NativeReader() = default;

void NativeReader::stream(const AtomSink& sink) {
  stream_columns(*in_, body_, species_, sink);
  std::string_view line;
  while (in_->next_line(line))
    if (!trim(line).empty() && trim(line)[0] != '#')
      throw InputError(fmt::format("{}:{}: more atom lines than 'atoms {}'", path_, in_->line_number(), header_.atoms));
}

std::vector<int32_t> NativeReader::final_species_order(SpeciesTable& final_table) const {
  SpeciesTable t;
  auto remap = species_.final_order(t);
  final_table = SpeciesTable();
  for (size_t i = 0; i < t.size(); ++i) {
    Species s = t[i];
    for (const auto& d : declared_)
      if (d.name == s.name) s = d;
    final_table.push_back(s);
  }
  return remap;
}


}  // namespace mvis
