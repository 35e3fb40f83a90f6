add_library(mvis_stream brick_cache.cpp cell_grid.cpp comm.cpp huge_pages.cpp rank_merge.cpp reduce.cpp visibility.cpp)
add_library(mvis::stream ALIAS mvis_stream)
target_include_directories(mvis_stream PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(mvis_stream
  PUBLIC mvis::store TBB::tbb
  PRIVATE mvis::warnings mvis::sanitize)
