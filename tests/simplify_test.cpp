// The simplify stage (prep/simplify.h): the simplified tets are a valid
// tetrahedralization of the same region (faces paired and on opposite
// sides, the same boundary faces and volume), the tets around atoms with a
// defect value stay, renders of the simplified mesh equal the full mesh's,
// threads and brick layouts do not change the result, and renders fall back
// to the full mesh for other colourings.
#include <gtest/gtest.h>
#include <tbb/global_control.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <fstream>
#include <map>
#include <functional>
#include <set>

#include "io/defects.h"
#include "io/error.h"
#include "io/mesh.h"
#include "io/simplified.h"
#include "io/store.h"
#include "prep/simplify.h"
#include "render/mesh_choice.h"
#include "tests/render_util.h"
#include "tests/test_util.h"

namespace mvis {
namespace {

using test::run_mvis;
using test::TempDir;

/// gen SAMPLE (N atoms), import (bricks of B atoms; the sample's crystal
/// spec when it has one), prep with PREP (defects when there is a spec).
std::string make(const TempDir& d, const std::string& sample, int atoms, int brick_atoms, const std::string& prep,
                 const std::string& global = "") {
  const std::string base = d.file(sample);
  if (!std::filesystem::exists(base + ".dump")) {
    const auto g = run_mvis(fmt::format("gen {} --atoms {} -o {}.dump", sample, atoms, base));
    EXPECT_EQ(g.code, 0) << g.err;
  }
  const std::string spec = base + ".dump.crystal.toml";
  std::string tag = global;  // "--threads 1" and "--threads 2" name two stores
  for (char& c : tag)
    if (!std::isalnum(static_cast<unsigned char>(c))) c = '_';
  const std::string store = fmt::format("{}-{}{}.h5", base, brick_atoms, tag);
  const auto i = run_mvis(fmt::format("import {}.dump -o {} --brick-atoms {} --force {}", base, store, brick_atoms,
                                      std::filesystem::exists(spec) ? "--crystal " + spec : ""));
  EXPECT_EQ(i.code, 0) << i.err;
  const auto p = run_mvis(fmt::format("{} prep {} {}", global, store, prep));
  EXPECT_EQ(p.code, 0) << p.err;
  return store;
}

using Key = std::pair<int64_t, std::array<int8_t, 3>>;  // row, image shift
using Face = std::array<Key, 3>;

struct Tets {
  std::vector<std::array<Key, 4>> t;
};

Tets read_tets(const Store& store, MeshKind kind) {
  MeshReader m(store, kind);
  std::vector<std::array<int64_t, 4>> cells;
  std::vector<TetImages> im;
  m.tets(0, m.info().tets, cells);
  m.tet_images(0, m.info().tets, im);
  Tets out;
  for (size_t i = 0; i < cells.size(); ++i) {
    std::array<Key, 4> k;
    for (size_t v = 0; v < 4; ++v) k[v] = {cells[i][v], {im[i][3 * v], im[i][3 * v + 1], im[i][3 * v + 2]}};
    out.t.push_back(k);
  }
  return out;
}

/// Per atom: whether any of its three normalised defect channels is non-zero.
std::vector<char> defect_atoms(const Store& store) {
  const auto cols = read_defect_rows(store, 0, store.meta().atoms,
                                     {DefectChannel::PositionalNorm, DefectChannel::ExtraNorm, DefectChannel::VacancyNorm});
  std::vector<char> defect(store.meta().atoms, 0);
  for (const auto& c : cols)
    for (size_t i = 0; i < c.size(); ++i) defect[i] = defect[i] || c[i] != 0;
  return defect;
}

/// The tets of `full` with a vertex whose atom `marked` picks, and how many
/// of them `simp` does not hold: as written, or with `any_order` as the
/// same four vertices in any order.
struct Around {
  size_t around = 0, lost = 0;
};
Around tets_around(const Tets& full, const Tets& simp, const std::function<bool(size_t)>& marked,
                   bool any_order = false) {
  auto key = [&](std::array<Key, 4> t) {
    if (any_order) std::sort(t.begin(), t.end());
    return t;
  };
  std::set<std::array<Key, 4>> kept;
  for (const auto& t : simp.t) kept.insert(key(t));
  Around a;
  for (const auto& t : full.t) {
    if (std::none_of(t.begin(), t.end(), [&](const Key& k) { return marked(size_t(k.first)); })) continue;
    ++a.around;
    a.lost += !kept.count(key(t));
  }
  return a;
}

Vec3 where(const AtomBatch& atoms, const Box& box, const Key& k) {
  return atoms.pos(size_t(k.first)) + image_offset(box, {k.second[0], k.second[1], k.second[2]});
}

double det(const Vec3& a, const Vec3& b, const Vec3& c, const Vec3& d) { return dot(b - a, cross(c - a, d - a)); }

/// Faces paired (at most two tets each, on opposite sides), no flat tet,
/// the same boundary faces as the full mesh (so the same surface and the
/// same region) and the same volume. Returns the simplified tet count.
size_t expect_valid(const std::string& path) {
  auto store = Store::open(path);
  const StoreMeta& meta = store->meta();
  AtomBatch atoms;
  store->read_atoms(0, meta.atoms, atoms, false);
  const Tets full = read_tets(*store, MeshKind::Full), simp = read_tets(*store, MeshKind::Simplified);
  EXPECT_LE(simp.t.size(), full.t.size());
  auto faces = [&](const Tets& m, std::map<Face, std::vector<double>>& out) {
    double volume = 0;
    for (const auto& t : m.t) {
      const double v = det(where(atoms, meta.box, t[0]), where(atoms, meta.box, t[1]), where(atoms, meta.box, t[2]),
                           where(atoms, meta.box, t[3]));
      EXPECT_NE(v, 0.0) << "a flat tet";
      volume += std::abs(v) / 6;
      for (size_t skip = 0; skip < 4; ++skip) {
        Face f;
        for (size_t k = 0, j = 0; k < 4; ++k)
          if (k != skip) f[j++] = t[k];
        std::sort(f.begin(), f.end());
        // which side of the face the tet lies on
        out[f].push_back(det(where(atoms, meta.box, f[0]), where(atoms, meta.box, f[1]), where(atoms, meta.box, f[2]),
                             where(atoms, meta.box, t[skip])));
      }
    }
    return volume;
  };
  std::map<Face, std::vector<double>> ff, sf;
  const double vf = faces(full, ff), vs = faces(simp, sf);
  EXPECT_NEAR(vs, vf, 1e-9 * vf);
  MeshInfo mi;
  read_mesh_info(*store, mi);
  SimplifiedInfo si;
  EXPECT_TRUE(read_simplified_info(*store, si));
  EXPECT_NEAR(si.volume, mi.volume, 1e-9 * mi.volume);
  size_t bad_pairs = 0;
  std::set<Face> fb, sb;
  for (const auto& [f, sides] : sf) {
    if (sides.size() == 1) sb.insert(f);
    bad_pairs += sides.size() > 2 || (sides.size() == 2 && !(sides[0] * sides[1] < 0));
  }
  for (const auto& [f, sides] : ff)
    if (sides.size() == 1) fb.insert(f);
  EXPECT_EQ(bad_pairs, 0u) << "faces with more than two tets or two on one side";
  EXPECT_TRUE(sb == fb) << "boundary faces: " << sb.size() << " simplified, " << fb.size() << " full";
  // the surface triangles are boundary faces of the simplified tets
  const Mesh m = read_mesh(*store);
  size_t missing = 0;
  for (size_t i = 0; i < m.triangles.size(); ++i) {
    Face f;
    for (size_t k = 0; k < 3; ++k) {
      std::array<int8_t, 3> s{0, 0, 0};
      if (!m.triangle_images.empty())
        s = {m.triangle_images[i][3 * k], m.triangle_images[i][3 * k + 1], m.triangle_images[i][3 * k + 2]};
      f[k] = {m.triangles[i][k], s};
    }
    std::sort(f.begin(), f.end());
    missing += !sb.count(f);
  }
  EXPECT_EQ(missing, 0u) << "surface triangles that are no simplified boundary face";
  return simp.t.size();
}

int max_diff(const RgbaImage& a, const RgbaImage& b) {
  int worst = 0;
  for (size_t i = 0; i < a.rgba.size(); ++i) worst = std::max(worst, std::abs(int(a.rgba[i]) - int(b.rgba[i])));
  return worst;
}

/// The lossless-render tests' scene: 96x72 at `view`, opaque enough that
/// the volume shows, coloured by `channel` (species through a two-entry map).
Scene lossless_scene(RenderMode mode, const char* view, double azimuth, const std::string& channel) {
  Scene s;
  s.mode = mode;
  s.width = 96;
  s.height = 72;
  s.view = view;
  s.azimuth = azimuth;
  s.color_by = channel;
  s.density = 20;
  if (channel == "species") s.colormap_entries = {{0, 0.9, 0.2, 0.1, 0.05}, {1, 0.1, 0.3, 0.9, 0.1}};
  return s;
}

/// Pixels of `img` that are not the white background.
size_t ink(const RgbaImage& img) {
  size_t n = 0;
  for (size_t i = 0; i < img.rgba.size(); i += 4) n += img.rgba[i] != 255 || img.rgba[i + 1] != 255;
  return n;
}

TEST(Simplify, OctahedronCentreCollapsesOntoACorner) {
  // centre 0 and the six corners of an octahedron: 8 tets, one per octant
  std::vector<Vec3> p = {{0, 0, 0}, {1, 0, 0}, {-1, 0, 0}, {0, 1, 0}, {0, -1, 0}, {0, 0, 1}, {0, 0, -1}};
  std::vector<std::array<int64_t, 4>> tets;
  for (int64_t x : {1, 2})
    for (int64_t y : {3, 4})
      for (int64_t z : {5, 6}) tets.push_back({0, x, y, z});
  std::vector<float> value(7, 0.5f);
  SimplifyInput in;
  in.tets = &tets;
  in.first = 0;
  in.last = 7;
  in.position = [&](int64_t row, const ImageShift&) { return p[size_t(row)]; };
  in.value = [&](int64_t row) { return value[size_t(row)]; };
  BrickSimplified s = simplify_brick(in);
  EXPECT_EQ(s.full_tets, 8u);
  EXPECT_EQ(s.tets.size(), 4u);  // the centre went onto a corner: four tets around one diagonal
  EXPECT_NEAR(s.volume, 4.0 / 3, 1e-12);
  for (const auto& t : s.tets) EXPECT_TRUE(std::find(t.begin(), t.end(), 0) == t.end());
  // a corner with another value keeps the centre's star whole
  value[6] = 0.25f;
  EXPECT_EQ(simplify_brick(in).tets.size(), 8u);
  value[6] = 0.5f;
  value[0] = std::nanf("");
  EXPECT_EQ(simplify_brick(in).tets.size(), 8u);
  // a centre owned by no brick row range is still collapsed only while the
  // tets stay owned: with rows [1, 7) no stretched tet may lose row 0
  value[0] = 0.5f;
  in.first = 1;
  const BrickSimplified owned = simplify_brick(in);
  for (const auto& t : owned.tets) EXPECT_GE(t[0], 1) << "a tet whose lowest row left the brick";
}

TEST(Simplify, ValidOnGeneratedSamples) {
  TempDir d;
  struct Case {
    const char* sample;
    const char* channel;
    bool fewer;  ///< uniform regions at this size (the dislocation strains every atom; the small crack leaves none)
  };
  for (const Case c : {Case{"cu-line-defect", "species", true}, Case{"cu-line-defect", "defects", false},
                       Case{"diamond-vacancy", "defects", true}, Case{"nacl-cracked", "defects", false},
                       Case{"sponge", "species", true}, Case{"fcc", "defects", true}}) {
    SCOPED_TRACE(fmt::format("{} for {}", c.sample, c.channel));
    const std::string store =
        make(d, c.sample, 4000, 1500, fmt::format("--simplify --simplify-for {}", c.channel));
    const size_t kept = expect_valid(store);
    MeshInfo mi;
    read_mesh_info(*Store::open(store), mi);
    if (c.fewer) {
      EXPECT_LT(kept, mi.tets);
    }
  }
}

TEST(Simplify, ValidInAPeriodicCell) {
  // image shifts: vertices are (row, shift), tets still owned at shift 0
  TempDir d;
  ASSERT_EQ(run_mvis(fmt::format("gen fcc --atoms 4000 --periodic -o {}", d.file("p.dump"))).code, 0);
  const std::string store = d.file("p.h5");
  ASSERT_EQ(run_mvis(fmt::format("import {} -o {} --crystal {}.crystal.toml --brick-atoms 1500", d.file("p.dump"),
                                 store, d.file("p.dump")))
                .code,
            0);
  const auto p = run_mvis(fmt::format("prep {} --simplify", store));
  ASSERT_EQ(p.code, 0) << p.err;
  ASSERT_TRUE(MeshReader(*Store::open(store), MeshKind::Simplified).has_images());
  EXPECT_LT(expect_valid(store), MeshReader(*Store::open(store)).info().tets);
}

TEST(Simplify, TetsAroundDefectAtomsStay) {
  TempDir d;
  for (const char* sample : {"diamond-vacancy", "fcc"}) {
    SCOPED_TRACE(sample);
    const std::string path = make(d, sample, 5000, 2000, "--simplify");
    auto store = Store::open(path);
    const std::vector<char> defect = defect_atoms(*store);
    ASSERT_GT(std::count(defect.begin(), defect.end(), 1), 0);
    const Tets full = read_tets(*store, MeshKind::Full), simp = read_tets(*store, MeshKind::Simplified);
    ASSERT_LT(simp.t.size(), full.t.size());
    const Around a = tets_around(full, simp, [&](size_t i) { return defect[i] != 0; });
    EXPECT_GT(a.around, 0u);
    EXPECT_EQ(a.lost, 0u) << "tets around atoms with a defect value were changed";
  }
}

TEST(Simplify, RendersEqualTheFullMesh) {
  TempDir d;
  struct Case {
    const char* sample;
    const char* channel;
  };
  for (const Case c : {Case{"cu-line-defect", "species"}, Case{"diamond-vacancy", "defects"},
                       Case{"sponge", "species"}}) {
    SCOPED_TRACE(c.sample);
    const std::string store = make(d, c.sample, 4000, 1500, fmt::format("--simplify --simplify-for {}", c.channel));
    for (const RenderMode mode : {RenderMode::VolumeSurface, RenderMode::Volume, RenderMode::Xray}) {
      for (const char* view : {"iso", "+x", "-z"}) {
        SCOPED_TRACE(fmt::format("{} {}", to_string(mode), view));
        const Scene s = lossless_scene(mode, view, 11, c.channel);
        // the GL volume's power-order sort needs the Delaunay mesh
        EXPECT_EQ(scene_mesh_kind(*Store::open(store), s),
                  mode == RenderMode::Volume ? MeshKind::Full : MeshKind::Simplified);
        Scene full = s;
        full.mesh = "full";
        EXPECT_EQ(scene_mesh_kind(*Store::open(store), full), MeshKind::Full);
        const RgbaImage a = test::render(store, s), b = test::render(store, full);
        EXPECT_LE(max_diff(a, b), 2);
        EXPECT_GT(ink(b), b.rgba.size() / 4 / 10);  // not a blank image
      }
    }
  }
}

TEST(Simplify, ThreadsAndBricksGiveTheSameResult) {
  TempDir d;
  const std::string one = make(d, "diamond-vacancy", 5000, 1200, "--simplify", "--threads 1");
  const std::string two = make(d, "diamond-vacancy", 5000, 1200, "--simplify", "--threads 2");
  const std::string whole = make(d, "diamond-vacancy", 5000, 100000, "--simplify");
  ASSERT_GT(Store::open(one)->bricks().size(), 3u);
  const Tets a = read_tets(*Store::open(one), MeshKind::Simplified), b = read_tets(*Store::open(two), MeshKind::Simplified);
  EXPECT_TRUE(a.t == b.t) << "1 and 2 threads: " << a.t.size() << " and " << b.t.size() << " tets";
  expect_valid(whole);
  for (const RenderMode mode : {RenderMode::VolumeSurface, RenderMode::Xray}) {
    SCOPED_TRACE(to_string(mode));
    Scene s;
    s.mode = mode;
    s.width = 120;
    s.height = 90;
    s.azimuth = 23;
    s.density = 20;
    EXPECT_LE(max_diff(test::render(one, s), test::render(whole, s)), 2) << "bricked and whole";
  }
}

TEST(Simplify, BrickGroupsFreezeOnlyTheirOwnFaces) {
  // all bricks in one group: only the surface frozen, as in a store of one
  // brick (whose rows, and so the ties between equal edges, differ)
  TempDir d;
  const std::string bricked = make(d, "diamond-vacancy", 5000, 1200, "--simplify --simplify-group-atoms 100000");
  const std::string whole = make(d, "diamond-vacancy", 5000, 100000, "--simplify");
  ASSERT_GT(Store::open(bricked)->bricks().size(), 3u);
  const size_t all = expect_valid(bricked), w = expect_valid(whole);
  // groups of two bricks' worth, and each brick alone: valid, more tets
  const auto pairs = run_mvis(fmt::format("prep {} --simplify --simplify-group-atoms 2400", bricked));
  ASSERT_EQ(pairs.code, 0) << pairs.err;
  const size_t two = expect_valid(bricked);
  const auto single = run_mvis(fmt::format("prep {} --simplify --simplify-group-atoms 0", bricked));
  ASSERT_EQ(single.code, 0) << single.err;
  const size_t one = expect_valid(bricked);
  EXPECT_LT(all, one) << "one group: " << all << " tets, each brick alone: " << one;
  EXPECT_LT(two, one) << "groups of two: " << two << " tets, each brick alone: " << one;
  EXPECT_NEAR(double(all), double(w), 0.02 * double(w)) << "one group against one brick";
}

TEST(Simplify, RendersFallBackForOtherChannelsAndTheStageResumes) {
  TempDir d;
  const std::string path = make(d, "diamond-vacancy", 3000, 1500, "--simplify");
  {
    auto store = Store::open(path);
    Scene s;
    EXPECT_EQ(scene_mesh_kind(*store, s), MeshKind::Simplified);  // auto = defects, as simplified
    s.color_by = "species";
    EXPECT_EQ(scene_mesh_kind(*store, s), MeshKind::Full);
    s.mode = RenderMode::Xray;  // the geometry only
    EXPECT_EQ(scene_mesh_kind(*store, s), MeshKind::Simplified);
    EXPECT_EQ(store->stages()["simplify"], StageStatus::Done);
  }
  const auto again = run_mvis(fmt::format("prep {} --simplify", path));
  EXPECT_EQ(again.code, 0) << again.err;
  EXPECT_NE(again.out.find("simplify already done"), std::string::npos) << again.out;
  const auto info = run_mvis(fmt::format("info {} --json", path));
  EXPECT_NE(info.out.find("\"simplified_tets\""), std::string::npos) << info.out;
  EXPECT_EQ(again.err.find("warning"), std::string::npos) << again.err;
  // a --mem whose half a brick's plan passes: the stage still runs, and says so
  const auto species = run_mvis(fmt::format("--mem 2M prep {} --simplify --simplify-for species", path));
  ASSERT_EQ(species.code, 0) << species.err;
  EXPECT_NE(species.err.find("prep: simplify: a brick of "), std::string::npos) << species.err;
  EXPECT_NE(species.err.find("over half of --mem"), std::string::npos) << species.err;
  EXPECT_EQ(test::count_lines(species.err), 1u) << species.err;
  {
    auto store = Store::open(path);
    Scene s;
    EXPECT_EQ(scene_mesh_kind(*store, s), MeshKind::Full);
    s.color_by = "species";
    EXPECT_EQ(scene_mesh_kind(*store, s), MeshKind::Simplified);
  }
  // a new mesh leaves the simplified one stale: renders take the full mesh
  ASSERT_EQ(run_mvis(fmt::format("prep {} --alpha 4.0", path)).code, 0);
  {
    auto store = Store::open(path);
    Scene s;
    s.color_by = "species";
    EXPECT_EQ(scene_mesh_kind(*store, s), MeshKind::Full);
    EXPECT_THROW(MeshReader reader(*store, MeshKind::Simplified), InputError);
  }
  // bad input: one line naming the option, a usage or input exit code
  const auto bad = run_mvis(fmt::format("prep {} --simplify --simplify-for nosuch", path));
  EXPECT_NE(bad.code, 0);
  EXPECT_EQ(test::count_lines(bad.err), 1u) << bad.err;
  EXPECT_NE(bad.err.find("--simplify-for: 'nosuch'"), std::string::npos) << bad.err;
  // an option that shapes the stage without --simplify is refused, not ignored
  for (const char* opt : {"--simplify-for species", "--simplify-quality", "--simplify-block 2", "--simplify-group-atoms 9"}) {
    const auto alone = run_mvis(fmt::format("prep {} {}", path, opt));
    EXPECT_EQ(alone.code, 1) << opt;
    EXPECT_EQ(test::count_lines(alone.err), 1u) << alone.err;
    const std::string name = std::string(opt).substr(0, std::string(opt).find(' '));
    EXPECT_NE(alone.err.find(name + ": it shapes the simplify stage; give --simplify too"), std::string::npos)
        << alone.err;
  }
  const auto mesh = run_mvis(fmt::format("render {} -o {} --mesh coarse", path, d.file("x.png")));
  EXPECT_NE(mesh.code, 0);
  EXPECT_NE(mesh.err.find("volume.mesh"), std::string::npos) << mesh.err;
}


// ---- --simplify-flat: an interval of values counted as one ----

/// A colour map over defect_scalar: `flat_rgba` over [0, edge], then a ramp.
Scene flat_map_scene(RenderMode mode, const char* view, double edge, float flat_opacity) {
  Scene s = lossless_scene(mode, view, 17, "defect_scalar");
  s.density = 5;
  s.colormap_entries = {{0.0, 0.2, 0.3, 0.5, flat_opacity}, {edge, 0.2, 0.3, 0.5, flat_opacity},
                        {0.35, 1.0, 0.6, 0.0, 0.05}, {1.0, 1.0, 0.0, 0.0, 0.2}};
  return s;
}

TEST(SimplifyFlat, CollapsesInsideTheIntervalAndRendersEqualUnderAFlatMap) {
  TempDir d;
  const std::string path = make(d, "cu-line-defect", 4000, 1500, "--simplify --simplify-for defect_scalar");
  const size_t exact = read_tets(*Store::open(path), MeshKind::Simplified).t.size();
  const auto p = run_mvis(fmt::format("prep {} --simplify --simplify-for defect_scalar --simplify-flat 0:0.24", path));
  ASSERT_EQ(p.code, 0) << p.err;
  const size_t flat = expect_valid(path);
  // the strain field gives nearly every atom a distinct value: the exact
  // rule keeps nearly everything, the interval lets most of it go
  EXPECT_LT(double(flat), 0.7 * double(exact)) << flat << " tets with the interval, " << exact << " without";
  auto store = Store::open(path);
  SimplifiedInfo si;
  ASSERT_TRUE(read_simplified_info(*store, si));
  ASSERT_TRUE(si.flat);
  EXPECT_EQ(*si.flat, std::make_pair(0.0, 0.24));
  // every tet with an atom outside [0, 0.24] stays as it was
  const auto value = read_defect_rows(*store, 0, store->meta().atoms, {DefectChannel::Scalar}).front();
  const Tets full = read_tets(*store, MeshKind::Full), simp = read_tets(*store, MeshKind::Simplified);
  const Around outside =
      tets_around(full, simp, [&](size_t i) { return !(value[i] >= 0 && double(value[i]) <= 0.24); });
  EXPECT_GT(outside.around, 0u);
  EXPECT_EQ(outside.lost, 0u) << "tets with an atom outside the interval were changed";
  // the map flat (a constant colour) over the interval widened by the
  // rounding margin: the simplified mesh, the image within 2/255
  for (const RenderMode mode : {RenderMode::VolumeSurface, RenderMode::Xray}) {
    for (const char* view : {"iso", "+x"}) {
      SCOPED_TRACE(fmt::format("{} {}", to_string(mode), view));
      const Scene s = flat_map_scene(mode, view, 0.25, 0.02);
      std::string why;
      EXPECT_EQ(scene_mesh_kind(*store, s, &why), MeshKind::Simplified) << why;
      Scene full_scene = s;
      full_scene.mesh = "full";
      const RgbaImage a = test::render(path, s), b = test::render(path, full_scene);
      EXPECT_LE(max_diff(a, b), 2);
      EXPECT_GT(ink(b), b.rgba.size() / 4 / 10);
    }
  }
  // clear over the interval: every tet drawn is one the full mesh draws (a
  // changed tet has all its atoms in the interval, so it is clear): the
  // same bytes
  {
    const Scene s = flat_map_scene(RenderMode::VolumeSurface, "iso", 0.25, 0);
    Scene full_scene = s;
    full_scene.mesh = "full";
    EXPECT_EQ(scene_mesh_kind(*store, s), MeshKind::Simplified);
    const RgbaImage a = test::render(path, s), b = test::render(path, full_scene);
    EXPECT_TRUE(a.rgba == b.rgba) << "max difference " << max_diff(a, b);
    EXPECT_GT(ink(b), b.rgba.size() / 4 / 20);
  }
  // not flat over it: the full mesh, saying why
  {
    std::string why;
    // flat only up to 0.24 itself: the rounding margin reaches past it
    EXPECT_EQ(scene_mesh_kind(*store, flat_map_scene(RenderMode::VolumeSurface, "iso", 0.24, 0.02), &why),
              MeshKind::Full);
    EXPECT_NE(why.find("colour map is neither constant nor clear over [0, 0.24]"), std::string::npos) << why;
    Scene ramp = flat_map_scene(RenderMode::VolumeSurface, "iso", 0.25, 0.02);
    ramp.colormap_entries[1][1] = 0.21;  // the colour moves inside the interval
    EXPECT_EQ(scene_mesh_kind(*store, ramp), MeshKind::Full);
    Scene preset = lossless_scene(RenderMode::VolumeSurface, "iso", 0, "defect_scalar");
    EXPECT_EQ(scene_mesh_kind(*store, preset, &why), MeshKind::Full);
    EXPECT_NE(why.find("preset colour map"), std::string::npos) << why;
    preset.mode = RenderMode::Xray;  // the geometry only
    EXPECT_EQ(scene_mesh_kind(*store, preset), MeshKind::Simplified);
  }
}

TEST(SimplifyFlat, TheDefectFormulaServesOnlyWhenConstantOverTheBox) {
  TempDir d;
  const std::string path = make(d, "cu-line-defect", 3000, 1500, "--simplify --simplify-flat 0:0.3");
  const size_t flat = expect_valid(path);
  EXPECT_LT(flat, read_tets(*Store::open(path), MeshKind::Full).t.size());
  auto store = Store::open(path);
  Scene s = lossless_scene(RenderMode::VolumeSurface, "iso", 5, "defects");
  std::string why;
  EXPECT_EQ(scene_mesh_kind(*store, s, &why), MeshKind::Full);  // the default colours vary with each channel
  EXPECT_NE(why.find("defect formula"), std::string::npos) << why;
  s.base_color = {1, 1, 1, 0.999f};  // every corner clamps to white at the opacity cap
  EXPECT_EQ(scene_mesh_kind(*store, s, &why), MeshKind::Simplified) << why;
  s.base_color = {1, 1, 1, 0.99f};  // not at the cap at the lowest corner
  EXPECT_EQ(scene_mesh_kind(*store, s), MeshKind::Full);
  s = lossless_scene(RenderMode::VolumeSurface, "iso", 5, "defects");
  s.multipliers = {0, 0, 0};  // the base colour everywhere
  EXPECT_EQ(scene_mesh_kind(*store, s, &why), MeshKind::Simplified) << why;
  Scene full_scene = s;
  full_scene.mesh = "full";
  EXPECT_LE(max_diff(test::render(path, s), test::render(path, full_scene)), 2);
}

TEST(SimplifyFlat, ThreadsBricksReportsAndBadInput) {
  TempDir d;
  const std::string prep = "--simplify --simplify-for defect_scalar --simplify-flat 0:0.24";
  const std::string one = make(d, "cu-line-defect", 4000, 1200, prep, "--threads 1");
  const std::string two = make(d, "cu-line-defect", 4000, 1200, prep, "--threads 2");
  const std::string whole = make(d, "cu-line-defect", 4000, 100000, prep);
  ASSERT_NE(one, two);
  ASSERT_GT(Store::open(one)->bricks().size(), 2u);
  const Tets a = read_tets(*Store::open(one), MeshKind::Simplified), b = read_tets(*Store::open(two), MeshKind::Simplified);
  EXPECT_TRUE(a.t == b.t) << "1 and 2 threads: " << a.t.size() << " and " << b.t.size() << " tets";
  expect_valid(whole);
  EXPECT_LE(max_diff(test::render(one, flat_map_scene(RenderMode::VolumeSurface, "iso", 0.25, 0.02)),
                     test::render(whole, flat_map_scene(RenderMode::VolumeSurface, "iso", 0.25, 0.02))),
            2)
      << "bricked and whole";
  // the render report says why the simplified mesh is not drawn
  const std::string ramp = d.file("ramp.toml");
  std::ofstream(ramp) << "[volume]\ncolor_by = \"defect_scalar\"\n"
                         "colormap_entries = [[0.0, 0.2, 0.3, 0.5, 0.0], [0.2, 0.2, 0.3, 0.5, 0.0], "
                         "[1.0, 1.0, 0.0, 0.0, 0.2]]\n";
  const auto r = run_mvis(fmt::format("render {} -o {} --scene {} --size 64x48", one, d.file("r.png"), ramp));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("full mesh (simplified mesh not drawn: the colour map is neither constant nor clear"),
            std::string::npos)
      << r.out;
  const auto info = run_mvis(fmt::format("info {} --json", one));
  EXPECT_NE(info.out.find("\"simplified_flat\": [0, 0.24]"), std::string::npos) << info.out;
  // a rerun with another interval redoes the stage
  const auto again = run_mvis(fmt::format("prep {} --simplify --simplify-for defect_scalar --simplify-flat 0:0.1", one));
  ASSERT_EQ(again.code, 0) << again.err;
  EXPECT_EQ(again.out.find("simplify already done"), std::string::npos) << again.out;
  EXPECT_GT(read_tets(*Store::open(one), MeshKind::Simplified).t.size(), a.t.size());
  // bad input: one line naming the option, non-zero exit, the store as it was
  for (const char* bad : {"--simplify --simplify-flat 1:0", "--simplify --simplify-flat 0:x", "--simplify --simplify-flat 0",
                          "--simplify --simplify-flat nan:1", "--simplify-flat 0:1"}) {
    SCOPED_TRACE(bad);
    const auto e = run_mvis(fmt::format("prep {} {}", one, bad));
    EXPECT_NE(e.code, 0);
    EXPECT_EQ(test::count_lines(e.err), 1u) << e.err;
    EXPECT_NE(e.err.find("--simplify-flat"), std::string::npos) << e.err;
  }
  SimplifiedInfo si;
  ASSERT_TRUE(read_simplified_info(*Store::open(one), si));
  EXPECT_EQ(*si.flat, std::make_pair(0.0, 0.1));
}

// ---- a --tetra pattern mesh: blocks of perfect cells become cones ----

/// The number after "KEY": in a JSON text (-1 when missing).
double json_number(const std::string& j, const std::string& key) {
  const size_t k = j.find("\"" + key + "\": ");
  if (k == std::string::npos) {
    ADD_FAILURE() << "no " << key << " in " << j;
    return -1;
  }
  return std::stod(j.substr(k + key.size() + 4));
}

/// gen fcc, import (bricks of B atoms), prep --tetra pattern with SIMPLIFY:
/// the store and prep's JSON report.
std::pair<std::string, std::string> make_pattern(const TempDir& d, const std::string& name, int atoms, int brick_atoms,
                                                 const std::string& simplify, const std::string& global = "") {
  const std::string base = d.file("fcc");
  if (!std::filesystem::exists(base + ".dump")) {
    EXPECT_EQ(run_mvis(fmt::format("gen fcc --atoms {} -o {}.dump", atoms, base)).code, 0);
    // free faces (the generator's cell is periodic in x and y; --tetra
    // pattern takes free cells only)
    std::string dump = test::read_file(base + ".dump");
    const size_t at = dump.find("ITEM: BOX BOUNDS"), eol = dump.find('\n', at);
    EXPECT_NE(at, std::string::npos);
    std::string line = dump.substr(at, eol - at);
    for (size_t p = line.find("pp"); p != std::string::npos; p = line.find("pp")) line.replace(p, 2, "ff");
    dump.replace(at, eol - at, line);
    test::write_file(base + ".dump", dump);
  }
  const std::string store = d.file(name + ".h5");
  const auto i = run_mvis(fmt::format("import {}.dump -o {} --brick-atoms {} --force --crystal {}.dump.crystal.toml",
                                      base, store, brick_atoms, base));
  EXPECT_EQ(i.code, 0) << i.err;
  const auto p = run_mvis(fmt::format("{} prep {} --tetra pattern --simplify --json {}", global, store, simplify));
  EXPECT_EQ(p.code, 0) << p.err;
  MeshInfo mi;
  EXPECT_TRUE(read_mesh_info(*Store::open(store), mi));
  EXPECT_EQ(mi.method, "pattern");
  EXPECT_GT(mi.pattern_tets, mi.tets / 2);
  return {store, p.out};
}

TEST(SimplifyPattern, BlocksBecomeConesAndTheMeshStaysValid) {
  TempDir d;
  // one brick, lossless for species (one species: every block's values agree)
  const auto [whole, json] = make_pattern(d, "w", 10000, 100000, "--simplify-for species");
  EXPECT_GT(json_number(json, "blocks"), 0) << json;
  const size_t cones = expect_valid(whole);
  MeshInfo mi;
  read_mesh_info(*Store::open(whole), mi);
  EXPECT_LT(cones, mi.tets / 4);
  // the same mesh with no blocks: every pattern tet expanded and collapsed
  const auto e = run_mvis(fmt::format("prep {} --tetra pattern --simplify --simplify-for species --simplify-block 0 --json", whole));
  ASSERT_EQ(e.code, 0) << e.err;
  EXPECT_EQ(json_number(e.out, "blocks"), 0) << e.out;
  EXPECT_EQ(json_number(e.out, "reused"), 0) << "the block size is a setting of the stage";
  expect_valid(whole);
  // by defects, bricked: the surface shell's defect values keep their tets
  const auto [bricked, jsonb] = make_pattern(d, "b", 10000, 5000, "--simplify-for defects --simplify-block 3");
  ASSERT_GT(Store::open(bricked)->bricks().size(), 2u);
  EXPECT_GT(json_number(jsonb, "blocks"), 0) << jsonb;
  EXPECT_GT(json_number(jsonb, "blocks_tried"), json_number(jsonb, "blocks")) << "no block touches the surface shell";
  expect_valid(bricked);
  // a bad block size: one line naming the option
  const auto bad = run_mvis(fmt::format("prep {} --simplify --simplify-block -3", whole));
  EXPECT_NE(bad.code, 0);
  EXPECT_EQ(test::count_lines(bad.err), 1u) << bad.err;
  EXPECT_NE(bad.err.find("--simplify-block"), std::string::npos) << bad.err;
}

TEST(SimplifyPattern, TetsAroundDefectAtomsStay) {
  TempDir d;
  const auto [path, json] = make_pattern(d, "b", 8000, 3000, "--simplify-for defects");
  auto store = Store::open(path);
  const std::vector<char> defect = defect_atoms(*store);
  ASSERT_GT(std::count(defect.begin(), defect.end(), 1), 0);
  const Tets full = read_tets(*store, MeshKind::Full), simp = read_tets(*store, MeshKind::Simplified);
  ASSERT_LT(simp.t.size(), full.t.size());
  // compared as vertex sets
  const Around a = tets_around(full, simp, [&](size_t i) { return defect[i] != 0; }, true);
  EXPECT_GT(a.around, 0u);
  EXPECT_EQ(a.lost, 0u) << "tets around atoms with a defect value were changed";
}

TEST(SimplifyPattern, RendersEqualTheFullMeshWhateverTheBricksAndThreads) {
  TempDir d;
  const auto [one, j1] = make_pattern(d, "one", 8000, 2000, "--simplify-for species", "--threads 1");
  const auto [whole, jw] = make_pattern(d, "whole", 8000, 100000, "--simplify-for species");
  ASSERT_GT(Store::open(one)->bricks().size(), 3u);
  EXPECT_GT(json_number(jw, "blocks"), 0) << jw;
  expect_valid(one);
  // the same mesh simplified again on 2 threads: the same tets
  const Tets a = read_tets(*Store::open(one), MeshKind::Simplified);
  std::filesystem::remove(one + ".d/simplified.h5");
  const auto two = run_mvis(fmt::format("--threads 2 prep {} --tetra pattern --simplify --simplify-for species", one));
  ASSERT_EQ(two.code, 0) << two.err;
  const Tets b = read_tets(*Store::open(one), MeshKind::Simplified);
  EXPECT_TRUE(a.t == b.t) << "1 and 2 threads: " << a.t.size() << " and " << b.t.size() << " tets";
  for (const RenderMode mode : {RenderMode::VolumeSurface, RenderMode::Xray}) {
    for (const char* view : {"iso", "+x"}) {
      SCOPED_TRACE(fmt::format("{} {}", to_string(mode), view));
      const Scene s = lossless_scene(mode, view, 17, "species");
      EXPECT_EQ(scene_mesh_kind(*Store::open(whole), s), MeshKind::Simplified);
      Scene full = s;
      full.mesh = "full";
      const RgbaImage simp = test::render(whole, s), ref = test::render(whole, full);
      EXPECT_LE(max_diff(simp, ref), 2) << "simplified and full";
      EXPECT_LE(max_diff(test::render(one, s), ref), 2) << "bricked and whole";
      EXPECT_GT(ink(ref), ref.rgba.size() / 4 / 10);
    }
  }
}

}  // namespace
}  // namespace mvis
