/// @file fuzz_target.cpp
/// @brief libFuzzer entry points for every reader and parser of io/ (issue
/// 24). One source, one executable per target: MVIS_FUZZ_TARGET names it
/// (a --format of import, "store", "crystal", "rng", "rrng", "size", and
/// with MVIS_FUZZ_SCENE "scene": a scene TOML, read, written back and read
/// again; with MVIS_FUZZ_CONFIG "config": a --config TOML file, parsed with
/// mvis's whole command line, once without a command and once under each).
/// A mvis::Error is the expected answer to a bad input; anything else that
/// escapes (another exception, a signal, an ASan or UBSan report) is a
/// crash for libFuzzer to keep. The libFuzzer targets are built only with
/// -DMVIS_FUZZ=ON (clang); with MVIS_FUZZ_REPLAY the same entry points make
/// tests/fuzz_replay (every build), which replays the seed corpus and the
/// regression inputs in ctest (replay_main.cpp).
#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <fstream>
#include <string>

#include "io/apt.h"
#include "io/crystal.h"
#include "io/error.h"
#include "io/progress.h"
#include "io/reader.h"
#include "io/store.h"
#include "io/verify.h"
#ifdef MVIS_FUZZ_SCENE
#include "render/scene.h"
#endif
#ifdef MVIS_FUZZ_CONFIG
#include <vector>

#include "tools/cli.h"
#endif

namespace {

#ifdef MVIS_FUZZ_REPLAY
// One replay executable serves every target (replay_main.cpp names it).
std::string kTarget;
#else
const std::string kTarget = MVIS_FUZZ_TARGET;
#endif

/// Readers take paths: the input goes to a file named as the format's
/// detection expects.
std::string input_path() {
  static const std::string p = [] {
    std::string ext = kTarget == "poscar"                          ? "POSCAR"
                      : kTarget == "store" || kTarget == "h5md"    ? "h5"
                      : kTarget == "crystal" || kTarget == "scene" || kTarget == "config" ? "toml"
                                                                   : kTarget;
    return "/tmp/mvis-fuzz-" + std::to_string(::getpid()) + "." + ext;
  }();
  return p;
}

void run(const std::string& path, const uint8_t* data, size_t size) {
  if (kTarget == "size") {
    mvis::parse_size(std::string(reinterpret_cast<const char*>(data), size), "--mem");
    mvis::parse_vec3(std::string(reinterpret_cast<const char*>(data), size), "--crystal-origin");
    mvis::parse_orientation(std::string(reinterpret_cast<const char*>(data), size), "--crystal-orientation");
    return;
  }
  {
    std::ofstream f(path, std::ios::binary | std::ios::trunc);
    f.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
  }
  if (kTarget == "crystal") {
    mvis::read_crystal_toml(path);
#ifdef MVIS_FUZZ_CONFIG
  } else if (kTarget == "config") {
    // `mvis --config FILE [COMMAND]`: top-level keys are global options,
    // a [COMMAND] table that command's; its options are checked only when
    // the command is given, hence one parse per command
    for (const char* command : {"", "help", "gen", "prep", "import", "info", "export", "render", "stats", "verify"}) {
      std::vector<std::string> args = {"mvis", "--config", path};
      if (*command) args.emplace_back(command);
      std::vector<char*> argv;
      for (std::string& a : args) argv.push_back(a.data());
      argv.push_back(nullptr);
      try {
        mvis::parse_cli(static_cast<int>(args.size()), argv.data());
      } catch (const mvis::Error&) {
        // the expected answer to a bad file, or to a command without its
        // arguments
      }
    }
#endif
#ifdef MVIS_FUZZ_SCENE
  } else if (kTarget == "scene") {
    // render writes the scene beside each image so the image can be made
    // again: what it writes must read back as the same scene
    const mvis::Scene scene = mvis::Scene::from_file(path);
    const std::string text = scene.to_toml();
    if (mvis::Scene::from_toml(text, "written").to_toml() != text) __builtin_trap();
#endif
  } else if (kTarget == "rng" || kTarget == "rrng") {
    mvis::RangeTable::read(path);
  } else if (kTarget == "store") {
    auto s = mvis::Store::open(path);
    mvis::AtomBatch b;
    for (size_t k = 0; k < s->bricks().size(); ++k) s->read_brick(k, b);
    s.reset();
    mvis::verify_store(path);
  } else {
    mvis::ReadOptions o;
    o.format = kTarget;
    auto r = mvis::open_reader(path, o);
    uint64_t n = 0;
    r->stream([&](const mvis::AtomBatch& batch, uint64_t) { n += batch.size(); });
    mvis::SpeciesTable t;
    r->final_species_order(t);
  }
}

}  // namespace

#ifdef MVIS_FUZZ_REPLAY
void mvis_fuzz_set_target(const std::string& target) { kTarget = target; }
#endif

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static bool quiet = [] {
    mvis::Progress::set_quiet(true);
    return true;
  }();
  (void)quiet;
  try {
    run(input_path(), data, size);
  } catch (const mvis::Error&) {
    // the expected answer to a bad input
  }
  return 0;
}
