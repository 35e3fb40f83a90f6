#include "tools/gen.h"

#include <fmt/format.h>
#include <sys/stat.h>
#include <tbb/parallel_for.h>

#include <cmath>
#include <iterator>

#include "io/crystal.h"
#include "io/error.h"
#include "io/text_numbers.h"
#include "io/lammps_dump.h"
#include "io/progress.h"

namespace mvis {

namespace {

struct Kind {
  const char* name;
  const char* species;  ///< default element(s), comma separated
  double lattice;       ///< default lattice constant, Å
  const char* source;
};

// Room-temperature lattice constants (Å): Cu 3.615, Fe (bcc, alpha) 2.8665,
// C (diamond) 3.5668, NaCl 5.640 — Kittel, Introduction to Solid State
// Physics, 8th ed., Table 1.3 / Ch. 1; Ar is given a mean spacing for the
// random gas-like sample.
const Kind kKinds[] = {
    {"random", "Ar", 2.5, "mean spacing N^(-1/3) of the cube"},
    {"fcc", "Cu", 3.615, "fcc Cu, a = 3.615 A"},
    {"bcc", "Fe", 2.8665, "bcc Fe, a = 2.8665 A"},
    {"diamond", "C", 3.5668, "diamond C, a = 3.5668 A"},
    {"rocksalt", "Na,Cl", 5.640, "rock-salt NaCl, a = 5.640 A"},
};

const Kind& find_kind(const std::string& k) {
  for (const auto& x : kKinds)
    if (k == x.name) return x;
  throw UsageError(fmt::format("gen: unknown sample '{}' (known: random, fcc, bcc, diamond, rocksalt)", k));
}

uint64_t splitmix(uint64_t x) {
  x += 0x9E3779B97F4A7C15ULL;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ULL;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBULL;
  return x ^ (x >> 31);
}


}  // namespace

double hash_uniform(uint64_t seed, uint64_t index, uint64_t stream) {
  const uint64_t h = splitmix(splitmix(seed ^ (stream * 0xD1B54A32D192ED03ULL)) + index);
  return static_cast<double>(h >> 11) * 0x1.0p-53;
}

std::vector<std::string> gen_kinds() {
  std::vector<std::string> v;
  for (const auto& k : kKinds) v.emplace_back(k.name);
  return v;
}

std::string gen_help() {
  std::string s = "Samples (default species, lattice constant):\n";
  for (const auto& k : kKinds) s += fmt::format("  {:<9} {:<6} {}\n", k.name, k.species, k.source);
  return s;
}

GenReport generate(const GenOptions& opt) {
  const Kind& kind = find_kind(opt.kind);
  if (opt.atoms == 0) throw UsageError("gen: --atoms must be a positive count");
  const double a = opt.lattice > 0 ? opt.lattice : kind.lattice;
  if (!std::isfinite(a) || a <= 0) throw UsageError("gen: --lattice must be a positive number");
  std::vector<std::string> species = opt.species.empty() ? split_commas(kind.species) : opt.species;
  const bool rocksalt = opt.kind == "rocksalt";
  if (species.size() != (rocksalt ? 2u : 1u))
    throw UsageError(fmt::format("gen: {} needs {} species, got {}", opt.kind, rocksalt ? 2 : 1, species.size()));
  struct stat st {};
  if (::stat(opt.output.c_str(), &st) == 0 && !opt.force)
    throw UsageError(fmt::format("{}: exists; pass --force to overwrite it", opt.output));

  GenReport rep;
  rep.atoms = opt.atoms;
  rep.lattice = a;
  const uint64_t N = opt.atoms;
  CrystalSpec spec;
  Box box;
  if (opt.kind == "random") {
    const double L = a * std::cbrt(static_cast<double>(N));
    box = Box::orthogonal({0, 0, 0}, {L, L, L}, {false, false, false});
  } else {
    if (opt.kind == "fcc") spec = CrystalSpec::fcc(species[0], a);
    else if (opt.kind == "bcc") spec = CrystalSpec::bcc(species[0], a);
    else if (opt.kind == "diamond") spec = CrystalSpec::diamond(species[0], a);
    else spec = CrystalSpec::rocksalt(species[0], species[1], a);
    const uint64_t nb = spec.basis.size();
    uint64_t n = static_cast<uint64_t>(std::ceil(std::cbrt(static_cast<double>(N) / nb)));
    while (n > 1 && (n - 1) * (n - 1) * (n - 1) * nb >= N) --n;
    while (n * n * n * nb < N) ++n;
    rep.cells = static_cast<int>(n);
    const bool complete = n * n * n * nb == N;
    const double L = a * static_cast<double>(n);
    // A partial top layer is not periodic along z.
    box = Box::orthogonal({0, 0, 0}, {L, L, L}, {true, true, complete});
  }

  const bool lattice = opt.kind != "random";
  std::vector<std::string> columns = {"id", "type", "element", "x", "y", "z"};
  LammpsDumpWriter w(opt.output, box, N, 0, columns);
  // Type numbers follow the species list order.
  auto type_of = [&](const std::string& s) {
    for (size_t i = 0; i < species.size(); ++i)
      if (species[i] == s) return static_cast<int>(i) + 1;
    return 1;
  };
  std::vector<int> basis_type;
  for (const auto& b : spec.basis) basis_type.push_back(type_of(b.species));
  const uint64_t nb = lattice ? spec.basis.size() : 1;
  const uint64_t n = static_cast<uint64_t>(std::max(rep.cells, 1));
  const double L = box.edges[0][0];

  const uint64_t chunk = 1u << 16;
  const uint64_t group = 16;
  Progress prog("gen: " + opt.kind, N, "atoms");
  std::vector<std::string> texts(group);
  for (uint64_t start = 0; start < N; start += chunk * group) {
    const uint64_t end = std::min(N, start + chunk * group);
    const uint64_t nchunks = (end - start + chunk - 1) / chunk;
    tbb::parallel_for(uint64_t(0), nchunks, [&](uint64_t c) {
      std::string& t = texts[c];
      t.clear();
      const uint64_t b = start + c * chunk, e = std::min(end, b + chunk);
      fmt::memory_buffer buf;
      for (uint64_t i = b; i < e; ++i) {
        double x, y, z;
        int type = 1;
        const std::string* el = &species[0];
        if (lattice) {
          const uint64_t cell = i / nb, s = i % nb;
          const uint64_t ci = cell % n, cj = (cell / n) % n, ck = cell / (n * n);
          const Vec3 p = spec.site_position(static_cast<int>(ci), static_cast<int>(cj), static_cast<int>(ck), s);
          x = p[0];
          y = p[1];
          z = p[2];
          type = basis_type[s];
          el = &spec.basis[s].species;
        } else {
          x = hash_uniform(opt.seed, i, 0) * L;
          y = hash_uniform(opt.seed, i, 1) * L;
          z = hash_uniform(opt.seed, i, 2) * L;
        }
        fmt::format_to(std::back_inserter(buf), "{} {} {} {:.6f} {:.6f} {:.6f}\n", i + 1, type, *el, x, y, z);
      }
      t.assign(buf.data(), buf.size());
    });
    for (uint64_t c = 0; c < nchunks; ++c) w.write(texts[c]);
    prog.update(end);
  }
  w.close();
  prog.finish();
  if (lattice) {
    std::string base = opt.output;
    if (base.size() > 3 && base.substr(base.size() - 3) == ".gz") base.resize(base.size() - 3);
    rep.crystal_path = base + ".crystal.toml";
    write_crystal_toml(spec, rep.crystal_path);
  }
  return rep;
}

}  // namespace mvis
