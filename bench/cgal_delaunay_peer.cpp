// The peer of `mvis prep` in bench/prep_bench.sh: CGAL's own global
// Delaunay_triangulation_3 of every atom of a store at once, sequential or
// parallel (Parallel_tag with a lock grid, TBB). This is a benchmark peer,
// not part of mvis, so CGAL is used here directly.
//
// Usage: cgal_delaunay_peer STORE sequential|parallel|periodic [THREADS]
// periodic: CGAL's Periodic_3_Delaunay_triangulation_3 (sequential) of a
// store whose cell is a periodic cube at the origin.
// Prints one JSON line: points, finite cells, read and build seconds, peak
// RSS. The build time covers the triangulation only (spatial sort and
// insertion), the peer's best case.
#include <CGAL/Delaunay_triangulation_3.h>
#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <CGAL/Periodic_3_Delaunay_triangulation_3.h>
#include <CGAL/Periodic_3_Delaunay_triangulation_traits_3.h>
#include <fmt/format.h>
#include <sys/resource.h>
#include <tbb/global_control.h>

#include <chrono>
#include <cstdlib>
#include <exception>
#include <stdexcept>
#include <string>
#include <vector>

#include "io/store.h"

using K = CGAL::Exact_predicates_inexact_constructions_kernel;
using Point = K::Point_3;
using SeqDT = CGAL::Delaunay_triangulation_3<K>;
using ParTds = CGAL::Triangulation_data_structure_3<CGAL::Triangulation_vertex_base_3<K>,
                                                    CGAL::Delaunay_triangulation_cell_base_3<K>, CGAL::Parallel_tag>;
using ParDT = CGAL::Delaunay_triangulation_3<K, ParTds>;
using PGt = CGAL::Periodic_3_Delaunay_triangulation_traits_3<K>;
using P3DT3 = CGAL::Periodic_3_Delaunay_triangulation_3<PGt>;

static double since(std::chrono::steady_clock::time_point t) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
}

int main(int argc, char** argv) try {
  if (argc < 3) {
    fmt::print(stderr, "usage: {} STORE sequential|parallel|periodic [THREADS]\n", argv[0]);
    return 2;
  }
  const std::string mode = argv[2];
  if (mode != "sequential" && mode != "parallel" && mode != "periodic") {
    fmt::print(stderr, "cgal_delaunay_peer: mode '{}' is not sequential, parallel or periodic\n", mode);
    return 2;
  }
  const int threads = argc > 3 ? std::atoi(argv[3]) : 2;
  tbb::global_control ctl(tbb::global_control::max_allowed_parallelism, static_cast<size_t>(std::max(1, threads)));
  auto t0 = std::chrono::steady_clock::now();
  auto store = mvis::Store::open(argv[1]);
  mvis::AtomBatch b;
  store->read_atoms(0, store->meta().atoms, b, false);
  std::vector<Point> pts;
  pts.reserve(b.size());
  for (size_t i = 0; i < b.size(); ++i) pts.emplace_back(b.position[3 * i], b.position[3 * i + 1], b.position[3 * i + 2]);
  b = mvis::AtomBatch{};
  const double read_s = since(t0);
  const auto& lo = store->meta().bounds.lo;
  const auto& hi = store->meta().bounds.hi;
  size_t cells = 0;
  auto t1 = std::chrono::steady_clock::now();
  if (mode == "periodic") {
    const mvis::Box& box = store->meta().box;
    const double L = box.edges[0][0];
    const bool cube = box.defined && box.periodic[0] && box.periodic[1] && box.periodic[2] && box.is_orthogonal() &&
                      box.edges[1][1] == L && box.edges[2][2] == L;
    if (!cube) throw std::runtime_error("periodic mode needs a cell that is a periodic cube");
    P3DT3 dt(PGt::Iso_cuboid_3(box.origin[0], box.origin[1], box.origin[2], box.origin[0] + L, box.origin[1] + L,
                               box.origin[2] + L));
    dt.insert(pts.begin(), pts.end(), true);
    cells = dt.number_of_cells();
  } else if (mode == "sequential") {
    SeqDT dt(pts.begin(), pts.end());
    cells = dt.number_of_finite_cells();
  } else {
    ParDT::Lock_data_structure locks(CGAL::Bbox_3(lo[0], lo[1], lo[2], hi[0], hi[1], hi[2]), 50);
    ParDT dt(pts.begin(), pts.end(), &locks);
    cells = dt.number_of_finite_cells();
  }
  const double build_s = since(t1);
  rusage ru{};
  getrusage(RUSAGE_SELF, &ru);
  fmt::print("{{\"mode\": \"{}\", \"threads\": {}, \"points\": {}, \"cells\": {}, \"read_s\": {:.3f}, \"build_s\": {:.3f}, "
             "\"peak_rss_mib\": {:.0f}}}\n",
             mode, threads, pts.size(), cells, read_s, build_s, ru.ru_maxrss / 1024.0);
  return 0;
} catch (const std::exception& e) {
  fmt::print(stderr, "cgal_delaunay_peer: {}\n", e.what());
  return 1;
}
