# libFuzzer targets (issue 24): only with -DMVIS_FUZZ=ON and clang (the
# "fuzz" preset). Every library is built with -fsanitize=fuzzer-no-link
# (coverage) plus ASan and UBSan through the preset's flags; the targets
# link libFuzzer's main. tools/fuzz.sh runs them over tests/data/fuzz/.
include(${CMAKE_CURRENT_LIST_DIR}/targets.cmake)
add_custom_target(fuzz_all)
foreach(t IN LISTS MVIS_FUZZ_TARGETS)
  set(exe fuzz_${t})
  string(REPLACE "-" "_" exe ${exe})
  add_executable(${exe} fuzz_target.cpp)
  target_compile_definitions(${exe} PRIVATE MVIS_FUZZ_TARGET="${t}")
  target_link_libraries(${exe} PRIVATE mvis::io)
  target_link_options(${exe} PRIVATE -fsanitize=fuzzer)
  add_dependencies(fuzz_all ${exe})
endforeach()
# The scene TOML is read in render/.
target_link_libraries(fuzz_scene PRIVATE mvis::render)
target_compile_definitions(fuzz_scene PRIVATE MVIS_FUZZ_SCENE=1)
# The --config TOML is read by the command line (tools/, CLI11's parser
# with every command's options).
target_link_libraries(fuzz_config PRIVATE mvis::tools)
target_compile_definitions(fuzz_config PRIVATE MVIS_FUZZ_CONFIG=1)
