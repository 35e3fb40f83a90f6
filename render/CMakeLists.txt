# Rendering: camera, transfer functions, CPU cell projection and XRAY, and
# the GL modes through OSMesa (which join this target, and only this one).
add_library(mvis_render camera.cpp plot.cpp raster.cpp)
add_library(mvis::render ALIAS mvis_render)
target_include_directories(mvis_render PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(mvis_render
  PUBLIC mvis::stream
  PRIVATE mvis::warnings mvis::sanitize)
