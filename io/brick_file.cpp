#include "io/brick_file.h"

#include <fmt/format.h>

#include <cstring>

#include "io/error.h"
#include "io/temp_files.h"

namespace mvis::brick_file {

namespace {
constexpr char kEnd[8] = {'M', 'V', 'I', 'S', 'E', 'N', 'D', '1'};
}

void write(const std::string& path, const char (&magic)[8], const std::string& params,
           const std::function<bool(FILE*)>& body) {
  const std::string tmp = path + ".tmp";
  TempFileGuard guard(tmp);
  FILE* f = std::fopen(tmp.c_str(), "wb");
  if (!f) throw IoError(fmt::format("{}: cannot create", tmp));
  const uint64_t plen = params.size();
  bool ok = put(f, magic, 8) && put(f, &plen, 1) && put(f, params.data(), plen) && body(f) && put(f, kEnd, 8);
  ok = (std::fclose(f) == 0) && ok;
  if (!ok || std::rename(tmp.c_str(), path.c_str()) != 0) {
    std::remove(tmp.c_str());
    throw IoError(fmt::format("{}: write failed (disk full?)", path));
  }
}

bool read(const std::string& path, const char (&magic)[8], const std::string& params,
          const std::function<bool(FILE*)>& body) {
  FILE* f = std::fopen(path.c_str(), "rb");
  if (!f) return false;
  char m[8], end[8];
  uint64_t plen = 0;
  bool ok = get(f, m, 8) && std::memcmp(m, magic, 8) == 0 && get(f, &plen, 1) && plen <= 4096;
  if (ok) {
    std::string p(plen, '\0');
    ok = get(f, p.data(), plen) && p == params;
  }
  ok = ok && body(f) && get(f, end, 8) && std::memcmp(end, kEnd, 8) == 0;
  std::fclose(f);
  return ok;
}

}  // namespace mvis::brick_file
