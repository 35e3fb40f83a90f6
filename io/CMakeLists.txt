# io/ is three libraries, each with what it needs and no more:
#   mvis::core     the data model (vectors, box, atoms, species, crystal spec),
#                  errors, progress, JSON, temporary-file cleanup: fmt only;
#   mvis::store    the HDF5 brick store, its stage files (transactions), the
#                  mesh and defect views: HDF5, libdeflate, zlib, TBB;
#   mvis::formats  every reader and writer of outside formats (LAMMPS, extxyz,
#                  POSCAR, CIF, H5MD, APT, native text, VTU/XDMF, PNG, EXR,
#                  crystal TOML) and the store exports.
add_library(mvis_core atoms.cpp box.cpp crystal.cpp json.cpp lattice.cpp lock.cpp progress.cpp species.cpp temp_files.cpp)
add_library(mvis::core ALIAS mvis_core)
target_include_directories(mvis_core PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(mvis_core PUBLIC fmt::fmt PRIVATE mvis::warnings mvis::sanitize)

add_library(mvis_store brick_file.cpp chunk_merge.cpp chunk_read.cpp defects.cpp density_surface.cpp h5.cpp mesh.cpp pattern_mesh.cpp simplified.cpp stage.cpp store.cpp structure.cpp verify.cpp)
add_library(mvis::store ALIAS mvis_store)
target_compile_definitions(mvis_store PRIVATE MVIS_VERSION="${PROJECT_VERSION}")
target_link_libraries(mvis_store
  PUBLIC mvis::core
  # h5.h (the HDF5 layer the formats share) carries HDF5's include path
  PUBLIC mvis_hdf5
  PRIVATE TBB::tbb ZLIB::ZLIB PkgConfig::LIBDEFLATE mvis::warnings mvis::sanitize)

add_library(mvis_formats
  apt.cpp cif.cpp column_text.cpp crystal_io.cpp export.cpp exr.cpp extxyz.cpp h5md.cpp lammps_data.cpp
  lammps_dump.cpp mesh_export.cpp native.cpp png.cpp poscar.cpp reader.cpp text_reader.cpp text_writer.cpp vdb.cpp)
add_library(mvis::formats ALIAS mvis_formats)
target_compile_definitions(mvis_formats PRIVATE MVIS_VERSION="${PROJECT_VERSION}")
target_link_libraries(mvis_formats
  PUBLIC mvis::store
  PRIVATE TBB::tbb ZLIB::ZLIB PNG::PNG OpenEXR::OpenEXR PkgConfig::TOMLPP mvis::warnings mvis::sanitize)
target_link_libraries(mvis_formats PRIVATE ${CMAKE_DL_LIBS})
# OpenVDB (libopenvdb-dev) for the .vdb writer, only in vdb_openvdb.cpp,
# built as a module that vdb.cpp loads with dlopen from the mvis
# executable's folder: linking libopenvdb into mvis would cost every
# command ~30 MB of RSS and ~30 ms of relocations (see io/vdb_module.h).
# OpenVDB's FindOpenVDB.cmake brings a FindTBB that would shadow TBB's
# config, so the library is found by name; Imath (half) comes with OpenEXR.
find_library(MVIS_OPENVDB_LIBRARY openvdb REQUIRED)
find_path(MVIS_OPENVDB_INCLUDE openvdb/openvdb.h REQUIRED)
add_library(mvis_openvdb MODULE vdb_openvdb.cpp)
target_include_directories(mvis_openvdb PRIVATE ${PROJECT_SOURCE_DIR})
target_include_directories(mvis_openvdb SYSTEM PRIVATE ${MVIS_OPENVDB_INCLUDE})
target_link_libraries(mvis_openvdb PRIVATE ${MVIS_OPENVDB_LIBRARY} Imath::Imath TBB::tbb mvis::warnings)
set_target_properties(mvis_openvdb PROPERTIES PREFIX "lib" LIBRARY_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/tools)
# oneTBB's concurrent_hash_map (OpenVDB's tree keeps its accessors in one)
# marks buckets with the pointer value 3 and its iterator static_casts it to
# a node before comparing: UBSan's alignment check reports "downcast of
# misaligned address 0x000000000003" in Tree::~Tree (found by the sanitized
# suite, reliability.density_stage). A false positive inside TBB's header;
# only this module, only that check.
if(MVIS_SANITIZE)
  target_compile_options(mvis_openvdb PRIVATE -fno-sanitize=alignment)
endif()

# Everything io/ offers, for the tools and tests that use all of it.
add_library(mvis_io INTERFACE)
add_library(mvis::io ALIAS mvis_io)
target_link_libraries(mvis_io INTERFACE mvis::formats)

# gemmi's cifdoc.hpp keeps a std::vector of the incomplete gemmi::cif::Item,
# which clang 14 with libstdc++ 12 rejects in C++20 (constexpr vector); the
# CIF reader needs nothing newer than C++17.
if(CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
  set_source_files_properties(cif.cpp PROPERTIES COMPILE_OPTIONS "-std=c++17")
endif()
