/// @file work_files.h
/// @brief The per-brick scratch files of the prep stages that work brick by
/// brick after the mesh (defects, structure, simplify): STORE.prep/
/// STAGE-NNNNNNN.bin, kept until the stage is merged so a killed run resumes.
#pragma once

#include <fmt/format.h>

#include <filesystem>
#include <string>
#include <vector>

#include "io/error.h"

namespace mvis {

/// STORE.prep/STAGE-NNNNNNN.bin for every brick (the folder created).
/// @throws IoError.
inline std::vector<std::string> stage_work_files(const std::string& store, const std::string& stage, size_t bricks) {
  const std::string dir = store + ".prep";
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) throw IoError(fmt::format("{}: cannot create ({})", dir, ec.message()));
  std::vector<std::string> files(bricks);
  for (size_t b = 0; b < bricks; ++b) files[b] = fmt::format("{}/{}-{:07d}.bin", dir, stage, b);
  return files;
}

/// Removes the per-brick files unless asked to keep them, and STORE.prep/
/// itself once nothing else is in it.
inline void drop_stage_work(const std::vector<std::string>& files, bool keep) {
  std::error_code ec;
  if (keep || files.empty()) return;
  for (const auto& f : files) {
    std::filesystem::remove(f, ec);
    std::filesystem::remove(f + ".tmp", ec);  // one a killed run was writing
  }
  std::filesystem::remove(std::filesystem::path(files.front()).parent_path(), ec);  // only when empty
}

}  // namespace mvis
