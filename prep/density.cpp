#include "prep/density.h"

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <sys/stat.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <filesystem>
#include <limits>
#include <map>

#include "io/atoms.h"
#include "io/defects.h"
#include "io/density_surface.h"
#include "io/error.h"
#include "io/progress.h"
#include "io/store.h"
#include "io/text_numbers.h"
#include "io/vdb.h"
#include "prep/prep.h"
#include "stream/brick_cache.h"
#include "stream/brick_pipeline.h"

namespace mvis {

namespace {

/// The Gaussian is cut at this many sigmas (the 0.3 % of an atom beyond
/// goes to the voxels inside by the per-atom normalisation).
constexpr double kCutoffSigmas = 3;

/// One requested grid and where each atom's value for it comes from.
struct GridSource {
  std::string name;
  enum class From { Weight, Species, Defect, Scalar } from = From::Weight;
  size_t index = 0;       ///< species, position in Plan::defects, or scalar column
  double lo = 0, hi = 0;  ///< the value's range over the atoms (Defect, Scalar)
  size_t quantity = 0;    ///< its fixed-point sum (0: the weights)
};

struct Plan {
  std::vector<GridSource> grids;
  std::vector<DefectChannel> defects;  ///< read for every brick, in this order
  bool scalars = false;                ///< store scalars are needed
  size_t quantities = 1;
  double asked = 0;  ///< the voxel edge asked for (--voxel or the default)
  Vec3 voxel{};      ///< voxel edge per axis (a periodic edge holds whole voxels)
  double sigma = 0, cutoff = 0;
  std::array<int64_t, 3> lo{}, hi{};  ///< the grid's voxel index box, inclusive
  std::array<bool, 3> periodic{};
  Vec3 period{};                      ///< cell edge along a periodic axis
};

/// The voxel edges for a requested edge v: v, except along a periodic axis,
/// whose edge is cut into a whole number of voxels (the nearest to v), so an
/// image shift is a whole number of voxels and the density wraps exactly.
Vec3 axis_voxels(const StoreMeta& m, const std::array<bool, 3>& periodic, double v) {
  Vec3 e{v, v, v};
  for (size_t k = 0; k < 3; ++k)
    if (periodic[k]) e[k] = m.box.edges[k][k] / std::max(1.0, std::round(m.box.edges[k][k] / v));
  return e;
}

/// The voxel index box of the grid: the atoms' bounds grown by the cutoff,
/// or along a periodic axis the cell's whole voxels (voxel i centred at
/// i v; those from the first at or above the origin).
void grid_box(const StoreMeta& m, const std::array<bool, 3>& periodic, const Vec3& v, double cutoff,
              std::array<int64_t, 3>& lo, std::array<int64_t, 3>& hi) {
  for (size_t k = 0; k < 3; ++k) {
    if (periodic[k]) {
      lo[k] = int64_t(std::ceil(m.box.origin[k] / v[k]));
      hi[k] = lo[k] + int64_t(std::llround(m.box.edges[k][k] / v[k])) - 1;
    } else {
      lo[k] = int64_t(std::ceil((m.bounds.lo[k] - cutoff) / v[k]));
      hi[k] = int64_t(std::floor((m.bounds.hi[k] + cutoff) / v[k]));
    }
  }
}

/// The dense block of the largest brick (its atoms' bounds grown by the cutoff).
double largest_block_bytes(const Store& store, const Vec3& v, double cutoff, size_t quantities) {
  double block = 0;
  for (const BrickInfo& b : store.bricks()) {
    if (b.count == 0) continue;
    double n = 1;
    for (size_t k = 0; k < 3; ++k) n *= (b.atoms.hi[k] - b.atoms.lo[k] + 2 * cutoff) / v[k] + 2;
    block = std::max(block, n);
  }
  return block * double(quantities) * 8;
}

double box_voxels(const std::array<int64_t, 3>& lo, const std::array<int64_t, 3>& hi) {
  double n = 1;
  for (size_t k = 0; k < 3; ++k) n *= double(std::max<int64_t>(hi[k] - lo[k] + 1, 0));
  return n;
}

/// What the grids cost at voxel size v: the sparse sums and float grids
/// over the whole box (an upper bound for a hollow sample) and the dense
/// block of the largest brick.
double grid_bytes(const Store& store, const std::array<bool, 3>& periodic, double v, double cutoff,
                  size_t quantities, size_t grids) {
  std::array<int64_t, 3> lo{}, hi{};
  const Vec3 e = axis_voxels(store.meta(), periodic, v);
  grid_box(store.meta(), periodic, e, cutoff, lo, hi);
  return box_voxels(lo, hi) * (double(quantities) * kVdbBytesPerSum + double(grids) * kVdbBytesPerGridVoxel) +
         largest_block_bytes(store, e, cutoff, quantities);
}

Plan make_plan(const Store& store, const VdbExportOptions& opt, double nearest) {
  const StoreMeta& m = store.meta();
  Plan p;
  // the grids asked for, resolved against the store
  DefectInfo di;
  const bool have_defects = read_defect_info(store, di);
  std::vector<std::string> names = opt.grids.empty() ? std::vector<std::string>{} : split_commas(opt.grids);
  const std::vector<std::string> known = vdb_grid_names(store.path());
  if (names.empty()) {
    names.push_back("density");
    size_t present = 0;
    for (const uint64_t c : m.species_count) present += c > 0;
    if (present > 1)
      for (size_t s = 0; s < m.species.size(); ++s)
        if (s < m.species_count.size() && m.species_count[s] > 0) names.push_back("density_" + m.species[s].name);
    if (have_defects)
      for (const DefectChannel c : kDefectChannels)
        if (c != DefectChannel::Site) names.push_back(defect_column_name(c));
  }
  for (const std::string& n : names) {
    for (const GridSource& g : p.grids)
      if (g.name == n) throw UsageError(fmt::format("--grids: '{}' is listed twice", n));
    GridSource g;
    g.name = n;
    bool found = n == "density";
    for (size_t s = 0; s < m.species.size() && !found; ++s)
      if (n == "density_" + m.species[s].name) {
        g.from = GridSource::From::Species;
        g.index = s;
        found = true;
      }
    if (!found && have_defects && n.rfind("defect_", 0) == 0 && n != "defect_site") {
      for (const DefectChannel c : kDefectChannels)
        if (n == defect_column_name(c)) {
          g.from = GridSource::From::Defect;
          g.index = p.defects.size();
          p.defects.push_back(c);
          found = true;
        }
    }
    for (size_t k = 0; k < m.scalar_names.size() && !found; ++k)
      if (n == m.scalar_names[k]) {
        g.from = GridSource::From::Scalar;
        g.index = k;
        p.scalars = true;
        found = true;
      }
    if (!found)
      throw UsageError(fmt::format("--grids: no grid '{}' in {} (known: {})", n, store.path(), fmt::join(known, ", ")));
    g.quantity = g.from == GridSource::From::Weight ? 0 : p.quantities++;
    p.grids.push_back(g);
  }
  // the cell: periodic axes wrap, which the axis-aligned voxels can only do
  // for an orthogonal cell
  p.sigma = opt.radius_scale * nearest / 2;
  p.cutoff = kCutoffSigmas * p.sigma;
  const double voxel = p.asked = opt.voxel > 0 ? opt.voxel : (opt.voxel_is_sigma ? p.sigma : nearest / 2);
  if (has_periodic_axes(m)) {
    if (!m.box.is_orthogonal())
      throw InputError(fmt::format("{}: the .vdb export of a triclinic periodic cell is not supported (the voxels "
                                   "are axis-aligned)", store.path()));
    for (size_t k = 0; k < 3; ++k) {
      p.periodic[k] = m.box.periodic[k];
      p.period[k] = m.box.edges[k][k];
      if (p.periodic[k] && p.period[k] <= 2 * p.cutoff)
        throw InputError(fmt::format("{}: the periodic cell ({:.6g} along {}) is not wider than the Gaussian "
                                     "kernel ({:.6g}); lower {}",
                                     store.path(), p.period[k], "xyz"[k], 2 * p.cutoff, opt.flags.radius_scale));
    }
  }
  p.voxel = axis_voxels(m, p.periodic, voxel);
  // OpenVDB's coordinates are 32-bit (checked in doubles, before any index is made)
  for (size_t k = 0; k < 3; ++k) {
    const double far = std::max({std::abs(m.bounds.lo[k]), std::abs(m.bounds.hi[k]), std::abs(m.box.origin[k]),
                                 std::abs(m.box.origin[k] + m.box.edges[k][k])}) +
                       p.cutoff;
    if (!(far / p.voxel[k] < 1e9))
      throw UsageError(fmt::format("{} {:.6g}: the atoms (up to {:.6g} from the origin) would be more than "
                                   "10^9 voxels away; use a larger voxel",
                                   opt.flags.voxel, voxel, far));
  }
  grid_box(m, p.periodic, p.voxel, p.cutoff, p.lo, p.hi);
  if (m.atoms >= (uint64_t(1) << 31))
    throw UsageError(fmt::format("{}: the .vdb export takes up to 2^31 atoms ({} here)", store.path(), m.atoms));
  // the value ranges of the mean grids (each over all atoms)
  for (GridSource& g : p.grids) {
    if (g.from != GridSource::From::Defect) continue;
    float lo = std::numeric_limits<float>::infinity(), hi = -lo;
    visit_defect_channel(store, p.defects[g.index], [&](const float* v, size_t n) {
      for (size_t i = 0; i < n; ++i) {
        lo = std::min(lo, v[i]);
        hi = std::max(hi, v[i]);
      }
    });
    g.lo = lo <= hi ? lo : 0;
    g.hi = lo <= hi ? hi : 0;
  }
  if (p.scalars) {
    std::vector<double> lo(m.scalar_names.size(), std::numeric_limits<double>::infinity()), hi(lo.size(), -lo[0]);
    AtomBatch b;
    for (size_t i = 0; i < store.bricks().size(); ++i) {
      store.read_brick(i, b, true);
      for (size_t k = 0; k < b.scalars.size() && k < lo.size(); ++k)
        for (const double x : b.scalars[k]) {
          lo[k] = std::min(lo[k], x);
          hi[k] = std::max(hi[k], x);
        }
    }
    for (GridSource& g : p.grids)
      if (g.from == GridSource::From::Scalar && lo[g.index] <= hi[g.index]) {
        g.lo = lo[g.index];
        g.hi = hi[g.index];
      }
  }
  return p;
}

/// The voxels [lo, hi] (inclusive, per axis) an atom at p reaches.
void kernel_range(const Plan& p, const Vec3& x, std::array<int64_t, 3>& lo, std::array<int64_t, 3>& hi) {
  for (size_t k = 0; k < 3; ++k) {
    lo[k] = int64_t(std::ceil((x[k] - p.cutoff) / p.voxel[k]));
    hi[k] = int64_t(std::floor((x[k] + p.cutoff) / p.voxel[k]));
  }
}

/// The Gaussian of an atom at x over its voxel range, x fastest, zero beyond
/// the cutoff; returns the sum. A function of x and the voxel lattice only,
/// so every brick computes the same bits for the same atom.
struct KernelScratch {
  std::array<std::vector<double>, 3> e, d2;  ///< per axis: exp(-d^2 / 2 sigma^2), d^2
  std::vector<double> g;
};

double kernel(const Plan& p, const Vec3& x, const std::array<int64_t, 3>& lo, const std::array<int64_t, 3>& hi,
              KernelScratch& ks) {
  auto& e = ks.e;
  auto& d2 = ks.d2;
  std::vector<double>& g = ks.g;
  const double inv = 1 / (2 * p.sigma * p.sigma);
  for (size_t k = 0; k < 3; ++k) {
    e[k].clear();
    d2[k].clear();
    for (int64_t i = lo[k]; i <= hi[k]; ++i) {
      const double d = double(i) * p.voxel[k] - x[k];
      d2[k].push_back(d * d);
      e[k].push_back(std::exp(-d * d * inv));
    }
  }
  const double rc2 = p.cutoff * p.cutoff;
  g.clear();
  double sum = 0;
  for (size_t z = 0; z < e[2].size(); ++z)
    for (size_t y = 0; y < e[1].size(); ++y)
      for (size_t xx = 0; xx < e[0].size(); ++xx) {
        const double v = d2[0][xx] + d2[1][y] + d2[2][z] <= rc2 ? e[0][xx] * e[1][y] * e[2][z] : 0.0;
        g.push_back(v);
        sum += v;
      }
  return sum;
}

struct Job {
  size_t brick = 0;
  bool reused = false;  ///< the blocks come from an earlier run's scratch file
  AtomBatch atoms;
  std::vector<std::vector<float>> defects;
  std::vector<VoxelBlock> blocks;
};

/// What one atom adds besides its weight: (quantity, value / range) pairs.
using Extras = std::vector<std::pair<size_t, double>>;

void splat_brick(const Plan& p, Job& job) {
  const size_t n = job.atoms.size();
  if (n == 0) return;
  // the image shifts that bring each atom's kernel into the grid box
  std::map<ImageShift, std::vector<size_t>> groups;
  for (size_t a = 0; a < n; ++a) {
    const Vec3 x = job.atoms.pos(a);
    std::array<std::vector<int32_t>, 3> opts;
    for (size_t k = 0; k < 3; ++k) {
      for (int32_t s = -1; s <= 1; ++s) {
        if (s != 0 && !p.periodic[k]) continue;
        const double y = x[k] + s * p.period[k];
        if (std::floor((y + p.cutoff) / p.voxel[k]) >= double(p.lo[k]) &&
            std::ceil((y - p.cutoff) / p.voxel[k]) <= double(p.hi[k]))
          opts[k].push_back(s);
      }
    }
    for (const int32_t i : opts[0])
      for (const int32_t j : opts[1])
        for (const int32_t k : opts[2]) groups[{i, j, k}].push_back(a);
  }
  KernelScratch own, image;  // the atom's kernel (its normaliser) and its image's
  std::array<int64_t, 3> klo{}, khi{};
  Extras extras;
  for (const auto& [group_shift, members] : groups) {
    // a structured binding cannot be captured before clang 16 (the fuzz
    // preset's clang 14)
    const auto& shift = group_shift;
    auto shifted = [&](size_t a) {
      Vec3 x = job.atoms.pos(a);
      for (size_t k = 0; k < 3; ++k) x[k] += shift[k] * p.period[k];
      return x;
    };
    // the block: the members' kernels, clipped to the grid box
    std::array<int64_t, 3> blo{}, bhi{};
    for (size_t k = 0; k < 3; ++k) {
      blo[k] = std::numeric_limits<int64_t>::max();
      bhi[k] = std::numeric_limits<int64_t>::min();
    }
    for (const size_t a : members) {
      kernel_range(p, shifted(a), klo, khi);
      for (size_t k = 0; k < 3; ++k) {
        blo[k] = std::min(blo[k], std::max(klo[k], p.lo[k]));
        bhi[k] = std::max(bhi[k], std::min(khi[k], p.hi[k]));
      }
    }
    VoxelBlock b;
    bool inside = true;
    for (size_t k = 0; k < 3; ++k) {
      inside = inside && bhi[k] >= blo[k];
      b.origin[k] = int32_t(blo[k]);
      b.dims[k] = int32_t(std::max<int64_t>(bhi[k] - blo[k] + 1, 0));
    }
    if (!inside) continue;
    b.sums.assign(p.quantities, std::vector<int64_t>(b.voxels(), 0));
    const size_t nx = size_t(b.dims[0]), ny = size_t(b.dims[1]);
    for (const size_t a : members) {
      // normalised over the atom's own (unshifted, unclipped) voxels, so its
      // voxels sum to one atom wherever the bricks and the box cut it
      const Vec3 x0 = job.atoms.pos(a);
      kernel_range(p, x0, klo, khi);
      const double norm = kernel(p, x0, klo, khi, own);
      if (!(norm > 0)) continue;
      const Vec3 x = shifted(a);
      kernel_range(p, x, klo, khi);
      const bool moved = shift != ImageShift{0, 0, 0};
      if (moved) kernel(p, x, klo, khi, image);
      const std::vector<double>& w = moved ? image.g : own.g;
      extras.clear();
      for (const GridSource& s : p.grids) {
        switch (s.from) {
          case GridSource::From::Weight: break;
          case GridSource::From::Species:
            if (size_t(job.atoms.species[a]) == s.index) extras.push_back({s.quantity, 1.0});
            break;
          case GridSource::From::Defect:
          case GridSource::From::Scalar: {
            const double range = std::max(std::abs(s.lo), std::abs(s.hi));
            const double v = s.from == GridSource::From::Defect ? double(job.defects[s.index][a])
                                                                : job.atoms.scalars[s.index][a];
            if (range > 0) extras.push_back({s.quantity, v / range});
            break;
          }
        }
      }
      const size_t kx = size_t(khi[0] - klo[0] + 1), ky = size_t(khi[1] - klo[1] + 1);
      const double unit = kVdbFixedOne / norm;
      for (int64_t z = std::max(klo[2], blo[2]); z <= std::min(khi[2], bhi[2]); ++z)
        for (int64_t y = std::max(klo[1], blo[1]); y <= std::min(khi[1], bhi[1]); ++y)
          for (int64_t xi = std::max(klo[0], blo[0]); xi <= std::min(khi[0], bhi[0]); ++xi) {
            const double wf =
                w[(size_t(z - klo[2]) * ky + size_t(y - klo[1])) * kx + size_t(xi - klo[0])] * unit;
            const int64_t W = std::llround(wf);
            if (W == 0) continue;
            const size_t i = (size_t(z - blo[2]) * ny + size_t(y - blo[1])) * nx + size_t(xi - blo[0]);
            b.sums[0][i] += W;
            for (const auto& [q, f] : extras) b.sums[q][i] += std::llround(wf * f);
          }
    }
    job.blocks.push_back(std::move(b));
  }
}

/// The smallest voxel (three significant digits, rounded up) at or above
/// `v` whose grids fit `budget`.
double voxel_that_fits(const Store& store, const Plan& p, double v, double budget) {
  const size_t grids = p.grids.size();
  for (int i = 0; grid_bytes(store, p.periodic, v, p.cutoff, p.quantities, grids) > budget; ++i, v *= 1.02)
    if (i == 4000) return 0;  // not even a handful of voxels fit
  const double step = std::pow(10.0, std::floor(std::log10(v)) - 2);
  return std::ceil(v / step) * step;
}

}  // namespace

std::vector<std::string> vdb_grid_names(const std::string& store_path) {
  auto store = Store::open(store_path);
  const StoreMeta& m = store->meta();
  std::vector<std::string> names{"density"};
  for (size_t s = 0; s < m.species.size(); ++s) names.push_back("density_" + m.species[s].name);
  DefectInfo di;
  if (read_defect_info(*store, di))
    for (const DefectChannel c : kDefectChannels)
      if (c != DefectChannel::Site) names.push_back(defect_column_name(c));
  for (const auto& s : m.scalar_names) names.push_back(s);
  return names;
}

namespace {

/// The checks, the plan and the memory test before any work.
struct Prepared {
  std::unique_ptr<Store> store;
  Plan plan;
  double nearest = 0;
};

Prepared prepare(const VdbExportOptions& opt) {
  if (!(opt.voxel >= 0) || !std::isfinite(opt.voxel))
    throw UsageError(fmt::format("{}: {} is not a positive length", opt.flags.voxel, opt.voxel));
  if (!(opt.radius_scale > 0) || !std::isfinite(opt.radius_scale))
    throw UsageError(fmt::format("{}: {} is not a positive number", opt.flags.radius_scale, opt.radius_scale));
  Prepared pr;
  pr.store = Store::open(opt.store);
  const Store& store = *pr.store;
  if (store.meta().atoms == 0) throw InputError(fmt::format("{}: no atoms to export", opt.store));
  pr.nearest = opt.nearest > 0 ? opt.nearest : sample_store(store).nearest;
  if (!(pr.nearest > 0)) throw InputError(fmt::format("{}: cannot measure nearest-neighbour distances", opt.store));
  pr.plan = make_plan(store, opt, pr.nearest);
  const Plan& plan = pr.plan;
  // refused before any work when the grid cannot fit the memory budget
  const double voxel = plan.asked;
  const double need = grid_bytes(store, plan.periodic, voxel, plan.cutoff, plan.quantities, plan.grids.size());
  if (need > double(opt.mem_bytes)) {
    const double fits = voxel_that_fits(store, plan, voxel, 0.9 * double(opt.mem_bytes));
    const double n = box_voxels(plan.lo, plan.hi);
    throw UsageError(fmt::format(
        "{} {:.6g}{}: {} grids over {:.4g} voxels need about {}, more than --mem {}; {}", opt.flags.voxel, voxel,
        opt.voxel > 0 ? "" : opt.voxel_is_sigma ? " (the default, sigma)" : " (the default, half the nearest-neighbour distance)",
        plan.grids.size(), n,
        format_bytes(need), format_bytes(double(opt.mem_bytes)),
        fits > 0 ? fmt::format("{} {:.6g} or larger fits", opt.flags.voxel, fits)
                 : std::string("no voxel size fits; raise --mem")));
  }
  return pr;
}

/// The settings a brick's splat depends on, for its scratch file: the
/// kernel, the voxel lattice and box, and the store (its id covers the
/// atoms and the brick table).
std::string splat_params(const Store& store, const Plan& p) {
  return fmt::format("density voxel={:.17g},{:.17g},{:.17g} sigma={:.17g} cutoff={:.17g} lo={},{},{} hi={},{},{} "
                     "periodic={}{}{} period={:.17g},{:.17g},{:.17g} bricks={} store={}",
                     p.voxel[0], p.voxel[1], p.voxel[2], p.sigma, p.cutoff, p.lo[0], p.lo[1], p.lo[2], p.hi[0],
                     p.hi[1], p.hi[2], int(p.periodic[0]), int(p.periodic[1]), int(p.periodic[2]), p.period[0],
                     p.period[1], p.period[2], store.bricks().size(), store.id());
}

/// Every brick splatted into `acc`, in parallel within --mem; with `work`,
/// each brick's blocks kept in (or taken from) its scratch file.
BrickPipelineTimes splat_all(const Store& store, const Plan& plan, uint64_t mem_bytes, VdbAccumulator& acc,
                             const char* label, const std::vector<std::string>* work = nullptr,
                             size_t* reused = nullptr) {
  const double fixed = grid_bytes(store, plan.periodic, plan.asked, plan.cutoff, plan.quantities, 0);
  const double block = largest_block_bytes(store, plan.voxel, plan.cutoff, plan.quantities);
  BrickPipelineOptions po;
  po.label = label;
  po.in_flight = bricks_in_flight(uint64_t(std::max(0.0, double(mem_bytes) - fixed + block)),
                                  uint64_t(std::max(block, 1.0)));
  if (work && work->size() != store.bricks().size()) throw InternalError("splat_all: one work file per brick expected");
  const std::string params = work ? splat_params(store, plan) : std::string();
  std::atomic<size_t> from_work{0};
  const BrickPipelineTimes t = run_bricks<Job>(
      store.bricks().size(), po,
      [&](size_t i, Job& j) {
        j.brick = i;
        if (work && read_brick_density((*work)[i], params, j.blocks)) {
          j.reused = true;
          ++from_work;
          return;
        }
        store.read_brick(i, j.atoms, plan.scalars);
        if (!plan.defects.empty())
          j.defects = read_defect_rows(store, store.bricks()[i].offset, j.atoms.size(), plan.defects);
      },
      [&](Job& j) {
        if (!j.reused) splat_brick(plan, j);
      },
      [&](Job& j) {
        if (work && !j.reused) write_brick_density((*work)[j.brick], params, j.blocks);
        for (const VoxelBlock& b : j.blocks) acc.add(b);
      });
  if (reused) *reused = from_work;
  return t;
}

}  // namespace

double check_density_grid(const VdbExportOptions& opt) { return prepare(opt).nearest; }

DensityGrid splat_density(const VdbExportOptions& opt_in, const std::vector<std::string>* work) {
  VdbExportOptions opt = opt_in;
  opt.grids = "density";
  Prepared pr = prepare(opt);
  const Plan& plan = pr.plan;
  DensityGrid g;
  g.sums = std::make_unique<VdbAccumulator>(plan.quantities);
  const BrickPipelineTimes times =
      splat_all(*pr.store, plan, opt.mem_bytes, *g.sums, "prep: density", work, &g.reused);
  g.voxel = plan.voxel;
  g.sigma = plan.sigma;
  g.nearest = pr.nearest;
  g.scale = 1 / (kVdbFixedOne * plan.voxel[0] * plan.voxel[1] * plan.voxel[2]);
  g.lo = plan.lo;
  g.hi = plan.hi;
  g.periodic = plan.periodic;
  g.splat_seconds = times.wall;
  return g;
}

VdbExportReport export_vdb(const VdbExportOptions& opt) {
  Stopwatch clock;
  struct stat st {};
  if (::stat(opt.output.c_str(), &st) == 0 && !opt.force)
    throw UsageError(fmt::format("{}: exists; pass --force to overwrite it", opt.output));
  const Prepared pr = prepare(opt);
  const Store& store = *pr.store;
  const StoreMeta& m = store.meta();
  const Plan& plan = pr.plan;
  const double nearest = pr.nearest;
  const double voxel = plan.asked;
  const std::string L = length_unit(m.units);
  VdbAccumulator acc(plan.quantities);
  const BrickPipelineTimes times = splat_all(store, plan, opt.mem_bytes, acc, "export: vdb");
  std::vector<VdbGridSpec> specs;
  const double cell = plan.voxel[0] * plan.voxel[1] * plan.voxel[2];
  for (const GridSource& g : plan.grids) {
    VdbGridSpec s;
    s.name = g.name;
    s.quantity = g.quantity;
    s.lo = g.lo;
    s.hi = g.hi;
    if (g.from == GridSource::From::Weight || g.from == GridSource::From::Species) {
      s.kind = VdbGridSpec::Kind::Density;
      s.scale = 1 / (kVdbFixedOne * cell);
      s.units = fmt::format("atoms/{}^3", L);
      s.source = g.from == GridSource::From::Weight ? "all atoms" : "species " + m.species[g.index].name;
    } else {
      s.kind = VdbGridSpec::Kind::Mean;
      s.scale = std::max(std::abs(g.lo), std::abs(g.hi));
      s.units = "as the per-atom channel (density-weighted mean)";
      s.source = g.name;
    }
    specs.push_back(s);
  }
  VdbExportReport rep;
  VdbFileInfo info;
  info.sample = std::filesystem::path(opt.store).stem().string();
  info.length_unit = L;
  info.voxel = plan.voxel;
  info.sigma = plan.sigma;
  info.creator = "mvis export --to vdb";
  Stopwatch file_clock;
  const VdbWriteReport w = acc.write(opt.output, specs, info);
  rep.write_seconds = file_clock.seconds();
  rep.bricks_seconds = times.wall;
  rep.splat_cpu = times.compute;
  rep.merge_cpu = times.write;
  for (const GridSource& g : plan.grids) rep.grids.push_back(g.name);
  rep.voxel = voxel;
  rep.voxel_edges = plan.voxel;
  rep.sigma = plan.sigma;
  rep.nearest = nearest;
  rep.atoms = m.atoms;
  rep.active_voxels = w.active_voxels;
  rep.bytes = w.bytes;
  rep.seconds = clock.seconds();
  return rep;
}

}  // namespace mvis
