#include "tools/samples.h"

#include <fmt/format.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <complex>
#include <numbers>

#include "io/error.h"
#include "io/text_numbers.h"
#include "tools/gen.h"

namespace mvis::gen {

namespace {

constexpr double kPi = std::numbers::pi;

/// An orthogonal cell a x b x c with the given basis.
CrystalSpec ortho(const std::string& name, double a, double b, double c, std::vector<BasisSite> basis) {
  CrystalSpec s;
  s.name = name;
  s.primitive = Mat3{{{a, 0, 0}, {0, b, 0}, {0, 0, c}}};
  s.basis = std::move(basis);
  return s;
}

const Vec3 kFccSites[4] = {{0, 0, 0}, {0.5, 0.5, 0}, {0.5, 0, 0.5}, {0, 0.5, 0.5}};

/// Zinc blende: cation on the fcc sites, anion shifted by (1/4, 1/4, 1/4).
CrystalSpec zincblende(const std::string& cation, const std::string& anion, double a) {
  std::vector<BasisSite> b;
  for (const Vec3& f : kFccSites) {
    b.push_back({cation, f});
    b.push_back({anion, {f[0] + 0.25, f[1] + 0.25, f[2] + 0.25}});
  }
  return ortho("zincblende " + cation + anion, a, a, a, std::move(b));
}

/// Ideal beta-cristobalite SiO2 (Fd-3m): Si on the diamond sites, O at the
/// midpoint of every Si-Si bond; 8 Si + 16 O per cubic cell.
CrystalSpec cristobalite(double a) {
  std::vector<BasisSite> b;
  const Vec3 bonds[4] = {{1, 1, 1}, {1, -1, -1}, {-1, 1, -1}, {-1, -1, 1}};
  for (const Vec3& f : kFccSites) {
    b.push_back({"Si", f});
    b.push_back({"Si", {f[0] + 0.25, f[1] + 0.25, f[2] + 0.25}});
    for (const Vec3& d : bonds) {
      Vec3 o = f + 0.125 * d;
      for (double& x : o) x -= std::floor(x);  // fractions in [0, 1)
      b.push_back({"O", o});
    }
  }
  return ortho("beta-cristobalite SiO2", a, a, a, std::move(b));
}

int layer_of(double z, double spacing) { return static_cast<int>(std::lround(z / spacing)); }

// ---------------------------------------------------------------------------
// Plain lattices and random points (exact atom counts; no ground truth).

class Plain : public Sample {
 public:
  Site state(const SiteRef& r, const Vec3&) const override {
    const uint64_t nb = lattices[0].spec.basis.size();
    const uint64_t linear =
        ((static_cast<uint64_t>(r.k) * cells[1] + r.j) * cells[0] + r.i) * nb + static_cast<uint64_t>(r.s);
    return linear < requested ? Site::Present : Site::Outside;
  }
};

// ---------------------------------------------------------------------------
// nacl-cracked: a planar crack y = y0 from the x = 0 face to x = c, opened
// with the elliptical (Griffith) profile delta(x) = delta0 sqrt(1 - (x/c)^2),
// the opening decaying into the crystal as exp(-|y - y0| / lambda).

class NaclCracked : public Sample {
 public:
  double y0 = 0, c = 0;
  static constexpr double kDelta0 = 1.0;  // Å, half the opening at the mouth
  static constexpr double kLambda = 4.0;  // Å
  void setup() override {
    const double a = lattices[0].spec.primitive[1][1];
    y0 = static_cast<double>(cells[1] / 2) * a + 0.25 * a;  // between two (010) planes
    c = 0.6 * size[0];
  }
  Vec3 displacement(const Vec3& p) const override {
    if (p[0] >= c) return {0, 0, 0};
    const double t = p[0] / c;
    const double d = kDelta0 * std::sqrt(1 - t * t) * std::exp(-std::abs(p[1] - y0) / kLambda);
    return {0, p[1] > y0 ? d : -d, 0};
  }
  bool maybe_displaced(const Vec3& p) const override {
    return p[0] < c + truth_cutoff && std::abs(p[1] - y0) < 8 * kLambda;
  }
  bool interior(const SiteRef&, const Vec3&, double) const override { return true; }
};

// ---------------------------------------------------------------------------
// cu-line-defect: a Volterra edge dislocation along z with b = a[100]
// (isotropic elasticity, Hirth & Lothe eq. 3-45 and 3-46).

class CuLineDefect : public Sample {
 public:
  double x0 = 0, y0 = 0, b = 0;
  static constexpr double kNu = 0.34;  // Poisson ratio of Cu
  void setup() override {
    const double a = lattices[0].spec.primitive[0][0];
    b = a;
    x0 = static_cast<double>(cells[0] / 2) * a + a / 8;  // off every site
    y0 = static_cast<double>(cells[1] / 2) * a + a / 4;  // between two (010) planes
  }
  Vec3 displacement(const Vec3& p) const override {
    const double x = p[0] - x0, y = p[1] - y0, r2 = x * x + y * y;
    const double ux = b / (2 * kPi) * (std::atan2(y, x) + x * y / (2 * (1 - kNu) * r2));
    const double uy = -b / (2 * kPi) *
                      ((1 - 2 * kNu) / (4 * (1 - kNu)) * std::log(r2 / (b * b)) +
                       (x * x - y * y) / (4 * (1 - kNu) * r2));
    return {ux, uy, 0};
  }
  bool maybe_displaced(const Vec3& p) const override {
    // |grad u| < 2b / (2 pi r): a bond of length d is off by less than the
    // tolerance beyond r = b d / (pi tol); twice that for safety. Bonds
    // across the cut change partner anywhere along it.
    const double x = p[0] - x0, y = p[1] - y0;
    const double rmax = 2 * b * truth_cutoff / (kPi * displaced_tol);
    return x * x + y * y < rmax * rmax || (x < 0 && std::abs(y) < truth_cutoff + b);
  }
  int bond_shift(const Vec3& p, const Vec3& q) const override {
    // Across the cut (the half plane x < x0, y = y0) u_x jumps by b, a
    // lattice vector: the atom there is bonded to the site one cell over.
    const Vec3 d = displacement(q) - displacement(p);
    int best = 0;
    for (int k : {-1, 1})
      if (norm(d - Vec3{k * b, 0, 0}) < norm(d - Vec3{best * b, 0, 0})) best = k;
    return best;
  }
  double bond_mismatch(const Vec3& p, const Vec3& q, int shift) const override {
    return norm(displacement(q) - displacement(p) - Vec3{shift * b, 0, 0});
  }
  bool interior(const SiteRef&, const Vec3&, double) const override { return true; }
};

// ---------------------------------------------------------------------------
// diamond-vacancy: a fraction of the sites left empty, chosen by hash.

class DiamondVacancy : public Sample {
 public:
  static constexpr double kFraction = 0.01;
  Site state(const SiteRef& r, const Vec3&) const override {
    return site_hash(r, 1) < kFraction ? Site::Vacancy : Site::Present;
  }
};

// ---------------------------------------------------------------------------
// diamond-a-centers: A centres, two substitutional N on neighbouring sites.
// An anchor on the first sublattice (even basis index) picks one of its four
// neighbours on the second; the pair becomes N.

class DiamondACenters : public Sample {
 public:
  static constexpr double kAnchor = 0.005;  // anchors per first-sublattice site
  bool anchor(const SiteRef& r) const { return r.s % 2 == 0 && site_hash(r, 2) < kAnchor; }
  size_t partner(const SiteRef& r) const {
    return std::min<size_t>(3, static_cast<size_t>(site_hash(r, 3) * 4));
  }
  int species_of(const SiteRef& r, const Vec3& p) const override {
    const int n = species_index("N");
    if (anchor(r)) return n;
    if (r.s % 2 == 1) {
      const auto& nb = neighbours[r.l][static_cast<size_t>(r.s)];
      for (const Neighbour& o : nb) {  // the four first-sublattice neighbours
        const SiteRef q{r.l, r.i + o.di, r.j + o.dj, r.k + o.dk, o.s};
        if (!anchor(q)) continue;
        const Neighbour& back = neighbours[r.l][static_cast<size_t>(o.s)][partner(q)];
        if (q.i + back.di == r.i && q.j + back.dj == r.j && q.k + back.dk == r.k && back.s == r.s) return n;
      }
    }
    return Sample::species_of(r, p);
  }
  bool interior(const SiteRef&, const Vec3&, double) const override { return true; }
};

// ---------------------------------------------------------------------------
// graphite-slided: AB graphite with some basal layers shifted in plane.

class GraphiteSlided : public Sample {
 public:
  int layers = 0, band = 0, single = 0;
  double spacing = 0;
  static constexpr double kShift = 0.6;  // Å
  void setup() override {
    spacing = lattices[0].spec.primitive[2][2] / 2;
    layers = static_cast<int>(2 * cells[2]);
    band = layers / 3;         // layers band and band + 1 slide along x
    single = 2 * layers / 3;   // this one along y
  }
  Vec3 displacement(const Vec3& p) const override {
    const int l = layer_of(p[2], spacing);
    if (l == band || l == band + 1) return {kShift, 0, 0};
    if (l == single) return {0, kShift, 0};
    return {0, 0, 0};
  }
  bool maybe_displaced(const Vec3& p) const override {
    const int l = layer_of(p[2], spacing);
    const int reach = static_cast<int>(std::ceil(truth_cutoff / spacing));
    return std::abs(l - band) <= reach + 1 || std::abs(l - single) <= reach;
  }
  bool interior(const SiteRef&, const Vec3&, double) const override { return true; }
};

// ---------------------------------------------------------------------------
// pd-hydrogen: H in the octahedral sites of fcc Pd, filled from the top face
// with occupancy c0 exp(-depth / lambda).

class PdHydrogen : public Sample {
 public:
  static constexpr double kC0 = 0.6;        // H/Pd at the surface (beta hydride ~0.6)
  static constexpr double kDecay = 0.3;     // lambda as a fraction of the height
  Site state(const SiteRef& r, const Vec3& p) const override {
    if (r.l == 0) return Site::Present;
    const double depth = size[2] - p[2];
    return site_hash(r, 4) < kC0 * std::exp(-depth / (kDecay * size[2])) ? Site::Present : Site::Outside;
  }
  bool interior(const SiteRef&, const Vec3&, double) const override { return true; }
};

// ---------------------------------------------------------------------------
// cacuo2-spiral: a cylinder (axis z) with a helical tube cut from inside.
// The tube's cross-section in each meridional plane is a disc of radius rho
// around (r_h, z_h(phi)), z_h climbing one pitch per turn.

class Cacuo2Spiral : public Sample {
 public:
  double cx = 0, cy = 0, R = 0, rh = 0, rho = 0, z0 = 0, z1 = 0, pitch = 0;
  static constexpr double kTurns = 2;
  void setup() override {
    cx = size[0] / 2;
    cy = size[1] / 2;
    R = 0.48 * std::min(size[0], size[1]);
    rh = 0.5 * R;
    rho = 0.2 * R;
    z0 = 0.15 * size[2];
    z1 = 0.85 * size[2];
    pitch = (z1 - z0) / kTurns;
  }
  /// Distance from p to the tube's centre line in p's meridional plane,
  /// and the distance to the cylinder axis.
  double tube_distance(const Vec3& p) const {
    const double x = p[0] - cx, y = p[1] - cy, r = std::hypot(x, y);
    double phi = std::atan2(y, x);
    if (phi < 0) phi += 2 * kPi;
    const double t0 = phi / (2 * kPi);
    double best = 1e300;
    const double m = std::floor((p[2] - z0) / pitch - t0);
    for (double k = m - 1; k <= m + 2; ++k) {
      const double t = t0 + k;  // turns along the helix
      if (t < 0 || t > kTurns) continue;
      const double zh = z0 + t * pitch;
      best = std::min(best, std::hypot(r - rh, p[2] - zh));
    }
    return best;
  }
  Site state(const SiteRef&, const Vec3& p) const override {
    if (std::hypot(p[0] - cx, p[1] - cy) > R) return Site::Outside;
    return tube_distance(p) < rho ? Site::Outside : Site::Present;
  }
  bool interior(const SiteRef&, const Vec3& p, double r) const override {
    const double rp = std::hypot(p[0] - cx, p[1] - cy);
    if (rp >= R - r) return false;
    // tube_distance changes faster than the position near the axis (the
    // helix height moves with the angle): bound its slope there.
    // the tube's flat ends (both at angle 0, heights z0 and z1)
    for (double ze : {z0, z1})
      if (norm(p - Vec3{cx + rh, cy, ze}) < rho + 2 * r) return false;
    const double near = std::max(rp - r, 1e-3);
    const double slope = std::sqrt(1 + std::pow(pitch / (2 * kPi * near), 2)) + 1;
    return tube_distance(p) > rho + slope * r;
  }
};

// ---------------------------------------------------------------------------
// sponge: spinodal-like Si network in SiO2. A Gaussian random field made of
// plane waves of one wavelength (Cahn's model of early spinodal
// decomposition), thresholded at its 70th percentile: 30 vol% Si. The Si
// phase is diamond Si, the oxide ideal beta-cristobalite; each keeps its
// sites a small gap away from the interface so the phases do not overlap.

class Sponge : public Sample {
 public:
  static constexpr int kWaves = 32;
  static constexpr double kWavelength = 60;  // Å
  static constexpr double kSiVolume = 0.30;
  static constexpr double kGap = 0.8;        // Å, each side of the interface
  std::vector<Vec3> k;
  std::vector<double> phase;
  double threshold = 0;
  /// exp(i k_w,a x) for every site coordinate x of every lattice: the field
  /// at a site is a product of three table entries per wave.
  struct Axis {
    std::vector<int> slot;                       ///< basis site -> distinct fraction
    size_t fractions = 0;
    std::vector<std::complex<double>> table;     ///< [(cell * fractions + slot) * waves + w]
  };
  std::vector<std::array<Axis, 3>> axes;

  void setup() override {
    const double k0 = 2 * kPi / kWavelength;
    k.clear();
    phase.clear();
    for (int w = 0; w < kWaves; ++w) {
      const double u = 2 * hash_uniform(seed, static_cast<uint64_t>(w), 11) - 1;
      const double a = 2 * kPi * hash_uniform(seed, static_cast<uint64_t>(w), 12);
      const double s = std::sqrt(1 - u * u);
      k.push_back({k0 * s * std::cos(a), k0 * s * std::sin(a), k0 * u});
      phase.push_back(2 * kPi * hash_uniform(seed, static_cast<uint64_t>(w), 13));
    }
    axes.clear();
    for (const auto& lat : lattices) {
      std::array<Axis, 3> ax;
      for (int a = 0; a < 3; ++a) {
        const double c = lat.spec.primitive[a][a];
        std::vector<double> fr;
        for (const auto& b : lat.spec.basis) {
          const double f = b.fractional[a];
          auto it = std::find_if(fr.begin(), fr.end(), [&](double x) { return std::abs(x - f) < 1e-12; });
          ax[a].slot.push_back(static_cast<int>(it - fr.begin()));
          if (it == fr.end()) fr.push_back(f);
        }
        ax[a].fractions = fr.size();
        const auto n = static_cast<size_t>(std::ceil(size[a] / c - 1e-9));
        ax[a].table.resize(n * fr.size() * kWaves);
        for (size_t i = 0; i < n; ++i)
          for (size_t f = 0; f < fr.size(); ++f)
            for (size_t w = 0; w < kWaves; ++w) {
              const double x = (static_cast<double>(i) + fr[f]) * c;
              const double arg = k[w][a] * x + (a == 0 ? phase[w] : 0.0);
              ax[a].table[(i * fr.size() + f) * kWaves + w] = {std::cos(arg), std::sin(arg)};
            }
      }
      axes.push_back(std::move(ax));
    }
    // The 70th percentile of the field over a 48^3 grid of the box.
    std::vector<double> v;
    const int g = 48;
    for (int a = 0; a < g; ++a)
      for (int b = 0; b < g; ++b)
        for (int c = 0; c < g; ++c)
          v.push_back(field({(a + 0.5) * size[0] / g, (b + 0.5) * size[1] / g, (c + 0.5) * size[2] / g}));
    auto at = v.begin() + static_cast<std::ptrdiff_t>((1 - kSiVolume) * static_cast<double>(v.size()));
    std::nth_element(v.begin(), at, v.end());
    threshold = *at;
  }
  double field(const Vec3& p) const {
    double f = 0;
    for (size_t w = 0; w < k.size(); ++w) f += std::cos(dot(k[w], p) + phase[w]);
    return std::sqrt(2.0 / kWaves) * f;
  }
  /// Signed distance from a site to the interface, positive in Si (first
  /// order: field over gradient).
  double distance(const SiteRef& r) const {
    const auto& ax = axes[static_cast<size_t>(r.l)];
    const std::complex<double>* t[3];
    const int64_t cell[3] = {r.i, r.j, r.k};
    for (int a = 0; a < 3; ++a) {
      const Axis& x = ax[static_cast<size_t>(a)];
      const size_t at = static_cast<size_t>(cell[a]) * x.fractions + static_cast<size_t>(x.slot[static_cast<size_t>(r.s)]);
      t[a] = x.table.data() + at * kWaves;
    }
    double f = 0;
    Vec3 g{0, 0, 0};
    for (size_t w = 0; w < kWaves; ++w) {
      const std::complex<double> z = t[0][w] * t[1][w] * t[2][w];
      f += z.real();
      g = g - z.imag() * k[w];
    }
    const double scale = std::sqrt(2.0 / kWaves);
    return (scale * f - threshold) / std::max(scale * norm(g), 1e-9);
  }
  Site state(const SiteRef& r, const Vec3&) const override {
    const double d = distance(r);
    return (r.l == 0 ? d > kGap : d < -kGap) ? Site::Present : Site::Outside;
  }
  bool interior(const SiteRef& r, const Vec3&, double rc) const override {
    return std::abs(distance(r)) > kGap + 2 * rc;
  }
};

// ---------------------------------------------------------------------------
// qdot / qdot-alloy: a lens (spherical cap) of InAs on a half-monolayer InAs
// wetting layer in zinc-blende GaAs. Strain: the isotropic Eshelby field of
// a sphere of the lens's volume at its centroid, eigenstrain the lattice
// mismatch times the In fraction.

class Qdot : public Sample {
 public:
  double in_fraction = 1;  ///< In on the dot's cations
  double zw = 0, rb = 0, h = 0, rs = 0, zs = 0, req = 0, eps = 0, a = 0;
  Vec3 centre{}, centroid{};
  static constexpr double kAInAs = 6.0583;  // Å (Vurgaftman et al. 2001)
  static constexpr double kNu = 0.31;       // GaAs
  static constexpr double kWetting = 0.5;   // In coverage of the wetting layer
  void setup() override {
    a = lattices[0].spec.primitive[0][0];
    zw = std::round(0.35 * size[2] / (a / 2)) * (a / 2);  // a cation plane
    rb = 0.25 * std::min(size[0], size[1]);
    h = 0.35 * rb;
    rs = (rb * rb + h * h) / (2 * h);
    zs = zw + h - rs;
    centre = {size[0] / 2, size[1] / 2, zs};
    const double vol = kPi * h * h * (3 * rs - h) / 3;
    req = std::cbrt(3 * vol / (4 * kPi));
    centroid = {size[0] / 2, size[1] / 2, zs + 3 * (2 * rs - h) * (2 * rs - h) / (4 * (3 * rs - h))};
    eps = in_fraction * (kAInAs - a) / a * (1 + kNu) / (3 * (1 - kNu));
  }
  bool in_dot(const Vec3& p) const { return p[2] >= zw - 1e-9 && norm(p - centre) <= rs; }
  int species_of(const SiteRef& r, const Vec3& p) const override {
    if (r.s % 2 == 1) return species_index("As");
    const bool wetting = layer_of(p[2], a / 2) == layer_of(zw, a / 2);
    if (in_dot(p) && !wetting) return site_hash(r, 5) < in_fraction ? species_index("In") : species_index("Ga");
    if (wetting) return site_hash(r, 6) < kWetting ? species_index("In") : species_index("Ga");
    return species_index("Ga");
  }
  Vec3 displacement(const Vec3& p) const override {
    const Vec3 d = p - centroid;
    const double r = norm(d);
    if (r <= req) return eps * d;
    return (eps * req * req * req / (r * r * r)) * d;
  }
  bool maybe_displaced(const Vec3& p) const override { return norm(p - centroid) < 2 * req + truth_cutoff; }
  bool interior(const SiteRef&, const Vec3&, double) const override { return true; }
};

// ---------------------------------------------------------------------------

struct Entry {
  SampleInfo info;
  std::unique_ptr<Sample> (*make)(const SampleParams&);
};

std::unique_ptr<Sample> plain(const std::string& name, const CrystalSpec& spec) {
  auto s = std::make_unique<Plain>();
  s->name = name;
  s->lattices.push_back({spec, false});
  for (const auto& b : spec.basis)
    if (std::find(s->species.begin(), s->species.end(), b.species) == s->species.end()) s->species.push_back(b.species);
  s->exact_count = true;
  s->writes_truth = false;
  s->tiles = true;
  return s;
}

template <class T>
std::unique_ptr<T> named(const std::string& name, std::vector<std::string> species, double cutoff) {
  auto s = std::make_unique<T>();
  s->name = name;
  s->species = std::move(species);
  s->truth_cutoff = cutoff;
  return s;
}

std::vector<std::string> plain_species(const SampleParams& p, const char* def, size_t n, const char* kind) {
  std::vector<std::string> sp = p.species.empty() ? split_commas(def) : p.species;
  if (sp.size() != n) throw UsageError(fmt::format("gen: {} needs {} species, got {}", kind, n, sp.size()));
  return sp;
}

double lattice_or(const SampleParams& p, double def) {
  if (p.lattice == 0) return def;
  if (!std::isfinite(p.lattice) || p.lattice <= 0) throw UsageError("gen: --lattice must be a positive number");
  return p.lattice;
}

std::unique_ptr<Sample> make_qdot(double in) {
  auto s = named<Qdot>(in < 1 ? "qdot-alloy" : "qdot", {"Ga", "As", "In"}, 1.1 * 5.6533 * std::sqrt(3.0) / 4);
  s->in_fraction = in;
  s->aspect = {1, 1, 0.6};
  s->lattices.push_back({zincblende("Ga", "As", 5.6533), false});
  return std::unique_ptr<Sample>(std::move(s));
}

// Lattice constants (Å). Sources:
//  Cu 3.615, Fe 2.8665, C (diamond) 3.5668, NaCl 5.640, Si 5.431, Pd 3.89:
//    Kittel, Introduction to Solid State Physics, 8th ed., Table 1.3 / Ch. 1.
//  Graphite a = 2.4612, c = 6.7079: Trucano & Chen, Nature 258, 136 (1975).
//  CaCuO2 (infinite layer, P4/mmm) a = 3.85, c = 3.18: Siegrist et al.,
//    Nature 334, 231 (1988) report a = 3.851, c = 3.195 for Ca0.86Sr0.14CuO2;
//    pure CaCuO2 films have c = 3.18.
//  GaAs 5.6533, InAs 6.0583: Vurgaftman, Meyer & Ram-Mohan, J. Appl. Phys.
//    89, 5815 (2001).
//  beta-cristobalite 7.16 (ideal cubic cell): Wyckoff, Crystal Structures 1.
const std::vector<Entry>& entries() {
  static const std::vector<Entry> e = [] {
    std::vector<Entry> v;
    v.push_back({{"random", 1000000, "uniform random points (Ar), mean spacing 2.5 A",
                  "  --lattice sets the mean spacing (default 2.5 A); --species the element."},
                 [](const SampleParams& p) {
                   auto s = std::make_unique<Plain>();
                   s->name = "random";
                   s->species = plain_species(p, "Ar", 1, "random");
                   s->random_points = true;
                   s->crystalline = false;
                   s->writes_truth = false;
                   s->spacing = lattice_or(p, 2.5);
                   return std::unique_ptr<Sample>(std::move(s));
                 }});
    v.push_back({{"fcc", 1000000, "perfect fcc Cu, a = 3.615 A (exact count, partial top layer)", ""},
                 [](const SampleParams& p) {
                   return plain("fcc", CrystalSpec::fcc(plain_species(p, "Cu", 1, "fcc")[0], lattice_or(p, 3.615)));
                 }});
    v.push_back({{"bcc", 1000000, "perfect bcc Fe, a = 2.8665 A", ""}, [](const SampleParams& p) {
                   return plain("bcc", CrystalSpec::bcc(plain_species(p, "Fe", 1, "bcc")[0], lattice_or(p, 2.8665)));
                 }});
    v.push_back({{"diamond", 1000000, "perfect diamond C, a = 3.5668 A", ""}, [](const SampleParams& p) {
                   return plain("diamond",
                                CrystalSpec::diamond(plain_species(p, "C", 1, "diamond")[0], lattice_or(p, 3.5668)));
                 }});
    v.push_back({{"rocksalt", 1000000, "perfect rock-salt NaCl, a = 5.640 A", ""}, [](const SampleParams& p) {
                   auto sp = plain_species(p, "Na,Cl", 2, "rocksalt");
                   return plain("rocksalt", CrystalSpec::rocksalt(sp[0], sp[1], lattice_or(p, 5.640)));
                 }});
    v.push_back({{"nacl-cracked", 25725, "rock-salt NaCl (a = 5.640 A) with a planar crack",
                  "  crack plane y = middle, from the x = 0 face to 0.6 Lx through all z; half opening\n"
                  "  1.0 A * sqrt(1 - (x/c)^2) (Griffith profile), decaying as exp(-|y - y0| / 4 A)."},
                 [](const SampleParams&) {
                   auto s = named<NaclCracked>("nacl-cracked", {"Na", "Cl"}, 1.1 * 5.640 / 2);
                   s->lattices.push_back({CrystalSpec::rocksalt("Na", "Cl", 5.640), false});
                   return std::unique_ptr<Sample>(std::move(s));
                 }});
    v.push_back({{"cu-line-defect", 173677, "fcc Cu (a = 3.615 A) with an edge dislocation along z",
                  "  Volterra edge dislocation, b = a[100] (a lattice vector), line along z through the\n"
                  "  middle, isotropic elastic field (Hirth & Lothe), Poisson ratio 0.34."},
                 [](const SampleParams&) {
                   auto s = named<CuLineDefect>("cu-line-defect", {"Cu"}, 1.1 * 3.615 / std::sqrt(2.0));
                   s->lattices.push_back({CrystalSpec::fcc("Cu", 3.615), false});
                   return std::unique_ptr<Sample>(std::move(s));
                 }});
    v.push_back({{"diamond-vacancy", 44982, "diamond C (a = 3.5668 A) with 1 % vacancies",
                  "  each site empty with probability 0.01 (hash of seed and site)."},
                 [](const SampleParams&) {
                   auto s = named<DiamondVacancy>("diamond-vacancy", {"C"}, 1.1 * 3.5668 * std::sqrt(3.0) / 4);
                   s->lattices.push_back({CrystalSpec::diamond("C", 3.5668), false});
                   s->tiles = true;
                   return std::unique_ptr<Sample>(std::move(s));
                 }});
    v.push_back({{"diamond-a-centers", 45005, "diamond C with A centres (substitutional N pairs)",
                  "  a first-sublattice site anchors a pair with probability 0.005; it and one of its\n"
                  "  four neighbours (chosen by hash) become N: about 0.5 % N."},
                 [](const SampleParams&) {
                   auto s = named<DiamondACenters>("diamond-a-centers", {"C", "N"}, 1.1 * 3.5668 * std::sqrt(3.0) / 4);
                   s->lattices.push_back({CrystalSpec::diamond("C", 3.5668), false});
                   return std::unique_ptr<Sample>(std::move(s));
                 }});
    v.push_back({{"graphite-slided", 66576, "AB graphite (a = 2.4612, c = 6.7079 A) with layers slid in plane",
                  "  orthohexagonal cell a x a*sqrt(3) x c (8 atoms); basal layers L/3 and L/3+1 slid\n"
                  "  0.6 A along x, layer 2L/3 slid 0.6 A along y. Truth cutoff 3.8 A includes the\n"
                  "  interlayer neighbours, so the layers next to a slid one count as displaced too."},
                 [](const SampleParams&) {
                   const double a = 2.4612, c = 6.7079;
                   auto s = named<GraphiteSlided>("graphite-slided", {"C"}, 3.8);
                   s->lattices.push_back({ortho("graphite C", a, a * std::sqrt(3.0), c,
                                                {{"C", {0, 0, 0}},
                                                 {"C", {0.5, 1.0 / 6, 0}},
                                                 {"C", {0.5, 0.5, 0}},
                                                 {"C", {0, 2.0 / 3, 0}},
                                                 {"C", {0.5, 1.0 / 6, 0.5}},
                                                 {"C", {0, 1.0 / 3, 0.5}},
                                                 {"C", {0, 2.0 / 3, 0.5}},
                                                 {"C", {0.5, 5.0 / 6, 0.5}}}),
                                          false});
                   return std::unique_ptr<Sample>(std::move(s));
                 }});
    v.push_back({{"pd-hydrogen", 137549, "fcc Pd (a = 3.89 A) absorbing interstitial H from the top face",
                  "  H in octahedral sites with occupancy 0.6 exp(-depth / (0.3 Lz)), depth from z = Lz."},
                 [](const SampleParams&) {
                   auto s = named<PdHydrogen>("pd-hydrogen", {"Pd", "H"}, 1.1 * 3.89 / std::sqrt(2.0));
                   s->lattices.push_back({CrystalSpec::fcc("Pd", 3.89), false});
                   s->lattices.push_back({ortho("octahedral sites", 3.89, 3.89, 3.89,
                                                {{"H", {0.5, 0, 0}}, {"H", {0, 0.5, 0}}, {"H", {0, 0, 0.5}},
                                                 {"H", {0.5, 0.5, 0.5}}}),
                                          true});
                   return std::unique_ptr<Sample>(std::move(s));
                 }});
    v.push_back({{"cacuo2-spiral", 199764, "CaCuO2 cylinder (a = 3.85, c = 3.18 A) with a spiral cavity",
                  "  infinite-layer P4/mmm: Cu (0,0,0), O (1/2,0,0) (0,1/2,0), Ca (1/2,1/2,1/2). Box\n"
                  "  1 : 1 : 1.5, cylinder radius 0.48 Lx along z; helical tube of radius 0.2 R around\n"
                  "  a helix of radius 0.5 R, two turns from 0.15 Lz to 0.85 Lz."},
                 [](const SampleParams&) {
                   auto s = named<Cacuo2Spiral>("cacuo2-spiral", {"Ca", "Cu", "O"}, 2.6);
                   s->aspect = {1, 1, 1.5};
                   s->square_xy = true;
                   s->lattices.push_back({ortho("infinite-layer CaCuO2", 3.85, 3.85, 3.18,
                                                {{"Cu", {0, 0, 0}},
                                                 {"O", {0.5, 0, 0}},
                                                 {"O", {0, 0.5, 0}},
                                                 {"Ca", {0.5, 0.5, 0.5}}}),
                                          false});
                   return std::unique_ptr<Sample>(std::move(s));
                 }});
    v.push_back({{"sponge", 534841, "Si network in SiO2 (spinodal-like), SiO overall",
                  "  Gaussian field of 32 plane waves of wavelength 60 A cut at its 70th percentile:\n"
                  "  30 vol% Si (diamond, a = 5.431 A) in ideal beta-cristobalite SiO2 (a = 7.16 A),\n"
                  "  0.8 A gap on each side of the interface; Si:O close to 1:1. Not one crystal,\n"
                  "  so no crystal spec; the truth lists the atoms at the Si/SiO2 interface."},
                 [](const SampleParams&) {
                   auto s = named<Sponge>("sponge", {"Si", "O"}, 2.6);
                   s->crystalline = false;
                   s->lattices.push_back({CrystalSpec::diamond("Si", 5.431), false});
                   s->lattices.push_back({cristobalite(7.16), false});
                   return std::unique_ptr<Sample>(std::move(s));
                 }});
    const char* qd =
        "  zinc-blende GaAs (a = 5.6533 A), box 1 : 1 : 0.6; wetting layer: the cation plane at\n"
        "  0.35 Lz, half In; lens: spherical cap on it, base radius 0.25 Lx, height 0.35 of that.\n"
        "  Strain: Eshelby sphere of the lens volume, mismatch (6.0583 - a)/a times the In\n"
        "  fraction, Poisson 0.31. Default is the full sample; the paper masked As and reduced\n"
        "  it (mvis import --mask As --reduce ...) to 86,338 (qdot) and 125,595 (qdot-alloy).";
    v.push_back({{"qdot", 1500000, "InAs lens quantum dot on a wetting layer in GaAs", qd},
                 [](const SampleParams&) { return make_qdot(1.0); }});
    v.push_back({{"qdot-alloy", 1500000, "the qdot with random 20 % In / 80 % Ga on the dot's cations", qd},
                 [](const SampleParams&) { return make_qdot(0.2); }});
    return v;
  }();
  return e;
}

}  // namespace
}  // namespace mvis::gen

namespace mvis {

double hash_uniform(uint64_t seed, uint64_t index, uint64_t stream) {
  const uint64_t x0 = seed ^ (stream * 0xD1B54A32D192ED03ULL);
  auto splitmix = [](uint64_t x) {
    x += 0x9E3779B97F4A7C15ULL;
    x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ULL;
    x = (x ^ (x >> 27)) * 0x94D049BB133111EBULL;
    return x ^ (x >> 31);
  };
  const uint64_t h = splitmix(splitmix(x0) + index);
  return static_cast<double>(h >> 11) * 0x1.0p-53;
}

}  // namespace mvis

namespace mvis::gen {

std::string defect_names(uint8_t mask) {
  static const char* names[] = {"displaced", "interstitial", "substitutional", "vacancy-neighbour", "surface"};
  std::string s;
  for (int b = 0; b < 5; ++b)
    if (mask & (1u << b)) {
      if (!s.empty()) s += ',';
      s += names[b];
    }
  return s;
}

int Sample::species_of(const SiteRef& r, const Vec3&) const {
  return species_index(lattices[static_cast<size_t>(r.l)].spec.basis[static_cast<size_t>(r.s)].species);
}

double Sample::bond_mismatch(const Vec3& p, const Vec3& q, int) const {
  return norm(displacement(q) - displacement(p));
}

double Sample::site_hash(const SiteRef& r, uint64_t stream) const {
  // 19 bits a cell index, 5 the basis site, 2 the lattice: unique below
  // 524288 cells per axis.
  const uint64_t key = ((((static_cast<uint64_t>(r.k) << 19 | static_cast<uint64_t>(r.j)) << 19 |
                          static_cast<uint64_t>(r.i))
                         << 5 | static_cast<uint64_t>(r.s))
                        << 2) |
                       static_cast<uint64_t>(r.l);
  return hash_uniform(seed, key, stream);
}

int Sample::species_index(const std::string& n) const {
  for (size_t i = 0; i < species.size(); ++i)
    if (species[i] == n) return static_cast<int>(i);
  throw InternalError(fmt::format("gen: sample {} has no species {}", name, n));
}

const std::vector<SampleInfo>& sample_catalogue() {
  static const std::vector<SampleInfo> c = [] {
    std::vector<SampleInfo> v;
    for (const auto& e : entries()) v.push_back(e.info);
    return v;
  }();
  return c;
}

const SampleInfo& sample_info(const std::string& name) {
  for (const auto& i : sample_catalogue())
    if (i.name == name) return i;
  std::string known;
  for (const auto& i : sample_catalogue()) known += (known.empty() ? "" : ", ") + i.name;
  throw UsageError(fmt::format("gen: unknown sample '{}' (known: {})", name, known));
}

std::unique_ptr<Sample> make_sample(const std::string& name, const SampleParams& params) {
  sample_info(name);  // the error for an unknown name
  for (const auto& e : entries())
    if (e.info.name == name) {
      const bool plain_kind = e.info.details.empty() || name == "random";
      if (!plain_kind && (params.lattice != 0 || !params.species.empty()))
        throw UsageError(fmt::format("gen: {} has fixed species and lattice constants; --lattice and --species are "
                                     "for random, fcc, bcc, diamond and rocksalt",
                                     name));
      auto s = e.make(params);
      s->name = name;
      return s;
    }
  throw InternalError("gen: catalogue lookup");
}

}  // namespace mvis::gen
