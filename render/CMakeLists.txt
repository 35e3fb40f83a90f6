# Rendering: camera, transfer functions, CPU cell projection and XRAY, and
# the GL modes through OSMesa (which join this target, and only this one).
add_library(mvis_render camera.cpp cell_clip.cpp composite.cpp cpu_render.cpp gl_render.cpp legend.cpp mesh_choice.cpp plot.cpp raster.cpp scene.cpp surface_source.cpp transfer.cpp
  vertex_source.cpp)
add_library(mvis::render ALIAS mvis_render)
target_include_directories(mvis_render PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(mvis_render
  PUBLIC mvis::stream mvis::formats
  PRIVATE TBB::tbb PkgConfig::TOMLPP ${CMAKE_DL_LIBS} mvis::warnings mvis::sanitize)
# OSMesa: only its headers at build time; the library is loaded by the GL
# modes when they run (gl_render.cpp)
target_include_directories(mvis_render PRIVATE ${OSMESA_INCLUDE_DIRS})
