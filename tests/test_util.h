/// @file test_util.h
/// @brief Helpers shared by the suites: a temporary directory, file
/// writing, running the mvis binary with its exit code and stderr, and
/// reading a generator's ground truth.
#pragma once

#include <fmt/format.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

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

}  // namespace mvis::test
