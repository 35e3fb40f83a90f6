/// @file replay_main.cpp
/// @brief fuzz_replay TARGET PATH...: runs the fuzz target TARGET's entry
/// point (fuzz_target.cpp) once on every file of the folders (or files)
/// given, as libFuzzer would on its corpus. Built in every build, with the
/// compiler and sanitizers of that build (no clang needed), so ctest
/// replays the seed corpus and every once-crashing input of
/// tests/data/fuzz (the fuzz.replay.* tests): an input that crashes or lets
/// another exception than mvis::Error escape fails the test. Finding new
/// crashes is libFuzzer's job (tools/fuzz.sh).
#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

void mvis_fuzz_set_target(const std::string& target);
extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size);

int main(int argc, char** argv) {
  if (argc < 3) {
    std::fprintf(stderr, "usage: fuzz_replay TARGET PATH...\n");
    return 1;
  }
  mvis_fuzz_set_target(argv[1]);
  std::vector<std::filesystem::path> inputs;
  for (int a = 2; a < argc; ++a) {
    const std::filesystem::path p(argv[a]);
    if (std::filesystem::is_directory(p)) {
      for (const auto& e : std::filesystem::directory_iterator(p))
        if (e.is_regular_file()) inputs.push_back(e.path());
    } else if (std::filesystem::is_regular_file(p)) {
      inputs.push_back(p);
    } else {
      std::fprintf(stderr, "fuzz_replay: %s: no such file or folder\n", p.c_str());
      return 1;
    }
  }
  std::sort(inputs.begin(), inputs.end());
  if (inputs.empty()) {
    std::fprintf(stderr, "fuzz_replay: no inputs for %s\n", argv[1]);
    return 1;
  }
  for (const auto& p : inputs) {
    std::ifstream f(p, std::ios::binary);
    const std::vector<char> bytes{std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>()};
    std::fprintf(stderr, "fuzz_replay %s: %s (%zu bytes)\n", argv[1], p.c_str(), bytes.size());
    LLVMFuzzerTestOneInput(reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size());
  }
  std::printf("fuzz_replay %s: %zu inputs, none crashed\n", argv[1], inputs.size());
  return 0;
}
