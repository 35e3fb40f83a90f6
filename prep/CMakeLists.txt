# Preprocessing: per-brick tetrahedralization, stitching, surface, defects.
# CGAL joins this target (and only this one) with the tetrahedralization.
find_package(CGAL REQUIRED)
add_library(mvis_prep certify.cpp defects.cpp delaunay.cpp density.cpp density_surface.cpp pattern.cpp prep.cpp simplify.cpp structure.cpp
  surface_measures.cpp)
add_library(mvis::prep ALIAS mvis_prep)
target_include_directories(mvis_prep PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(mvis_prep
  PUBLIC mvis::stream mvis::formats
  PRIVATE CGAL::CGAL TBB::tbb mvis::warnings mvis::sanitize)
# oneTBB's flow graph casts its task objects down before their dynamic type
# is set, which UBSan's vptr check reports (a false positive inside TBB's
# headers); prep.cpp holds no polymorphic type of ours.
if(MVIS_SANITIZE)
  set_source_files_properties(prep.cpp PROPERTIES COMPILE_OPTIONS -fno-sanitize=vptr)
endif()
