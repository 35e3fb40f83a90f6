// Issue 24: inputs that once crashed a reader (tests/data/fuzz/regress/FORMAT/,
// one folder per --format, and store/ for damaged stores) are refused with
// one line and exit 2, never a signal.
#include <gtest/gtest.h>

#include <sys/wait.h>

#include <csignal>
#include <thread>
#include <algorithm>
#include <filesystem>
#include <string>
#include <utility>
#include <vector>

#include "io/error.h"
#include "io/h5.h"
#include "test_util.h"

namespace mvis {
namespace {

using test::run_mvis;
using test::TempDir;

// stderr without the line a sanitized build adds where malloc returns null
// (ASAN_OPTIONS=allocator_may_return_null=1: "==PID==WARNING:
// AddressSanitizer failed to allocate ..."); the Release build has none
std::string without_sanitizer_notes(const std::string& err) {
  std::string out;
  size_t at = 0;
  while (at < err.size()) {
    size_t end = err.find('\n', at);
    end = end == std::string::npos ? err.size() : end + 1;
    const std::string line = err.substr(at, end - at);
    if (!(line.rfind("==", 0) == 0 && line.find("WARNING: AddressSanitizer failed to allocate") != std::string::npos))
      out += line;
    at = end;
  }
  return out;
}

std::vector<std::filesystem::path> regression_inputs(const std::string& format) {
  std::vector<std::filesystem::path> out;
  const std::filesystem::path dir = std::filesystem::path(MVIS_TEST_DATA) / "fuzz" / "regress" / format;
  for (const auto& e : std::filesystem::directory_iterator(dir)) out.push_back(e.path());
  std::sort(out.begin(), out.end());
  return out;
}

TEST(FuzzRegressions, ImportRefusesEveryOnceCrashingInput) {
  size_t seen = 0;
  for (const auto& e : std::filesystem::directory_iterator(std::filesystem::path(MVIS_TEST_DATA) / "fuzz" / "regress")) {
    const std::string format = e.path().filename().string();
    if (format == "store") continue;  // not an input format: below
    for (const auto& input : regression_inputs(format)) {
      TempDir d;
      const auto r = run_mvis(fmt::format("-q import '{}' --format {} -o {}", input.string(), format, d.file("s.h5")));
      const std::string err = without_sanitizer_notes(r.err);
      EXPECT_EQ(r.code, 2) << input << ": " << r.err;
      EXPECT_EQ(err.rfind("mvis: error: " + input.string(), 0), 0u) << r.err;
      EXPECT_EQ(test::count_lines(err), 1u) << r.err;
      EXPECT_FALSE(std::filesystem::exists(d.file("s.h5"))) << input;
      ++seen;
    }
  }
  EXPECT_GE(seen, 2u);
}

TEST(FuzzRegressions, StoreCommandsRefuseEveryOnceFailingStore) {
  const auto inputs = regression_inputs("store");
  ASSERT_FALSE(inputs.empty());
  for (const auto& input : inputs) {
    for (const char* command :
         {"info '{}'", "verify '{}'", "render '{}' -o {} --size 32x32", "export '{}' --to vtu -o {}"}) {
      TempDir d;
      const auto r = run_mvis("-q " + fmt::format(fmt::runtime(command), input.string(), d.file("out")));
      EXPECT_EQ(r.code, 2) << input << " " << command << ": " << r.err;
      EXPECT_EQ(r.err.rfind("mvis: error: " + input.string() + ": not a valid mvis store", 0), 0u) << r.err;
      EXPECT_EQ(test::count_lines(r.err), 1u) << r.err;
      EXPECT_FALSE(std::filesystem::exists(d.file("out"))) << input << " " << command;
    }
  }
}

// The two inputs that made HDF5 1.10.8 itself fault, each answered with
// the cause: a chunk dimension of 0 divides by zero inside H5Dopen2
// (contained: h5::contain), a float whose size says 2048 bytes overflowed
// the chunk buffer inside H5Dread (refused before the read:
// h5::check_readable).
TEST(FuzzRegressions, FaultsInsideHdf5AreContainedOrRefusedFirst) {
  const std::filesystem::path regress = std::filesystem::path(MVIS_TEST_DATA) / "fuzz" / "regress";
  {
    const std::string input = (regress / "h5md" / "chunk_dims_sigfpe.h5").string();
    TempDir d;
    const auto r = run_mvis(fmt::format("-q import '{}' --format h5md -o {}", input, d.file("s.h5")));
    EXPECT_EQ(r.code, 2) << r.err;
    EXPECT_EQ(r.err, "mvis: error: " + input +
                         ": malformed HDF5 dataset '/mvis/species/name' (the HDF5 library faulted on it: SIGFPE; "
                         "the file is damaged)\n");
    EXPECT_FALSE(std::filesystem::exists(d.file("s.h5")));
  }
  const std::string input = (regress / "store" / "read_heap_overflow.h5").string();
  for (const char* command : {"info", "verify"}) {
    const auto r = run_mvis(fmt::format("-q {} '{}'", command, input));
    EXPECT_EQ(r.code, 2) << command << ": " << r.err;
    EXPECT_EQ(r.err, "mvis: error: " + input + ": not a valid mvis store: " + input +
                         ": malformed HDF5 dataset '/mvis/crystal/basis_fractional': a number of 2048 bytes "
                         "(damaged file)\n")
        << command;
  }
}

// A deflated chunk whose zlib stream (and Fletcher32 sum) is valid but
// inflates to fewer or more bytes than the chunk's layout says: HDF5 1.10.8
// would hand back uninitialised heap bytes as species (short) or cut the
// stream silently (long). Both are refused before the read, naming the file,
// the dataset and both sizes: exit 2 from import and prep, and verify lists
// it as a problem (exit 3, a damaged store). The inputs are the seed store
// tests/data/fuzz/store/fcc.h5 with its species chunk rewritten by
// tools/damage_deflate_chunk.py (-40 and +40 bytes).
TEST(FuzzRegressions, DeflatedChunkOfTheWrongSizeIsRefusedBeforeTheRead) {
  const std::filesystem::path regress = std::filesystem::path(MVIS_TEST_DATA) / "fuzz" / "regress" / "h5md";
  const std::pair<const char*, const char*> cases[] = {
      {"inflate_short.h5", "inflates to 120 bytes, its layout and type say 160"},
      {"inflate_long.h5", "inflates to more than the 160 bytes its layout and type say"}};
  for (const auto& [file, why] : cases) {
    const std::string input = (regress / file).string();
    const std::string error = input + ": malformed HDF5 dataset '/particles/all/species': the chunk at row 0 " +
                              why + " (damaged file)";
    TempDir d;
    // a copy for prep, which would otherwise write into the test data
    std::filesystem::copy_file(input, d.file("s.h5"));
    const auto import = run_mvis(fmt::format("-q import '{}' --format h5md -o {}", input, d.file("o.h5")));
    EXPECT_EQ(import.code, 2) << import.err;
    EXPECT_EQ(import.err, "mvis: error: " + error + "\n");
    EXPECT_FALSE(std::filesystem::exists(d.file("o.h5")));
    const auto prep = run_mvis(fmt::format("-q prep {} --no-defects", d.file("s.h5")));
    EXPECT_EQ(prep.code, 2) << prep.err;
    EXPECT_EQ(test::count_lines(prep.err), 1u) << prep.err;
    // the file named once (the store reader did not prefix it again)
    EXPECT_EQ(prep.err, "mvis: error: " + d.file("s.h5") + ": malformed HDF5 dataset '/particles/all/species': the chunk "
                            "at row 0 " + why + " (damaged file)\n");
    const auto verify = run_mvis(fmt::format("verify '{}'", input));
    EXPECT_EQ(verify.code, 3) << verify.err;
    // listed once (the invariant that reads the same chunk adds nothing),
    // and the error line names the file once
    EXPECT_EQ(verify.out.find("problem: "), verify.out.rfind("problem: ")) << verify.out;
    EXPECT_NE(verify.out.find("problem: " + error + "\n"), std::string::npos) << verify.out;
    EXPECT_EQ(verify.err, "mvis: error: " + input + ": damaged: " + error.substr(input.size() + 2) + "\n") << verify.err;
  }
}

// contain() turns a fault on its own thread into an InputError naming the
// file and the dataset, and leaves every other fault to kill the process.
TEST(HdfFaultContainment, FaultInsideBecomesErrorOutsideStillKills) {
  for (int sig : {SIGFPE, SIGSEGV, SIGBUS}) {
    try {
      h5::contain("a.h5", "/x", [sig] { ::raise(sig); });
      ADD_FAILURE() << "no error for signal " << sig;
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find("a.h5: malformed HDF5 dataset '/x' (the HDF5 library faulted on it: "),
                std::string::npos)
          << e.what();
    }
  }
  // an mvis::Error thrown inside passes through unchanged
  EXPECT_THROW(h5::contain("a.h5", "/x", [] { throw IoError("disk"); }), IoError);
  // after contain() (its handler installed), a fault elsewhere is fatal:
  // the process dies of it, or (a sanitized build) the sanitizer's own
  // handler, which contain() hands it to, reports it and exits non-zero
  const auto died_of = [](int sig) {
    return [sig](int status) {
      return WIFSIGNALED(status) ? WTERMSIG(status) == sig : WIFEXITED(status) && WEXITSTATUS(status) != 0;
    };
  };
  EXPECT_EXIT(::raise(SIGFPE), died_of(SIGFPE), "");
  EXPECT_EXIT(
      {
        std::thread t([] { ::raise(SIGSEGV); });
        h5::contain("a.h5", "/x", [&] { t.join(); });
      },
      died_of(SIGSEGV), "");
}

}  // namespace
}  // namespace mvis
