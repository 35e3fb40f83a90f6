# Preprocessing: per-brick tetrahedralization, stitching, surface, defects.
# CGAL joins this target (and only this one) with the tetrahedralization.
add_library(mvis_prep certify.cpp)
add_library(mvis::prep ALIAS mvis_prep)
target_include_directories(mvis_prep PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(mvis_prep
  PUBLIC mvis::stream
  PRIVATE TBB::tbb mvis::warnings mvis::sanitize)
