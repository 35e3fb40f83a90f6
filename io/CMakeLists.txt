add_library(mvis_io
  apt.cpp atoms.cpp box.cpp cif.cpp column_text.cpp crystal.cpp defects.cpp exr.cpp export.cpp extxyz.cpp h5.cpp h5md.cpp json.cpp lammps_data.cpp
  lammps_dump.cpp mesh.cpp mesh_export.cpp stage.cpp native.cpp png.cpp poscar.cpp scene.cpp progress.cpp reader.cpp species.cpp store.cpp temp_files.cpp text_reader.cpp text_writer.cpp)
add_library(mvis::io ALIAS mvis_io)
target_include_directories(mvis_io PUBLIC ${PROJECT_SOURCE_DIR})
target_compile_definitions(mvis_io PRIVATE MVIS_VERSION="${PROJECT_VERSION}")
target_link_libraries(mvis_io
  PUBLIC fmt::fmt
  PRIVATE mvis_hdf5 TBB::tbb ZLIB::ZLIB PNG::PNG OpenEXR::OpenEXR PkgConfig::LIBDEFLATE PkgConfig::TOMLPP
          mvis::warnings mvis::sanitize)
