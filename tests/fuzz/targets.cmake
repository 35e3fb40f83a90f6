# The fuzz targets (tests/fuzz/fuzz_target.cpp, seeds in tests/data/fuzz/T/):
# built as libFuzzer executables by tests/fuzz/CMakeLists.txt (MVIS_FUZZ),
# replayed over their seeds by the fuzz.replay.* tests (tests/CMakeLists.txt).
# tools/fuzz.sh runs the same list.
set(MVIS_FUZZ_TARGETS lammps-dump lammps-data extxyz poscar cif h5md pos epos apt mvis-text store crystal rng rrng size
  scene config)
