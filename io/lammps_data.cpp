#include "io/lammps_data.h"

#include <fmt/format.h>
#include <fmt/ranges.h>

#include <algorithm>
#include <cmath>
#include <map>

#include "io/error.h"
#include "io/progress.h"
#include "io/species.h"
#include "io/text_numbers.h"

namespace mvis {

std::string element_from_mass(double mass) {
  std::string best;
  double err = 0.1;
  for (const auto& e : elements()) {
    const double d = std::abs(e.mass - mass);
    if (d <= err) {
      err = d;
      best = e.symbol;
    }
  }
  return best;
}

namespace {
std::string_view strip_comment(std::string_view s) {
  const size_t h = s.find('#');
  return trim(h == std::string_view::npos ? s : s.substr(0, h));
}
bool is_section(std::string_view s) {
  static const char* const kSections[] = {"Atoms", "Velocities", "Masses", "Bonds", "Angles", "Dihedrals",
                                          "Impropers", "Pair Coeffs", "PairIJ Coeffs", "Bond Coeffs",
                                          "Angle Coeffs", "Dihedral Coeffs", "Improper Coeffs", "Ellipsoids",
                                          "Lines", "Triangles", "Bodies"};
  for (const char* k : kSections)
    if (s.substr(0, std::string_view(k).size()) == k) return true;
  return false;
}
}  // namespace

LammpsDataReader::LammpsDataReader(const std::string& path, const ReadOptions& opt, size_t block_lines)
    : ColumnTextReader(path) {
  std::string_view line;
  if (!in_->next_line(line)) throw InputError(fmt::format("{}: empty file, not a LAMMPS data file", path));
  Vec3 lo{0, 0, 0}, hi{0, 0, 0};
  double xy = 0, xz = 0, yz = 0;
  bool have_atoms = false, have_box[3] = {false, false, false};
  uint64_t ntypes = 0;
  std::map<int64_t, std::string> type_name;
  std::map<int64_t, bool> named_by_comment;  ///< type -> its name came from a "# Cu" comment
  // Header: "N atoms", "N atom types", "lo hi xlo xhi", "xy xz yz xy xz yz".
  for (;;) {
    if (!in_->next_line(line))
      throw InputError(fmt::format("{}:{}: truncated: no 'Atoms' section", path, in_->line_number() + 1));
    const std::string_view s = strip_comment(line);
    if (s.empty()) continue;
    if (is_section(s)) break;
    auto t = split_ws(s);
    auto num = [&](size_t i, double& v) {
      if (i >= t.size() || !parse_double(t[i], v) || !std::isfinite(v))
        throw InputError(fmt::format("{}:{}: '{}' is not a finite number", path, in_->line_number(),
                                     i < t.size() ? std::string(t[i]) : std::string("(missing)")));
    };
    if (t.size() == 2 && t[1] == "atoms") {
      if (!parse_uint(t[0], header_.atoms))
        throw InputError(fmt::format("{}:{}: the atom count '{}' is not a count", path, in_->line_number(), t[0]));
      have_atoms = true;
    } else if (t.size() == 3 && t[1] == "atom" && t[2] == "types") {
      if (!parse_uint(t[0], ntypes))
        throw InputError(fmt::format("{}:{}: the type count '{}' is not a count", path, in_->line_number(), t[0]));
    } else if (t.size() == 4 && (t[2] == "xlo" || t[2] == "ylo" || t[2] == "zlo")) {
      const int a = t[2][0] - 'x';
      num(0, lo[a]);
      num(1, hi[a]);
      have_box[a] = true;
    } else if (t.size() == 6 && t[3] == "xy") {
      num(0, xy);
      num(1, xz);
      num(2, yz);
    }
    // other header lines (bonds, extra/..., ellipsoids) do not concern atoms
  }
  if (!have_atoms) throw InputError(fmt::format("{}: the header has no 'N atoms' line", path));
  for (int a = 0; a < 3; ++a)
    if (!have_box[a]) throw InputError(fmt::format("{}: the header has no '{}lo {}hi' line", path, "xyz"[a], "xyz"[a]));
  // LAMMPS' default boundary is periodic; the data file does not say.
  header_.box = Box::lammps_triclinic(lo, hi, xy, xz, yz, {true, true, true});
  if (!(header_.box.volume() > 0)) throw InputError(fmt::format("{}: the box has zero or negative volume", path));

  // Sections up to Atoms: Masses names the types.
  for (;;) {
    const std::string_view s = strip_comment(line);
    const std::string title(s);
    if (title.rfind("Atoms", 0) == 0) break;
    const bool masses = title == "Masses";
    if (!in_->next_line(line) || !trim(line).empty())
      throw InputError(fmt::format("{}:{}: expected a blank line after '{}'", path, in_->line_number(), title));
    for (;;) {
      if (!in_->next_line(line))
        throw InputError(fmt::format("{}:{}: truncated: no 'Atoms' section", path, in_->line_number() + 1));
      if (trim(line).empty()) continue;
      if (is_section(trim(line))) break;
      if (!masses) continue;
      auto t = split_ws(strip_comment(line));
      int64_t type = 0;
      double mass = 0;
      if (t.size() < 2 || !parse_int(t[0], type) || !parse_double(t[1], mass))
        throw InputError(fmt::format("{}:{}: a Masses line needs 'type mass'", path, in_->line_number()));
      // "1 63.546 # Cu" (as ASE and many tools write) names the element
      std::string name;
      const size_t h = line.find('#');
      if (h != std::string_view::npos) {
        auto c = split_ws(line.substr(h + 1));
        if (!c.empty() && find_element(c[0])) name = std::string(c[0]);
      }
      named_by_comment[type] = !name.empty();
      if (name.empty()) name = element_from_mass(mass);
      if (!name.empty()) type_name[type] = name;
    }
  }
  // "Atoms # style"; else --atom-style; else guessed from the first line.
  std::string style = opt.atom_style;
  {
    const size_t h = line.find('#');
    if (style.empty() && h != std::string_view::npos) {
      auto c = split_ws(line.substr(h + 1));
      if (!c.empty()) style = std::string(c[0]);
    }
  }
  const uint64_t atoms_line = in_->line_number();
  if (!in_->next_line(line) || !trim(line).empty())
    throw InputError(fmt::format("{}:{}: expected a blank line after 'Atoms'", path, in_->line_number()));
  body_.first_line = in_->line_number() + 1;
  // The column count is decided before the parallel parse, from the first
  // atom line (kept and handed to the parser).
  if (header_.atoms > 0) {
    if (!in_->next_line(line))
      throw InputError(fmt::format("{}:{}: truncated: no atom lines", path, in_->line_number() + 1));
    first_atom_text_ = std::string(line) + '\n';
  }
  // the newline, trailing blanks and a trailing comment are no columns
  const std::string_view first_text(first_atom_text_.data(), first_atom_text_.empty() ? 0 : first_atom_text_.size() - 1);
  const auto first = split_ws(strip_comment(first_text));
  const size_t n = first.size();
  if (style.empty()) {
    if (n == 5 || n == 8) style = "atomic";
    else if (n == 7 || n == 10) style = "full";
    else if ((n == 6 || n == 9) && first[2].find_first_of(".eE") != std::string_view::npos) style = "charge";
    else
      throw InputError(fmt::format("{}:{}: 'Atoms' names no atom style and {} columns do not tell; use --atom-style",
                                   path, atoms_line, n));
  }
  std::vector<std::string> cols;
  if (style == "atomic") cols = {"id", "type", "x", "y", "z"};
  else if (style == "charge") cols = {"id", "type", "q", "x", "y", "z"};
  else if (style == "full") cols = {"id", "mol", "type", "q", "x", "y", "z"};
  else if (style == "molecular" || style == "bond" || style == "angle") cols = {"id", "mol", "type", "x", "y", "z"};
  else
    throw InputError(fmt::format("{}:{}: atom style '{}' is not supported (atomic, charge, full, molecular, bond, angle)",
                                 path, atoms_line, style));
  if (header_.atoms > 0) {
    if (n == cols.size() + 3) cols.insert(cols.end(), {"ix", "iy", "iz"});
    else if (n != cols.size())
      throw InputError(fmt::format("{}:{}: atom style '{}' has {} columns (or {} with image flags), found {}", path,
                                   body_.first_line, style, cols.size(), cols.size() + 3, n));
  }
  for (const auto& c : cols) {
    ColumnSpec spec{c, ColumnRole::Scalar, -1};
    if (c == "id") spec.role = ColumnRole::Id;
    else if (c == "type") spec.role = ColumnRole::Type;
    else if (c == "x" || c == "y" || c == "z") spec = {c, ColumnRole::Pos, c[0] - 'x'};
    if (spec.role == ColumnRole::Scalar) {
      spec.index = static_cast<int>(body_.scalar_names.size());
      body_.scalar_names.push_back(c);
    }
    body_.columns.push_back(spec);
  }
  header_.scalar_names = body_.scalar_names;
  body_.path = path;
  body_.atoms = header_.atoms;
  body_.box = header_.box;
  body_.block_lines = block_lines;
  body_.count_what = "the header's atom count";
  body_.hash_comments = true;  // msi2lmp and hand-made files end atom lines with "# O"
  // Names: --types, else Masses (comment or mass), else typeN.
  if (!opt.type_names.empty()) {
    body_.type_names = opt.type_names;
  } else if (!type_name.empty()) {
    // A mass is only a guess: two types with the same guessed element (LJ
    // units, all masses 1, or two force-field types of one element) are
    // left as typeN rather than merged. A comment names the element on
    // purpose, so types it names alike become one species (type kept below).
    std::map<std::string, std::vector<int64_t>> guessed;
    for (const auto& [t, nm] : type_name)
      if (!named_by_comment[t]) guessed[nm].push_back(t);
    for (const auto& [nm, ts] : guessed) {
      if (ts.size() < 2) continue;
      std::vector<std::string> kept;
      for (int64_t t : ts) {
        type_name.erase(t);
        kept.push_back(fmt::format("type{}", t));
      }
      warn(fmt::format("{}: Masses: types {} all have the mass of {}; they are kept apart as {} (name them with "
                       "--types, or with '# {}' comments in Masses)",
                       path, fmt::join(ts, ", "), nm, fmt::join(kept, ", "), nm));
    }
    const int64_t top = std::max<int64_t>(static_cast<int64_t>(ntypes),
                                          type_name.empty() ? 0 : type_name.rbegin()->first);
    if (!type_name.empty())
      for (int64_t t = 1; t <= top; ++t)
        body_.type_names.push_back(type_name.count(t) ? type_name[t] : fmt::format("type{}", t));
  }
  // Two types under one name would lose the LAMMPS type: keep it as the
  // scalar `type` then.
  {
    std::vector<std::string> sorted = body_.type_names;
    std::sort(sorted.begin(), sorted.end());
    if (std::adjacent_find(sorted.begin(), sorted.end()) != sorted.end()) {
      for (auto& c : body_.columns)
        if (c.role == ColumnRole::Type) {
          c.index = static_cast<int>(body_.scalar_names.size());
          body_.scalar_names.push_back("type");
        }
      header_.scalar_names = body_.scalar_names;
      warn(fmt::format("{}: several LAMMPS types share a species name ({}); the type is kept as the scalar 'type'",
                       path, fmt::join(body_.type_names, ",")));
    }
  }
}

LammpsDataReader::~LammpsDataReader() = default;

void LammpsDataReader::stream(const AtomSink& sink) {
  if (streamed_) throw InternalError("LammpsDataReader::stream called twice");
  streamed_ = true;
  stream_columns(*in_, body_, species_, sink, first_atom_text_);
  std::string_view line;
  while (in_->next_line(line)) {
    if (trim(line).empty()) continue;
    if (!is_section(trim(line)))
      throw InputError(fmt::format("{}:{}: more atom lines than the header's {} atoms", path_, in_->line_number(),
                                   header_.atoms));
    break;
  }
}


}  // namespace mvis
