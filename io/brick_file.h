/// @file brick_file.h
/// @brief The frame of the stages' per-brick scratch files (STORE.prep/):
/// an 8-byte magic, the settings string, the stage's body, an end mark. A
/// file is written to PATH.tmp and renamed when complete, so a killed run
/// leaves either no file or a whole one; a file made with other settings,
/// cut short or of another kind reads as absent. For io/ only.
#pragma once

#include <cstdint>
#include <cstdio>
#include <functional>
#include <string>

namespace mvis::brick_file {

template <class T>
bool put(FILE* f, const T* p, size_t n) {
  return n == 0 || std::fwrite(p, sizeof(T), n, f) == n;
}
template <class T>
bool get(FILE* f, T* p, size_t n) {
  return n == 0 || std::fread(p, sizeof(T), n, f) == n;
}

/// Writes magic, params, body(f) (false: a write failed), the end mark.
/// @throws IoError naming the file.
void write(const std::string& path, const char (&magic)[8], const std::string& params,
           const std::function<bool(FILE*)>& body);
/// True when the file exists, has this magic and params, body(f) reads it
/// (returns true) and the end mark follows.
bool read(const std::string& path, const char (&magic)[8], const std::string& params,
          const std::function<bool(FILE*)>& body);

}  // namespace mvis::brick_file
