find_package(GTest REQUIRED)
include(GoogleTest)

function(mvis_test name)
  add_executable(${name} ${name}.cpp)
  target_link_libraries(${name} PRIVATE ${ARGN} GTest::gtest GTest::gtest_main TBB::tbb mvis::warnings mvis::sanitize)
  target_compile_definitions(${name} PRIVATE MVIS_BIN="$<TARGET_FILE:mvis>"
                                             MVIS_TEST_DATA="${CMAKE_CURRENT_SOURCE_DIR}/data")
  add_dependencies(${name} mvis)
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
endfunction()

mvis_test(io_test mvis::io ZLIB::ZLIB)
mvis_test(readers_test mvis::io)
mvis_test(export_test mvis::partition)
mvis_test(apt_test mvis::io)
mvis_test(partition_test mvis::partition)
mvis_test(stream_test mvis::stream mvis::partition)
mvis_test(cli_test mvis::io)
mvis_test(prep_test mvis::prep)
mvis_test(density_surface_test mvis::prep)
mvis_test(render_test mvis::render)
mvis_test(cpu_render_test mvis::render TBB::tbb OpenEXR::OpenEXR)
mvis_test(gl_render_test mvis::render)
mvis_test(periodic_render_test mvis::render)
mvis_test(simplify_test mvis::render mvis::prep)
mvis_test(gen_test mvis::tools)
mvis_test(tetra_test mvis::prep)
mvis_test(defects_test mvis::prep mvis::tools)
mvis_test(structure_test mvis::prep)
mvis_test(reliability_test mvis::io)

# Peers as oracles: ASE reads the same LAMMPS dumps, h5py reads the store.
add_test(NAME oracle.ase_and_h5py
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/oracle_test.py $<TARGET_FILE:mvis>)
set_tests_properties(oracle.ase_and_h5py PROPERTIES TIMEOUT 300)

# VTK (python3-vtk9) and h5py read the exported mesh.
add_test(NAME oracle.vtk_mesh_export
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/mesh_export_test.py $<TARGET_FILE:mvis>)
set_tests_properties(oracle.vtk_mesh_export PROPERTIES TIMEOUT 300)

# The store's stage transactions under kill -9, reruns and re-imports (h5py
# follows the store's links into its stage files).
add_test(NAME store.stage_transactions
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/store_test.py $<TARGET_FILE:mvis>)
set_tests_properties(store.stage_transactions PROPERTIES TIMEOUT 600)

# Issue 18: inputs laid out as real programs write them (MDAnalysis and
# ZnH5MD H5MD, ASE and pymatgen CIF and POSCAR, read back by them as oracles).
add_test(NAME readers.real_files
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/real_files_test.py $<TARGET_FILE:mvis>)
set_tests_properties(readers.real_files PROPERTIES TIMEOUT 300)

# Issue 25: the structure stage (cna, acna, csp) against LAMMPS cna/atom and
# centro/atom; bricked = one brick and 1 = 2 threads, bit for bit.
add_test(NAME structure.lammps_oracle
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/structure_test.py $<TARGET_FILE:mvis>)
set_tests_properties(structure.lammps_oracle PROPERTIES TIMEOUT 600)
# prep --tetra none: the structure and defects stages without the mesh, the
# same bytes as a full prep; mesh options refused.
add_test(NAME structure.no_mesh
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/structure_no_mesh_test.py $<TARGET_FILE:mvis>)
set_tests_properties(structure.no_mesh PROPERTIES TIMEOUT 300)

# Issue 23: the .vdb export read back by OpenVDB's Python module
# (python3-openvdb): grids, metadata, integrals, ranges, bricked = one brick.
add_test(NAME oracle.openvdb_export
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/vdb_test.py $<TARGET_FILE:mvis>)
set_tests_properties(oracle.openvdb_export PROPERTIES TIMEOUT 300)
# Issue 22: mpirun -np 1/2/3 prep, import (byte-range shares) and render
# (sort-last chain) write what one process writes; a killed rank resumes per
# brick; one error line; unshared stores refused. About 3 min alone, 8 at a
# load of 20 on 2 cores: hence the timeout.
if(MVIS_MPI)
  add_test(NAME mpi.ranks_equal_single_process
    COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/mpi_test.py $<TARGET_FILE:mvis>)
  set_tests_properties(mpi.ranks_equal_single_process PROPERTIES TIMEOUT 1200)
endif()
# Issue 24: flipped bytes in checksummed chunks, kill -9 of export and
# render, a full disk in every stage, two writers on one store.
add_test(NAME reliability.faults
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/reliability_test.py $<TARGET_FILE:mvis>)
set_tests_properties(reliability.faults PROPERTIES TIMEOUT 600)
# Issues 19, 20, 24 together: verify takes a pattern mesh and its simplified
# mesh, --simplify with --tetra auto makes a Delaunay mesh.
add_test(NAME stages.pattern_simplify_verify
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/stages_together_test.py $<TARGET_FILE:mvis>)
set_tests_properties(stages.pattern_simplify_verify PROPERTIES TIMEOUT 300)

# Issue 24: faults injected by an LD_PRELOAD shim (a full disk at a random
# byte, EIO on reading the store) in every stage, and kill -9 of simplify.
# The shim is plain C with no sanitizer: it is preloaded into the (maybe
# sanitized) mvis and only wraps libc's read and write calls.
add_library(mvis_fault_inject MODULE fault_inject.c)
target_link_libraries(mvis_fault_inject PRIVATE ${CMAKE_DL_LIBS})
target_compile_options(mvis_fault_inject PRIVATE -Wall -Wextra $<$<BOOL:${MVIS_WERROR}>:-Werror>)
add_test(NAME reliability.injected_faults
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/fault_test.py $<TARGET_FILE:mvis> $<TARGET_FILE:mvis_fault_inject>)
set_tests_properties(reliability.injected_faults PROPERTIES TIMEOUT 600)
