// End-to-end tests of the mvis program: exit codes, one-line errors, no
// half-written outputs, bounded memory.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <set>

#include "io/crystal.h"
#include "io/store.h"
#include "test_util.h"

namespace mvis {
namespace {

using test::run_mvis;
using test::TempDir;

void expect_one_line_error(const test::RunResult& r, int code, const std::string& needle) {
  EXPECT_EQ(r.code, code) << r.err;
  EXPECT_EQ(r.err.rfind("mvis: error: ", 0), 0u) << r.err;
  EXPECT_EQ(test::count_lines(r.err), 1u) << r.err;
  EXPECT_NE(r.err.find(needle), std::string::npos) << r.err;
}

TEST(Cli, VersionAndHelp) {
  auto v = run_mvis("--version");
  EXPECT_EQ(v.code, 0);
  // the version, then the MPI library it is built with (or "no MPI ...")
  EXPECT_EQ(v.out.rfind("mvis 0.1.0 (", 0), 0u) << v.out;
  EXPECT_TRUE(v.out.ends_with(")\n")) << v.out;
  EXPECT_EQ(v.out.find('\n'), v.out.size() - 1) << v.out;
  auto h = run_mvis("help");
  EXPECT_EQ(h.code, 0);
  for (const char* cmd : {"gen", "import", "info", "--threads", "--mem", "--quiet", "--config"})
    EXPECT_NE(h.out.find(cmd), std::string::npos) << cmd;
  auto hi = run_mvis("help import");
  EXPECT_EQ(hi.code, 0);
  for (const char* opt : {"--brick-atoms", "--frame", "--force", "--types", "--tmp", "--format"})
    EXPECT_NE(hi.out.find(opt), std::string::npos) << opt;
  auto hg = run_mvis("help gen");
  EXPECT_NE(hg.out.find("rocksalt"), std::string::npos);
  expect_one_line_error(run_mvis("help nosuchcommand"), 1, "unknown command");
}

TEST(Cli, UsageErrorsExitOne) {
  expect_one_line_error(run_mvis("import"), 1, "input");
  expect_one_line_error(run_mvis("import a.dump -o b.h5 --bogus"), 1, "bogus");
  expect_one_line_error(run_mvis("--mem lots import a.dump -o b.h5"), 1, "--mem");
  expect_one_line_error(run_mvis("gen hexagonal -o x.dump --atoms 10"), 1, "unknown sample 'hexagonal'");
  expect_one_line_error(run_mvis("import a.dump -o b.h5 --frame -3"), 1, "--frame");
}

class CliData : public ::testing::Test {
 protected:
  void SetUp() override {
    auto r = run_mvis(fmt::format("gen random -o {} --atoms 50000 --seed 3", d.file("r.dump")));
    ASSERT_EQ(r.code, 0) << r.err;
  }
  TempDir d;
};

TEST_F(CliData, ImportAndInfoJson) {
  auto r = run_mvis(fmt::format("import {} -o {} --brick-atoms 5000", d.file("r.dump"), d.file("s.h5")));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("imported 50000 atoms"), std::string::npos) << r.out;
  auto j = run_mvis(fmt::format("info --json {}", d.file("s.h5")));
  ASSERT_EQ(j.code, 0) << j.err;
  for (const char* key : {"\"atoms\": 50000", "\"bricks\": ", "\"bounds\": [[", "\"box\": {", "\"species\": {\"Ar\": 50000}",
                          "\"scalars\": [\"type\"]", "\"stages\": {", "\"import\": \"done\"", "\"tetra\": \"absent\""})
    EXPECT_NE(j.out.find(key), std::string::npos) << key << " in " << j.out;
  auto raw = run_mvis(fmt::format("info --json {}", d.file("r.dump")));
  ASSERT_EQ(raw.code, 0) << raw.err;
  EXPECT_NE(raw.out.find("\"atoms\": 50000"), std::string::npos) << raw.out;
  EXPECT_NE(raw.out.find("\"kind\": \"lammps-dump\""), std::string::npos) << raw.out;
}

TEST_F(CliData, ExportFromTheCommandLine) {
  ASSERT_EQ(run_mvis(fmt::format("import {} -o {}", d.file("r.dump"), d.file("s.h5"))).code, 0);
  auto r = run_mvis(fmt::format("export {} --to extxyz -o {}", d.file("s.h5"), d.file("s.extxyz")));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("exported 50000 atoms"), std::string::npos) << r.out;
  EXPECT_EQ(test::read_file(d.file("s.extxyz")).substr(0, 6), "50000\n");
  expect_one_line_error(run_mvis(fmt::format("export {} --to pdb -o {}", d.file("s.h5"), d.file("x.pdb"))), 1,
                        "unknown format 'pdb'");
  expect_one_line_error(run_mvis(fmt::format("export {} --to extxyz -o {}", d.file("s.h5"), d.file("s.extxyz"))), 1,
                        "--force");
  expect_one_line_error(run_mvis(fmt::format("export {} --to extxyz -o {}", d.file("none.h5"), d.file("y"))), 3,
                        "none.h5");
}

TEST_F(CliData, ExistingOutputIsNotOverwritten) {
  test::write_file(d.file("s.h5"), "mine");
  auto r = run_mvis(fmt::format("import {} -o {}", d.file("r.dump"), d.file("s.h5")));
  expect_one_line_error(r, 1, "--force");
  EXPECT_EQ(test::read_file(d.file("s.h5")), "mine");
  auto g = run_mvis(fmt::format("gen fcc -o {} --atoms 10", d.file("r.dump")));
  expect_one_line_error(g, 1, "--force");
  auto f = run_mvis(fmt::format("import {} -o {} --force", d.file("r.dump"), d.file("s.h5")));
  EXPECT_EQ(f.code, 0) << f.err;
  EXPECT_TRUE(Store::is_hdf5(d.file("s.h5")));
}

TEST_F(CliData, MissingAndUnwritableFilesExitThree) {
  expect_one_line_error(run_mvis(fmt::format("import {} -o {}", d.file("none.dump"), d.file("s.h5"))), 3,
                        d.file("none.dump"));
  expect_one_line_error(run_mvis(fmt::format("import {} -o /nonexistent/dir/s.h5", d.file("r.dump"))), 3,
                        "/nonexistent/dir/s.h5");
  expect_one_line_error(run_mvis(fmt::format("import {} -o /proc/mvis-test.h5", d.file("r.dump"))), 3,
                        "/proc/mvis-test");
  expect_one_line_error(run_mvis(fmt::format("info {}", d.file("none.h5"))), 3, "none.h5");
}

TEST_F(CliData, FullDiskIsAnErrorAndLeavesNothing) {
  // A file-size limit makes every write past ~100 KB fail like a full disk.
  for (const char* mem : {"2G", "32M"}) {  // in-memory path and on-disk spill
    auto r = run_mvis(fmt::format("--mem {} import {} -o {} --brick-atoms 1000", mem, d.file("r.dump"), d.file("s.h5")),
                      "ulimit -f 200;");
    expect_one_line_error(r, 3, d.path());
    EXPECT_FALSE(std::filesystem::exists(d.file("s.h5"))) << mem;
    for (const auto& e : std::filesystem::directory_iterator(d.path()))
      EXPECT_EQ(e.path().filename(), "r.dump") << "left behind: " << e.path();
  }
}

TEST_F(CliData, MemAboveWhatTheProcessMayUseIsRefusedUpFront) {
  // issue 24: refused before any work, not an OOM kill mid-run
  const std::string import = fmt::format("import {} -o {}", d.file("r.dump"), d.file("s.h5"));
  auto r = run_mvis("--mem 2G " + import, "ulimit -v 1000000;");
  expect_one_line_error(r, 1, "--mem 2G: more than half of the 976.6 MiB this process may use (ulimit -v 1000000); "
                              "pass --mem 488M or less");
  EXPECT_FALSE(std::filesystem::exists(d.file("s.h5")));
  // the suggested budget is honoured, and the default shrinks to it
  for (const std::string mem : {"--mem 488M ", ""}) {
    auto ok = run_mvis(mem + import + " --force", "ulimit -v 1000000;");
    EXPECT_EQ(ok.code, 0) << mem << ok.err;
  }
}

TEST_F(CliData, BadInputExitsTwoWithFileAndLine) {
  std::string text = test::read_file(d.file("r.dump"));
  // corrupt a value in the middle of the atom lines
  const size_t at = text.find("\n25000 ");
  ASSERT_NE(at, std::string::npos);
  const size_t x = text.find(' ', text.find(' ', at + 1) + 1);
  text.replace(x + 1, 3, "1e9999");
  test::write_file(d.file("bad.dump"), text);
  auto r = run_mvis(fmt::format("import {} -o {}", d.file("bad.dump"), d.file("s.h5")));
  expect_one_line_error(r, 2, d.file("bad.dump") + ":25009:");
  EXPECT_FALSE(std::filesystem::exists(d.file("s.h5")));
  test::write_file(d.file("cut.dump"), text.substr(0, text.size() / 3));
  expect_one_line_error(run_mvis(fmt::format("import {} -o {}", d.file("cut.dump"), d.file("s.h5"))), 2,
                        "truncated");
  expect_one_line_error(run_mvis(fmt::format("info {}", d.file("cut.dump"))), 2, "truncated");
  test::write_file(d.file("fake.h5"), "\x89HDF\r\n\x1a\ngarbage");
  expect_one_line_error(run_mvis(fmt::format("info {}", d.file("fake.h5"))), 2, "fake.h5");
}

TEST_F(CliData, GzipInputGivesTheSameAtoms) {
  ASSERT_EQ(run_mvis(fmt::format("gen random -o {} --atoms 50000 --seed 3", d.file("r.dump.gz"))).code, 0);
  ASSERT_EQ(run_mvis(fmt::format("import {} -o {}", d.file("r.dump"), d.file("a.h5"))).code, 0);
  ASSERT_EQ(run_mvis(fmt::format("import {} -o {}", d.file("r.dump.gz"), d.file("b.h5"))).code, 0);
  auto a = Store::open(d.file("a.h5")), b = Store::open(d.file("b.h5"));
  AtomBatch x, y;
  a->read_atoms(0, 50000, x);
  b->read_atoms(0, 50000, y);
  EXPECT_EQ(x.position, y.position);
  EXPECT_EQ(x.id, y.id);
}

TEST_F(CliData, ReduceReportsTheKeptFraction) {
  auto r = run_mvis(fmt::format("import {} -o {} --reduce 1.0:0.2", d.file("r.dump"), d.file("s.h5")));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("reduced 50000 atoms to "), std::string::npos) << r.out;
  EXPECT_FALSE(std::filesystem::exists(d.file("s.h5.unreduced.tmp")));
  auto st = Store::open(d.file("s.h5"));
  EXPECT_LT(st->meta().atoms, 50000u);
  EXPECT_GT(st->meta().atoms, 9000u);  // 20 % sample plus the boundary layer
  expect_one_line_error(run_mvis(fmt::format("import {} -o {} --reduce -2 --force", d.file("r.dump"), d.file("s.h5"))),
                        1, "--reduce");
  expect_one_line_error(run_mvis(fmt::format("import {} -o {} --reduce 1:3 --force", d.file("r.dump"), d.file("s.h5"))),
                        1, "fraction");
}

TEST_F(CliData, ConfigFileSetsOptions) {
  test::write_file(d.file("c.toml"), "quiet = true\n[import]\nbrick-atoms = 1000\n");
  auto r = run_mvis(fmt::format("--config {} import {} -o {}", d.file("c.toml"), d.file("r.dump"), d.file("s.h5")));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(r.out, "") << "quiet from the config";
  auto st = Store::open(d.file("s.h5"));
  EXPECT_GE(st->bricks().size(), 40u) << "brick-atoms from the config";
}

// A --config key that names no option was ignored: the run went on
// without the setting the user believed made (issue 24, found writing the
// --config fuzz target). Now one line naming the file and the key, exit 1,
// nothing written; a table of another command is still allowed.
TEST_F(CliData, ConfigFileWithAnUnknownKeyIsRefused) {
  const std::string c = d.file("c.toml"), s = d.file("s.h5");
  const std::string import = fmt::format("--config {} import {} -o {}", c, d.file("r.dump"), s);
  test::write_file(c, "quiet = true\n[import]\nbrick-atom = 1000\n");
  expect_one_line_error(run_mvis(import), 1, "--config " + c + ": 'import.brick-atom' is not an option here");
  test::write_file(c, "qiuet = true\n");
  expect_one_line_error(run_mvis(import), 1, "--config " + c + ": 'qiuet' is not an option here");
  test::write_file(c, "[imprt]\nbrick-atoms = 1000\n");
  expect_one_line_error(run_mvis(import), 1, "--config " + c + ": [imprt] is not a command");
  test::write_file(c, "[import]\nbrick-atoms = \"many\"\n");
  expect_one_line_error(run_mvis(import), 1, "--brick-atoms");
  EXPECT_FALSE(std::filesystem::exists(s));
  // the options of a command not run are read (and unused)
  test::write_file(c, "quiet = true\n[render]\nsize = \"32x32\"\n[import]\nbrick-atoms = 1000\n");
  auto r = run_mvis(import);
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_GE(Store::open(s)->bricks().size(), 40u) << "brick-atoms from the config";
}

TEST(Import, TwoBadLinesGiveTheFirstOnEveryRun) {
  // A 300k-atom dump parsed in parallel blocks, with bad numbers planted at
  // a fifth and at four fifths: every run, whatever the threads, names the
  // first.
  test::TempDir d;
  auto g = test::run_mvis(fmt::format("gen random --atoms 300000 -o {}", d.file("r.dump")));
  ASSERT_EQ(g.code, 0) << g.err;
  std::string text = test::read_file(d.file("r.dump"));
  size_t line = 1, first_line = 0;
  for (size_t at = 0, planted = 0; at < text.size() && planted < 2; ++at) {
    if (text[at] != '\n') continue;
    ++line;
    if (line == 9 + 60000 || line == 9 + 240000) {
      // the last column of the line: a stray letter after the number
      const size_t end = text.find('\n', at + 1);
      text.insert(end, "q");
      if (!planted) first_line = line;
      ++planted;
    }
  }
  test::write_file(d.file("bad.dump"), text);
  std::set<std::string> errors;
  for (const char* threads : {"1", "2", "2", "2"}) {
    auto r = test::run_mvis(fmt::format("--threads {} import {} -o {} --force", threads, d.file("bad.dump"),
                                        d.file("b.h5")));
    EXPECT_EQ(r.code, 2) << r.err;
    errors.insert(r.err);
  }
  ASSERT_EQ(errors.size(), 1u) << *errors.begin() << " / " << *errors.rbegin();
  EXPECT_NE(errors.begin()->find(fmt::format("bad.dump:{}:", first_line)), std::string::npos) << *errors.begin();
  EXPECT_FALSE(std::filesystem::exists(d.file("b.h5")));
}

TEST(Signals, InterruptedImportLeavesNoTemporaryFiles) {
  TempDir d;
  ASSERT_EQ(run_mvis(fmt::format("gen random -o {} --atoms 3000000", d.file("big.dump"))).code, 0);
  // SIGINT while the spill and the store are being written.
  const std::string cmd = fmt::format(
      "{} -q --mem 32M import {} -o {} --brick-atoms 20000 & pid=$!; sleep 0.6; kill -INT $pid; wait $pid; echo $? > {}",
      MVIS_BIN, d.file("big.dump"), d.file("s.h5"), d.file("rc"));
  ASSERT_EQ(std::system(("sh -c '" + cmd + "' >/dev/null 2>&1").c_str()), 0);
  const std::string rc = test::read_file(d.file("rc"));
  for (const auto& e : std::filesystem::directory_iterator(d.path())) {
    const std::string name = e.path().filename().string();
    EXPECT_TRUE(name == "big.dump" || name == "rc" || name == "s.h5") << "left behind: " << name;
  }
  if (rc == "130\n") {
    EXPECT_FALSE(std::filesystem::exists(d.file("s.h5"))) << "an interrupted import leaves no store";
  } else {
    // the machine was fast enough to finish first: then the store is whole
    EXPECT_EQ(rc, "0\n");
    EXPECT_EQ(Store::open(d.file("s.h5"))->meta().atoms, 3000000u);
  }
}

TEST(Gen, DeterministicExactAndPhysical) {
  TempDir d;
  ASSERT_EQ(run_mvis(fmt::format("gen random -o {} --atoms 1000 --seed 7", d.file("a"))).code, 0);
  ASSERT_EQ(run_mvis(fmt::format("--threads 1 gen random -o {} --atoms 1000 --seed 7", d.file("b"))).code, 0);
  ASSERT_EQ(run_mvis(fmt::format("gen random -o {} --atoms 1000 --seed 8", d.file("c"))).code, 0);
  EXPECT_EQ(test::read_file(d.file("a")), test::read_file(d.file("b")));
  EXPECT_NE(test::read_file(d.file("a")), test::read_file(d.file("c")));
  for (const char* kind : {"fcc", "bcc", "diamond", "rocksalt"}) {
    const std::string out = d.file(std::string(kind) + ".dump");
    auto r = run_mvis(fmt::format("gen {} -o {} --atoms 1001", kind, out));
    ASSERT_EQ(r.code, 0) << r.err;
    const std::string text = test::read_file(out);
    EXPECT_EQ(test::count_lines(text), 9u + 1001u) << kind;
    CrystalSpec spec = read_crystal_toml(out + ".crystal.toml");
    EXPECT_EQ(spec.basis.size(), std::string(kind) == "bcc" ? 2u : (std::string(kind) == "fcc" ? 4u : 8u));
    // nearest-neighbour distance from the file matches the structure
    std::vector<Vec3> p;
    size_t pos = text.find("ITEM: ATOMS");
    pos = text.find('\n', pos) + 1;
    while (pos < text.size() && p.size() < 400) {
      double x, y, z;
      char el[8];
      long id, type;
      std::sscanf(text.c_str() + pos, "%ld %ld %7s %lf %lf %lf", &id, &type, el, &x, &y, &z);
      p.push_back({x, y, z});
      pos = text.find('\n', pos) + 1;
    }
    double best = 1e9;
    for (size_t i = 0; i < p.size(); ++i)
      for (size_t j = i + 1; j < p.size(); ++j) best = std::min(best, norm(p[i] - p[j]));
    const double a = spec.primitive[0][0];
    const double expect = std::string(kind) == "fcc" ? a / std::sqrt(2.0)
                          : std::string(kind) == "bcc" ? a * std::sqrt(3.0) / 2
                          : std::string(kind) == "diamond" ? a * std::sqrt(3.0) / 4
                                                           : a / 2;
    EXPECT_NEAR(best, expect, 1e-5) << kind;
  }
  // rocksalt alternates species
  auto info = run_mvis(fmt::format("info --json {}", d.file("rocksalt.dump")));
  EXPECT_NE(info.out.find("\"species\": {\"Na\": 501, \"Cl\": 500}"), std::string::npos) << info.out;
}

TEST(Gen, PeriodicFlagsInEveryFormat) {
  TempDir d;
  // bare --periodic: all three axes, and it must not swallow the next option
  auto r = run_mvis(fmt::format("gen fcc --periodic -o {} --atoms 1001", d.file("a.dump")));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("periodic along xyz"), std::string::npos) << r.out;
  const std::string dump = test::read_file(d.file("a.dump"));
  EXPECT_NE(dump.find("ITEM: BOX BOUNDS pp pp pp\n"), std::string::npos) << dump.substr(0, 200);
  EXPECT_EQ(test::count_lines(dump), 9u + 4u * 6 * 6 * 7) << "whole cells nearest 1001 atoms";
  ASSERT_EQ(run_mvis(fmt::format("gen bcc -o {} --atoms 500 --periodic xz", d.file("b.xyz"))).code, 0);
  EXPECT_NE(test::read_file(d.file("b.xyz")).find("pbc=\"T F T\""), std::string::npos);
  ASSERT_EQ(run_mvis(fmt::format("gen rocksalt -o {} --atoms 512 --periodic=yz", d.file("c.h5"))).code, 0);
  auto st = Store::open(d.file("c.h5"));
  EXPECT_EQ(st->meta().box.periodic, (std::array<bool, 3>{false, true, true}));
  EXPECT_EQ(st->meta().atoms, 512u);
  // without --periodic: as before (the exact count, a partial top layer)
  ASSERT_EQ(run_mvis(fmt::format("gen fcc -o {} --atoms 1001", d.file("e.dump"))).code, 0);
  EXPECT_NE(test::read_file(d.file("e.dump")).find("ITEM: BOX BOUNDS pp pp ff\n"), std::string::npos);
  expect_one_line_error(run_mvis(fmt::format("gen qdot -o {} --periodic", d.file("q.dump"))), 1,
                        "--periodic is for the plain lattices");
  expect_one_line_error(run_mvis(fmt::format("gen fcc -o {} --periodic xw", d.file("w.dump"))), 1,
                        "'xw' is not a set of the axes");
  EXPECT_FALSE(std::filesystem::exists(d.file("q.dump")));
}

TEST(Import, WrapWarnsOnceAndStoreBytesDoNotDependOnThreadsOrMem) {
  TempDir d;
  std::string s = "ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n3000\nITEM: BOX BOUNDS pp pp ff\n0 20\n0 20\n0 20\n"
                  "ITEM: ATOMS id type x y z\n";
  for (int i = 0; i < 3000; ++i)  // every third atom a period or two out along x or y
    s += fmt::format("{} 1 {} {} {}\n", i + 1, 0.001 + 0.0066 * i + (i % 3 == 0 ? 20 * (i % 2 ? 1 : -2) : 0),
                     19.9 - 0.0066 * i - (i % 3 == 1 ? 20 : 0), 0.0066 * i);
  test::write_file(d.file("in.dump"), s);
  std::string ref;
  for (const char* g : {"--threads 1 --mem 32M", "--threads 2 --mem 32M", "--threads 2 --mem 2G", "--threads 1 --mem 2G"}) {
    auto r = run_mvis(fmt::format("{} import {} -o {} --brick-atoms 100 --force", g, d.file("in.dump"), d.file("s.h5")));
    ASSERT_EQ(r.code, 0) << r.err;
    EXPECT_EQ(r.err, fmt::format("mvis: warning: {}: wrapped 2000 atoms outside the periodic cell back into it "
                                 "(along xy)\n",
                                 d.file("in.dump")))
        << g;
    const std::string bytes = test::read_file(d.file("s.h5"));
    if (ref.empty()) ref = bytes;
    EXPECT_TRUE(bytes == ref) << g << ": store bytes differ";
  }
  // the same with the cmp a user would run: two stores of one name, renamed
  ASSERT_EQ(run_mvis(fmt::format("-q --threads 1 --mem 32M import {} -o {} --brick-atoms 100 --force", d.file("in.dump"), d.file("s.h5")))
                .code, 0);
  std::filesystem::rename(d.file("s.h5"), d.file("t1.h5"));
  ASSERT_EQ(run_mvis(fmt::format("-q --threads 2 --mem 4G import {} -o {} --brick-atoms 100 --force", d.file("in.dump"), d.file("s.h5")))
                .code, 0);
  EXPECT_EQ(std::system(fmt::format("cmp -s {} {}", d.file("t1.h5"), d.file("s.h5")).c_str()), 0);
  auto st = Store::open(d.file("s.h5"));
  for (size_t a = 0; a < 3; ++a) {
    EXPECT_GE(st->meta().bounds.lo[a], 0.0);
    EXPECT_LT(st->meta().bounds.hi[a], 20.0);
  }
  // a left-handed cell: one line, exit 2, naming the file
  test::write_file(d.file("left.xyz"), "1\nLattice=\"0 10 0 10 0 0 0 0 10\" Properties=species:S:1:pos:R:3\nCu 1 1 1\n");
  expect_one_line_error(run_mvis(fmt::format("import {} -o {}", d.file("left.xyz"), d.file("l.h5"))), 2,
                        d.file("left.xyz") + ": the cell is left-handed");
  EXPECT_FALSE(std::filesystem::exists(d.file("l.h5")));
}

TEST(Memory, GenStaysBoundedFor10MillionAtoms) {
#ifdef MVIS_SANITIZE
  GTEST_SKIP() << "sanitizer shadow memory makes RSS meaningless";
#endif
  TempDir d;
  // 10^7 atoms are 400 MB of positions, ids and species; a small budget
  // keeps a few slabs in flight.
  auto r = run_mvis(fmt::format("--mem 16M gen cu-line-defect --atoms 10000000 -o {}", d.file("big.h5")));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_LT(r.max_rss_kb, 100 * 1024) << "peak RSS " << r.max_rss_kb << " KiB";
  auto st = Store::open(d.file("big.h5"));
  EXPECT_NEAR(static_cast<double>(st->meta().atoms), 1e7, 1e5);
}

// Issue 18 item 14: reports and messages say what happened.
TEST(Cli, RenderReportCountsTheMeshNotTheBandSetups) {
  TempDir d;
  ASSERT_EQ(run_mvis(fmt::format("-q gen fcc --atoms 500 -o {}", d.file("f.dump"))).code, 0);
  ASSERT_EQ(run_mvis(fmt::format("-q import {} -o {}", d.file("f.dump"), d.file("f.h5"))).code, 0);
  ASSERT_EQ(run_mvis(fmt::format("-q prep {} --no-defects", d.file("f.h5"))).code, 0);
  const auto info = run_mvis(fmt::format("info --json {}", d.file("f.h5")));
  const size_t at = info.out.find("\"tets\": ");
  ASSERT_NE(at, std::string::npos) << info.out;
  const uint64_t tets = std::stoull(info.out.substr(at + 8));
  // 4 bands of 16 rows: tets that reach two bands are set up twice
  auto r = run_mvis(fmt::format("render {} -o {} --size 64x64 --tile 16", d.file("f.h5"), d.file("f.png")));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find(fmt::format(": {} tets, ", tets)), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("set-ups over the bands"), std::string::npos) << r.out;
}

TEST(Cli, DropUnrangedThatLeavesNothingSaysSo) {
  TempDir d;
  std::string pos;
  for (float v : {1.0f, 2.0f, 3.0f, 99.0f, 4.0f, 5.0f, 6.0f, 98.0f}) {
    uint32_t u;
    std::memcpy(&u, &v, 4);
    for (int k = 3; k >= 0; --k) pos.push_back(static_cast<char>((u >> (8 * k)) & 0xFF));
  }
  test::write_file(d.file("a.pos"), pos);
  test::write_file(d.file("a.rrng"), "[Ranges]\nNumber=1\nRange1=26.5 27.5 Vol:0.0166 Al:1\n");
  expect_one_line_error(run_mvis(fmt::format("import {} -o {} --ranges {} --drop-unranged", d.file("a.pos"),
                                             d.file("s.h5"), d.file("a.rrng"))),
                        2, "a.pos: no atoms left: every ion lies outside the ranges (--drop-unranged)");
  expect_one_line_error(run_mvis(fmt::format("import {} -o {} --ranges {} --mask unranged", d.file("a.pos"),
                                             d.file("s.h5"), d.file("a.rrng"))),
                        2, "a.pos: no atoms left after --mask unranged");
}

TEST(Memory, ImportStaysBoundedOnAnInputFarLargerThanMem) {
#ifdef MVIS_SANITIZE
  GTEST_SKIP() << "sanitizer shadow memory makes RSS meaningless";
#endif
  TempDir d;
  ASSERT_EQ(run_mvis(fmt::format("gen random -o {} --atoms 2000000", d.file("big.dump"))).code, 0);
  const auto input_bytes = std::filesystem::file_size(d.file("big.dump"));
  ASSERT_GT(input_bytes, 80u << 20);
  auto r = run_mvis(fmt::format("--mem 32M import {} -o {} --brick-atoms 20000", d.file("big.dump"), d.file("s.h5")));
  ASSERT_EQ(r.code, 0) << r.err;
  // 32 MiB budget plus the fixed cost of the process (libraries, parse
  // blocks, HDF5 buffers): far below the 80+ MiB input and ~80 MiB of atoms.
  EXPECT_LT(r.max_rss_kb, 80 * 1024) << "peak RSS " << r.max_rss_kb << " KiB";
  auto st = Store::open(d.file("s.h5"));
  EXPECT_EQ(st->meta().atoms, 2000000u);
}

}  // namespace
}  // namespace mvis
