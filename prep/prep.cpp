#include "prep/prep.h"

#include <fmt/format.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <atomic>
#include <exception>
#include <cmath>
#include <filesystem>
#include <limits>
#include <mutex>

#include "io/error.h"
#include "io/progress.h"
#include "io/store.h"
#include "io/text_numbers.h"
#include "prep/certify.h"
#include "prep/delaunay.h"
#include "stream/brick_cache.h"

namespace mvis {

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

/// Median nearest-neighbour distance over up to 8 bricks spread through
/// the store (their own atoms; the few at a brick face see a farther
/// neighbour, which the median ignores).
double sample_nearest(const Store& store) {
  const auto& bricks = store.bricks();
  std::vector<double> d;
  const size_t step = std::max<size_t>(1, bricks.size() / 8);
  AtomBatch b;
  for (size_t i = 0; i < bricks.size(); i += step) {
    store.read_atoms(bricks[i].offset, std::min<uint64_t>(bricks[i].count, 20000), b, false);
    std::vector<Vec3> p;
    for (size_t k = 0; k < b.size(); ++k) p.push_back(b.pos(k));
    const double m = median_nearest_distance(p);
    if (m > 0) d.push_back(m);
  }
  if (d.empty()) return 0;
  std::sort(d.begin(), d.end());
  return d[d.size() / 2];
}

std::string brick_file(const std::string& dir, size_t b) { return fmt::format("{}/brick-{:07d}.bin", dir, b); }

}  // namespace

PrepReport run_prep(const PrepOptions& opt) {
  auto store = Store::open(opt.store);
  const StoreMeta& meta = store->meta();
  const auto& bricks = store->bricks();
  PrepReport rep;
  rep.bricks = bricks.size();
  if (meta.atoms < 4)
    throw InputError(fmt::format("{}: {} atoms; a tetrahedral mesh needs at least 4", opt.store, meta.atoms));

  // alpha
  double alpha = kInf;
  std::string rule = "none";
  if (opt.alpha == "auto") {
    rep.nearest = sample_nearest(*store);
    if (rep.nearest <= 0) throw InputError(fmt::format("{}: cannot measure nearest-neighbour distances", opt.store));
    alpha = kAutoAlphaFactor * rep.nearest;
    rule = fmt::format("auto: {} x median nearest-neighbour distance {:.6g} A", kAutoAlphaFactor, rep.nearest);
  } else if (opt.alpha != "none") {
    if (!parse_double(opt.alpha, alpha) || !(alpha > 0) || !std::isfinite(alpha))
      throw UsageError(fmt::format("--alpha: '{}' is not auto, none or a positive radius in A", opt.alpha));
    rule = "given";
  }
  // Halo: 4 alpha certifies the kept tets (2 alpha) and their neighbours
  // across every face, which decides the surface. Without alpha, start at
  // four nearest-neighbour distances and widen where certification fails.
  const Vec3 span = meta.bounds_hi - meta.bounds_lo;
  const double diag = norm(span);
  double halo0 = 4 * alpha;
  if (!std::isfinite(alpha)) {
    if (rep.nearest == 0) rep.nearest = sample_nearest(*store);
    halo0 = std::max(4 * rep.nearest, 1e-6 * diag);
  }
  const std::string params =
      fmt::format("alpha={:.17g} halo={:.17g} merge={} atoms={} bricks={}", alpha, halo0, opt.merge_duplicates,
                  meta.atoms, bricks.size());

  // Already done with these settings: nothing to do.
  MeshInfo have;
  if (read_mesh_info(opt.store, have)) {
    auto st = store->stages();
    if (st["tetra"] == StageStatus::Done && st["surface"] == StageStatus::Done && have.alpha_rule == rule &&
        (have.alpha == alpha || (std::isinf(alpha) && std::isinf(have.alpha)))) {
      rep.mesh = have;
      rep.already_done = true;
      return rep;
    }
  }

  const std::string dir = opt.store + ".prep";
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) throw IoError(fmt::format("{}: cannot create ({})", dir, ec.message()));

  // Memory: a CGAL triangulation costs about 1 KB per point; bricks in
  // flight are bounded by the budget and the thread count.
  uint64_t biggest = 1;
  for (const auto& b : bricks) biggest = std::max(biggest, b.count);
  const uint64_t per_brick = biggest * 3 * 1024;  // the brick, its halo, the triangulation
  const int threads = tbb::this_task_arena::max_concurrency();
  const int in_flight = static_cast<int>(std::clamp<uint64_t>(opt.mem_bytes / 2 / per_brick, 1,
                                                              static_cast<uint64_t>(threads)));
  BrickCache cache(*store, opt.mem_bytes / 4);
  Progress prog("prep: tetra+surface", bricks.size(), "bricks");
  std::atomic<size_t> done{0}, reused{0}, widened{0};
  std::atomic<uint64_t> dropped{0};
  // The error of the lowest brick is the one reported, whatever the
  // thread count; no exception leaves the parallel loop.
  std::mutex err_mu;
  std::exception_ptr first_error;
  size_t first_error_brick = std::numeric_limits<size_t>::max();
  auto fail = [&](size_t b) {
    std::lock_guard<std::mutex> l(err_mu);
    if (b < first_error_brick) {
      first_error_brick = b;
      first_error = std::current_exception();
    }
  };
  std::vector<std::string> files(bricks.size());
  tbb::task_arena arena(in_flight);
  // Without alpha, hull faces are certified against the extreme points of
  // all atoms: those of each brick, then of their union.
  std::vector<Vec3> hull;
  if (!std::isfinite(alpha)) {
    std::vector<std::vector<Vec3>> part(bricks.size());
    arena.execute([&] {
      tbb::parallel_for(size_t(0), bricks.size(), size_t(1), [&](size_t b) {
        auto own = cache.get(b);
        std::vector<Vec3> p(own->size());
        for (size_t i = 0; i < own->size(); ++i) p[i] = own->pos(i);
        part[b] = extreme_points(p);
      });
    });
    std::vector<Vec3> all;
    for (const auto& p : part) all.insert(all.end(), p.begin(), p.end());
    hull = extreme_points(all);
  }
  arena.execute([&] {
    tbb::parallel_for(size_t(0), bricks.size(), size_t(1), [&](size_t b) {
      try {
        files[b] = brick_file(dir, b);
        BrickMesh m;
        if (read_brick_mesh(files[b], params, m)) {
          ++reused;
          dropped += m.dropped;
          prog.update(++done);
          return;
        }
        auto own = cache.get(b);
        LocalInput in;
        in.lo = bricks[b].lo;
        in.hi = bricks[b].hi;
        in.all_lo = meta.bounds_lo;
        in.all_hi = meta.bounds_hi;
        in.alpha = alpha;
        in.merge_duplicates = opt.merge_duplicates;
        in.hull = &hull;
        double h = halo0;
        for (int attempt = 0;; ++attempt) {
          Halo halo = halo_query(*store, cache, b, h, HaloShape::Box);
          in.pos.clear();
          in.row.clear();
          in.id.clear();
          for (size_t i = 0; i < own->size(); ++i) {
            in.pos.push_back(own->pos(i));
            in.row.push_back(static_cast<int64_t>(bricks[b].offset + i));
            in.id.push_back(own->id[i]);
          }
          for (size_t i = 0; i < halo.atoms.size(); ++i) {
            in.pos.push_back(halo.atoms.pos(i));
            in.row.push_back(static_cast<int64_t>(halo.row[i]));
            in.id.push_back(halo.atoms.id[i]);
          }
          in.owned = own->size();
          in.halo = h;
          LocalResult r = triangulate_local(in);
          if (!r.duplicates.empty() && !opt.merge_duplicates) {
            std::string ids;
            for (size_t k = 0; k < std::min<size_t>(r.duplicates.size(), 5); ++k)
              ids += fmt::format("{}{} = {}", k ? ", " : "", r.duplicates[k].first, r.duplicates[k].second);
            throw InputError(fmt::format("{}: {} coincident atoms (ids {}{}); pass --merge-duplicates to drop the "
                                         "later ones",
                                         opt.store, r.duplicates.size(), ids, r.duplicates.size() > 5 ? ", ..." : ""));
          }
          bool everything = true;  // the grown brick holds every atom
          for (int k = 0; k < 3; ++k)
            everything &= meta.bounds_lo[k] >= in.lo[k] - h && meta.bounds_hi[k] <= in.hi[k] + h;
          if (r.dimension < 3 && everything)
            throw InputError(fmt::format("{}: all atoms are {}; no tetrahedra exist", opt.store,
                                         r.dimension == 2 ? "coplanar" : "collinear or coincident"));
          if (r.dimension == 3 && r.uncertified == 0) {
            m = std::move(r.mesh);
            break;
          }
          if (std::isfinite(alpha) && r.dimension == 3)
            throw InternalError(fmt::format("brick {}: {} kept tets fail the 4-alpha halo certificate", b,
                                            r.uncertified));
          if (everything || attempt >= 12)
            throw InputError(fmt::format("{}: brick {} cannot be certified ({} tets or hull faces fail with a "
                                         "{:.4g} A halo)",
                                         opt.store, b, r.uncertified, h));
          // double it, or just enough to hold every atom
          double h_all = 0;
          for (int k = 0; k < 3; ++k)
            h_all = std::max({h_all, in.lo[k] - meta.bounds_lo[k], meta.bounds_hi[k] - in.hi[k]});
          h = std::min(2 * h, h_all);
          ++widened;
        }
        dropped += m.dropped;
        write_brick_mesh(files[b], params, m);
        prog.update(++done);
      } catch (...) {
        fail(b);
      }
    });
  });
  if (first_error) std::rethrow_exception(first_error);
  prog.finish();
  MeshInfo info;
  info.alpha = alpha;
  info.alpha_rule = rule;
  info.halo = halo0;
  info.dropped = dropped;
  commit_mesh(*store, files, params, info);
  read_mesh_info(opt.store, rep.mesh);
  rep.reused = reused;
  rep.widened = widened;
  if (!opt.keep_work) std::filesystem::remove_all(dir, ec);
  return rep;
}

}  // namespace mvis
