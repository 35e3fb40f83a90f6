// Issue 24: inputs that once crashed a reader (tests/data/fuzz/regress/FORMAT/,
// one folder per --format, and store/ for damaged stores) are refused with
// one line and exit 2, never a signal.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <string>
#include <vector>

#include "test_util.h"

namespace mvis {
namespace {

using test::run_mvis;
using test::TempDir;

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
      EXPECT_EQ(r.code, 2) << input << ": " << r.err;
      EXPECT_EQ(r.err.rfind("mvis: error: " + input.string(), 0), 0u) << r.err;
      EXPECT_EQ(test::count_lines(r.err), 1u) << r.err;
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
    for (const char* command : {"verify '{}'", "render '{}' -o {} --size 32x32", "export '{}' --to vtu -o {}"}) {
      TempDir d;
      const auto r = run_mvis("-q " + fmt::format(fmt::runtime(command), input.string(), d.file("out")));
      EXPECT_EQ(r.code, 2) << input << " " << command << ": " << r.err;
      EXPECT_EQ(r.err.rfind("mvis: error: " + input.string() + ": not a valid mvis store", 0), 0u) << r.err;
      EXPECT_EQ(test::count_lines(r.err), 1u) << r.err;
      EXPECT_FALSE(std::filesystem::exists(d.file("out"))) << input << " " << command;
    }
  }
}

}  // namespace
}  // namespace mvis
