#include "render/scene.h"

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <toml++/toml.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <map>
#include <sstream>

#include "io/error.h"

namespace mvis {

std::vector<std::string> colormap_presets() { return {"viridis", "inferno", "coolwarm", "grey"}; }

namespace {

// indexed by the enums' values
constexpr std::array<const char*, 5> kModes = {"volume-surface", "xray", "surface", "atoms", "volume"};
constexpr std::array<const char*, 2> kXrayMaps = {"linear", "beer-lambert"};
const std::vector<std::string> kViews = {"iso", "+x", "-x", "+y", "-y", "+z", "-z"};

bool known(const std::vector<std::string>& v, const std::string& s) {
  return std::find(v.begin(), v.end(), s) != v.end();
}

/// Reads one TOML table into a scene, refusing keys it does not know.
class Reader {
 public:
  Reader(const toml::table& root, const std::string& source) : root_(root), source_(source) {
    static const std::map<std::string, std::vector<std::string>> kKeys = {
        {"image", {"mode", "width", "height", "tile", "background", "legend"}},
        {"camera", {"view", "azimuth", "elevation", "fov", "orthographic", "zoom", "eye", "target", "up"}},
        {"volume", {"color_by", "colormap", "colormap_entries", "range", "density", "mesh"}},
        {"defects", {"base_color", "positional_color", "extra_color", "vacancy_color", "multipliers"}},
        {"surface", {"show", "color", "opacity", "ambient", "diffuse", "specular", "shininess", "smooth"}},
        {"light", {"direction", "directions"}},
        {"xray", {"map", "mu", "max", "color"}},
        {"atoms", {"radius_scale", "color_by", "clean_opacity", "defect_threshold", "wrap"}}};
    for (const auto& [k, v] : root) {
      const std::string key(k.str());
      if (key == "cut") {
        const toml::array* a = v.as_array();
        if (!a) throw InputError(fmt::format("{}: 'cut' must be an array of tables [[cut]] with point and normal", source));
        for (size_t i = 0; i < a->size(); ++i) {
          const toml::table* t = (*a)[i].as_table();
          if (!t) throw InputError(fmt::format("{}: cut {} must be a table with point and normal", source, i + 1));
          for (const auto& [kk, vv] : *t)
            if (kk.str() != "point" && kk.str() != "normal")
              throw InputError(fmt::format("{}: unknown key 'cut.{}' (known: point, normal)", source, kk.str()));
        }
        continue;
      }
      auto it = kKeys.find(key);
      if (it == kKeys.end())
        throw InputError(fmt::format("{}: unknown table [{}] (known: image, camera, volume, defects, surface, atoms, cut, light, xray)",
                                     source, key));
      const toml::table* t = v.as_table();
      if (!t) throw InputError(fmt::format("{}: '{}' must be a table", source, key));
      for (const auto& [kk, vv] : *t)
        if (!known(it->second, std::string(kk.str())))
          throw InputError(fmt::format("{}: unknown key '{}.{}' (known: {})", source, key, kk.str(),
                                       fmt::join(it->second, ", ")));
    }
  }

  const toml::node* node(const char* table, const char* key) const {
    const toml::table* t = root_[table].as_table();
    return t ? t->get(key) : nullptr;
  }
  std::string where(const char* table, const char* key) const { return fmt::format("{}: {}.{}", source_, table, key); }

  void get(const char* t, const char* k, double& out) const {
    if (const auto* n = node(t, k)) {
      auto v = n->value<double>();
      if (!v || !std::isfinite(*v)) throw InputError(where(t, k) + " must be a finite number");
      out = *v;
    }
  }
  void get(const char* t, const char* k, int& out) const {
    if (const auto* n = node(t, k)) {
      auto v = n->value<int64_t>();
      if (!v || !n->is_integer()) throw InputError(where(t, k) + " must be an integer");
      if (*v < -(1LL << 30) || *v > (1LL << 30)) throw InputError(where(t, k) + " is out of range");
      out = int(*v);
    }
  }
  void get(const char* t, const char* k, bool& out) const {
    if (const auto* n = node(t, k)) {
      auto v = n->value<bool>();
      if (!v) throw InputError(where(t, k) + " must be true or false");
      out = *v;
    }
  }
  void get(const char* t, const char* k, std::string& out) const {
    if (const auto* n = node(t, k)) {
      auto v = n->value<std::string>();
      if (!v) throw InputError(where(t, k) + " must be a string");
      out = *v;
    }
  }
  std::vector<double> numbers(const toml::node* n, const std::string& w, size_t count) const {
    const toml::array* a = n->as_array();
    if (!a || a->size() != count) throw InputError(fmt::format("{} must be an array of {} numbers", w, count));
    std::vector<double> out;
    for (size_t i = 0; i < count; ++i) {
      auto v = (*a)[i].value<double>();
      if (!v || !std::isfinite(*v)) throw InputError(fmt::format("{} element {} is not a finite number", w, i + 1));
      out.push_back(*v);
    }
    return out;
  }
  template <size_t N, class T>
  void get(const char* t, const char* k, std::array<T, N>& out) const {
    if (const auto* n = node(t, k)) {
      const auto v = numbers(n, where(t, k), N);
      for (size_t i = 0; i < N; ++i) out[i] = T(v[i]);
    }
  }
  void get(const char* t, const char* k, std::optional<Vec3>& out) const {
    if (const auto* n = node(t, k)) {
      const auto v = numbers(n, where(t, k), 3);
      out = Vec3{v[0], v[1], v[2]};
    }
  }

 private:
  const toml::table& root_;
  std::string source_;
};

std::string read_text(const std::string& path, const char* what) {
  std::ifstream f(path);
  if (!f) throw IoError(fmt::format("{}: cannot open the {}", path, what));
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

void read_camera(const Reader& r, Scene& s) {
  r.get("camera", "view", s.view);
  r.get("camera", "azimuth", s.azimuth);
  r.get("camera", "elevation", s.elevation);
  r.get("camera", "fov", s.fov);
  r.get("camera", "orthographic", s.orthographic);
  r.get("camera", "zoom", s.zoom);
  r.get("camera", "eye", s.eye);
  r.get("camera", "target", s.target);
  r.get("camera", "up", s.up);
}

std::string num(double v) { return fmt::format("{}", v); }
template <size_t N, class T>
std::string arr(const std::array<T, N>& a) {
  std::string s = "[";
  for (size_t i = 0; i < N; ++i) s += (i ? ", " : "") + num(double(a[i]));
  return s + "]";
}
std::string str(const std::string& s) {
  std::string out = "\"";
  for (char c : s) {
    if (c == '"' || c == '\\') out += '\\';
    out += c;
  }
  return out + "\"";
}

}  // namespace

const char* to_string(RenderMode m) { return kModes.at(size_t(m)); }
const char* to_string(XrayMap m) { return kXrayMaps.at(size_t(m)); }

RenderMode parse_render_mode(const std::string& text, const std::string& source) {
  for (size_t i = 0; i < kModes.size(); ++i)
    if (text == kModes[i]) return RenderMode(i);
  throw InputError(fmt::format("{}: image.mode '{}' is not a mode ({})", source, text, fmt::join(kModes, ", ")));
}

XrayMap parse_xray_map(const std::string& text, const std::string& source) {
  for (size_t i = 0; i < kXrayMaps.size(); ++i)
    if (text == kXrayMaps[i]) return XrayMap(i);
  throw InputError(fmt::format("{}: xray.map must be linear or beer-lambert", source));
}

bool is_gl_mode(RenderMode m) { return m == RenderMode::Surface || m == RenderMode::Atoms || m == RenderMode::Volume; }

Scene Scene::from_toml(const std::string& text, const std::string& source) {
  toml::table root;
  try {
    root = toml::parse(text, source);
  } catch (const toml::parse_error& e) {
    throw InputError(fmt::format("{}: line {}: {}", source, e.source().begin.line, e.description()));
  }
  const Reader r(root, source);
  Scene s;
  std::string mode = to_string(s.mode), xray_map = to_string(s.xray_map);
  r.get("image", "mode", mode);
  r.get("image", "width", s.width);
  r.get("image", "height", s.height);
  r.get("image", "tile", s.tile);
  r.get("image", "background", s.background);
  r.get("image", "legend", s.legend);
  read_camera(r, s);
  r.get("volume", "color_by", s.color_by);
  r.get("volume", "colormap", s.colormap);
  r.get("volume", "mesh", s.mesh);
  if (const auto* n = r.node("volume", "colormap_entries")) {
    const toml::array* a = n->as_array();
    if (!a || a->empty())
      throw InputError(r.where("volume", "colormap_entries") + " must be an array of [value, r, g, b, opacity] rows");
    for (size_t i = 0; i < a->size(); ++i) {
      const auto v = r.numbers(&(*a)[i], fmt::format("{} row {}", r.where("volume", "colormap_entries"), i + 1), 5);
      s.colormap_entries.push_back({v[0], v[1], v[2], v[3], v[4]});
    }
  }
  if (const auto* n = r.node("volume", "range")) {
    const auto v = r.numbers(n, r.where("volume", "range"), 2);
    s.range_lo = v[0];
    s.range_hi = v[1];
  }
  r.get("volume", "density", s.density);
  r.get("defects", "base_color", s.base_color);
  r.get("defects", "positional_color", s.positional_color);
  r.get("defects", "extra_color", s.extra_color);
  r.get("defects", "vacancy_color", s.vacancy_color);
  r.get("defects", "multipliers", s.multipliers);
  r.get("surface", "show", s.surface);
  r.get("surface", "color", s.surface_color);
  r.get("surface", "opacity", s.surface_opacity);
  r.get("surface", "ambient", s.ambient);
  r.get("surface", "diffuse", s.diffuse);
  r.get("surface", "specular", s.specular);
  r.get("surface", "shininess", s.shininess);
  r.get("surface", "smooth", s.smooth);
  if (const toml::array* cuts = root["cut"].as_array()) {
    for (size_t i = 0; i < cuts->size(); ++i) {
      const toml::table& t = *(*cuts)[i].as_table();
      CutPlane c;
      for (const char* key : {"point", "normal"}) {
        const toml::node* n = t.get(key);
        if (!n) throw InputError(fmt::format("{}: cut {} has no '{}'", source, i + 1, key));
        const auto v = r.numbers(n, fmt::format("{}: cut {} {}", source, i + 1, key), 3);
        (std::string(key) == "point" ? c.point : c.normal) = Vec3{v[0], v[1], v[2]};
      }
      s.cuts.push_back(c);
    }
  }
  std::optional<Vec3> light;
  r.get("light", "direction", light);
  if (light) s.lights = {*light};
  if (const auto* n = r.node("light", "directions")) {
    if (light) throw InputError(r.where("light", "directions") + " and light.direction: give one of them");
    const toml::array* a = n->as_array();
    if (!a || a->empty()) throw InputError(r.where("light", "directions") + " must be an array of [x, y, z] rows");
    s.lights.clear();
    for (size_t i = 0; i < a->size(); ++i) {
      const auto v = r.numbers(&(*a)[i], fmt::format("{} row {}", r.where("light", "directions"), i + 1), 3);
      s.lights.push_back({v[0], v[1], v[2]});
    }
  }
  r.get("atoms", "radius_scale", s.radius_scale);
  r.get("atoms", "color_by", s.atom_color_by);
  r.get("atoms", "clean_opacity", s.clean_opacity);
  r.get("atoms", "defect_threshold", s.defect_threshold);
  r.get("atoms", "wrap", s.atoms_wrap);
  r.get("xray", "map", xray_map);
  r.get("xray", "mu", s.xray_mu);
  r.get("xray", "max", s.xray_max);
  r.get("xray", "color", s.xray_color);
  // image.mode was validate's first check and xray.map came after the
  // atoms.* ones: a file with several mistakes reports much the same first
  s.mode = parse_render_mode(mode, source);
  s.validate(source);
  s.xray_map = parse_xray_map(xray_map, source);
  return s;
}

std::vector<Scene> Scene::views_from_file(const std::string& path) const {
  toml::table root;
  try {
    root = toml::parse(read_text(path, "views file"), path);
  } catch (const toml::parse_error& e) {
    throw InputError(fmt::format("{}: line {}: {}", path, e.source().begin.line, e.description()));
  }
  for (const auto& [k, v] : root)
    if (k.str() != "view") throw InputError(fmt::format("{}: unknown key '{}' (a views file holds [[view]] tables)", path, k.str()));
  const toml::array* views = root["view"].as_array();
  if (!views || views->empty()) throw InputError(fmt::format("{}: no [[view]] tables", path));
  std::vector<Scene> out;
  for (size_t i = 0; i < views->size(); ++i) {
    const std::string where = fmt::format("{}: view {}", path, i + 1);
    const toml::table* t = (*views)[i].as_table();
    if (!t) throw InputError(where + " must be a table of camera keys");
    toml::table one;
    one.insert("camera", *t);
    Scene s = *this;
    read_camera(Reader(one, where), s);
    s.validate(where);
    out.push_back(std::move(s));
  }
  return out;
}

Scene Scene::from_file(const std::string& path) { return from_toml(read_text(path, "scene file"), path); }

void Scene::validate(const std::string& source) const {
  auto bad = [&](const std::string& key, const std::string& why) {
    return InputError(fmt::format("{}: {} {}", source, key, why));
  };
  if (width < 1 || height < 1 || width > 65536 || height > 65536)
    throw bad("image.width/height", fmt::format("{}x{} is out of range (1..65536)", width, height));
  if (tile < 16 || tile > 8192) throw bad("image.tile", fmt::format("{} is out of range (16..8192)", tile));
  auto unit = [&](const std::string& key, const float* c, size_t n) {
    for (size_t i = 0; i < n; ++i)
      if (!(c[i] >= 0 && c[i] <= 1)) throw bad(key, "components must lie in [0, 1]");
  };
  unit("image.background", background.data(), 3);
  if (!known(kViews, view)) throw bad("camera.view", fmt::format("'{}' is not a preset ({})", view, fmt::join(kViews, ", ")));
  if (!(fov > 0.5 && fov < 170)) throw bad("camera.fov", "must lie in (0.5, 170) degrees");
  if (!(zoom > 0)) throw bad("camera.zoom", "must be positive");
  if (bool(eye) != bool(target) || bool(eye) != bool(up)) throw bad("camera.eye/target/up", "must be given together");
  if (eye && norm(*target - *eye) == 0) throw bad("camera.eye", "equals camera.target");
  if (eye && norm(cross(*target - *eye, *up)) == 0) throw bad("camera.up", "is parallel to the view direction");
  if (mesh != "simplified" && mesh != "full")
    throw bad("volume.mesh", fmt::format("'{}' is neither 'simplified' nor 'full'", mesh));
  if (colormap_entries.empty() && !known(colormap_presets(), colormap))
    throw bad("volume.colormap", fmt::format("'{}' is not a preset ({})", colormap, fmt::join(colormap_presets(), ", ")));
  for (size_t i = 0; i < colormap_entries.size(); ++i) {
    const auto& e = colormap_entries[i];
    for (size_t k = 1; k < 5; ++k)
      if (!(e[k] >= 0 && e[k] <= 1)) throw bad(fmt::format("volume.colormap_entries row {}", i + 1), "colour and opacity must lie in [0, 1]");
    if (e[4] >= 1) throw bad(fmt::format("volume.colormap_entries row {}", i + 1), "opacity per A must be below 1");
    if (i && !(e[0] > colormap_entries[i - 1][0]))
      throw bad(fmt::format("volume.colormap_entries row {}", i + 1), "values must increase");
  }
  if (range_lo && !(*range_hi > *range_lo)) throw bad("volume.range", "must be [lo, hi] with hi > lo");
  if (!(density >= 0)) throw bad("volume.density", "must not be negative");
  for (const auto& [key, c] : {std::pair<const char*, const Rgba*>{"defects.base_color", &base_color},
                               {"defects.positional_color", &positional_color},
                               {"defects.extra_color", &extra_color},
                               {"defects.vacancy_color", &vacancy_color}}) {
    unit(key, c->data(), 4);
    if ((*c)[3] >= 1) throw bad(key, "opacity per A must be below 1");
  }
  for (double m : multipliers)
    if (!(m >= 0)) throw bad("defects.multipliers", "must not be negative");
  unit("surface.color", surface_color.data(), 3);
  if (!(surface_opacity >= 0 && surface_opacity <= 1)) throw bad("surface.opacity", "must lie in [0, 1]");
  for (const auto& [key, v] : {std::pair<const char*, double>{"surface.ambient", ambient}, {"surface.diffuse", diffuse},
                               {"surface.specular", specular}})
    if (!(v >= 0 && v <= 4)) throw bad(key, "must lie in [0, 4]");
  if (!(shininess >= 1 && shininess <= 1000)) throw bad("surface.shininess", "must lie in [1, 1000]");
  if (lights.empty() || lights.size() > 4) throw bad("light.directions", "must hold 1 to 4 lights");
  for (const Vec3& l : lights)
    if (norm(l) == 0) throw bad("light.direction", "must not be zero");
  for (size_t i = 0; i < cuts.size(); ++i)
    if (norm(cuts[i].normal) == 0) throw bad(fmt::format("cut {} normal", i + 1), "must not be zero");
  if (!(radius_scale > 0 && radius_scale <= 10)) throw bad("atoms.radius_scale", "must lie in (0, 10]");
  if (!(clean_opacity >= 0 && clean_opacity <= 1)) throw bad("atoms.clean_opacity", "must lie in [0, 1]");
  if (!(defect_threshold >= 0)) throw bad("atoms.defect_threshold", "must not be negative");
  if (!(xray_mu > 0)) throw bad("xray.mu", "must be positive");
  if (!(xray_max >= 0)) throw bad("xray.max", "must not be negative");
  unit("xray.color", xray_color.data(), 3);
}

std::string Scene::to_toml() const {
  std::string t = "# mvis scene: every parameter of the render (see README, 'mvis render')\n";
  t += fmt::format("[image]\nmode = {}\nwidth = {}\nheight = {}\ntile = {}\nbackground = {}\nlegend = {}\n\n",
                   str(to_string(mode)), width, height, tile, arr(background), legend);
  t += fmt::format("[camera]\nview = {}\nazimuth = {}\nelevation = {}\nfov = {}\northographic = {}\nzoom = {}\n", str(view),
                   num(azimuth), num(elevation), num(fov), orthographic, num(zoom));
  if (eye) t += fmt::format("eye = {}\ntarget = {}\nup = {}\n", arr(*eye), arr(*target), arr(*up));
  t += fmt::format("\n[volume]\ncolor_by = {}\ncolormap = {}\nmesh = {}\n", str(color_by), str(colormap), str(mesh));
  if (!colormap_entries.empty()) {
    t += "colormap_entries = [";
    for (size_t i = 0; i < colormap_entries.size(); ++i) t += (i ? ", " : "") + arr(colormap_entries[i]);
    t += "]\n";
  }
  if (range_lo) t += fmt::format("range = [{}, {}]\n", num(*range_lo), num(*range_hi));
  t += fmt::format("density = {}\n\n", num(density));
  t += fmt::format("[defects]\nbase_color = {}\npositional_color = {}\nextra_color = {}\nvacancy_color = {}\nmultipliers = {}\n\n",
                   arr(base_color), arr(positional_color), arr(extra_color), arr(vacancy_color), arr(multipliers));
  t += fmt::format("[surface]\nshow = {}\ncolor = {}\nopacity = {}\nambient = {}\ndiffuse = {}\nspecular = {}\nshininess = {}\nsmooth = {}\n\n",
                   surface, arr(surface_color), num(surface_opacity), num(ambient), num(diffuse), num(specular),
                   num(shininess), smooth);
  t += fmt::format("[atoms]\nradius_scale = {}\ncolor_by = {}\nclean_opacity = {}\ndefect_threshold = {}\nwrap = {}\n\n",
                   num(radius_scale), str(atom_color_by), num(clean_opacity), num(defect_threshold), atoms_wrap);
  for (const auto& c : cuts) t += fmt::format("[[cut]]\npoint = {}\nnormal = {}\n\n", arr(c.point), arr(c.normal));
  t += "[light]\ndirections = [";
  for (size_t i = 0; i < lights.size(); ++i) t += (i ? ", " : "") + arr(lights[i]);
  t += "]\n\n";
  t += fmt::format("[xray]\nmap = {}\nmu = {}\nmax = {}\ncolor = {}\n", str(to_string(xray_map)), num(xray_mu), num(xray_max),
                   arr(xray_color));
  return t;
}

}  // namespace mvis
