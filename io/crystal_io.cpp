// The crystal spec's files: its TOML form, and unit cells read from CIF or
// POSCAR (formats, so not in the core library with the spec itself).
#include <fmt/format.h>

#include <cmath>
#include <fstream>
#include <sstream>
#include <toml++/toml.h>

#include "io/cif.h"
#include "io/crystal.h"
#include "io/error.h"
#include "io/poscar.h"

namespace mvis {

namespace {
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

}  // namespace mvis
