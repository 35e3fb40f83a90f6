/// @file defects.h
/// @brief Where the defects stage keeps its per-atom values: one small
/// binary file per brick in `STORE.prep/` while `mvis prep` runs (resumable,
/// like the mesh), merged at the end into the stage file
/// `STORE.d/defects.h5` (shown in the store as `/mvis/defects`), published
/// by rename (io/stage.h): nothing else in the store is written.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

namespace mvis {

class Store;

/// The per-atom defect channels, in the order of the datasets under
/// /mvis/defects, of defect_column_names() and of the exported columns.
enum class DefectChannel { Site, Positional, Vacancy, Extra, PositionalNorm, VacancyNorm, ExtraNorm, Scalar };
inline constexpr std::array<DefectChannel, 8> kDefectChannels = {
    DefectChannel::Site,           DefectChannel::Positional,  DefectChannel::Vacancy,   DefectChannel::Extra,
    DefectChannel::PositionalNorm, DefectChannel::VacancyNorm, DefectChannel::ExtraNorm, DefectChannel::Scalar};
/// The dataset under /mvis/defects: "positional_norm".
const char* defect_dataset_name(DefectChannel c);
/// The column the exports write and --color-by names: "defect_positional_norm".
std::string defect_column_name(DefectChannel c);
/// The channel of a column name ("defect_scalar", ...).
/// @throws InputError "WHAT: no defect channel 'NAME' (known: ...)".
DefectChannel parse_defect_column(const std::string& name, const std::string& what);

/// The defect channels of a brick's atoms, in store row order.
struct BrickDefects {
  std::vector<int32_t> site;          ///< basis site the atom occupies (-1: none of its species)
  std::vector<float> positional;      ///< Å: largest offset of a neighbour (within LNR) from its site
  std::vector<float> vacancy;         ///< perfect-crystal neighbour sites with no atom (a count)
  std::vector<float> extra;           ///< neighbours within LNR on no site (a count)
  std::vector<int32_t> neighbours;    ///< sites within LNR of the atom's site (the normalisation)
  size_t size() const { return site.size(); }
};

/// @throws IoError. Written via `path.tmp`, renamed when complete.
void write_brick_defects(const std::string& path, const std::string& params, const BrickDefects& d);
/// False when missing, incomplete or made with other params.
bool read_brick_defects(const std::string& path, const std::string& params, BrickDefects& d);

struct DefectInfo {
  double lnr = 0, tolerance = 0;     ///< Å
  double mult_positional = 1, mult_extra = 1, mult_vacancy = 1;
  std::string crystal;               ///< the spec's name, or "columns: A,B,C" (--defect-from)
  uint64_t flagged = 0;              ///< atoms with a non-zero scalar (set by commit_defects)
  /// --defect-from: the channels are input columns (positional, extra,
  /// vacancy in that order; channels[k] false when not given), normalised
  /// by their range over the sample (set by commit_defects)
  bool from_columns = false;
  std::array<bool, 3> channels{true, true, true};
  std::array<float, 3> lo{0, 0, 0}, hi{0, 0, 0};  ///< positional, extra, vacancy
  /// False for a raw channel --defect-from left out (`channels`); true else.
  bool given(DefectChannel c) const;
};

/// The per-atom channels and their normalised forms (rules in README and
/// prep/defects.h, normalise_defects).
struct Defects {
  BrickDefects raw;
  std::vector<float> positional_norm, vacancy_norm, extra_norm, scalar;
  DefectInfo info;
};

/// The normalised channels of one atom.
struct NormalisedDefects {
  float positional, vacancy, extra, scalar;
};
/// Atom i of a brick's raw channels, normalised (the rule is the defects
/// stage's, in prep/).
using DefectNormaliser = std::function<NormalisedDefects(const BrickDefects&, size_t i, const DefectInfo&)>;

/// Merges the per-brick files (brick order) into defects.h5, with the
/// normalised channels and the scalar from `normalise`, and marks the stage
/// done. With `info.from_columns` it first sets info.lo/hi, each channel's
/// range over the sample. @throws IoError.
void commit_defects(const Store& store, const std::vector<std::string>& files, const std::string& params,
                    DefectInfo& info, const DefectNormaliser& normalise);
/// Every atom's channels (tests, info, small samples). @throws InputError
/// when the store has none (say which prep to run).
Defects read_defects(const Store& store);
Defects read_defects(const std::string& store_path);  ///< opens the store
/// One float channel of /mvis/defects (any but Site, an integer) in store
/// row order, a million rows at a time, so statistics over 10^9 atoms need
/// no more memory than that.
/// @throws InputError (no defects yet, Site).
void visit_defect_channel(const Store& store, DefectChannel channel,
                          const std::function<void(const float* values, size_t n)>& f);
void visit_defect_channel(const std::string& store_path, DefectChannel channel,
                          const std::function<void(const float* values, size_t n)>& f);  ///< opens the store
/// The names of every per-atom defect channel as the exports write them
/// (defect_site, defect_positional, ..., defect_scalar), in kDefectChannels order.
std::vector<std::string> defect_column_names();
/// Rows [offset, offset + count) of the defect channels `which` (Site as
/// float), one vector per channel in that order.
/// @throws InputError when the store has none.
std::vector<std::vector<float>> read_defect_rows(const Store& store, uint64_t offset, uint64_t count,
                                                 const std::vector<DefectChannel>& which);
/// The attributes only; false when the store has no defect values.
bool read_defect_info(const Store& store, DefectInfo& info);
bool read_defect_info(const std::string& store_path, DefectInfo& info);  ///< opens the store

}  // namespace mvis
