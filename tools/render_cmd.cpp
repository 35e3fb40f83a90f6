#include "tools/render_cmd.h"

#include <fmt/format.h>

#include <filesystem>
#include <memory>
#include <fstream>
#include <sstream>
#include <vector>

#include "io/error.h"
#include "io/exr.h"
#include "io/mesh.h"
#include "io/png.h"
#include "io/progress.h"
#include "render/scene.h"
#include "io/store.h"
#include "render/cpu_render.h"
#include "render/gl_render.h"
#include "render/mesh_choice.h"
#include "stream/comm.h"

namespace mvis {
namespace {

std::vector<double> numbers(const std::string& s, const std::string& opt, size_t n) {
  std::vector<double> v;
  std::stringstream ss(s);
  std::string item;
  while (std::getline(ss, item, ',')) {
    try {
      size_t used = 0;
      v.push_back(std::stod(item, &used));
      if (used != item.size()) throw std::invalid_argument(item);
    } catch (const std::exception&) {
      throw UsageError(fmt::format("{} {}: '{}' is not a number", opt, s, item));
    }
  }
  if (v.size() != n) throw UsageError(fmt::format("{} {}: expected {} comma-separated numbers", opt, s, n));
  return v;
}

Vec3 vec3(const std::string& s, const std::string& opt) {
  const auto v = numbers(s, opt, 3);
  return {v[0], v[1], v[2]};
}

/// IMAGE.png -> IMAGE.scene.toml
std::string scene_path(const std::string& image) {
  std::filesystem::path p(image);
  p.replace_extension(".scene.toml");
  return p.string();
}

std::string frame_path(const std::string& image, int frame) {
  std::filesystem::path p(image);
  const std::string ext = p.extension().string();
  p.replace_extension();
  return fmt::format("{}-{:04d}{}", p.string(), frame, ext.empty() ? ".png" : ext);
}

/// The frames, rendered and written. `spread`: over every rank of an
/// mpirun job (the CPU modes' chain, rank 0 writes; a collective after
/// each frame); otherwise by this process alone.
void render_frames(const RenderCommand& c, const Scene& s, const std::vector<Scene>& scenes,
                   const std::vector<std::string>& outputs, bool spread) {
  const Comm& comm = world();
  const bool writes = !spread || comm.rank() == 0;
  const bool many = c.orbit > 0 || !c.views.empty();
  const int frames = int(scenes.size());
  auto store = Store::open(c.store);
  // the CPU modes keep the colouring and each brick's set-up across frames
  std::unique_ptr<CpuRenderSession> session;
  if (!is_gl_mode(s.mode)) session = std::make_unique<CpuRenderSession>(*store, s, c.mem);
  const Stopwatch clock;
  for (int f = 0; f < frames; ++f) {
    const Scene& fs = scenes[size_t(f)];
    // only the writing rank (rank 0, the last of the render's chain) makes pixels
    std::unique_ptr<PngWriter> png;
    if (writes)
      png = std::make_unique<PngWriter>(outputs[size_t(f)], fs.width, fs.height,
                                        std::vector<std::pair<std::string, std::string>>{{"Software", "mvis render"},
                                                                                         {"Source", c.store}});
    const RowSink sink = [&](const uint8_t* rgba, int rows) { png->write_rows(rgba, rows); };
    const bool gl = is_gl_mode(fs.mode);
    std::unique_ptr<ExrWriter> exr;
    FloatRowSink floats;
    if (!c.exr.empty() && writes) {
      exr = std::make_unique<ExrWriter>(c.exr, fs.width, fs.height);
      floats = [&](const float* rgba, const float* depth, int rows) { exr->write_rows(rgba, depth, rows); };
    }
    const RenderReport r = gl ? render_gl(*store, fs, sink, c.mem) : session->render(fs, sink, exr ? &floats : nullptr);
    const auto finish = [&] {
      if (!writes) return;
      if (exr) exr->finish();
      png->finish();
      const std::string sp = scene_path(outputs[size_t(f)]);
      std::ofstream out(sp + ".tmp");
      out << fs.to_toml();
      out.close();
      if (!out) throw IoError(fmt::format("{}: cannot write the scene", sp));
      std::filesystem::rename(sp + ".tmp", sp);
    };
    if (spread)
      on_root(comm, finish);  // every rank hears of a failure here
    else
      finish();
    if (!c.quiet) {
      // The CPU modes set a tet up again for every band it reaches: the
      // mesh's own counts come from the store, the set-ups after them.
      // a simplified mesh asked for (the default) and there, but not drawn: why
      std::string why, not_simplified;
      if ((fs.mode == RenderMode::VolumeSurface || fs.mode == RenderMode::Xray || fs.mode == RenderMode::Volume) &&
          r.mesh == "full" && fs.mesh == "simplified" && scene_mesh_kind(*store, fs, &why) == MeshKind::Full &&
          why != "no simplified mesh")
        not_simplified = fmt::format(" (simplified mesh not drawn: {})", why);
      std::string cpu_what;
      if (fs.mode == RenderMode::VolumeSurface || fs.mode == RenderMode::Xray) {
        const MeshReader mr(*store, r.mesh == "simplified" ? MeshKind::Simplified : MeshKind::Full);
        const MeshInfo& mi = mr.info();
        cpu_what = fmt::format("{} tets, {} surface triangles", mi.tets, mi.triangles);
        if (r.tets != mi.tets || r.triangles != mi.triangles)
          cpu_what += fmt::format(" ({} tet and {} triangle set-ups over the bands)", r.tets, r.triangles);
        cpu_what += fmt::format(", {} fragments, {} mesh{}", r.fragments, r.mesh, not_simplified);
        if (r.clear_tets)
          cpu_what += fmt::format(", {} fully transparent tets left out (summed over the bands their brick reaches)",
                                  r.clear_tets);
      }
      const std::string what = fs.mode == RenderMode::Atoms     ? fmt::format("{} atoms", r.atoms)
                               : fs.mode == RenderMode::Surface ? fmt::format("{} surface triangles", r.triangles)
                               : fs.mode == RenderMode::Volume  ? fmt::format("{} tets{}", r.tets, not_simplified)
                                                                : cpu_what;
      fmt::print("rendered {} ({}x{}, {}, colour: {}) in {:.2f} s: {}, {} band(s) -> {} (+ {})\n", c.store, fs.width,
                 fs.height, to_string(fs.mode), r.channel, r.seconds, what, r.bands, outputs[size_t(f)],
                 scene_path(outputs[size_t(f)]));
    }
  }
  if (many && !c.quiet) {
    const double t = clock.seconds();
    fmt::print("{} frames in {:.2f} s: {:.3f} frames/s{}\n", frames, t, frames / t,
               session ? " (colouring and brick set-up kept across frames)" : "");
  }
}

}  // namespace

void run_render(const RenderCommand& c) {
  Scene s = c.scene_file.empty() ? Scene{} : Scene::from_file(c.scene_file);
  if (!c.size.empty()) {
    int w = 0, h = 0;
    char x = 0, extra = 0;
    if (std::sscanf(c.size.c_str(), "%d%c%d%c", &w, &x, &h, &extra) != 3 || (x != 'x' && x != 'X'))
      throw UsageError(fmt::format("--size {}: expected WIDTHxHEIGHT, e.g. 1920x1080", c.size));
    s.width = w;
    s.height = h;
  }
  if (c.tile) s.tile = *c.tile;
  if (!c.view.empty()) s.view = c.view;
  if (c.azimuth) s.azimuth = *c.azimuth;
  if (c.elevation) s.elevation = *c.elevation;
  if (c.fov) s.fov = *c.fov;
  if (c.zoom) s.zoom = *c.zoom;
  if (c.ortho) s.orthographic = true;
  if (!c.eye.empty() || !c.target.empty() || !c.up.empty()) {
    if (c.eye.empty() || c.target.empty() || c.up.empty())
      throw UsageError("--eye, --target and --up go together");
    s.eye = vec3(c.eye, "--eye");
    s.target = vec3(c.target, "--target");
    s.up = vec3(c.up, "--up");
  }
  if (!c.color_by.empty()) {
    s.color_by = c.color_by;
    // a channel colours the atom balls too (the volume formula does not)
    if (c.color_by != "defects" && c.color_by != "auto") s.atom_color_by = c.color_by;
  }
  if (!c.mesh.empty()) s.mesh = c.mesh;
  if (!c.colormap.empty()) {
    s.colormap = c.colormap;
    s.colormap_entries.clear();
  }
  if (!c.range.empty()) {
    const auto r = numbers(c.range, "--range", 2);
    s.range_lo = r[0];
    s.range_hi = r[1];
  }
  if (c.density) s.density = *c.density;
  if (c.no_surface) s.surface = false;
  if (c.no_clear_skip) s.skip_clear = false;
  if (c.flat) s.smooth = false;
  if (c.mu) s.xray_mu = *c.mu;
  if (c.xray_max) s.xray_max = *c.xray_max;
  if (c.no_legend) s.legend = false;
  if (c.wrap) s.atoms_wrap = true;
  for (const auto& cut : c.cuts) {
    const auto v = numbers(cut, "--cut", 6);
    s.cuts.push_back({{v[0], v[1], v[2]}, {v[3], v[4], v[5]}});
  }
  try {
    // --mode was validate's first check; --xray-map came after the atoms.*
    // ones: with several mistakes the one reported is (almost) the same
    if (!c.mode.empty()) s.mode = parse_render_mode(c.mode, "command line");
    s.validate("command line");
    if (!c.xray_map.empty()) s.xray_map = parse_xray_map(c.xray_map, "command line");
  } catch (const InputError& e) {
    throw UsageError(e.what());
  }
  if (c.orbit < 0 || c.orbit > 100000) throw UsageError(fmt::format("--orbit {}: must be 1..100000 frames", c.orbit));

  if (!c.exr.empty() && is_gl_mode(s.mode))
    throw UsageError(fmt::format("--exr: float output comes from the CPU modes (volume-surface, xray), not {}",
                                 to_string(s.mode)));
  if (!c.exr.empty() && c.orbit > 0) throw UsageError("--exr and --orbit: one EXR per render; leave one out");
  if (!c.views.empty() && c.orbit > 0) throw UsageError("--views and --orbit: give one list of cameras");
  if (!c.exr.empty() && !c.views.empty()) throw UsageError("--exr and --views: one EXR per render; leave one out");
  // the frames: an orbit, a views file, or the one scene
  std::vector<Scene> scenes;
  if (!c.views.empty()) {
    try {
      scenes = s.views_from_file(c.views);
    } catch (const IoError& e) {
      throw InputError(e.what());
    }
  } else {
    const int n = c.orbit > 0 ? c.orbit : 1;
    for (int f = 0; f < n; ++f) {
      scenes.push_back(s);
      if (c.orbit > 0) scenes.back().azimuth = s.azimuth + 360.0 * f / n;
    }
  }
  const bool many = c.orbit > 0 || !c.views.empty();
  std::vector<std::string> outputs;
  const int frames = int(scenes.size());
  for (int f = 0; f < frames; ++f) outputs.push_back(many ? frame_path(c.output, f) : c.output);
  // Under mpirun the CPU modes render sort-last over every rank (each its
  // run of the bricks, render/cpu_render.cpp) and rank 0 writes the files;
  // the GL modes run on rank 0 alone while the others wait.
  const Comm& comm = world();
  on_root(comm, [&] {
    if (!c.exr.empty() && !c.force && std::filesystem::exists(c.exr))
      throw UsageError(fmt::format("{}: exists; pass --force to overwrite it", c.exr));
    if (!c.force)
      for (const auto& o : outputs)
        for (const auto& p : {o, scene_path(o)})
          if (std::filesystem::exists(p)) throw UsageError(fmt::format("{}: exists; pass --force to overwrite it", p));
  });
  if (is_gl_mode(s.mode) && comm.size() > 1) {
    on_root(comm, [&] { render_frames(c, s, scenes, outputs, false); });
    return;
  }
  render_frames(c, s, scenes, outputs, true);
}

}  // namespace mvis
