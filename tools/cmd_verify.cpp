/// @file cmd_verify.cpp
/// @brief `mvis verify STORE [--json]`: every chunk read against its
/// checksum and the store's invariants checked (io/verify.h). Exit 0 when
/// the store is sound, 3 when anything is damaged.
#include <CLI/CLI.hpp>
#include <fmt/format.h>

#include <memory>
#include <string>

#include "io/error.h"
#include "io/json.h"
#include "io/verify.h"
#include "tools/cli_common.h"
#include "tools/commands.h"

namespace mvis {

namespace {

struct VerifyArgs {
  std::string store;
  bool json = false;
};

std::string report_json(const VerifyReport& r) {
  JsonWriter j;
  j.begin_object().key("store").value(r.store).key("ok").value(r.problems.empty());
  j.key("atoms").value(r.atoms).key("bricks").value(r.bricks);
  j.key("files").begin_array();
  for (const VerifyFile& f : r.files)
    j.begin_object()
        .key("path")
        .value(f.path)
        .key("datasets")
        .value(f.datasets)
        .key("chunks")
        .value(f.chunks)
        .key("bytes")
        .value(f.bytes)
        .key("unchecksummed_datasets")
        .value(f.unchecked)
        .end_object();
  j.end_array().key("stages").begin_object();
  for (const auto& [name, st] : r.stages) j.key(name).value(to_string(st));
  j.end_object().key("problems").begin_array();
  for (const auto& p : r.problems) j.value(p);
  j.end_array().end_object();
  return j.str() + "\n";
}

void execute(const VerifyArgs& a, const GlobalOptions& g) {
  const auto lock = lock_store(a.store, FileLock::Mode::Shared, "verify");
  const VerifyReport r = verify_store(a.store);
  if (a.json) {
    fmt::print("{}", report_json(r));
  } else {
    uint64_t chunks = 0, bytes = 0, unchecked = 0;
    for (const VerifyFile& f : r.files) {
      chunks += f.chunks;
      bytes += f.bytes;
      unchecked += f.unchecked;
    }
    for (const auto& p : r.problems) fmt::print("problem: {}\n", p);
    if (!g.quiet)
      fmt::print("{}: {} ({} files, {} chunks, {} bytes read; {} atoms in {} bricks{})\n", a.store,
                 r.problems.empty() ? "ok" : fmt::format("{} problem(s)", r.problems.size()), r.files.size(), chunks,
                 bytes, r.atoms, r.bricks,
                 unchecked ? fmt::format("; {} datasets without checksums", unchecked) : std::string());
  }
  if (!r.problems.empty()) {
    // "STORE: damaged: what" (the first problem, without the store's name
    // again where it begins with it)
    const std::string& first = r.problems.front();
    const bool named = with_file(a.store, first) == first;
    throw IoError(fmt::format("{}: damaged: {}{}", a.store, named ? first.substr(a.store.size() + 2) : first,
                              r.problems.size() > 1 ? fmt::format(" (and {} more)", r.problems.size() - 1) : ""));
  }
}

}  // namespace

Command add_verify(CLI::App& app, const GlobalOptions& g) {
  auto a = std::make_shared<VerifyArgs>();
  auto* sub = app.add_subcommand(
      "verify", "Read every chunk of a store and its stage files against their checksums and check its invariants");
  sub->add_option("store", a->store, "Store (.h5)")->required();
  sub->add_flag("--json", a->json, "Machine-readable report");
  return {sub, [a, &g] { execute(*a, g); }};
}

}  // namespace mvis
