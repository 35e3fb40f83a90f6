/// @file native.h
/// @brief The mvis native text format (after MaterialVis' input: species
/// and coordinates, optional radii, cell and crystal block). See README,
/// "Native format". The atom lines are parsed in parallel blocks.
#pragma once

#include <memory>
#include <optional>
#include <string>

#include "io/column_text.h"
#include "io/crystal.h"
#include "io/reader.h"

namespace mvis {

class NativeReader final : public ColumnTextReader {
 public:
  NativeReader(const std::string& path, const ReadOptions& opt, size_t block_lines = 1u << 15);
  ~NativeReader() override;
  std::string format() const override { return "mvis-text"; }
  void stream(const AtomSink& sink) override;
  std::vector<int32_t> final_species_order(SpeciesTable& final_table) const override;
  /// The crystal block, when the file has one.
  const std::optional<CrystalSpec>& crystal() const { return crystal_; }

 private:
  std::vector<Species> declared_;  ///< "species" lines: radius and colour overrides
  std::optional<CrystalSpec> crystal_;
};

/// First line of a native file.
constexpr const char* kNativeMagic = "mvis-atoms";

}  // namespace mvis
