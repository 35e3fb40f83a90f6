add_library(mvis_partition import.cpp layout.cpp)
add_library(mvis::partition ALIAS mvis_partition)
target_include_directories(mvis_partition PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(mvis_partition
  PUBLIC mvis::formats
  PRIVATE mvis::stream TBB::tbb mvis::warnings mvis::sanitize)
