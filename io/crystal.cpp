#include "io/crystal.h"

#include <fmt/format.h>

#include <cmath>
#include <fstream>
#include <sstream>
#include <toml++/toml.h>

#include "io/cif.h"
#include "io/error.h"
#include "io/poscar.h"
#include "io/text_numbers.h"

namespace mvis {

namespace {
CrystalSpec cubic(const std::string& name, double a, std::vector<BasisSite> basis) {
  if (!(a > 0) || !std::isfinite(a))
    throw UsageError(fmt::format("lattice constant must be a positive number, got {}", a));
  CrystalSpec c;
  c.name = name;
  c.primitive = {{{a, 0, 0}, {0, a, 0}, {0, 0, a}}};
  c.basis = std::move(basis);
  return c;
}

std::string vec_toml(const Vec3& v) { return fmt::format("[{}, {}, {}]", v[0], v[1], v[2]); }

Vec3 read_vec(const toml::node* n, const std::string& source, const std::string& field) {
  const toml::array* arr = n ? n->as_array() : nullptr;
  if (!arr || arr->size() != 3)
    throw InputError(fmt::format("{}: field '{}' must be an array of 3 numbers", source, field));
  Vec3 v;
  for (size_t i = 0; i < 3; ++i) {
    auto x = (*arr)[i].value<double>();
    if (!x || !std::isfinite(*x))
      throw InputError(fmt::format("{}: field '{}' element {} is not a finite number", source,
                                   field, i + 1));
    v[i] = *x;
  }
  return v;
}
}  // namespace

CrystalSpec CrystalSpec::fcc(const std::string& s, double a) {
  return cubic("fcc " + s, a,
               {{s, {0, 0, 0}}, {s, {0.5, 0.5, 0}}, {s, {0.5, 0, 0.5}}, {s, {0, 0.5, 0.5}}});
}

CrystalSpec CrystalSpec::bcc(const std::string& s, double a) {
  return cubic("bcc " + s, a, {{s, {0, 0, 0}}, {s, {0.5, 0.5, 0.5}}});
}

CrystalSpec CrystalSpec::diamond(const std::string& s, double a) {
  std::vector<BasisSite> b;
  for (Vec3 f : {Vec3{0, 0, 0}, Vec3{0.5, 0.5, 0}, Vec3{0.5, 0, 0.5}, Vec3{0, 0.5, 0.5}}) {
    b.push_back({s, f});
    b.push_back({s, {f[0] + 0.25, f[1] + 0.25, f[2] + 0.25}});
  }
  return cubic("diamond " + s, a, std::move(b));
}

CrystalSpec CrystalSpec::rocksalt(const std::string& cation, const std::string& anion, double a) {
  std::vector<BasisSite> b;
  for (Vec3 f : {Vec3{0, 0, 0}, Vec3{0.5, 0.5, 0}, Vec3{0.5, 0, 0.5}, Vec3{0, 0.5, 0.5}}) {
    b.push_back({cation, f});
    b.push_back({anion, {std::fmod(f[0] + 0.5, 1.0), f[1], f[2]}});  // keep fractions in [0, 1)
  }
  return cubic("rocksalt " + cation + anion, a, std::move(b));
}

Vec3 CrystalSpec::site_position(int i, int j, int k, size_t s) const {
  const Vec3& f = basis[s].fractional;
  const double u = i + f[0], v = j + f[1], w = k + f[2];
  Vec3 lattice = u * primitive[0] + v * primitive[1] + w * primitive[2];
  Vec3 rotated{dot(orientation[0], lattice), dot(orientation[1], lattice),
               dot(orientation[2], lattice)};
  return origin + rotated;
}

std::string CrystalSpec::to_toml() const {
  std::ostringstream o;
  o << "# mvis crystal spec: primitive vectors in Angstrom, basis in fractional coordinates\n";
  o << fmt::format("name = \"{}\"\n", name);
  o << fmt::format("primitive = [{}, {}, {}]\n", vec_toml(primitive[0]), vec_toml(primitive[1]),
                   vec_toml(primitive[2]));
  o << fmt::format("orientation = [{}, {}, {}]\n", vec_toml(orientation[0]),
                   vec_toml(orientation[1]), vec_toml(orientation[2]));
  o << fmt::format("origin = {}\n", vec_toml(origin));
  for (const auto& b : basis)
    o << fmt::format("\n[[basis]]\nspecies = \"{}\"\nposition = {}\n", b.species,
                     vec_toml(b.fractional));
  return o.str();
}

CrystalSpec CrystalSpec::from_toml(const std::string& text, const std::string& source) {
  toml::table t;
  try {
    t = toml::parse(text, source);
  } catch (const toml::parse_error& e) {
    throw InputError(fmt::format("{}:{}: {}", source, e.source().begin.line, e.description()));
  }
  CrystalSpec c;
  c.name = t["name"].value_or(std::string("crystal"));
  const toml::array* prim = t["primitive"].as_array();
  if (!prim || prim->size() != 3)
    throw InputError(fmt::format("{}: field 'primitive' must hold 3 vectors", source));
  for (size_t i = 0; i < 3; ++i)
    c.primitive[i] = read_vec(prim->get(i), source, fmt::format("primitive[{}]", i + 1));
  if (std::abs(det(c.primitive)) < 1e-12)
    throw InputError(fmt::format("{}: field 'primitive': vectors are linearly dependent", source));
  if (const toml::array* o = t["orientation"].as_array()) {
    if (o->size() != 3)
      throw InputError(fmt::format("{}: field 'orientation' must hold 3 vectors", source));
    for (size_t i = 0; i < 3; ++i)
      c.orientation[i] = read_vec(o->get(i), source, fmt::format("orientation[{}]", i + 1));
  }
  if (t.contains("origin")) c.origin = read_vec(t.get("origin"), source, "origin");
  const toml::array* basis = t["basis"].as_array();
  if (!basis || basis->empty())
    throw InputError(fmt::format("{}: field 'basis' must list at least one site", source));
  for (size_t i = 0; i < basis->size(); ++i) {
    const toml::table* site = basis->get(i)->as_table();
    const std::string where = fmt::format("basis[{}]", i + 1);
    if (!site) throw InputError(fmt::format("{}: field '{}' must be a table", source, where));
    auto sp = (*site)["species"].value<std::string>();
    if (!sp || sp->empty())
      throw InputError(fmt::format("{}: field '{}.species' is missing", source, where));
    c.basis.push_back({*sp, read_vec(site->get("position"), source, where + ".position")});
  }
  return c;
}

void write_crystal_toml(const CrystalSpec& spec, const std::string& path) {
  const std::string tmp = path + ".tmp";
  {
    std::ofstream f(tmp);
    f << spec.to_toml();
    f.flush();
    if (!f) throw IoError(fmt::format("{}: cannot write the crystal spec", path));
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0)
    throw IoError(fmt::format("{}: cannot rename {} into place", path, tmp));
}

CrystalSpec read_crystal_toml(const std::string& path) {
  std::ifstream f(path);
  if (!f) throw IoError(fmt::format("{}: cannot open the crystal spec", path));
  std::stringstream s;
  s << f.rdbuf();
  return CrystalSpec::from_toml(s.str(), path);
}

}  // namespace mvis

namespace mvis {

CrystalSpec read_crystal(const std::string& path) {
  const bool toml = path.size() > 5 && path.substr(path.size() - 5) == ".toml";
  if (toml) return read_crystal_toml(path);
  const bool cif = path.size() > 4 && (path.substr(path.size() - 4) == ".cif" || path.substr(path.size() - 4) == ".CIF");
  if (cif) return read_cif_crystal(path);
  if (!looks_like_poscar_name(path))
    throw UsageError(fmt::format("--crystal {}: unknown spec format (use a .toml spec, a .cif or a POSCAR/.vasp unit cell)", path));
  PoscarReader r(path, {});
  CrystalSpec c;
  c.name = path.substr(path.find_last_of('/') == std::string::npos ? 0 : path.find_last_of('/') + 1);
  const Box& box = r.header().box;
  c.primitive = box.edges;
  r.stream([&](const AtomBatch& b, uint64_t) {
    for (size_t i = 0; i < b.size(); ++i) {
      Vec3 f = box.to_fractional(b.pos(i));
      for (auto& x : f) x -= std::floor(x);  // into [0, 1)
      c.basis.push_back({r.species()[b.species[i]].name, f});
    }
  });
  if (c.basis.empty()) throw InputError(fmt::format("{}: the unit cell holds no atoms", path));
  return c;
}

Vec3 parse_vec3(const std::string& text, const std::string& what) {
  const auto parts = split_commas(text);
  Vec3 v{};
  if (parts.size() != 3) throw UsageError(fmt::format("{}: '{}' is not x,y,z", what, text));
  for (int i = 0; i < 3; ++i)
    if (!parse_double(trim(parts[i]), v[i]) || !std::isfinite(v[i]))
      throw UsageError(fmt::format("{}: '{}' is not a number", what, parts[i]));
  return v;
}

Mat3 parse_orientation(const std::string& text, const std::string& what) {
  Mat3 m{};
  size_t b = 0;
  for (int r = 0; r < 3; ++r) {
    size_t e = text.find(';', b);
    if ((e == std::string::npos) != (r == 2))
      throw UsageError(fmt::format("{}: '{}' is not three rows a,b,c;d,e,f;g,h,i", what, text));
    m[r] = parse_vec3(text.substr(b, e == std::string::npos ? std::string::npos : e - b), what);
    b = e + 1;
  }
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      if (std::abs(dot(m[i], m[j]) - (i == j ? 1.0 : 0.0)) > 1e-6)
        throw UsageError(fmt::format("{}: the rows of '{}' are not orthonormal (a rotation is needed)", what, text));
  if (det(m) < 0) throw UsageError(fmt::format("{}: '{}' is a reflection, not a rotation", what, text));
  return m;
}

}  // namespace mvis
