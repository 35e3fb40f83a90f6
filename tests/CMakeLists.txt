find_package(GTest REQUIRED)
include(GoogleTest)

# Every test's time limits scale by MVIS_TEST_TIME_SCALE: a sanitized build
# runs 2-4 times slower (ASan's shadow memory and checks, -O1), so its
# limits grow instead of its checks weakening. It scales the TIMEOUT of
# each test here and, through the tests' environment, the limits the
# Python tests put on single mvis runs.
if(MVIS_SANITIZE)
  set(mvis_default_time_scale 4)
else()
  set(mvis_default_time_scale 1)
endif()
set(MVIS_TEST_TIME_SCALE ${mvis_default_time_scale} CACHE STRING "Factor on every test's time limits (4 under MVIS_SANITIZE)")

# mvis_test_limits(TEST SECONDS): TIMEOUT SECONDS x the scale, and the
# scale in the test's environment.
function(mvis_test_limits test seconds)
  math(EXPR t "${seconds} * ${MVIS_TEST_TIME_SCALE}")
  set_tests_properties(${test} PROPERTIES TIMEOUT ${t} ENVIRONMENT MVIS_TEST_TIME_SCALE=${MVIS_TEST_TIME_SCALE})
endfunction()

function(mvis_test name)
  add_executable(${name} ${name}.cpp)
  target_link_libraries(${name} PRIVATE ${ARGN} GTest::gtest GTest::gtest_main TBB::tbb mvis::warnings mvis::sanitize)
  target_compile_definitions(${name} PRIVATE MVIS_BIN="$<TARGET_FILE:mvis>"
                                             MVIS_TEST_DATA="${CMAKE_CURRENT_SOURCE_DIR}/data")
  add_dependencies(${name} mvis)
  math(EXPR timeout "600 * ${MVIS_TEST_TIME_SCALE}")
  math(EXPR discovery "60 * ${MVIS_TEST_TIME_SCALE}")
  # labelled by executable: the fuzz-io test preset picks the io suites
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT ${discovery} PROPERTIES TIMEOUT ${timeout}
    ENVIRONMENT MVIS_TEST_TIME_SCALE=${MVIS_TEST_TIME_SCALE} LABELS ${name})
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
mvis_test_limits(oracle.ase_and_h5py 300)

# VTK (python3-vtk9) and h5py read the exported mesh.
add_test(NAME oracle.vtk_mesh_export
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/mesh_export_test.py $<TARGET_FILE:mvis>)
mvis_test_limits(oracle.vtk_mesh_export 300)

# The store's stage transactions under kill -9, reruns and re-imports (h5py
# follows the store's links into its stage files).
add_test(NAME store.stage_transactions
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/store_test.py $<TARGET_FILE:mvis>)
mvis_test_limits(store.stage_transactions 600)

# Issue 18: inputs laid out as real programs write them (MDAnalysis and
# ZnH5MD H5MD, ASE and pymatgen CIF and POSCAR, read back by them as oracles).
add_test(NAME readers.real_files
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/real_files_test.py $<TARGET_FILE:mvis>)
mvis_test_limits(readers.real_files 300)

# Issue 25: the structure stage (cna, acna, csp) against LAMMPS cna/atom and
# centro/atom; bricked = one brick and 1 = 2 threads, bit for bit.
add_test(NAME structure.lammps_oracle
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/structure_test.py $<TARGET_FILE:mvis>)
mvis_test_limits(structure.lammps_oracle 600)
# prep --tetra none: the structure and defects stages without the mesh, the
# same bytes as a full prep; mesh options refused.
add_test(NAME structure.no_mesh
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/structure_no_mesh_test.py $<TARGET_FILE:mvis>)
mvis_test_limits(structure.no_mesh 300)

# Issue 23: the .vdb export read back by OpenVDB's Python module
# (python3-openvdb): grids, metadata, integrals, ranges, bricked = one brick.
add_test(NAME oracle.openvdb_export
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/vdb_test.py $<TARGET_FILE:mvis>)
mvis_test_limits(oracle.openvdb_export 300)
# Issue 23: the density surface stage killed mid-splat resumes per brick to
# the same bytes; a finished one does no work; info and verify list it.
add_test(NAME reliability.density_stage
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/density_stage_test.py $<TARGET_FILE:mvis>)
mvis_test_limits(reliability.density_stage 300)
# Issue 22: mpirun -np 1/2/3 prep, import (byte-range shares) and render
# (sort-last chain) write what one process writes; a killed rank resumes per
# brick; one error line; unshared stores refused. About 3 min alone, 8 at a
# load of 20 on 2 cores: hence the timeout.
if(MVIS_MPI)
  add_test(NAME mpi.ranks_equal_single_process
    COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/mpi_test.py $<TARGET_FILE:mvis>)
  mvis_test_limits(mpi.ranks_equal_single_process 1200)
endif()
# Issue 24: flipped bytes in checksummed chunks, kill -9 of export and
# render, a full disk in every stage, two writers on one store.
add_test(NAME reliability.faults
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/reliability_test.py $<TARGET_FILE:mvis>)
mvis_test_limits(reliability.faults 600)
# Issues 19, 20, 24 together: verify takes a pattern mesh and its simplified
# mesh, --simplify with --tetra auto makes a Delaunay mesh.
add_test(NAME stages.pattern_simplify_verify
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/stages_together_test.py $<TARGET_FILE:mvis>)
mvis_test_limits(stages.pattern_simplify_verify 300)
# Issue 19: the exported tets and surface of a pattern mesh, checked with VTK.
add_test(NAME oracle.vtk_pattern_mesh
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/pattern_vtk_test.py $<TARGET_FILE:mvis>)
mvis_test_limits(oracle.vtk_pattern_mesh 300)

# Issue 24: faults injected by an LD_PRELOAD shim (a full disk at a random
# byte, EIO on reading the store) in every stage, and kill -9 of simplify.
# The shim is plain C with no sanitizer: it is preloaded into the (maybe
# sanitized) mvis and only wraps libc's read and write calls.
add_library(mvis_fault_inject MODULE fault_inject.c)
target_link_libraries(mvis_fault_inject PRIVATE ${CMAKE_DL_LIBS})
target_compile_options(mvis_fault_inject PRIVATE -Wall -Wextra $<$<BOOL:${MVIS_WERROR}>:-Werror>)
add_test(NAME reliability.injected_faults
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/fault_test.py $<TARGET_FILE:mvis> $<TARGET_FILE:mvis_fault_inject>)
mvis_test_limits(reliability.injected_faults 600)

# Issue 24: every fuzz target's entry point replayed over its seed corpus
# and its once-crashing inputs (tests/data/fuzz/T/, regress/T/), in this
# build's compiler and sanitizers: the asan preset runs the corpus under
# ASan + UBSan without clang, and the targets cannot rot unbuilt.
include(${CMAKE_CURRENT_SOURCE_DIR}/fuzz/targets.cmake)
add_executable(fuzz_replay fuzz/fuzz_target.cpp fuzz/replay_main.cpp)
target_compile_definitions(fuzz_replay PRIVATE MVIS_FUZZ_REPLAY=1 MVIS_FUZZ_SCENE=1 MVIS_FUZZ_CONFIG=1)
target_link_libraries(fuzz_replay PRIVATE mvis::tools mvis::warnings mvis::sanitize)
foreach(t IN LISTS MVIS_FUZZ_TARGETS)
  set(inputs ${CMAKE_CURRENT_SOURCE_DIR}/data/fuzz/${t})
  if(IS_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/data/fuzz/regress/${t})
    list(APPEND inputs ${CMAKE_CURRENT_SOURCE_DIR}/data/fuzz/regress/${t})
  endif()
  add_test(NAME fuzz.replay.${t} COMMAND fuzz_replay ${t} ${inputs})
  mvis_test_limits(fuzz.replay.${t} 120)
  set_tests_properties(fuzz.replay.${t} PROPERTIES LABELS fuzz_replay)
endforeach()

# The longest tests start first where ctest has no timings of its own yet
# (a clean build tree; .ci/run gives the sanitized run the Release run's):
# their wall seconds in Release on 2 shared cores (bench/RESULTS.md, issue 24,
# rel5). Only the order matters: with -j2 a long test started last is the
# run's tail.
set_tests_properties(store.stage_transactions PROPERTIES COST 170)
set_tests_properties(structure.lammps_oracle PROPERTIES COST 60)
set_tests_properties(reliability.injected_faults PROPERTIES COST 55)
set_tests_properties(reliability.faults PROPERTIES COST 37)
if(MVIS_MPI)
  set_tests_properties(mpi.ranks_equal_single_process PROPERTIES COST 160)
endif()
