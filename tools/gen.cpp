#include "tools/gen.h"

#include <fmt/format.h>
#include <sys/stat.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <charconv>
#include <cmath>
#include <iterator>
#include <memory>
#include <optional>

#include "io/crystal.h"
#include "io/error.h"
#include "io/lammps_dump.h"
#include "io/progress.h"
#include "io/store.h"
#include "io/text_writer.h"
#include "tools/samples.h"

namespace mvis {

using gen::Sample;
using gen::Site;
using gen::SiteRef;

namespace {

bool ends_with(const std::string& s, const char* suffix) {
  const size_t n = std::char_traits<char>::length(suffix);
  return s.size() >= n && s.compare(s.size() - n, n, suffix) == 0;
}

std::string format_for(const GenOptions& opt) {
  if (!opt.format.empty()) {
    if (opt.format != "lammps-dump" && opt.format != "extxyz" && opt.format != "h5md")
      throw UsageError(fmt::format("gen: --format: unknown format '{}' (known: lammps-dump, extxyz, h5md)", opt.format));
    return opt.format;
  }
  const std::string& o = opt.output;
  if (ends_with(o, ".h5") || ends_with(o, ".h5md") || ends_with(o, ".hdf5")) return "h5md";
  if (ends_with(o, ".xyz") || ends_with(o, ".extxyz") || ends_with(o, ".xyz.gz") || ends_with(o, ".extxyz.gz"))
    return "extxyz";
  return "lammps-dump";
}

/// Appends x with six decimals (what "{:.6f}" prints, without "-0.000000"):
/// integer arithmetic, several times faster than general formatting.
void put_fixed6(fmt::memory_buffer& out, double x) {
  long long v = std::llround(x * 1e6);
  char buf[32];
  char* p = buf;
  if (v < 0) {
    *p++ = '-';
    v = -v;
  }
  p = std::to_chars(p, buf + sizeof buf, v / 1000000).ptr;
  *p++ = '.';
  long long f = v % 1000000;
  for (int d = 5; d >= 0; --d) {
    p[d] = static_cast<char>('0' + f % 10);
    f /= 10;
  }
  out.append(buf, p + 6);
}

void put_int(fmt::memory_buffer& out, uint64_t v) {
  char buf[24];
  out.append(buf, std::to_chars(buf, buf + sizeof buf, v).ptr);
}

enum class Out { Dump, Xyz, H5md };

/// One lattice's cell grid over the box.
struct Grid {
  int64_t n[3];
  double c[3];
  std::vector<int64_t> slab_begin;  ///< first cell layer (k) of each slab, plus the end
};

/// The atoms (and truth) of one slab.
struct SlabOut {
  uint64_t count = 0;
  uint64_t vacancies = 0;
  std::vector<double> pos;
  std::vector<int32_t> species;
  std::vector<uint8_t> flags;
  std::string text, truth;
  Vec3 lo{1e300, 1e300, 1e300}, hi{-1e300, -1e300, -1e300};
};

class Engine {
 public:
  Engine(Sample& s, uint64_t slab_atoms) : s_(s), slab_atoms_(slab_atoms) {}

  /// Sets the box to `cells` of lattice 0 and lays out the slabs.
  void layout(const std::array<int64_t, 3>& cells) {
    const CrystalSpec& c0 = s_.lattices[0].spec;
    for (int a = 0; a < 3; ++a) {
      s_.cells[a] = cells[static_cast<size_t>(a)];
      s_.size[a] = static_cast<double>(cells[static_cast<size_t>(a)]) * c0.primitive[a][a];
    }
    s_.setup();
    const double per_layer = static_cast<double>(cells[0] * cells[1]) * static_cast<double>(sites_per_cell0());
    layers_per_slab_ = std::max<int64_t>(1, static_cast<int64_t>(static_cast<double>(slab_atoms_) / std::max(per_layer, 1.0)));
    slabs_ = static_cast<size_t>((cells[2] + layers_per_slab_ - 1) / layers_per_slab_);
    const double slab_h = static_cast<double>(layers_per_slab_) * c0.primitive[2][2];
    grids_.clear();
    for (const auto& lat : s_.lattices) {
      Grid g{};
      for (int a = 0; a < 3; ++a) {
        g.c[a] = lat.spec.primitive[a][a];
        g.n[a] = static_cast<int64_t>(std::ceil(s_.size[a] / g.c[a] - 1e-9));
      }
      g.slab_begin.assign(slabs_ + 1, g.n[2]);
      g.slab_begin[0] = 0;
      // cell layer k goes to the slab holding its base plane z = k c
      for (size_t t = 1; t < slabs_; ++t)
        g.slab_begin[t] = std::min<int64_t>(
            g.n[2], static_cast<int64_t>(std::ceil(static_cast<double>(t) * slab_h / g.c[2] - 1e-9)));
      grids_.push_back(std::move(g));
    }
  }

  size_t slabs() const { return slabs_; }
  /// The periodic axes: the ground truth takes lattice neighbours across
  /// those faces, and random points stay below the far face as written
  /// (six decimals), so a periodic box holds none on it.
  void set_periodic(const std::array<bool, 3>& p) { periodic_ = p; }

  uint64_t sites_per_cell0() const {
    // sites of every lattice per cell volume of lattice 0
    const CrystalSpec& c0 = s_.lattices[0].spec;
    const double v0 = c0.primitive[0][0] * c0.primitive[1][1] * c0.primitive[2][2];
    double n = 0;
    for (const auto& l : s_.lattices) {
      const double v = l.spec.primitive[0][0] * l.spec.primitive[1][1] * l.spec.primitive[2][2];
      n += static_cast<double>(l.spec.basis.size()) * v0 / v;
    }
    return static_cast<uint64_t>(std::llround(n));
  }

  /// Visits the occupied sites of slab t (lattice by lattice, k, j, i, s).
  template <class F>
  void for_sites(size_t t, F&& f) const {
    for (size_t l = 0; l < s_.lattices.size(); ++l) {
      const Grid& g = grids_[l];
      const CrystalSpec& spec = s_.lattices[l].spec;
      const int nb = static_cast<int>(spec.basis.size());
      for (int64_t k = g.slab_begin[t]; k < g.slab_begin[t + 1]; ++k)
        for (int64_t j = 0; j < g.n[1]; ++j)
          for (int64_t i = 0; i < g.n[0]; ++i)
            for (int b = 0; b < nb; ++b) {
              const SiteRef r{static_cast<int>(l), i, j, k, b};
              const Vec3 p = spec.site_position(static_cast<int>(i), static_cast<int>(j), static_cast<int>(k),
                                                static_cast<size_t>(b));
              if (!inside(p)) continue;
              const Site st = s_.state(r, p);
              f(r, p, st);
            }
    }
  }

  /// Across a periodic face a lattice neighbour is the site whole boxes
  /// over (the box is whole cells of the site's lattice there).
  bool wrap_site(SiteRef& q) const {
    const Grid& g = grids_[static_cast<size_t>(q.l)];
    int64_t* idx[3] = {&q.i, &q.j, &q.k};
    bool moved = false;
    for (int a = 0; a < 3; ++a) {
      const int64_t n = g.n[a];
      if (!periodic_[a] || (*idx[a] >= 0 && *idx[a] < n)) continue;
      *idx[a] = ((*idx[a] % n) + n) % n;
      moved = true;
    }
    return moved;
  }

  bool inside(const Vec3& p) const {
    for (int a = 0; a < 3; ++a)
      if (p[a] < 0 || p[a] >= s_.size[a] - 1e-9) return false;
    return true;
  }

  struct Count {
    uint64_t atoms = 0;
    Vec3 lo{1e300, 1e300, 1e300}, hi{-1e300, -1e300, -1e300};  ///< of the displaced atoms
  };
  Count count(size_t t) const {
    Count c;
    for_sites(t, [&](const SiteRef&, const Vec3& p, Site st) {
      if (st != Site::Present) return;
      ++c.atoms;
      const Vec3 x = p + s_.displacement(p);
      for (int a = 0; a < 3; ++a) {
        c.lo[a] = std::min(c.lo[a], x[a]);
        c.hi[a] = std::max(c.hi[a], x[a]);
      }
    });
    return c;
  }

  /// The ground-truth bits of an occupied site.
  uint8_t truth(const SiteRef& r, const Vec3& p, int species) const {
    const auto& lat = s_.lattices[static_cast<size_t>(r.l)];
    if (lat.interstitial) return gen::kInterstitial;
    uint8_t f = 0;
    if (species != s_.species_index(lat.spec.basis[static_cast<size_t>(r.s)].species)) f |= gen::kSubstitutional;
    const double rc = s_.truth_cutoff;
    bool near_face = false;
    for (int a = 0; a < 3; ++a) near_face |= !periodic_[a] && (p[a] < rc || p[a] > s_.size[a] - rc);
    const bool disp = s_.maybe_displaced(p);
    if (!near_face && !disp && s_.interior(r, p, rc)) return f;
    auto position = [&](const SiteRef& q) {
      return lat.spec.site_position(static_cast<int>(q.i), static_cast<int>(q.j), static_cast<int>(q.k),
                                    static_cast<size_t>(q.s));
    };
    for (const gen::Neighbour& o : s_.neighbours[static_cast<size_t>(r.l)][static_cast<size_t>(r.s)]) {
      SiteRef q{r.l, r.i + o.di, r.j + o.dj, r.k + o.dk, o.s};
      Vec3 qp = position(q);
      const int shift = disp ? s_.bond_shift(p, qp) : 0;
      if (shift != 0) {
        q.i -= shift;
        qp = position(q);
      }
      if (wrap_site(q)) qp = position(q);
      if (!inside(qp)) {
        f |= gen::kSurface;
        continue;
      }
      const Site st = s_.state(q, qp);
      if (st == Site::Vacancy) f |= gen::kVacancyNeighbour;
      else if (st == Site::Outside) f |= gen::kSurface;
      else if (disp && s_.bond_mismatch(p, qp, shift) > s_.displaced_tol) f |= gen::kDisplaced;
    }
    return f;
  }

  void emit(size_t t, uint64_t first_id, Out format, SlabOut& out) const {
    out = SlabOut{};
    fmt::memory_buffer text, truth_buf;
    auto add = [&](const Vec3& x, int sp, uint8_t flags) {
      const uint64_t id = first_id + out.count++;
      if (format == Out::H5md) {
        out.pos.insert(out.pos.end(), x.begin(), x.end());
        out.species.push_back(sp);
      } else {
        const std::string& el = s_.species[static_cast<size_t>(sp)];
        if (format == Out::Xyz) {
          text.append(el.data(), el.data() + el.size());
        } else {
          put_int(text, id);
          text.push_back(' ');
          put_int(text, static_cast<uint64_t>(sp + 1));
          text.push_back(' ');
          text.append(el.data(), el.data() + el.size());
        }
        for (int a = 0; a < 3; ++a) {
          text.push_back(' ');
          put_fixed6(text, x[a]);
        }
        if (format == Out::Xyz) {
          text.push_back(' ');
          put_int(text, id);
        }
        text.push_back('\n');
      }
      for (int a = 0; a < 3; ++a) {
        out.lo[a] = std::min(out.lo[a], x[a]);
        out.hi[a] = std::max(out.hi[a], x[a]);
      }
      if (flags) fmt::format_to(std::back_inserter(truth_buf), "{} {}\n", id, gen::defect_names(flags));
      out.flags.push_back(flags);
    };
    if (s_.random_points) {
      const uint64_t b = t * slab_atoms_, e = std::min(s_.requested, b + slab_atoms_);
      for (uint64_t i = b; i < e; ++i) {
        Vec3 x{hash_uniform(s_.seed, i, 0) * s_.size[0], hash_uniform(s_.seed, i, 1) * s_.size[1],
               hash_uniform(s_.seed, i, 2) * s_.size[2]};
        for (size_t a = 0; a < 3; ++a)
          // a point that would read back on the far face is its image at 0
          if (periodic_[a] && static_cast<double>(std::llround(x[a] * 1e6)) / 1e6 >= s_.size[a]) x[a] = 0;
        add(x, 0, 0);
      }
    } else {
      for_sites(t, [&](const SiteRef& r, const Vec3& p, Site st) {
        if (st == Site::Vacancy) ++out.vacancies;
        if (st != Site::Present) return;
        const int sp = s_.species_of(r, p);
        const uint8_t flags = s_.writes_truth ? truth(r, p, sp) : 0;
        add(p + s_.displacement(p), sp, flags);
      });
    }
    out.text.assign(text.data(), text.size());
    out.truth.assign(truth_buf.data(), truth_buf.size());
  }

 private:
  Sample& s_;
  uint64_t slab_atoms_;
  int64_t layers_per_slab_ = 1;
  size_t slabs_ = 0;
  std::vector<Grid> grids_;
  std::array<bool, 3> periodic_{false, false, false};
};

/// Cells per axis whose product is near `cells` with the sample's aspect.
std::array<int64_t, 3> choose_cells(const Sample& s, double cells) {
  const CrystalSpec& c0 = s.lattices[0].spec;
  const double c[3] = {c0.primitive[0][0], c0.primitive[1][1], c0.primitive[2][2]};
  const double scale = std::cbrt(cells * c[0] * c[1] * c[2] / (s.aspect[0] * s.aspect[1] * s.aspect[2]));
  double ideal[3];
  for (int a = 0; a < 3; ++a) ideal[a] = std::max(1.0, scale * s.aspect[a] / c[a]);
  struct Candidate {
    std::array<int64_t, 3> n;
    double err, dev;
  };
  std::vector<Candidate> cand;
  const auto lo = [](double x) { return std::max<int64_t>(1, static_cast<int64_t>(std::floor(0.7 * x))); };
  const auto hi = [](double x) { return static_cast<int64_t>(std::ceil(1.4 * x)) + 1; };
  for (int64_t nx = lo(ideal[0]); nx <= hi(ideal[0]); ++nx)
    for (int64_t ny = lo(ideal[1]); ny <= hi(ideal[1]); ++ny) {
      if (s.square_xy && ny != nx) continue;
      const int64_t nz = std::max<int64_t>(1, std::llround(cells / static_cast<double>(nx * ny)));
      const double n[3] = {static_cast<double>(nx), static_cast<double>(ny), static_cast<double>(nz)};
      double dev = 0;
      for (int a = 0; a < 3; ++a) dev = std::max(dev, std::abs(std::log(n[a] / ideal[a])));
      cand.push_back({{nx, ny, nz}, std::abs(static_cast<double>(nx * ny * nz) - cells) / cells, dev});
    }
  // The closest aspect among the boxes within 0.25 % of the count, allowing
  // more distortion only when none is close (small samples); else the
  // closest count.
  for (double tier : {0.1, 0.2, 0.35}) {
    const Candidate* best = nullptr;
    for (const auto& x : cand)
      if (x.err <= 0.0025 && x.dev <= tier && (!best || x.dev < best->dev)) best = &x;
    if (best) return best->n;
  }
  const Candidate* best = &cand.front();
  for (const auto& x : cand)
    if (x.err + 0.1 * x.dev < best->err + 0.1 * best->dev) best = &x;
  return best->n;
}

/// Lattice neighbours within `rc` of every basis site.
std::vector<std::vector<gen::Neighbour>> neighbours_of(const CrystalSpec& spec, double rc) {
  std::vector<std::vector<gen::Neighbour>> out(spec.basis.size());
  int reach[3];
  for (int a = 0; a < 3; ++a) reach[a] = static_cast<int>(std::ceil(rc / spec.primitive[a][a])) + 1;
  for (size_t s = 0; s < spec.basis.size(); ++s) {
    const Vec3 p = spec.site_position(0, 0, 0, s);
    for (int dk = -reach[2]; dk <= reach[2]; ++dk)
      for (int dj = -reach[1]; dj <= reach[1]; ++dj)
        for (int di = -reach[0]; di <= reach[0]; ++di)
          for (size_t q = 0; q < spec.basis.size(); ++q) {
            const double d = norm(spec.site_position(di, dj, dk, q) - p);
            if (d > 1e-9 && d <= rc) out[s].push_back({di, dj, dk, static_cast<int>(q)});
          }
  }
  return out;
}

std::string base_of(const std::string& out) {
  for (const char* ext : {".gz", ".h5md", ".h5", ".hdf5"})
    if (ends_with(out, ext)) return out.substr(0, out.size() - std::char_traits<char>::length(ext));
  return out;
}

void refuse_existing(const std::string& path, bool force) {
  struct stat st {};
  if (!path.empty() && ::stat(path.c_str(), &st) == 0 && !force)
    throw UsageError(fmt::format("{}: exists; pass --force to overwrite it", path));
}

std::string axes_of(const std::array<bool, 3>& p) {
  std::string s;
  for (size_t a = 0; a < 3; ++a)
    if (p[a]) s += "xyz"[a];
  return s;
}

}  // namespace

std::array<bool, 3> parse_periodic_axes(const std::string& axes) {
  std::array<bool, 3> p{false, false, false};
  // a --config file says `periodic = true` (or false) as TOML would
  if (axes.empty() || axes == "true") return {true, true, true};
  if (axes == "false") return p;
  for (char c : axes) {
    const size_t a = c == 'x' ? 0 : c == 'y' ? 1 : c == 'z' ? 2 : 3;
    if (a == 3 || p[a])
      throw UsageError(fmt::format("gen: --periodic: '{}' is not a set of the axes x, y, z (e.g. xyz, xy, z)", axes));
    p[a] = true;
  }
  return p;
}

std::string gen_help() {
  std::string s = "Samples (default atoms; parameters):\n";
  for (const auto& i : gen::sample_catalogue()) {
    s += fmt::format("  {:<18} {:>9}  {}\n", i.name, i.default_atoms, i.summary);
    // parameter lines indented under the name
    for (size_t at = 0; !i.details.empty() && at < i.details.size();) {
      const size_t nl = std::min(i.details.find('\n', at), i.details.size());
      s += "      " + i.details.substr(at, nl - at) + "\n";
      at = nl + 1;
    }
  }
  s += "Every sample but random and the plain lattices writes FILE.truth.txt (base name\n"
       "without .gz/.h5): one line 'id kinds' per defective atom, kinds from displaced,\n"
       "interstitial, substitutional, vacancy-neighbour, surface. Crystalline samples\n"
       "write FILE.crystal.toml.";
  return s;
}

GenReport generate(const GenOptions& opt) {
  auto sample = gen::make_sample(opt.kind, {opt.lattice, opt.species});
  Sample& s = *sample;
  s.seed = opt.seed;
  s.requested = opt.atoms ? opt.atoms : gen::sample_info(opt.kind).default_atoms;
  const uint64_t N = s.requested;
  const bool any_periodic = opt.periodic[0] || opt.periodic[1] || opt.periodic[2];
  // Only samples whose atoms tile across the faces: the others have free
  // surfaces, a void or a crack, a strain field that does not repeat, or a
  // second lattice that is not whole cells of the first.
  if (any_periodic && !s.tiles && !s.random_points)
    throw UsageError(fmt::format("gen: --periodic is for the plain lattices (fcc, bcc, diamond, rocksalt), "
                                 "diamond-vacancy and random; {} has surfaces or fields that do not repeat across "
                                 "the cell faces",
                                 opt.kind));
  GenReport rep;
  rep.format = format_for(opt);
  const std::string base = base_of(opt.output);
  if (s.crystalline) rep.crystal_path = base + ".crystal.toml";
  if (s.writes_truth) rep.truth_path = base + ".truth.txt";
  for (const auto& p : {opt.output, rep.crystal_path, rep.truth_path}) refuse_existing(p, opt.force);

  const uint64_t slab_atoms = 1u << 16;
  Engine eng(s, slab_atoms);
  eng.set_periodic(opt.periodic);
  std::vector<uint64_t> counts;
  Box box;
  if (s.random_points) {
    const double L = s.spacing * std::cbrt(static_cast<double>(N));
    s.size = {L, L, L};
    box = Box::orthogonal({0, 0, 0}, {L, L, L}, opt.periodic);
    for (uint64_t b = 0; b < N; b += slab_atoms) counts.push_back(std::min(slab_atoms, N - b));
  } else {
    for (size_t l = 0; l < s.lattices.size(); ++l) {
      for (int a = 0; a < 3; ++a)
        for (int b = 0; b < 3; ++b)
          if (a != b && s.lattices[l].spec.primitive[a][b] != 0)
            throw InternalError("gen: lattices must have orthogonal cells along x, y, z");
      s.neighbours.push_back(neighbours_of(s.lattices[l].spec, s.truth_cutoff));
    }
    Vec3 lo{}, hi{};
    auto count_all = [&](const std::array<int64_t, 3>& cells) {
      eng.layout(cells);
      std::vector<Engine::Count> c(eng.slabs());
      tbb::parallel_for(size_t(0), c.size(), [&](size_t t) { c[t] = eng.count(t); });
      std::vector<uint64_t> n;
      lo = {0, 0, 0};
      hi = s.size;
      for (const auto& x : c) {
        n.push_back(x.atoms);
        for (int a = 0; a < 3; ++a) {
          lo[a] = std::min(lo[a], x.lo[a]);
          hi[a] = std::max(hi[a], x.hi[a]);
        }
      }
      return n;
    };
    // The box holds the lattice region and every displaced atom.
    auto box_of = [&](std::array<bool, 3> periodic) {
      if (periodic[0] || periodic[1] || periodic[2]) return Box::orthogonal({0, 0, 0}, s.size, periodic);
      Vec3 top;
      for (int a = 0; a < 3; ++a) top[a] = std::nextafter(hi[a], 1e300);
      return Box::orthogonal(lo, top, periodic);
    };
    auto total = [](const std::vector<uint64_t>& c) {
      uint64_t n = 0;
      for (auto x : c) n += x;
      return n;
    };
    const double per_cell = static_cast<double>(eng.sites_per_cell0());
    std::array<int64_t, 3> cells{};
    if (s.exact_count && any_periodic) {
      // Whole cells along every axis (a partial layer breaks the tiling of
      // its rows too), as close to N atoms as a near-cubic box allows.
      cells = choose_cells(s, static_cast<double>(N) / per_cell);
      s.requested = static_cast<uint64_t>(cells[0] * cells[1] * cells[2]) * eng.sites_per_cell0();
      counts = count_all(cells);
      box = Box::orthogonal({0, 0, 0}, s.size, opt.periodic);
    } else if (s.exact_count) {
      // a cube of cells, the top layer filled in order up to N atoms
      const double nb = static_cast<double>(s.lattices[0].spec.basis.size());
      int64_t n = std::max<int64_t>(1, static_cast<int64_t>(std::ceil(std::cbrt(static_cast<double>(N) / nb))));
      while (n > 1 && static_cast<double>((n - 1) * (n - 1) * (n - 1)) * nb >= static_cast<double>(N)) --n;
      cells = {n, n, n};
      counts = count_all(cells);
      const bool complete = static_cast<double>(n * n * n) * nb == static_cast<double>(N);
      box = box_of({true, true, complete});
    } else {
      // Occupied fraction of the sites: calibrated on a sample of at most
      // ~1M atoms, then refined at full size until within 0.3 %.
      double fraction = 1;
      if (N > (1u << 20)) {
        const auto c = count_all(choose_cells(s, static_cast<double>(1u << 20) / per_cell));
        fraction = static_cast<double>(std::max<uint64_t>(total(c), 1)) /
                   (per_cell * static_cast<double>(s.cells[0] * s.cells[1] * s.cells[2]));
      }
      // The occupied fraction changes a little with the cell counts (a shape
      // cut from whole cells), so keep the closest of a few tries.
      std::array<int64_t, 3> best{}, last{};
      double best_err = 1e300;
      for (int iter = 0; iter < 6; ++iter) {
        cells = choose_cells(s, static_cast<double>(N) / (per_cell * fraction));
        if (iter > 0 && cells == last) break;
        const auto c = count_all(cells);
        last = cells;
        const uint64_t got = total(c);
        const double err = std::abs(static_cast<double>(got) - static_cast<double>(N)) / static_cast<double>(N);
        if (err < best_err) {
          best_err = err;
          best = cells;
          counts = c;
        }
        if (err <= 0.003) break;
        fraction = static_cast<double>(std::max<uint64_t>(got, 1)) /
                   (per_cell * static_cast<double>(cells[0] * cells[1] * cells[2]));
      }
      if (best != last) counts = count_all(best);
      // no displacement field where periodic (Sample::tiles): the atoms lie
      // in [0, size)
      box = any_periodic ? Box::orthogonal({0, 0, 0}, s.size, opt.periodic) : box_of({false, false, false});
    }
    for (int a = 0; a < 3; ++a) rep.cells[static_cast<size_t>(a)] = s.cells[a];
  }
  uint64_t atoms = 0;
  std::vector<uint64_t> first(counts.size());
  for (size_t t = 0; t < counts.size(); ++t) {
    first[t] = atoms + 1;
    atoms += counts[t];
  }
  if (atoms == 0) throw UsageError(fmt::format("gen: {} with {} atoms requested has no atoms", opt.kind, N));
  rep.atoms = atoms;
  rep.size = {s.size[0], s.size[1], s.size[2]};
  rep.periodic = box.periodic;

  // Writers, all under temporary names until everything is written.
  std::optional<LammpsDumpWriter> dump;
  std::optional<TextFileWriter> xyz, truth;
  std::unique_ptr<StoreWriter> h5;
  if (rep.format == "lammps-dump") {
    dump.emplace(opt.output, box, atoms, 0, std::vector<std::string>{"id", "type", "element", "x", "y", "z"});
  } else if (rep.format == "extxyz") {
    xyz.emplace(opt.output);
    xyz->put(fmt::format("{}\nLattice=\"{} 0 0 0 {} 0 0 0 {}\" Origin=\"{} {} {}\" pbc=\"{} {} {}\" "
                         "Properties=species:S:1:pos:R:3:id:I:1\n",
                         atoms, box.edges[0][0], box.edges[1][1], box.edges[2][2], box.origin[0], box.origin[1],
                         box.origin[2], box.periodic[0] ? 'T' : 'F', box.periodic[1] ? 'T' : 'F',
                         box.periodic[2] ? 'T' : 'F'));
  } else {
    StoreMeta meta;
    meta.box = box;
    for (const auto& n : s.species) meta.species.intern(n);
    meta.atoms = atoms;
    meta.units = "metal";
    meta.source = fmt::format("mvis gen {} --atoms {} --seed {}", opt.kind, N, opt.seed);
    meta.params_json = fmt::format("{{\"gen\": \"{}\", \"atoms\": {}, \"seed\": {}", opt.kind, N, opt.seed);
    if (any_periodic) {
      meta.source += " --periodic " + axes_of(opt.periodic);
      meta.params_json += fmt::format(", \"periodic\": \"{}\"", axes_of(opt.periodic));
    }
    meta.params_json += "}";
    h5 = std::make_unique<StoreWriter>(opt.output, opt.force, meta, 1);
  }
  if (!rep.truth_path.empty()) {
    truth.emplace(rep.truth_path);
    truth->put(fmt::format("# mvis gen ground truth\n# sample {} seed {} atoms {}\n"
                           "# lattice-neighbour cutoff {} A, displaced when a bond is off by more than {} A\n"
                           "# kinds: displaced interstitial substitutional vacancy-neighbour surface\n"
                           "# id kinds\n",
                           opt.kind, opt.seed, atoms, s.truth_cutoff, s.displaced_tol));
  }

  const Out out_kind = rep.format == "h5md" ? Out::H5md : rep.format == "extxyz" ? Out::Xyz : Out::Dump;
  // Slabs are made in parallel a group at a time and written in order.
  const uint64_t mem = opt.mem_bytes ? opt.mem_bytes : (256u << 20);
  const uint64_t slab_bytes = slab_atoms * 96;  // text or binary, plus truth
  const uint64_t workers = static_cast<uint64_t>(tbb::this_task_arena::max_concurrency());
  const size_t group = static_cast<size_t>(std::clamp<uint64_t>(mem / 2 / slab_bytes, 2, 4 * workers));
  Progress prog("gen: " + opt.kind, atoms, "atoms");
  std::vector<SlabOut> outs(group);
  Vec3 lo{1e300, 1e300, 1e300}, hi{-1e300, -1e300, -1e300};
  uint64_t done = 0;
  AtomBatch batch;
  for (size_t t0 = 0; t0 < counts.size(); t0 += group) {
    const size_t n = std::min(group, counts.size() - t0);
    tbb::parallel_for(size_t(0), n, [&](size_t g) { eng.emit(t0 + g, first[t0 + g], out_kind, outs[g]); });
    for (size_t g = 0; g < n; ++g) {
      SlabOut& o = outs[g];
      if (o.count != counts[t0 + g]) throw InternalError(fmt::format("gen: slab {} count changed", t0 + g));
      if (dump) dump->write(o.text);
      if (xyz) xyz->put(o.text);
      if (h5) {
        batch.clear();
        batch.position = std::move(o.pos);
        batch.species = std::move(o.species);
        batch.id.resize(o.count);
        for (uint64_t i = 0; i < o.count; ++i) batch.id[i] = static_cast<int64_t>(first[t0 + g] + i);
        h5->append_atoms(batch, 0, batch.size());
      }
      if (truth) truth->put(o.truth);
      for (uint8_t f : o.flags)
        for (int b = 0; b < 5; ++b) rep.defects[static_cast<size_t>(b)] += (f >> b) & 1u;
      rep.vacancies += o.vacancies;
      for (int a = 0; a < 3; ++a) {
        lo[a] = std::min(lo[a], o.lo[a]);
        hi[a] = std::max(hi[a], o.hi[a]);
      }
      o = SlabOut{};
    }
    prog.update(done += [&] {
      uint64_t m = 0;
      for (size_t g = 0; g < n; ++g) m += counts[t0 + g];
      return m;
    }());
  }
  if (truth) {
    truth->put(fmt::format("# totals: displaced {} interstitial {} substitutional {} vacancy-neighbour {} surface {}; "
                           "empty lattice sites {}\n",
                           rep.defects[0], rep.defects[1], rep.defects[2], rep.defects[3], rep.defects[4],
                           rep.vacancies));
  }
  // Commit the atoms last: a crash before leaves no complete-looking output.
  if (truth) truth->commit();
  if (!rep.crystal_path.empty()) write_crystal_toml(s.lattices[0].spec, rep.crystal_path);
  if (dump) dump->close();
  if (xyz) xyz->commit();
  if (h5) {
    BrickInfo all;
    for (int a = 0; a < 3; ++a) {
      all.region.lo[a] = std::min(0.0, lo[a]);
      all.region.hi[a] = std::max(s.size[a], std::nextafter(hi[a], 1e300));
    }
    all.atoms = Bounds3(lo, hi);
    all.offset = 0;
    all.count = atoms;
    h5->set_bricks({all});
    h5->set_bounds(all.atoms);
    h5->commit();
  }
  prog.finish();
  return rep;
}

}  // namespace mvis
