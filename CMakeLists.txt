cmake_minimum_required(VERSION 3.22)
project(mvis VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(MVIS_WERROR "Treat warnings as errors (CI builds)" OFF)
option(MVIS_SANITIZE "Build with AddressSanitizer and UBSan" OFF)
option(MVIS_BUILD_TESTS "Build the GoogleTest suites" ON)

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  set(CMAKE_CXX_COMPILER_LAUNCHER "${CCACHE_PROGRAM}")
  set(CMAKE_C_COMPILER_LAUNCHER "${CCACHE_PROGRAM}")
endif()

# Warnings and sanitizers travel as INTERFACE targets so each library states
# what it wants instead of one global flag soup.
add_library(mvis_warnings INTERFACE)
target_compile_options(mvis_warnings INTERFACE -Wall -Wextra -Wpedantic -Wshadow=local
  -Wnon-virtual-dtor -Wcast-align $<$<BOOL:${MVIS_WERROR}>:-Werror>)
# (-Wnull-dereference left out: GCC 12 reports false positives inside
# std::vector::resize when inlined into TBB pipeline filters.)
add_library(mvis::warnings ALIAS mvis_warnings)

add_library(mvis_sanitize INTERFACE)
if(MVIS_SANITIZE)
  target_compile_options(mvis_sanitize INTERFACE -fsanitize=address,undefined -fno-omit-frame-pointer)
  target_link_options(mvis_sanitize INTERFACE -fsanitize=address,undefined)
  target_compile_definitions(mvis_sanitize INTERFACE MVIS_SANITIZE=1)
endif()
add_library(mvis::sanitize ALIAS mvis_sanitize)

find_package(PkgConfig REQUIRED)
find_package(fmt REQUIRED)
find_package(TBB REQUIRED)
find_package(ZLIB REQUIRED)
find_package(HDF5 REQUIRED COMPONENTS C)
pkg_check_modules(LIBDEFLATE REQUIRED IMPORTED_TARGET libdeflate)
pkg_check_modules(TOMLPP REQUIRED IMPORTED_TARGET tomlplusplus)
find_package(CLI11 CONFIG QUIET)
if(NOT CLI11_FOUND)
  find_path(CLI11_INCLUDE_DIR CLI/CLI.hpp REQUIRED)
  add_library(CLI11::CLI11 INTERFACE IMPORTED)
  set_target_properties(CLI11::CLI11 PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${CLI11_INCLUDE_DIR}")
endif()

add_library(mvis_hdf5 INTERFACE)
target_include_directories(mvis_hdf5 SYSTEM INTERFACE ${HDF5_INCLUDE_DIRS})
target_link_libraries(mvis_hdf5 INTERFACE ${HDF5_C_LIBRARIES})
target_compile_definitions(mvis_hdf5 INTERFACE ${HDF5_DEFINITIONS})

add_subdirectory(io)
add_subdirectory(partition)
add_subdirectory(stream)
add_subdirectory(prep)
add_subdirectory(render)
add_subdirectory(tools)
add_subdirectory(bench)

if(MVIS_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
