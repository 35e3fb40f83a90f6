# Command implementations and generators are a library so tests can call
# them; the executable is a thin main over it.
add_library(mvis_tools
  cli.cpp cli_common.cpp cmd_export.cpp cmd_gen.cpp cmd_help.cpp cmd_import.cpp cmd_info.cpp cmd_prep.cpp
  cmd_render.cpp cmd_stats.cpp cmd_verify.cpp gen.cpp render_cmd.cpp samples.cpp stats.cpp)
add_library(mvis::tools ALIAS mvis_tools)
target_include_directories(mvis_tools PUBLIC ${PROJECT_SOURCE_DIR})
target_compile_definitions(mvis_tools PRIVATE MVIS_VERSION="${PROJECT_VERSION}")
target_link_libraries(mvis_tools
  PUBLIC mvis::io mvis::partition mvis::stream mvis::prep mvis::render
  PRIVATE CLI11::CLI11 TBB::tbb mvis::warnings mvis::sanitize)

add_executable(mvis main.cpp)
target_link_libraries(mvis PRIVATE mvis::tools mvis::warnings mvis::sanitize)
