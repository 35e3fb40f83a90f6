#include "io/extxyz.h"

#include <fmt/format.h>

#include <algorithm>
#include <cctype>
#include <cmath>

#include "io/error.h"
#include "io/progress.h"
#include "io/text_numbers.h"

namespace mvis {

namespace {
std::string lower(std::string s) {
  for (auto& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}
bool is_true(std::string_view t) { return t == "T" || t == "t" || t == "True" || t == "true" || t == "1"; }
bool is_false(std::string_view t) { return t == "F" || t == "f" || t == "False" || t == "false" || t == "0"; }
}  // namespace

std::vector<std::pair<std::string, std::string>> parse_extxyz_comment(std::string_view s, const std::string& where) {
  std::vector<std::pair<std::string, std::string>> out;
  size_t i = 0;
  auto skip_ws = [&] {
    while (i < s.size() && (s[i] == ' ' || s[i] == '\t')) ++i;
  };
  auto read_value = [&]() -> std::string {
    if (i < s.size() && (s[i] == '"' || s[i] == '\'' || s[i] == '{')) {
      const char close = s[i] == '{' ? '}' : s[i];
      const size_t e = s.find(close, i + 1);
      if (e == std::string_view::npos) throw InputError(fmt::format("{}: unterminated quote in the comment line", where));
      std::string v(s.substr(i + 1, e - i - 1));
      i = e + 1;
      return v;
    }
    const size_t b = i;
    while (i < s.size() && s[i] != ' ' && s[i] != '\t') ++i;
    return std::string(s.substr(b, i - b));
  };
  for (;;) {
    skip_ws();
    if (i >= s.size()) break;
    const size_t b = i;
    while (i < s.size() && s[i] != '=' && s[i] != ' ' && s[i] != '\t') ++i;
    std::string key(s.substr(b, i - b));
    skip_ws();
    if (i < s.size() && s[i] == '=') {
      ++i;
      skip_ws();
      out.emplace_back(key, read_value());
    } else {
      out.emplace_back(key, "T");
    }
  }
  return out;
}

ExtXyzReader::ExtXyzReader(const std::string& path, const ReadOptions& opt, size_t block_lines)
    : ColumnTextReader(path) {
  body_.path = path;
  body_.block_lines = block_lines;
  body_.type_names = opt.type_names;
  body_.count_what = "the atom count";
  int64_t target = opt.frame;
  if (target < 0) {
    // Count frames on a first read, then reopen.
    uint64_t frames = 0;
    std::string_view line;
    while (in_->next_line(line)) {
      if (trim(line).empty()) continue;
      uint64_t n = 0;
      if (!parse_uint(trim(line), n))
        throw InputError(fmt::format("{}:{}: expected the atom count of a frame, found '{}'", path,
                                     in_->line_number(), std::string(line.substr(0, 40))));
      if (in_->skip_lines(n + 1) != n + 1)
        throw InputError(fmt::format("{}:{}: truncated in frame {}", path, in_->line_number(), frames));
      ++frames;
    }
    if (frames == 0) throw InputError(fmt::format("{}: empty file, not an XYZ file", path));
    target = static_cast<int64_t>(frames - 1);
    in_ = std::make_unique<LineReader>(path);
  }
  std::string_view line;
  for (int64_t f = 0;; ++f) {
    do {
      if (!in_->next_line(line)) {
        if (f == 0) throw InputError(fmt::format("{}: empty file, not an XYZ file", path));
        throw InputError(fmt::format("{}: has {} frame(s); frame {} does not exist", path, f, target));
      }
    } while (trim(line).empty());
    uint64_t n = 0;
    if (!parse_uint(trim(line), n))
      throw InputError(fmt::format("{}:{}: expected the atom count of a frame, found '{}'", path, in_->line_number(),
                                   std::string(line.substr(0, 40))));
    if (f < target) {
      if (in_->skip_lines(n + 1) != n + 1)
        throw InputError(fmt::format("{}:{}: truncated: frame {} has fewer than {} atom lines", path,
                                     in_->line_number(), f, n));
      continue;
    }
    header_.atoms = n;
    if (!in_->next_line(line))
      throw InputError(fmt::format("{}:{}: truncated: no comment line", path, in_->line_number() + 1));
    parse_comment(line);
    body_.atoms = n;
    body_.first_line = in_->line_number() + 1;
    break;
  }
}

ExtXyzReader::~ExtXyzReader() = default;

void ExtXyzReader::parse_comment(std::string_view line) {
  const std::string where = fmt::format("{}:{}", path_, in_->line_number());
  auto kv = parse_extxyz_comment(line, where);
  std::string props = "species:S:1:pos:R:3";
  bool have_lattice = false, have_pbc = false;
  Box box;
  for (const auto& [k, v] : kv) {
    const std::string key = lower(k);
    if (key == "lattice") {
      auto t = split_ws(v);
      if (t.size() != 9) throw InputError(fmt::format("{}: Lattice needs 9 numbers, has {}", where, t.size()));
      for (int i = 0; i < 9; ++i)
        if (!parse_double(t[i], box.edges[i / 3][i % 3]) || !std::isfinite(box.edges[i / 3][i % 3]))
          throw InputError(fmt::format("{}: Lattice value '{}' is not a finite number", where, t[i]));
      have_lattice = true;
    } else if (key == "origin") {
      auto t = split_ws(v);
      if (t.size() != 3) throw InputError(fmt::format("{}: Origin needs 3 numbers", where));
      for (int i = 0; i < 3; ++i)
        if (!parse_double(t[i], box.origin[i])) throw InputError(fmt::format("{}: Origin value '{}' is not a number", where, t[i]));
    } else if (key == "properties") {
      props = v;
    } else if (key == "pbc") {
      auto t = split_ws(v);
      if (t.size() != 3) throw InputError(fmt::format("{}: pbc needs 3 values (T/F)", where));
      for (int i = 0; i < 3; ++i) {
        if (is_true(t[i])) box.periodic[i] = true;
        else if (is_false(t[i])) box.periodic[i] = false;
        else throw InputError(fmt::format("{}: pbc value '{}' is not T or F", where, t[i]));
      }
      have_pbc = true;
    } else if (key == "time") {
      double t = 0;
      if (parse_double(v, t)) {
        header_.time = t;
        header_.has_time = true;
      }
    }
  }
  if (have_lattice) {
    if (!(box.volume() > 0)) throw InputError(fmt::format("{}: Lattice has zero volume", where));
    box.defined = true;
    if (!have_pbc) box.periodic = {true, true, true};  // as ASE reads it
  }
  header_.box = box;

  // Properties=name:type:count:...
  std::vector<std::string> parts;
  {
    size_t b = 0;
    while (b <= props.size()) {
      size_t e = props.find(':', b);
      if (e == std::string::npos) e = props.size();
      parts.push_back(props.substr(b, e - b));
      b = e + 1;
    }
  }
  if (parts.size() % 3 != 0) throw InputError(fmt::format("{}: Properties '{}' is not name:type:count triples", where, props));
  bool have_pos = false, have_species = false;
  for (size_t p = 0; p < parts.size(); p += 3) {
    const std::string& name = parts[p];
    const std::string type = parts[p + 1];
    uint64_t count = 0;
    if (!parse_uint(parts[p + 2], count) || count == 0)
      throw InputError(fmt::format("{}: Properties: column count of '{}' is '{}'", where, name, parts[p + 2]));
    const std::string lname = lower(name);
    if ((lname == "pos" || lname == "positions") && type == "R" && count == 3 && !have_pos) {
      for (int a = 0; a < 3; ++a) body_.columns.push_back({name, ColumnRole::Pos, a});
      have_pos = true;
      continue;
    }
    if ((lname == "species" || lname == "element") && type == "S" && count == 1 && !have_species) {
      body_.columns.push_back({name, ColumnRole::Element, -1});
      have_species = true;
      continue;
    }
    if ((lname == "z" || lname == "numbers") && type == "I" && count == 1 && !have_species) {
      // atomic numbers: keep as a scalar; species need names
      body_.columns.push_back({name, ColumnRole::Scalar, static_cast<int>(body_.scalar_names.size())});
      body_.scalar_names.push_back(name);
      continue;
    }
    if (lname == "id" && type == "I" && count == 1) {
      body_.columns.push_back({name, ColumnRole::Id, -1});
      continue;
    }
    if (type != "R" && type != "I" && type != "L" && type != "S")
      throw InputError(fmt::format("{}: Properties: column '{}' has unknown type '{}' (R, I, L or S)", where, name, type));
    if (type == "S") {
      warn(fmt::format("{}: text column '{}' is not kept (only numbers are per-atom scalars)", where, name));
      for (uint64_t k = 0; k < count; ++k) body_.columns.push_back({name, ColumnRole::Skip, -1});
      continue;
    }
    static const char* const kAxes[] = {"x", "y", "z"};
    for (uint64_t k = 0; k < count; ++k) {
      const std::string sname = count == 1 ? name : (count == 3 ? fmt::format("{}_{}", name, kAxes[k]) : fmt::format("{}_{}", name, k));
      body_.columns.push_back({sname, type == "L" ? ColumnRole::Bool : ColumnRole::Scalar,
                               static_cast<int>(body_.scalar_names.size())});
      body_.scalar_names.push_back(sname);
    }
  }
  if (!have_pos) throw InputError(fmt::format("{}: Properties has no pos:R:3 column", where));
  if (!have_species) body_.default_species.assign(1, 'X');  // (assign from a literal trips GCC 12 -Wrestrict)
  header_.scalar_names = body_.scalar_names;
  body_.box = box;
}

void ExtXyzReader::stream(const AtomSink& sink) {
  if (streamed_) throw InternalError("ExtXyzReader::stream called twice");
  streamed_ = true;
  stream_body(sink);
  // What follows must be another frame (a count line) or nothing.
  std::string_view line;
  while (in_->next_line(line)) {
    if (trim(line).empty()) continue;
    uint64_t n = 0;
    if (!parse_uint(trim(line), n))
      throw InputError(fmt::format("{}:{}: more atom lines than the atom count ({})", path_, in_->line_number(),
                                   header_.atoms));
    break;
  }
}


}  // namespace mvis
