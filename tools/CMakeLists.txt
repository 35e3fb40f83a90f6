# Command implementations and generators are a library so tests can call
# them; the executable is a thin main over it.
add_library(mvis_tools
  cli.cpp cli_common.cpp cmd_export.cpp cmd_gen.cpp cmd_help.cpp cmd_import.cpp cmd_info.cpp cmd_prep.cpp
  cmd_render.cpp cmd_stats.cpp cmd_verify.cpp gen.cpp mpi_world.cpp render_cmd.cpp samples.cpp stats.cpp)
add_library(mvis::tools ALIAS mvis_tools)
target_include_directories(mvis_tools PUBLIC ${PROJECT_SOURCE_DIR})
target_compile_definitions(mvis_tools PRIVATE MVIS_VERSION="${PROJECT_VERSION}")
target_link_libraries(mvis_tools
  PUBLIC mvis::io mvis::partition mvis::stream mvis::prep mvis::render
  PRIVATE CLI11::CLI11 TBB::tbb mvis::warnings mvis::sanitize)

# MPI (mpirun -np N mvis ...) reaches this target only: the libraries see
# the ranks through stream/comm.h.
if(MVIS_MPI)
  target_link_libraries(mvis_tools PRIVATE MPI::MPI_C)
  target_compile_definitions(mvis_tools PRIVATE MVIS_HAVE_MPI=1 OMPI_SKIP_MPICXX=1 MPICH_SKIP_MPICXX=1)
endif()

add_executable(mvis main.cpp)
target_link_libraries(mvis PRIVATE mvis::tools mvis::warnings mvis::sanitize)
add_dependencies(mvis mvis_openvdb)  # the module `export --to vdb` loads (io/vdb_module.h)
