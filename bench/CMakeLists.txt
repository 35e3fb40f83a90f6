# Benchmark peers (programs the bench scripts run beside mvis on the same
# inputs). CGAL's global Delaunay triangulation is the peer of `mvis prep`;
# it uses CGAL directly because it is CGAL, not mvis. Its parallel mode
# needs CGAL's TBB switch (what CGAL's own CGAL_TBB_support module sets).
find_package(CGAL REQUIRED)
add_executable(cgal_delaunay_peer cgal_delaunay_peer.cpp)
target_compile_definitions(cgal_delaunay_peer PRIVATE CGAL_LINKED_WITH_TBB NOMINMAX)
target_link_libraries(cgal_delaunay_peer PRIVATE mvis::io CGAL::CGAL TBB::tbb TBB::tbbmalloc fmt::fmt mvis::warnings)
