/// @file test_util.h
/// @brief Helpers shared by the suites: a temporary directory, file
/// writing, running the mvis binary with its exit code and stderr, and
/// reading a generator's ground truth.
#pragma once

#include <fmt/format.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <random>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>

namespace mvis::test {

class TempDir {
 public:
  TempDir() {
    std::string tmpl = (std::filesystem::temp_directory_path() / "mvis-test-XXXXXX").string();
    if (!mkdtemp(tmpl.data())) std::abort();
    path_ = tmpl;
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::permissions(path_, std::filesystem::perms::owner_all, ec);
    std::filesystem::remove_all(path_, ec);
  }
  std::string file(const std::string& name) const { return (std::filesystem::path(path_) / name).string(); }
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

inline void write_file(const std::string& path, const std::string& text) {
  std::ofstream f(path, std::ios::binary);
  f << text;
}

inline std::string read_file(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

struct RunResult {
  int code = -1;
  std::string out, err;
  long max_rss_kb = 0;  ///< peak resident set of the child
};

/// Runs `mvis ARGS` through the shell (ARGS may hold redirections or a
/// leading `ulimit`), capturing stdout and stderr.
inline RunResult run_mvis(const std::string& args, const std::string& prefix = "") {
  TempDir d;
  const std::string out = d.file("out"), err = d.file("err");
  const std::string cmd = fmt::format("{} {} {} >{} 2>{} </dev/null", prefix, MVIS_BIN, args, out, err);
  RunResult r;
  pid_t pid = fork();
  if (pid == 0) {
    execl("/bin/sh", "sh", "-c", cmd.c_str(), static_cast<char*>(nullptr));
    _exit(127);
  }
  int status = 0;
  struct rusage ru {};
  wait4(pid, &status, 0, &ru);
  r.code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  r.max_rss_kb = ru.ru_maxrss;
  r.out = read_file(out);
  r.err = read_file(err);
  return r;
}

inline size_t count_lines(const std::string& s) {
  size_t n = 0;
  for (char c : s) n += c == '\n';
  return n;
}

/// A `mvis gen` ground-truth file: atom id -> its kinds (comma-separated).
inline std::map<int64_t, std::string> load_truth(const std::string& path) {
  std::map<int64_t, std::string> t;
  std::istringstream in(read_file(path));
  std::string line;
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '#') continue;
    std::istringstream ls(line);
    int64_t id;
    std::string kinds;
    ls >> id >> kinds;
    t[id] = kinds;
  }
  return t;
}

/// A LAMMPS dump of n random points (uniform in fractional coordinates, 6
/// decimals) in the restricted triclinic pp pp pp cell tilt = {lx, ly, lz,
/// xy, xz, yz}, ids 1..n, type 1, and a column q = 1 when `with_q`.
inline std::string random_triclinic_dump(int n, const std::array<double, 6>& tilt, uint64_t seed, bool with_q) {
  const auto [lx, ly, lz, xy, xz, yz] = tilt;
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0, 1);
  std::string s = fmt::format("ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n{}\nITEM: BOX BOUNDS xy xz yz pp pp pp\n"
                              "{} {} {}\n{} {} {}\n0 {} {}\nITEM: ATOMS id type x y z{}\n",
                              n, std::min({0.0, xy, xz, xy + xz}), lx + std::max({0.0, xy, xz, xy + xz}), xy,
                              std::min(0.0, yz), ly + std::max(0.0, yz), xz, lz, yz, with_q ? " q" : "");
  for (int i = 0; i < n; ++i) {
    const double f0 = u(rng), f1 = u(rng), f2 = u(rng);
    s += fmt::format("{} 1 {:.6f} {:.6f} {:.6f}{}\n", i + 1, f0 * lx + f1 * xy + f2 * xz, f1 * ly + f2 * yz, f2 * lz,
                     with_q ? " 1" : "");
  }
  return s;
}

}  // namespace mvis::test
