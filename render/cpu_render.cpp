#include "render/cpu_render.h"

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <climits>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <limits>
#include <optional>
#include <memory>
#include <mutex>
#include <span>
#include <sstream>
#include <string>

#include "io/defects.h"
#include "io/error.h"
#include "io/mesh.h"
#include "io/progress.h"
#include "io/store.h"
#include "render/cell_clip.h"
#include "render/composite.h"
#include "render/legend.h"
#include "render/mesh_choice.h"
#include "render/surface_source.h"
#include "render/vertex_source.h"
#include "render/transfer.h"
#include "stream/comm.h"
#include "stream/lru_cache.h"
#include "stream/visibility.h"

namespace mvis {

Camera scene_camera(const Scene& s, const Vec3& lo, const Vec3& hi) {
  const double aspect = double(s.width) / double(s.height);
  Camera c;
  if (s.eye) {
    c.eye = *s.eye;
    c.target = *s.target;
    c.up = *s.up;
    c.fov_deg = s.fov;
    c.orthographic = s.orthographic;
    const double dist = norm(c.target - c.eye);
    const double radius = 0.5 * norm(hi - lo);
    c.ortho_height = 2 * radius / s.zoom * std::max(1.0, 1.0 / aspect);
    c.near_plane = std::max(1e-6, (dist - radius) * 0.5);
    c.far_plane = dist + 2 * radius;
  } else {
    c = Camera::preset(s.view);
    c.fov_deg = s.fov;
    c.orthographic = s.orthographic;
    c.fit(lo, hi, aspect);
    if (s.zoom != 1) {
      if (c.orthographic)
        c.ortho_height /= s.zoom;
      else
        c.eye = c.target + (1.0 / s.zoom) * (c.eye - c.target);
    }
    if (s.azimuth != 0 || s.elevation != 0) c.orbit(s.azimuth, s.elevation);
  }
  if (!c.orthographic) {
    bool inside = true;
    for (int k = 0; k < 3; ++k) inside = inside && c.eye[k] > lo[k] && c.eye[k] < hi[k];
    if (inside)
      throw InputError(fmt::format("the camera ({:.4g}, {:.4g}, {:.4g}) is inside the sample's bounds; move it out "
                                   "(camera.eye, or a zoom below {:.3g})",
                                   c.eye[0], c.eye[1], c.eye[2], s.zoom));
  }
  return c;
}

namespace {

constexpr int kWork = 32;  ///< work tile edge, pixels
constexpr float kOpaque = 0.995f;

// ---------------------------------------------------------------- rays

/// Pixel (x, y) (integer index; its centre is at +0.5) -> ray o + t d,
/// both affine in x and y. For perspective d is not unit: t is view depth
/// and |d| converts it to distance.
struct Rays {
  Vec3 o0, ox, oy, d0, dx, dy;
  bool perspective = true;
  Vec3 origin(double x, double y) const { return o0 + x * ox + y * oy; }
  Vec3 dir(double x, double y) const { return d0 + x * dx + y * dy; }
};

Rays make_rays(const Camera& c, int w, int h) {
  const Vec3 f = c.forward();
  const Vec3 s = normalized(cross(f, c.up));
  const Vec3 u = cross(s, f);
  const double aspect = double(w) / double(h);
  Rays r;
  if (c.orthographic) {
    const double th = c.ortho_height / 2, tw = th * aspect;
    // o = eye + s tw (2 (x + .5) / w - 1) + u th (1 - 2 (y + .5) / h)
    r.o0 = c.eye + (tw * (1.0 / w - 1)) * s + (th * (1 - 1.0 / h)) * u;
    r.ox = (2 * tw / w) * s;
    r.oy = (-2 * th / h) * u;
    r.d0 = f;
    r.dx = r.dy = Vec3{0, 0, 0};
    r.perspective = false;
  } else {
    const double th = std::tan(c.fov_deg * 3.14159265358979323846 / 360), tw = th * aspect;
    r.o0 = c.eye;
    r.ox = r.oy = Vec3{0, 0, 0};
    r.d0 = f + (tw * (1.0 / w - 1)) * s + (th * (1 - 1.0 / h)) * u;
    r.dx = (2 * tw / w) * s;
    r.dy = (-2 * th / h) * u;
  }
  return r;
}

/// World point -> continuous pixel coordinates (pixel centres at +0.5)
/// and view depth; depth <= 0 behind the eye.
struct Projector {
  Vec3 eye, s, u, f;
  double kx, ky, w, h;
  bool ortho;
  explicit Projector(const Camera& c, int width, int height) {
    eye = c.eye;
    f = c.forward();
    s = normalized(cross(f, c.up));
    u = cross(s, f);
    w = width;
    h = height;
    ortho = c.orthographic;
    const double th = ortho ? c.ortho_height / 2 : std::tan(c.fov_deg * 3.14159265358979323846 / 360);
    ky = 1 / th;
    kx = 1 / (th * w / h);
  }
  Vec3 operator()(const Vec3& p) const {
    const Vec3 q = p - eye;
    const double z = dot(q, f), xs = dot(q, s), ys = dot(q, u);
    const double div = ortho ? 1.0 : z;
    return {(xs * kx / div + 1) * 0.5 * w, (1 - ys * ky / div) * 0.5 * h, z};
  }
};

/// Pixel index range covered by points with these projections (inclusive,
/// clamped to the image); false when empty.
struct PixelBox {
  int x0, y0, x1, y1;
};
bool pixel_box(const Vec3* proj, int n, int width, int height, PixelBox& b) {
  double xmin = 1e300, xmax = -1e300, ymin = 1e300, ymax = -1e300;
  bool behind = false, front = false;
  for (int i = 0; i < n; ++i) {
    if (proj[i][2] <= 1e-9) {
      behind = true;
      continue;
    }
    front = true;
    xmin = std::min(xmin, proj[i][0]);
    xmax = std::max(xmax, proj[i][0]);
    ymin = std::min(ymin, proj[i][1]);
    ymax = std::max(ymax, proj[i][1]);
  }
  if (!front) return false;
  if (behind) {  // straddles the eye plane: every pixel may see it
    b = {0, 0, width - 1, height - 1};
    return true;
  }
  b.x0 = std::max(0, int(std::ceil(xmin - 0.5)));
  b.x1 = std::min(width - 1, int(std::floor(xmax - 0.5)));
  b.y0 = std::max(0, int(std::ceil(ymin - 0.5)));
  b.y1 = std::min(height - 1, int(std::floor(ymax - 0.5)));
  return b.x0 <= b.x1 && b.y0 <= b.y1;
}

uint64_t mix64(uint64_t z) {
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}

/// The tie-break key of an image copy of a tet or triangle (the copy at
/// shift zero keeps the key of its atom ids).
uint64_t copy_key(uint64_t key, const ImageShift& n) {
  if (n == ImageShift{0, 0, 0}) return key;
  return mix64(key ^ (uint64_t(uint32_t(n[0] + 128)) | uint64_t(uint32_t(n[1] + 128)) << 16 |
                      uint64_t(uint32_t(n[2] + 128)) << 32));
}

/// Where the copies of item i start among the copies of n items (first[n]:
/// how many): one per image shift that meets a periodic cell (`shifts`
/// fills them for item i), one, unshifted, without a periodic cell.
template <class Shifts>
std::vector<uint64_t> copy_offsets(const CellClip& clip, size_t n, const Shifts& shifts) {
  std::vector<uint64_t> first(n + 1, 1);
  first[0] = 0;
  if (clip.active())
    tbb::parallel_for(tbb::blocked_range<size_t>(0, n, 4096), [&](const tbb::blocked_range<size_t>& rg) {
      std::vector<ImageShift> sh;
      for (size_t i = rg.begin(); i != rg.end(); ++i) {
        shifts(i, sh);
        first[i + 1] = sh.size();
      }
    });
  for (size_t i = 0; i < n; ++i) first[i + 1] += first[i];
  return first;
}

// ---------------------------------------------------------------- records

/// The bricks (visibility ranks, ascending) whose owned space a tet or
/// triangle's bounding box meets: one (the common case) is kept inline,
/// several in the band's list at `at`.
struct Owners {
  uint32_t first, n;  ///< (no initialisers: find_owners sets them; see TetRec)
  uint64_t at;
};

/// A tet set up for the camera: barycentric coordinate i along the ray of
/// pixel (x, y) is (A + Ax x + Ay y) + t (B + Bx x + By y).
struct TetRec {
  /// (the set-up writes every field it reads: nothing is written when the
  /// band's array grows - a value-initialised resize zeroed 336 bytes a
  /// record, serially, and touched every page)
  TetRec() {}
  double A[4], Ax[4], Ay[4], B[4], Bx[4], By[4];
  Rgba v[4];
  uint64_t key;
  PixelBox box;
  float sx[4], sy[4];  ///< projected vertices (pixel coordinates), for row spans
  bool spans;  ///< all vertices in front of the eye: sx, sy valid
  bool flat;   ///< its four vertex values are equal: constant all over it
  Owners owners;
};

/// The pixels of row y whose centres may lie in the projection of a tet:
/// the projection is the convex hull of the projected vertices, and its
/// section at a row is spanned by where the row crosses the six segments
/// between them. Widened by a thousandth of a pixel; the exact ray test
/// decides. False when the row misses.
bool row_span(const TetRec& t, int y, int& x0, int& x1) {
  const float yc = float(y) + 0.5f;
  float lo = std::numeric_limits<float>::infinity(), hi = -lo;
  for (int i = 0; i < 4; ++i)
    for (int j = i + 1; j < 4; ++j) {
      const float ya = t.sy[i] - yc, yb = t.sy[j] - yc;
      if (ya * yb > 0) continue;
      float x;
      if (ya == yb)
        x = t.sx[i];
      else
        x = t.sx[i] + (t.sx[j] - t.sx[i]) * (ya / (ya - yb));
      lo = std::min(lo, std::min(x, ya == yb ? t.sx[j] : x));
      hi = std::max(hi, std::max(x, ya == yb ? t.sx[j] : x));
    }
  if (!(lo <= hi)) return false;
  x0 = std::max(x0, int(std::ceil(lo - 0.5f - 1e-3f)));
  x1 = std::min(x1, int(std::floor(hi - 0.5f + 1e-3f)));
  return x0 <= x1;
}

/// A surface triangle (vertices in a canonical rotation that keeps its
/// outward orientation).
struct TriRec {
  Vec3 p[3];
  std::array<float, 3> n[3];  ///< vertex normals
  Vec3 face;                  ///< unit face normal
  uint64_t key;
  PixelBox box;
  Owners owners;
};

bool setup_tet(const Vec3 (&p)[4], const Rays& r, TetRec& t) {
  const Vec3 e1 = p[1] - p[0], e2 = p[2] - p[0], e3 = p[3] - p[0];
  const double det = dot(e1, cross(e2, e3));
  if (!(std::fabs(det) > 0)) return false;
  // rows of the inverse of [e1 e2 e3]: the gradients of barycentrics 1..3
  Vec3 m[4];
  m[1] = (1 / det) * cross(e2, e3);
  m[2] = (1 / det) * cross(e3, e1);
  m[3] = (1 / det) * cross(e1, e2);
  m[0] = -1.0 * (m[1] + m[2] + m[3]);
  double k[4];
  for (int i = 1; i < 4; ++i) k[i] = -dot(m[i], p[0]);
  k[0] = 1 - k[1] - k[2] - k[3];
  for (int i = 0; i < 4; ++i) {
    t.A[i] = dot(m[i], r.o0) + k[i];
    t.Ax[i] = dot(m[i], r.ox);
    t.Ay[i] = dot(m[i], r.oy);
    t.B[i] = dot(m[i], r.d0);
    t.Bx[i] = dot(m[i], r.dx);
    t.By[i] = dot(m[i], r.dy);
  }
  return true;
}

/// Ray-space 2-D edge test with a tie rule, so a ray through an edge or a
/// vertex shared by consistently oriented triangles hits exactly one of
/// them (XRAY counts surface crossings, so a double or missed hit would
/// flip entry and exit). Woop, Benthin and Wald's watertight test, in
/// double precision.
bool hit_triangle(const TriRec& tr, const Vec3& o, const Vec3& d, double& t, double (&bary)[3]) {
  int kz = 0;
  for (int k = 1; k < 3; ++k)
    if (std::fabs(d[k]) > std::fabs(d[kz])) kz = k;
  int kx = (kz + 1) % 3, ky = (kx + 1) % 3;
  if (d[kz] < 0) std::swap(kx, ky);
  const double sx = d[kx] / d[kz], sy = d[ky] / d[kz], sz = 1 / d[kz];
  double px[3], py[3], pz[3];
  for (int i = 0; i < 3; ++i) {
    const Vec3 a = tr.p[i] - o;
    px[i] = a[kx] - sx * a[kz];
    py[i] = a[ky] - sy * a[kz];
    pz[i] = sz * a[kz];
  }
  // edge function e_i: the edge opposite vertex i, from vertex i+1 to i+2
  double e[3];
  for (int i = 0; i < 3; ++i) {
    const int a = (i + 1) % 3, b = (i + 2) % 3;
    e[i] = px[b] * py[a] - py[b] * px[a];
  }
  const bool neg = e[0] < 0 || e[1] < 0 || e[2] < 0, pos = e[0] > 0 || e[1] > 0 || e[2] > 0;
  if (neg && pos) return false;
  const double det = e[0] + e[1] + e[2];
  if (det == 0) return false;
  // ties: an edge through the ray counts for the triangle on one side only
  // (top-left rule in ray space, oriented by the triangle's winding)
  for (int i = 0; i < 3; ++i) {
    if (e[i] != 0) continue;
    const int a = (i + 1) % 3, b = (i + 2) % 3;
    double ex = px[b] - px[a], ey = py[b] - py[a];
    if (det < 0) {
      ex = -ex;
      ey = -ey;
    }
    if (!(ey > 0 || (ey == 0 && ex < 0))) return false;
  }
  const double tt = (e[0] * pz[0] + e[1] * pz[1] + e[2] * pz[2]) / det;
  if (!(tt > 0)) return false;
  t = tt;
  for (int i = 0; i < 3; ++i) bary[i] = e[i] / det;
  return true;
}

// ---------------------------------------------------------------- fragments

struct Frag {
  float t0, t1;    ///< view depth (ray parameter) of entry and exit; t1 = t0 for a surface hit
  uint8_t kind;    ///< 0 surface, 1 volume (surface first at equal depth)
  uint8_t flat;    ///< a volume segment of a constant value (v0 = v1: its tet's flat)
  uint16_t pixel;  ///< index inside the work tile
  uint64_t key;
  Rgba v0, v1;     ///< values at entry and exit; a surface hit's shaded colour in v0
};

/// A run of constant-value volume segments is integrated once, over the
/// sum of their lengths (a homogeneous medium's emission and absorption
/// depend only on the path length in it, not on the gaps between the
/// pieces). The lengths are summed in fixed point, so the sum - and the
/// image - does not depend on the order they are added in: a pixel whose
/// segments are all of one constant value needs no depth sort at all.
constexpr double kRunUnit = 1.0 / (1 << 24);     ///< fixed-point unit of a run's length (view depth)
constexpr double kRunMaxPiece = double(1ull << 38);  ///< longer segments are not merged (no overflow)
inline uint64_t run_length(double len) { return uint64_t(len / kRunUnit + 0.5); }  // (len >= 0)

inline bool frag_less(const Frag& a, const Frag& b) {
  if (a.t0 != b.t0) return a.t0 < b.t0;
  if (a.kind != b.kind) return a.kind < b.kind;
  if (a.key != b.key) return a.key < b.key;
  return a.t1 < b.t1;
}

/// Emission-absorption over a segment of geometric length len along which
/// the colour (c[0..2]) and the extinction (c[3], 1/A) vary linearly from
/// c0 to c1. Split into pieces that each absorb under 10 %; in each, the
/// extinction at its midpoint (so the optical depth, the integral of a
/// linear extinction, is exact) and the closed-form integral of a linear
/// colour under that constant extinction.
inline double exp_neg_small(double x) {  // exp(-x) for 0 <= x <= 0.1, to 1e-9
  return 1 - x * (1 - x * (0.5 - x * (1.0 / 6 - x * (1.0 / 24 - x * (1.0 / 120 - x / 720)))));
}

/// Stops once trans falls to `stop` (early ray termination; the caller
/// scales it by what lies in front of this partial image).
inline void integrate(const Rgba& c0, const Rgba& c1, double len, double (&acc)[3], double& trans, double stop) {
  if (!(len > 0)) return;
  const double tau_max = std::max(c0[3], c1[3]);
  if (tau_max * len <= 0.1) {  // one piece (the common case)
    const double x = 0.5 * (double(c0[3]) + double(c1[3])) * len;
    if (!(x > 0)) return;
    const double e = exp_neg_small(x), alpha = 1 - e;
    const double g = x < 1e-4 ? x * (0.5 - x / 3) : alpha / x - e;
    for (int k = 0; k < 3; ++k) acc[k] += trans * (c0[k] * alpha + (c1[k] - c0[k]) * g);
    trans *= e;
    return;
  }
  const int pieces = std::min(int(std::ceil(tau_max * len / 0.1)), 256);
  const double l = len / pieces;
  for (int p = 0; p < pieces && trans > stop; ++p) {
    const double fa = double(p) / pieces, fb = double(p + 1) / pieces, fm = 0.5 * (fa + fb);
    const double x = (c0[3] + fm * (c1[3] - c0[3])) * l;
    if (!(x > 0)) continue;  // no extinction: no emission either
    const double e = pieces < 256 ? exp_neg_small(x) : std::exp(-x);  // x <= 0.1 unless capped
    const double alpha = 1 - e;
    // weight of the colour's slope: (1 - e) / x - e, ~ x / 2 for small x
    const double g = x < 1e-4 ? x * (0.5 - x / 3) : alpha / x - e;
    for (int k = 0; k < 3; ++k) {
      const double ca = c0[k] + fa * (c1[k] - c0[k]), cb = c0[k] + fb * (c1[k] - c0[k]);
      acc[k] += trans * (ca * alpha + (cb - ca) * g);
    }
    trans *= e;
  }
}

struct Shading {
  std::vector<Vec3> lights;  ///< unit, world, towards each light
  Rgb color;
  double opacity, ambient, diffuse, specular, shininess;
  bool smooth;
};

Rgba shade_normal(const Shading& sh, Vec3 n, const Vec3& d) {
  const Vec3 v = -1.0 * normalized(d);
  if (dot(n, v) < 0) n = -1.0 * n;  // two-sided: the side facing the eye
  double diffuse = 0, spec = 0;
  for (const Vec3& l : sh.lights) {
    const double ndl = std::max(0.0, dot(n, l));
    const Vec3 refl = 2 * dot(n, l) * n - l;
    diffuse += ndl;
    spec += ndl > 0 ? std::pow(std::max(0.0, dot(refl, v)), sh.shininess) : 0;
  }
  Rgba c;
  for (int k = 0; k < 3; ++k)
    c[size_t(k)] = float(std::min(1.0, sh.color[size_t(k)] * (sh.ambient + sh.diffuse * diffuse) + sh.specular * spec));
  c[3] = float(sh.opacity);
  return c;
}

Rgba shade(const Shading& sh, const TriRec& tr, const double (&bary)[3], const Vec3& d) {
  Vec3 n = tr.face;
  if (sh.smooth) {
    Vec3 s{0, 0, 0};
    for (int i = 0; i < 3; ++i) s = s + bary[i] * Vec3{tr.n[i][0], tr.n[i][1], tr.n[i][2]};
    if (norm(s) > 0) n = normalized(s);
  }
  return shade_normal(sh, n, d);
}

/// The part of a ray the cut planes keep: [lo, hi] (empty when lo > hi),
/// and which plane bounds each end (-1: none).
struct Kept {
  double lo = 0, hi = std::numeric_limits<double>::infinity();
  int lo_plane = -1, hi_plane = -1;
};
Kept kept_interval(const std::vector<CutPlane>& cuts, const Vec3& o, const Vec3& d) {
  Kept k;
  for (size_t i = 0; i < cuts.size(); ++i) {
    const double nd = dot(cuts[i].normal, d), c = dot(cuts[i].normal, cuts[i].point - o);
    if (nd > 0) {
      if (c / nd < k.hi) {
        k.hi = c / nd;
        k.hi_plane = int(i);
      }
    } else if (nd < 0) {
      if (c / nd > k.lo) {
        k.lo = c / nd;
        k.lo_plane = int(i);
      }
    } else if (c < 0) {
      k.lo = 1;
      k.hi = 0;
    }
  }
  return k;
}

// ---------------------------------------------------------------- the renderer


struct BrickView {
  size_t brick;
  PixelBox box;
  uint64_t tets, tris;
  std::vector<uint32_t> dests;  ///< visibility ranks of the owned spaces its tets and triangles may reach
};

/// A pixel's ray as the bricks are composited front to back.
struct RayState {
  PartialPixel acc;           ///< the bricks so far, over one another
  bool capped = false;        ///< the front cut face is drawn
  bool done = false;          ///< the far cut face is drawn: nothing behind counts
  bool inside = false;        ///< XRAY: an odd number of surface crossings so far
  double t_in = 0, len = 0;   ///< XRAY: where the open crossing entered; path length so far
};

/// A thread's working memory for render_tile, kept from tile to tile.
struct TileScratch {
  std::vector<Frag> frags, sorted;
  std::vector<uint32_t> counts;
  std::vector<uint64_t> keys;
  std::vector<uint32_t> order;
  std::vector<RayState> rays;  ///< the tile's pixels' rays
  std::vector<Kept> kept;
  std::vector<double> cell;     ///< (periodic cell) each ray's parameters inside it
  std::vector<uint32_t> at;
  uint64_t n = 0;  ///< fragments of the last tile
};

/// A tet in canonical vertex order (by atom id) at its positions, with
/// its vertex values: what does not depend on the camera. A periodic
/// mesh: one per copy of a tet (each whole-cell shift that meets the
/// cell), at the shifted positions, keyed by copy_key.
struct TetGeom {
  Vec3 p[4];
  Rgba v[4];
  uint64_t key;
};
constexpr uint64_t kTetChunk = 1 << 18;  ///< tets read (and kept) at a time
constexpr size_t kSetupPart = 1 << 15;   ///< records set up at a time (the scratch: ~12 MB)

/// A chunk of a brick's tets. `drawn`: where the colouring makes some
/// tets fully transparent, the others' indices (the empty-space skip: a
/// tet of zero extinction everywhere adds nothing to a ray; a chunk of
/// such tets, e.g. a brick of perfect crystal coloured by a defect channel
/// whose map is clear at zero, is set up not at all).
struct GeomPool;
struct BrickTets {
  std::vector<TetGeom> tets;
  bool any_clear = false;
  std::vector<uint32_t> drawn;  ///< (any_clear only)
  GeomPool* pool = nullptr;     ///< where `tets` goes back to
  ~BrickTets();
  static uint64_t bytes(const BrickTets& b) {
    return b.tets.size() * sizeof(TetGeom) + b.drawn.size() * sizeof(uint32_t) + 64;
  }
};

/// The arrays of chunks the cache let go, for the next chunks read: a
/// chunk's 44 MB array is above malloc's mmap threshold, so a fresh one
/// came from the kernel at every read, page by page (a frame of 1M atoms
/// in five bands faulted in ~5 GB: a fifth of its CPU time). Keeps two.
struct GeomPool {
  std::mutex mu;
  std::vector<std::vector<TetGeom>> free;
  std::vector<TetGeom> take() {
    std::lock_guard<std::mutex> lock(mu);
    if (free.empty()) return {};
    std::vector<TetGeom> v = std::move(free.back());
    free.pop_back();
    return v;
  }
  void give(std::vector<TetGeom>&& v) {
    std::lock_guard<std::mutex> lock(mu);
    if (free.size() < 2 && v.capacity() > 0) free.push_back(std::move(v));
  }
};
BrickTets::~BrickTets() {
  if (pool) pool->give(std::move(tets));
}

/// MVIS_CHAIN_TRACE=PREFIX (bench/mpi_bench.sh): each rank writes
/// PREFIX.rankN, one line per step of the frame, "KIND BAND ROW CPU": the
/// calling thread's CPU seconds since the step before. KIND: P the frame's
/// set-up (before the ranks meet), S a band part's set-up, D a row group
/// drawn (after its rays came from the rank in front; before they go on),
/// W a band written. With --threads 1 that is all of a rank's work, and
/// bench/mpi_chain.py replays the steps on free cores by the chain's rules.
class ChainTrace {
 public:
  explicit ChainTrace(int rank) {
    const char* p = std::getenv("MVIS_CHAIN_TRACE");
    if (p && *p) path_ = fmt::format("{}.rank{}", p, rank);
    last_ = now();
  }
  ~ChainTrace() {
    if (path_.empty()) return;
    if (std::FILE* f = std::fopen(path_.c_str(), "a")) {
      std::fputs(text_.c_str(), f);
      std::fclose(f);
    }
  }
  void mark(const char* kind, int band, int row) {
    if (path_.empty()) return;
    const double t = now();
    text_ += fmt::format("{} {} {} {:.6f}\n", kind, band, row, t - last_);
    last_ = t;
  }

 private:
  static double now() {
    timespec ts{};
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    return double(ts.tv_sec) + 1e-9 * double(ts.tv_nsec);
  }
  std::string path_, text_;
  double last_ = 0;
};

class Renderer {
 public:
  /// The colouring is the scene's; frames may change its camera and size.
  Renderer(const Store& store, const Scene& scene, uint64_t mem)
      : store_(store),
        scene_(scene),
        mesh_(store, scene_mesh_kind(store, scene)),
        clip_(mesh_.has_images() ? store.meta().box : Box()),
        mem_(mem),
        pool_(std::make_unique<GeomPool>()),
        geom_(mem / 8) {}

  RenderReport run(const Scene& view, const RowSink& sink, const FloatRowSink* fsink);

 private:
  /// The colouring, on the first frame; under mpirun with a range to
  /// scan, only this rank's share of it (range_share_), the colour map
  /// then made by finish_colour from every rank's share.
  void prepare_colour();
  void finish_colour(const std::pair<double, double>* range);
  void prepare_view();
  /// Tets [at, at + count) of brick b (at: a multiple of kTetChunk), read
  /// and looked up once and kept across bands and frames while they fit a
  /// eighth of --mem: a chunk at a time, so a miss costs no more memory
  /// than reading the chunk did.
  /// `dests` (under mpirun, a brick not wholly this rank's): only the tets
  /// that may reach this rank's space, found among those owners.
  std::shared_ptr<const BrickTets> brick_tets(size_t b, uint64_t at, uint64_t count,
                                              const std::vector<uint32_t>* dests = nullptr);
  static uint64_t chunk_key(size_t b, uint64_t at) { return uint64_t(b) << 24 | (at / kTetChunk); }
  /// The vertex data of every brick whose atoms `rows` use (held while
  /// they are in use), loaded in brick order; `index` maps a brick to its
  /// place in `held`.
  template <class Rows>
  void hold(const Rows& rows, std::vector<std::shared_ptr<const BrickVerts>>& held, std::vector<size_t>& index);
  LegendSpec legend_spec() const;
  /// False when the band's set-up outgrew half of --mem (it is then
  /// cleared; the caller halves the band, then its columns).
  /// Columns [x0, x1) of the rows (x0 a multiple of kWork): a band whose
  /// full width does not fit even one work tile high is set up in column
  /// parts. A single work tile always completes.
  bool setup_band(int y0, int y1, int x0 = 0, int x1 = INT_MAX);
  /// One work tile of the set-up rows: its fragments gathered, sorted per
  /// pixel and integrated into `band` (rows band_y0 ...), or, on a rank
  /// with a rank behind it, into ray_out_; `s` is the calling thread's
  /// reusable memory.
  void render_tile(int tx, int y0, int y1, std::vector<uint8_t>& band, int band_y0, TileScratch& s) const;
  /// A brick's sorted fragments of one pixel into its partial pixel `part`;
  /// `stop`: the transmittance at which the whole ray counts as opaque.
  void composite_volume(const std::vector<Frag>& f, size_t a, size_t b, double scale, const Kept& kept,
                        const Vec3& d, PartialPixel& part, double stop, RayState& ray) const;
  void volume_piece(const Rgba& v0, const Rgba& v1, double len, double (&acc)[3], double& trans, double stop) const;
  /// The tet's extinction is zero all over it under the colouring (the
  /// bounds of its vertex values widened for the rounding of the
  /// barycentric interpolation).
  bool clear_tet(const TetGeom& g) const;
  /// Whether a fragment at ray parameter t of pixel (x, y) belongs to the
  /// brick of visibility rank `rank` (it begins in that brick's space).
  bool owns(const Owners& o, uint32_t rank, int x, int y, double t) const {
    if (o.n == 1) return o.first == rank;
    return span_owner(rays_.origin(x, y), rays_.dir(x, y), space_, &owners_[o.at], o.n, t) == rank;
  }
  /// The owners of a box (the bricks whose space it meets), looked for
  /// among `dests` first and, should rounding or a periodic image put it
  /// outside them all, among every brick.
  void find_owners(const Vec3& lo, const Vec3& hi, const std::vector<uint32_t>& dests, Owners& o,
                   std::vector<uint32_t>* list) const;
  /// This rank draws the bricks of visibility rank r.
  bool mine(uint32_t r) const { return r >= vis_lo_ && r < vis_hi_; }

  const Store& store_;
  Scene scene_;
  MeshReader mesh_;
  /// A periodic mesh: every tet and triangle drawn at each translate that
  /// meets the cell, clipped to it; XRAY then sums the tets' chords.
  CellClip clip_;
  uint64_t mem_;
  bool coloured_ = false;  ///< prepare_colour ran
  std::optional<std::pair<double, double>> range_share_;  ///< this rank's share of the value range
  std::unique_ptr<GeomPool> pool_;      ///< (before geom_: outlives what it holds)
  LruCache<uint64_t, BrickTets> geom_;  ///< by chunk_key
  uint64_t run_tag_ = 0;  ///< under mpirun: the bricks of this rank's run, for which geom_ holds tets
  bool xray_ = false, colormap_ = false;
  /// the colouring makes some values fully transparent (set by prepare_colour)
  bool may_clear_ = false;
  Channel channel_;
  std::unique_ptr<VertexSource> verts_;
  /// The density surface, drawn instead of the alpha one where prep made it (not by XRAY)
  std::unique_ptr<DensitySurfaceSource> dens_;
  std::unique_ptr<ColorMap> cmap_;
  Camera cam_;
  Rays rays_;
  std::unique_ptr<Projector> proj_;
  Shading shading_{};
  double xray_max_ = 0;
  std::vector<Vec3> cut_normal_;  ///< unit
  const FloatRowSink* fsink_ = nullptr;  ///< --exr
  mutable std::vector<float> fband_, zband_;  ///< the band's float colour and depth (--exr)
  std::vector<BrickView> bricks_;
  std::vector<Bounds3> space_;     ///< owned space of each brick, by visibility rank
  std::vector<uint32_t> owners_;   ///< the band's owner lists of tets and triangles with several
  double owner_eps_ = 0;           ///< slack of the owner test, so rounding never drops a brick
  // the band being made
  std::vector<TetRec> tets_;
  std::vector<TriRec> tris_;
  /// setup_band's records of a chunk of tets or a brick's triangles, with
  /// their boxes and whether kept: reused across chunks and bands, freed
  /// at the end of a frame
  std::vector<TetRec> tet_scratch_;
  std::vector<TriRec> tri_scratch_;
  std::vector<Bounds3> box_scratch_;
  std::vector<uint8_t> ok_scratch_;
  std::vector<uint32_t> pending_scratch_;
  /// per work tile of the band: (rank << 33 | triangle << 32 | index), by
  /// rank; tile i's are tile_items_[tile_first_[i] .. tile_first_[i + 1]),
  /// one array counted before it is filled, so the band's set-up knows its
  /// bytes (per-tile vectors grew by doubling, outside the budget)
  std::vector<uint64_t> tile_items_;
  std::vector<uint64_t> tile_first_;
  int tiles_x_ = 0;
  int setup_y0_ = 0;  ///< the first row set up (tile_items_ start there)
  bool backwards_ = false;  ///< the last set-up went through the bricks backwards
  // Sort-last over the ranks of an mpirun job: the visibility order is cut
  // into one contiguous run per rank (by the tets and triangles of its
  // bricks), the front run on the last rank. The rays pass along the
  // chain front to back, rank size-1 to rank 0, a row of work tiles at a
  // time, as the RayState a single process carries from brick to brick,
  // so every rank continues exactly where the bricks in front of it left
  // each ray (early termination, cut faces and XRAY parity included) and
  // rank 0 makes the pixels: the same operations in the same order as one
  // process. A rank posts each row's rays and goes on (non-blocking
  // sends): the queue in flight is the rows of its last two bands, so a
  // rank whose bricks cover other rows than those of the rank behind it
  // runs up to two bands ahead instead of waiting for it row by row.
  uint32_t vis_lo_ = 0, vis_hi_ = UINT32_MAX;
  int from_ = -1, to_ = -1;  ///< the ranks in front of and behind this one (-1: none)
  std::vector<RayState> ray_in_;  ///< the band's rays (row-major) as `from_` left them
  /// ... and as this rank leaves them, for `to_`: two bands' buffers, used
  /// in turn; each stays in place until its band's last post is sent
  std::vector<RayState> ray_buf_[2];
  uint64_t buf_sent_[2] = {0, 0};  ///< the ticket of the last post from each buffer
  RayState* ray_out_ = nullptr;    ///< the band's buffer
  RenderReport report_;
};

void Renderer::prepare_colour() {
  const StoreMeta& m = store_.meta();
  xray_ = scene_.mode == RenderMode::Xray;
  if (m.atoms == 0) throw InputError(fmt::format("{}: the store has no atoms", store_.path()));
  DefectInfo di;
  const bool have_defects = read_defect_info(store_, di);
  if (!xray_) {
    channel_ = resolve_channel(store_, scene_.color_by, have_defects);
    colormap_ = channel_.kind != Channel::DefectFormula;
  } else {
    channel_.kind = Channel::Species;  // unused values; cheapest to load
    channel_.name = "path length";
  }
  verts_ = std::make_unique<VertexSource>(store_, &mesh_, scene_, channel_, std::max<uint64_t>(mem_ / 8, 16u << 20));
  if (!xray_ && scene_.surface) dens_ = DensitySurfaceSource::open(store_);
  // under mpirun each rank scans its share of the bricks for the value
  // range, and `finish_colour` joins the shares
  range_share_ = {};
  if (colormap_ && colormap_scans_values(scene_, *verts_, channel_) && world().size() > 1) {
    std::vector<double> atoms;
    for (const BrickInfo& b : store_.bricks()) atoms.push_back(double(b.count));
    const auto [b0, b1] = rank_bricks(atoms, world().rank(), world().size());
    range_share_ = channel_value_range(*verts_, b0, b1);
    return;
  }
  if (colormap_) finish_colour(nullptr);
  // Which tets are clear is fixed by the colouring, so a chunk's list is
  // made once with its tets. The defect formula is clear where its
  // opacity is: the base colour's opacity 0 (the crystal unseen) at least.
  if (!colormap_) may_clear_ = !xray_ && (scene_.density == 0 || scene_.base_color[3] == 0);
}

void Renderer::finish_colour(const std::pair<double, double>* range) {
  cmap_ = std::make_unique<ColorMap>(channel_colormap(scene_, *verts_, store_.bricks().size(), channel_, range));
  may_clear_ = !xray_ && (scene_.density == 0 || cmap_->has_clear());
}

bool Renderer::clear_tet(const TetGeom& g) const {
  if (scene_.density == 0) return true;
  if (!colormap_) return g.v[0][3] == 0 && g.v[1][3] == 0 && g.v[2][3] == 0 && g.v[3][3] == 0;
  double lo = g.v[0][0], hi = lo;
  for (int k = 1; k < 4; ++k) {
    lo = std::min<double>(lo, g.v[k][0]);
    hi = std::max<double>(hi, g.v[k][0]);
  }
  // the interpolated value stays within this margin of the vertices' bounds
  const double m = cmap_->rounding_margin(lo, hi);
  return std::isfinite(lo) && std::isfinite(hi) && cmap_->clear(lo - m, hi + m);
}

void Renderer::prepare_view() {
  const StoreMeta& m = store_.meta();
  report_ = RenderReport{};
  report_.mesh = mesh_.kind() == MeshKind::Simplified ? "simplified" : "full";
  report_.channel = xray_ ? "path length (A)" : (colormap_ ? channel_.name : "defects (positional, extra, vacancy)");
  if (cmap_) {
    report_.range_lo = cmap_->lo();
    report_.range_hi = cmap_->hi();
  }
  shading_.lights.clear();
  cut_normal_.clear();
  bricks_.clear();
  space_.clear();
  Bounds3 drawn = render_bounds(m);
  // the density surface lies a little outside the atoms
  Bounds3 atoms = m.bounds;
  if (dens_)
    for (Bounds3* b : {&atoms, &drawn}) {
      b->extend(dens_->bounds().lo);
      b->extend(dens_->bounds().hi);
    }
  cam_ = scene_camera(scene_, drawn.lo, drawn.hi);
  rays_ = make_rays(cam_, scene_.width, scene_.height);
  proj_ = std::make_unique<Projector>(cam_, scene_.width, scene_.height);
  const Vec3 f = cam_.forward(), s = normalized(cross(f, cam_.up)), u = cross(s, f);
  for (const Vec3& l : scene_.lights) shading_.lights.push_back(normalized(l[0] * s + l[1] * u - l[2] * f));
  shading_.color = scene_.surface_color;
  shading_.opacity = scene_.surface_opacity;
  shading_.ambient = scene_.ambient;
  shading_.diffuse = scene_.diffuse;
  shading_.specular = scene_.specular;
  shading_.shininess = scene_.shininess;
  shading_.smooth = scene_.smooth;
  xray_max_ = scene_.xray_max > 0 ? scene_.xray_max : norm(drawn.hi - drawn.lo);
  for (const auto& c : scene_.cuts) cut_normal_.push_back(normalized(c.normal));

  // Each brick's screen footprint: its region grown by the mesh halo (a
  // brick's tets and triangles use atoms within the halo of it), cut to
  // the atoms' bounds; a periodic brick's copies may land anywhere in the
  // cell.
  const double halo = mesh_.info().halo > 0 ? mesh_.info().halo : norm(m.bounds.hi - m.bounds.lo);
  // sort-last: every brick owns a part of space, composited nearest first
  // (stream/visibility.h, render/composite.h)
  const auto order = visibility_order(store_.bricks(), view_point(cam_));
  std::vector<size_t> rank(store_.bricks().size());
  for (size_t i = 0; i < order.size(); ++i) rank[order[i]] = i;
  {
    const auto owned = owned_space(store_.bricks());
    for (size_t i : order) space_.push_back(owned[i]);
  }
  owner_eps_ = 1e-9 * std::max(1.0, norm(m.bounds.hi - m.bounds.lo));
  const auto& toff = mesh_.tet_brick_count();
  const auto& soff = mesh_.triangle_brick_count();
  bool any = false;
  for (size_t b = 0; b < store_.bricks().size(); ++b) {
    const BrickInfo& bi = store_.bricks()[b];
    if (bi.count == 0) continue;
    Vec3 lo, hi;
    for (int k = 0; k < 3; ++k) {
      lo[k] = clip_.active() ? drawn.lo[k] : std::max(atoms.lo[k], std::min(bi.atoms.lo[k], bi.region.lo[k]) - halo);
      hi[k] = clip_.active() ? drawn.hi[k] : std::min(atoms.hi[k], std::max(bi.atoms.hi[k], bi.region.hi[k]) + halo);
    }
    Vec3 corners[8];
    for (int c = 0; c < 8; ++c)
      corners[c] = (*proj_)({c & 1 ? hi[0] : lo[0], c & 2 ? hi[1] : lo[1], c & 4 ? hi[2] : lo[2]});
    BrickView v{b, {}, b < toff.size() ? toff[b] : 0, dens_ ? dens_->count(b) : b < soff.size() ? soff[b] : 0, {}};
    if (!pixel_box(corners, 8, scene_.width, scene_.height, v.box)) continue;
    Owners all{};
    find_owners(lo, hi, {}, all, &v.dests);
    any = true;
    bricks_.push_back(v);
  }
  if (!any)
    throw InputError(fmt::format("{}: the sample is outside the view (camera {}); check camera.eye/target or the "
                                 "zoom",
                                 store_.path(), scene_.eye ? "as given" : scene_.view));
  // set up the bricks whose tets are kept first (so a frame evicts only
  // what it has no room for, whatever the order of the last one), then
  // nearest first (keeps the vertex cache on the near bricks); the image
  // does not depend on this order
  std::sort(bricks_.begin(), bricks_.end(), [&](const BrickView& a, const BrickView& b) {
    const bool ka = geom_.contains(chunk_key(a.brick, 0)), kb = geom_.contains(chunk_key(b.brick, 0));
    return ka != kb ? ka : rank[a.brick] < rank[b.brick];
  });
  // under mpirun: this rank's run of the visibility order, cut by the tets
  // and triangles of the bricks in view, the front run on the last rank
  const Comm& c = world();
  vis_lo_ = 0;
  vis_hi_ = UINT32_MAX;
  from_ = to_ = -1;
  if (c.size() > 1) {
    std::vector<double> cost(space_.size(), 0.0);
    for (const BrickView& v : bricks_) cost[rank[v.brick]] = double(v.tets + v.tris) + 1;
    const int P = c.size(), r = c.rank();
    const auto [lo, hi] = rank_bricks(cost, P - 1 - r, P);
    vis_lo_ = uint32_t(lo);
    vis_hi_ = uint32_t(hi);
    from_ = r + 1 < P ? r + 1 : -1;
    to_ = r - 1;
    // the tets kept of a brick not wholly this rank's depend on the bricks
    // of its run: another run (another view) loads them again
    std::vector<size_t> run(order.begin() + std::ptrdiff_t(lo), order.begin() + std::ptrdiff_t(hi));
    std::sort(run.begin(), run.end());
    uint64_t tag = 0x51ed270b27a3c8f1ULL ^ run.size();
    for (size_t b : run) tag = mix64(tag ^ uint64_t(b));
    if (tag != run_tag_) geom_.clear();
    run_tag_ = tag;
  }
}

void Renderer::find_owners(const Vec3& lo, const Vec3& hi, const std::vector<uint32_t>& dests, Owners& o,
                           std::vector<uint32_t>* list) const {
  auto meets = [&](uint32_t r) {
    const Bounds3& s = space_[r];
    for (size_t k = 0; k < 3; ++k)
      if (!(s.lo[k] <= hi[k] + owner_eps_ && s.hi[k] >= lo[k] - owner_eps_)) return false;
    return true;
  };
  o.n = 0;
  auto look = [&](uint32_t r) {
    if (!meets(r)) return;
    if (o.n++ == 0) o.first = r;
    if (list) list->push_back(r);
  };
  for (uint32_t r : dests) look(r);
  if (o.n == 0)
    for (uint32_t r = 0; r < uint32_t(space_.size()); ++r) look(r);
}

LegendSpec Renderer::legend_spec() const {
  LegendSpec l;
  if (xray_) {
    l.bar = {scene_.background, scene_.xray_color};
    l.lo_label = "0 A";
    if (scene_.xray_map == XrayMap::Linear) {
      l.title = "XRAY: path length through the sample";
      l.hi_label = legend_number(xray_max_) + " A";
    } else {
      l.title = fmt::format("XRAY: 1 - exp(-{} L)", legend_number(scene_.xray_mu));
      l.hi_label = legend_number(std::log(100.0) / scene_.xray_mu) + " A (99%)";
    }
    return l;
  }
  return colormap_ ? channel_legend(store_, scene_, channel_, *cmap_) : defect_legend(scene_);
}

template <class Rows>
void Renderer::hold(const Rows& rows, std::vector<std::shared_ptr<const BrickVerts>>& held,
                    std::vector<size_t>& index) {
  held.clear();
  index.assign(store_.bricks().size(), SIZE_MAX);
  for (const auto& row : rows)
    for (int64_t r : row) {
      const size_t k = verts_->brick_of(uint64_t(r));
      if (index[k] == SIZE_MAX) {
        index[k] = held.size();
        held.push_back(nullptr);
      }
    }
  // load in brick order (deterministic I/O), in parallel
  std::vector<size_t> need;
  for (size_t k = 0; k < index.size(); ++k)
    if (index[k] != SIZE_MAX) need.push_back(k);
  tbb::parallel_for(size_t(0), need.size(), [&](size_t j) { held[index[need[j]]] = verts_->get(need[j]); });
}

std::shared_ptr<const BrickTets> Renderer::brick_tets(size_t b, uint64_t at, uint64_t n,
                                                      const std::vector<uint32_t>* dests) {
  return geom_.get(
      chunk_key(b, at),
      [&] {
        auto out = std::make_shared<BrickTets>();
        // a periodic cell: each vertex sits at its atom plus its image shift
        const bool images = mesh_.has_images();
        const Box& cell = store_.meta().box;
        std::vector<std::array<int64_t, 4>> rows;
        std::vector<TetImages> imgs;
        std::vector<std::shared_ptr<const BrickVerts>> held;
        std::vector<size_t> index;
        mesh_.tets(mesh_.tet_brick_offset()[b] + at, n, rows);
        if (images) mesh_.tet_images(mesh_.tet_brick_offset()[b] + at, n, imgs);
        hold(rows, held, index);
        // tet i in canonical vertex order (by atom id) at its stored image
        // position, with its values and the key of its ids
        auto place = [&](size_t i, TetGeom& g) {
          std::array<std::pair<int64_t, int64_t>, 4> v;  // (id, vertex)
          std::array<const BrickVerts*, 4> src;
          std::array<size_t, 4> idx;
          for (size_t k = 0; k < 4; ++k) {
            const uint64_t row = uint64_t(rows[i][k]);
            src[k] = held[index[verts_->brick_of(row)]].get();
            idx[k] = size_t(row - src[k]->first);
            v[k] = {src[k]->id[idx[k]], int64_t(k)};
          }
          std::sort(v.begin(), v.end());
          uint64_t key = 0x9e3779b97f4a7c15ULL;
          for (size_t k = 0; k < 4; ++k) {
            const size_t o = size_t(v[k].second);
            g.p[k] = src[o]->pos[idx[o]];
            if (images) g.p[k] = g.p[k] + image_offset(cell, image_of(imgs[i], o));
            g.v[k] = src[o]->value[idx[o]];
            key = mix64(key ^ uint64_t(v[k].first));
          }
          g.key = key;
        };
        // under mpirun, a brick whose tets reach other ranks' space as well
        // as this one's: only the tets whose box meets this rank's space
        // (the owner test setup_band makes, so it would drop the others),
        // before they are placed, coloured and kept
        std::vector<uint32_t> kept;
        if (dests) {
          std::vector<uint8_t> keep(n, 0);
          tbb::parallel_for(tbb::blocked_range<size_t>(0, n, 4096), [&](const tbb::blocked_range<size_t>& rg) {
            std::vector<uint32_t> list;
            for (size_t i = rg.begin(); i != rg.end(); ++i) {
              Bounds3 box;
              for (size_t k = 0; k < 4; ++k) {
                const uint64_t row = uint64_t(rows[i][k]);
                const BrickVerts* src = held[index[verts_->brick_of(row)]].get();
                Vec3 p = src->pos[size_t(row - src->first)];
                if (images) p = p + image_offset(cell, image_of(imgs[i], k));
                box.extend(p);
              }
              Owners o{};
              list.clear();
              find_owners(box.lo, box.hi, *dests, o, &list);
              keep[i] = std::any_of(list.begin(), list.end(), [&](uint32_t r) { return mine(r); });
            }
          });
          for (size_t i = 0; i < n; ++i)
            if (keep[i]) kept.push_back(uint32_t(i));
        }
        const size_t m = dests ? kept.size() : size_t(n);
        auto tet_of = [&](size_t j) { return dests ? size_t(kept[j]) : j; };
        // the copies of tet j: first[j] .. first[j + 1] (one per shift that
        // meets the cell; one, unshifted, when the cell is not periodic)
        const std::vector<uint64_t> first = copy_offsets(clip_, m, [&](size_t j, std::vector<ImageShift>& sh) {
          TetGeom g;
          place(tet_of(j), g);
          clip_.shifts(g.p, 4, sh);
        });
        out->tets = pool_->take();
        out->pool = pool_.get();
        out->tets.resize(first[m]);
        tbb::parallel_for(tbb::blocked_range<size_t>(0, m, 4096), [&](const tbb::blocked_range<size_t>& rg) {
          std::vector<ImageShift> sh{{0, 0, 0}};
          for (size_t i = rg.begin(); i != rg.end(); ++i) {
            TetGeom at_image;
            place(tet_of(i), at_image);
            if (clip_.active()) clip_.shifts(at_image.p, 4, sh);
            for (size_t c = 0; c < sh.size(); ++c) {
              TetGeom& g = out->tets[first[i] + c];
              g = at_image;
              const Vec3 off = image_offset(cell, sh[c]);
              for (size_t k = 0; k < 4; ++k) g.p[k] = at_image.p[k] + off;
              g.key = copy_key(at_image.key, sh[c]);
            }
          }
        });
        if (may_clear_) {
          std::vector<uint8_t> clear(out->tets.size());
          tbb::parallel_for(tbb::blocked_range<size_t>(0, out->tets.size(), 4096),
                            [&](const tbb::blocked_range<size_t>& rg) {
                              for (size_t i = rg.begin(); i != rg.end(); ++i) clear[i] = clear_tet(out->tets[i]);
                            });
          for (size_t i = 0; i < clear.size(); ++i)
            if (!clear[i]) out->drawn.push_back(uint32_t(i));
          out->any_clear = out->drawn.size() < out->tets.size();
          if (!out->any_clear) out->drawn = {};
        }
        return std::shared_ptr<const BrickTets>(std::move(out));
      },
      BrickTets::bytes);
}

bool Renderer::setup_band(int y0, int y1, int x0, int x1) {
  x1 = std::min(x1, scene_.width);
  // The band's set-up - its records, their work-tile entries and owner
  // lists - is held to half of --mem, counted before anything is added,
  // so a band that outgrows it fails before it allocates past it (a
  // vector grown by doubling beyond it held the old and the new copy:
  // 2.8 GiB under --mem 2G). A single work tile always completes.
  const bool may_fail = y1 - y0 > kWork || x1 - x0 > kWork;
  const double budget = double(mem_) / 2;
  uint64_t items = 0;  // work-tile entries so far
  std::vector<uint32_t>& pending = pending_scratch_;  // a part's records binned, copied into tets_ after it
  pending.clear();
  auto bytes = [&](uint64_t more_tets, uint64_t more_tris, uint64_t more_items) {
    return double((tets_.size() + pending.size() + more_tets) * sizeof(TetRec) + (tris_.size() + more_tris) * sizeof(TriRec) +
                  (items + more_items) * sizeof(uint64_t) + owners_.size() * sizeof(uint32_t) +
                  tile_first_.size() * sizeof(uint64_t));
  };
  tets_.clear();
  tris_.clear();
  tiles_x_ = (scene_.width + kWork - 1) / kWork;
  const int tiles_y = (y1 - y0 + kWork - 1) / kWork;
  const size_t ntiles = size_t(tiles_x_) * size_t(tiles_y);
  // counts first (tile i's at [i + 1]), made offsets once the band holds
  tile_first_.assign(ntiles + 1, 0);
  owners_.clear();
  auto fail = [&] {
    tets_.clear();
    tris_.clear();
    owners_.clear();
    return false;
  };
  std::vector<std::array<int64_t, 3>> tri_rows;
  // a periodic cell: each vertex sits at its atom plus its image shift
  const bool images = mesh_.has_images();
  const Box& cell = store_.meta().box;
  std::vector<TriImages> tri_imgs;
  uint64_t clear_tets = 0;  // (counted once the band's set-up holds)
  setup_y0_ = y0;
  {
    // room for the band's records at once (at most every tet and triangle
    // of the bricks over it, unless a periodic cell copies some): growing
    // by doubling copied them and touched twice the memory
    uint64_t nt = 0, nr = 0;
    for (const BrickView& bv : bricks_)
      if (!(bv.box.y1 < y0 || bv.box.y0 >= y1 || bv.box.x1 < x0 || bv.box.x0 >= x1)) {
        nt += bv.tets;
        nr += bv.tris;
      }
    // (no more than the half of --mem a band may take)
    tets_.reserve(size_t(std::min<uint64_t>(nt, mem_ / 2 / sizeof(TetRec))));
    tris_.reserve(size_t(std::min<uint64_t>(nr, mem_ / 2 / sizeof(TriRec))));
  }
  // A record goes to the work tiles under it once per brick it may begin
  // in (the bricks of this rank): each (tile, entry) to f.
  auto each_bin = [&](const PixelBox& box, const Owners& o, uint64_t item, const auto& f) {
    const int cy0 = std::max(box.y0, y0), cy1 = std::min(box.y1, y1 - 1);
    if (cy0 > cy1) return;
    for (uint32_t j = 0; j < o.n; ++j) {
      const uint32_t owner = o.n == 1 ? o.first : owners_[o.at + j];
      if (!mine(owner)) continue;  // another rank's part of space
      const uint64_t key = uint64_t(owner) << 33 | item;
      for (int ty = (cy0 - y0) / kWork; ty <= (cy1 - y0) / kWork && ty < tiles_y; ++ty)
        for (int tx = std::max(box.x0, x0) / kWork; tx <= std::min(box.x1, x1 - 1) / kWork; ++tx)
          f(size_t(ty * tiles_x_ + tx), key);
    }
  };
  // Whether a record fits: false when the band must be set up smaller.
  // A vector at its capacity grows only while old and new copy fit.
  auto room = [&](auto& recs, uint64_t more_items, bool tet) {
    if (!may_fail) return true;
    if (bytes(tet, !tet, more_items) > budget) return false;
    if (recs.size() + (tet ? pending.size() : 0) < recs.capacity()) return true;
    return bytes(tet, !tet, more_items) + double(recs.capacity() * 2 * sizeof(recs[0])) <= budget;
  };
  // Every other set-up goes through the bricks and their chunks backwards,
  // so the chunks the last one read last, still in the cache, come first
  // (the same order each time evicts every chunk just before it is needed
  // again once a frame's chunks outgrow the cache); the image does not
  // depend on the order.
  backwards_ = !backwards_;
  for (size_t bi = 0; bi < bricks_.size(); ++bi) {
    const BrickView& bv = bricks_[backwards_ ? bricks_.size() - 1 - bi : bi];
    if (bv.box.y1 < y0 || bv.box.y0 >= y1 || bv.box.x1 < x0 || bv.box.x0 >= x1) continue;
    if (std::none_of(bv.dests.begin(), bv.dests.end(), [&](uint32_t r) { return mine(r); })) continue;
    // (always, in a single process)
    const bool whole = std::all_of(bv.dests.begin(), bv.dests.end(), [&](uint32_t r) { return mine(r); });
    const size_t b = bv.brick;
    // every brick whose atoms these triangles use, held while they are set up
    std::vector<std::shared_ptr<const BrickVerts>> held;
    std::vector<size_t> held_index;  // brick -> index in held
    auto vertex = [&](int64_t row, const BrickVerts*& bvp, size_t& i) {
      const size_t k = verts_->brick_of(uint64_t(row));
      bvp = held[held_index[k]].get();
      i = size_t(uint64_t(row) - bvp->first);
    };
    // a record's owner list (several owners) and its work-tile entries,
    // counted; false (nothing added) when it does not fit the band
    auto bin = [&](auto& recs, auto& rec, const Vec3& lo, const Vec3& hi, bool tet, uint32_t deferred = UINT32_MAX) {
      Owners& o = rec.owners;
      const size_t owners_at = owners_.size();
      if (o.n > 1) {
        o.at = owners_at;
        find_owners(lo, hi, bv.dests, o, &owners_);
      }
      uint64_t n = 0;
      each_bin(rec.box, o, 0, [&](size_t, uint64_t) { ++n; });
      if (!room(recs, n, tet)) {
        owners_.resize(owners_at);
        return false;
      }
      each_bin(rec.box, o, 0, [&](size_t tile, uint64_t) { ++tile_first_[tile + 1]; });
      items += n;
      if (deferred != UINT32_MAX)
        pending.push_back(deferred);
      else
        recs.push_back(rec);
      return true;
    };

    // XRAY of a periodic cell sums the tets' chords (below)
    if ((!xray_ || clip_.active()) && bv.tets) {
      const uint64_t chunks = (bv.tets + kTetChunk - 1) / kTetChunk;
      for (uint64_t c = 0; c < chunks; ++c) {
        const uint64_t at = (backwards_ ? chunks - 1 - c : c) * kTetChunk;
        const std::shared_ptr<const BrickTets> geo =
            brick_tets(b, at, std::min(kTetChunk, bv.tets - at), whole || clip_.active() ? nullptr : &bv.dests);
        // the clear tets left out, unless a transparent tet still counts:
        // the depth of the first material (--exr) and the cut faces (drawn
        // where the material meets the plane) see them
        const bool skip = geo->any_clear && scene_.skip_clear && !fsink_ && scene_.cuts.empty();
        const size_t n = skip ? geo->drawn.size() : geo->tets.size();  // with a periodic cell's copies
        if (skip) clear_tets += geo->tets.size() - n;
        // the records of the chunk, kSetupPart at a time, in memory kept
        // across chunks and bands (fresh vectors cost their page faults and
        // zeroing every chunk); a record is read only where ok, and then
        // every field is set
        for (size_t part = 0; part < n; part += kSetupPart) {
          const size_t m = std::min(n - part, kSetupPart);
          if (tet_scratch_.size() < m) tet_scratch_.resize(m);
          if (box_scratch_.size() < m) box_scratch_.resize(m);
          ok_scratch_.assign(m, 0);
          TetRec* const recs = tet_scratch_.data();
          Bounds3* const boxes = box_scratch_.data();
          uint8_t* const ok = ok_scratch_.data();
          tbb::parallel_for(tbb::blocked_range<size_t>(0, m, 4096), [&](const tbb::blocked_range<size_t>& rg) {
            for (size_t i = rg.begin(); i != rg.end(); ++i) {
              const TetGeom& g = geo->tets[skip ? geo->drawn[part + i] : part + i];
              const Vec3(&p)[4] = g.p;
              Vec3 pr[4];
              TetRec& t = recs[i];
              // first whether it reaches the band (most of a brick's tets
              // do not, with several bands), then whether this rank draws
              // it (a neighbour brick's tets mostly go to another rank);
              // the same tets pass as in any other order of the tests
              for (int k = 0; k < 4; ++k) pr[k] = (*proj_)(p[k]);
              if (!pixel_box(pr, 4, scene_.width, scene_.height, t.box)) continue;
              if (t.box.y1 < y0 || t.box.y0 >= y1 || t.box.x1 < x0 || t.box.x0 >= x1) continue;
              boxes[i] = Bounds3{};
              for (int k = 0; k < 4; ++k) boxes[i].extend(p[k]);
              find_owners(boxes[i].lo, boxes[i].hi, bv.dests, t.owners, nullptr);
              if (t.owners.n == 1 && !mine(t.owners.first)) continue;  // another rank draws it
              for (int k = 0; k < 4; ++k) {
                t.v[k] = g.v[k];
                t.sx[k] = float(pr[k][0]);
                t.sy[k] = float(pr[k][1]);
              }
              t.key = g.key;
              t.flat = g.v[0] == g.v[1] && g.v[0] == g.v[2] && g.v[0] == g.v[3];
              bool cut_away = false;
              for (const CutPlane& cp : scene_.cuts) {
                bool all = true;
                for (int k = 0; k < 4 && all; ++k) all = dot(cp.normal, p[k] - cp.point) > 0;
                cut_away = cut_away || all;
              }
              if (cut_away) continue;
              if (!setup_tet(p, rays_, t)) continue;
              t.spans = pr[0][2] > 1e-9 && pr[1][2] > 1e-9 && pr[2][2] > 1e-9 && pr[3][2] > 1e-9;
              ok[i] = 1;
            }
          });
          for (size_t i = 0; i < m; ++i)
            if (ok[i] && !bin(tets_, recs[i], boxes[i].lo, boxes[i].hi, true, uint32_t(i))) return fail();
          // the records kept, copied in parallel (a serial copy of 336
          // bytes a tet was most of the binning's time)
          const size_t base = tets_.size();
          tets_.resize(base + pending.size());
          tbb::parallel_for(tbb::blocked_range<size_t>(0, pending.size(), 4096),
                            [&](const tbb::blocked_range<size_t>& rg) {
                              for (size_t j = rg.begin(); j != rg.end(); ++j) tets_[base + j] = recs[pending[j]];
                            });
          pending.clear();
        }
      }
    }
    // XRAY of a periodic cell sums the tets' chords: a surface cut open at
    // the cell faces has no parity to count
    if ((xray_ ? !clip_.active() : scene_.surface) && bv.tris) {
      if (!dens_) {
        mesh_.triangles(mesh_.triangle_brick_offset()[b], bv.tris, tri_rows);
        if (images) mesh_.triangle_images(mesh_.triangle_brick_offset()[b], bv.tris, tri_imgs);
        hold(tri_rows, held, held_index);
      }
      // triangle i rotated (keeping the winding) so the lowest id comes
      // first, at its stored image position; or the density surface's
      auto place = [&](size_t i, TriRec& t) {
        if (dens_) {
          PlacedTri q;
          dens_->place(b, i, q);
          for (int k = 0; k < 3; ++k) {
            t.p[k] = q.p[k];
            t.n[k] = q.n[k];
          }
          t.key = q.key;
          return;
        }
        std::array<const BrickVerts*, 3> src;
        std::array<size_t, 3> idx;
        std::array<int64_t, 3> ids;
        for (int k = 0; k < 3; ++k) {
          vertex(tri_rows[i][size_t(k)], src[size_t(k)], idx[size_t(k)]);
          ids[size_t(k)] = src[size_t(k)]->id[idx[size_t(k)]];
        }
        const int first = int(std::min_element(ids.begin(), ids.end()) - ids.begin());
        uint64_t key = 0x632be59bd9b4e019ULL;
        for (int k = 0; k < 3; ++k) {
          const size_t o = size_t((first + k) % 3);
          t.p[k] = src[o]->pos[idx[o]];
          if (images) t.p[k] = t.p[k] + image_offset(cell, image_of(tri_imgs[i], o));
          t.n[k] = src[o]->normal[idx[o]];
          key = mix64(key ^ uint64_t(ids[o]));
        }
        t.key = key;
      };
      // the copies of triangle i: first[i] .. first[i + 1]
      const std::vector<uint64_t> first = copy_offsets(clip_, bv.tris, [&](size_t i, std::vector<ImageShift>& sh) {
        TriRec t;
        place(i, t);
        clip_.shifts(t.p, 3, sh);
      });
      const size_t nrec = first[bv.tris];
      if (tri_scratch_.size() < nrec) tri_scratch_.resize(nrec);
      if (box_scratch_.size() < nrec) box_scratch_.resize(nrec);
      ok_scratch_.assign(nrec, 0);
      TriRec* const recs = tri_scratch_.data();
      Bounds3* const boxes = box_scratch_.data();
      uint8_t* const ok = ok_scratch_.data();
      tbb::parallel_for(tbb::blocked_range<size_t>(0, bv.tris, 4096), [&](const tbb::blocked_range<size_t>& rg) {
        std::vector<ImageShift> sh{{0, 0, 0}};
        for (size_t i = rg.begin(); i != rg.end(); ++i) {
          TriRec at_image;
          place(i, at_image);
          if (clip_.active()) clip_.shifts(at_image.p, 3, sh);
          for (size_t c = 0; c < sh.size(); ++c) {
            const size_t r = first[i] + c;
            TriRec& t = recs[r];
            t = at_image;
            const Vec3 off = image_offset(cell, sh[c]);
            Vec3 pr[3];
            for (int k = 0; k < 3; ++k) {
              t.p[k] = t.p[k] + off;
              pr[k] = (*proj_)(t.p[k]);
            }
            t.key = copy_key(at_image.key, sh[c]);
            const Vec3 fn = cross(t.p[1] - t.p[0], t.p[2] - t.p[0]);
            if (!(norm(fn) > 0)) continue;
            t.face = normalized(fn);
            if (!pixel_box(pr, 3, scene_.width, scene_.height, t.box)) continue;
            // a triangle seen edge-on covers no pixel centre but may still be
            // crossed at one: widen its box by a pixel
            t.box.x0 = std::max(0, t.box.x0 - 1);
            t.box.y0 = std::max(0, t.box.y0 - 1);
            t.box.x1 = std::min(scene_.width - 1, t.box.x1 + 1);
            t.box.y1 = std::min(scene_.height - 1, t.box.y1 + 1);
            if (t.box.y1 < y0 || t.box.y0 >= y1 || t.box.x1 < x0 || t.box.x0 >= x1) continue;
            boxes[r] = Bounds3{};
            for (int k = 0; k < 3; ++k) boxes[r].extend(t.p[k]);
            find_owners(boxes[r].lo, boxes[r].hi, bv.dests, t.owners, nullptr);
            if (t.owners.n == 1 && !mine(t.owners.first)) continue;  // another rank draws it
            ok[r] = 1;
          }
        }
      });
      for (size_t i = 0; i < nrec; ++i)
        if (ok[i] && !bin(tris_, recs[i], boxes[i].lo, boxes[i].hi, false)) return fail();
    }
  }
  if (tets_.size() >= (uint64_t(1) << 32) || tris_.size() >= (uint64_t(1) << 32))
    throw IoError("render: over 2^32 tets or triangles in one band; raise the image's band count (--tile)");
  // the work tiles' entries, filled at their counted offsets, then each
  // tile's records brick by brick, nearest first
  for (size_t i = 0; i < ntiles; ++i) tile_first_[i + 1] += tile_first_[i];
  if (items < tile_items_.capacity() / 2) tile_items_ = {};  // (an earlier band's larger array)
  tile_items_.resize(items);
  {
    std::vector<uint64_t> at(tile_first_.begin(), tile_first_.end() - 1);
    auto put = [&](size_t tile, uint64_t key) { tile_items_[at[tile]++] = key; };
    for (size_t i = 0; i < tets_.size(); ++i) each_bin(tets_[i].box, tets_[i].owners, i, put);
    for (size_t i = 0; i < tris_.size(); ++i) each_bin(tris_[i].box, tris_[i].owners, uint64_t(1) << 32 | i, put);
  }
  tbb::parallel_for(size_t(0), ntiles, [&](size_t i) {
    std::sort(tile_items_.begin() + long(tile_first_[i]), tile_items_.begin() + long(tile_first_[i + 1]));
  });
  report_.tets += tets_.size();
  report_.clear_tets += clear_tets;
  report_.triangles += tris_.size();
  return true;
}

void Renderer::volume_piece(const Rgba& v0, const Rgba& v1, double len, double (&acc)[3], double& trans,
                            double stop) const {
  if (!colormap_) {
    integrate(v0, v1, len, acc, trans, stop);
    return;
  }
  // colour map: split where the map's slope changes, so colour and
  // opacity are linear along each piece
  thread_local std::vector<double> cuts;
  const double s0 = v0[0], s1 = v1[0];
  cmap_->breakpoints(s0, s1, cuts);
  auto at = [&](double v) {
    Rgba c = cmap_->at(v);
    c[3] = float(extinction(c[3], scene_.density));
    return c;
  };
  double from = 0;
  Rgba ca = at(s0);
  for (size_t c = 0; c <= cuts.size(); ++c) {
    const double to = c < cuts.size() ? (cuts[c] - s0) / (s1 - s0) : 1.0;
    const Rgba cb = c < cuts.size() ? at(cuts[c]) : at(s1);
    integrate(ca, cb, len * (to - from), acc, trans, stop);
    from = to;
    ca = cb;
  }
}

void Renderer::composite_volume(const std::vector<Frag>& f, size_t a, size_t b, double scale, const Kept& kept,
                                const Vec3& d, PartialPixel& part, double stop, RayState& ray) const {
  if (kept.lo > kept.hi) return;
  double& trans = part.trans;
  auto surface = [&](const Rgba& c) {
    for (int k = 0; k < 3; ++k) part.rgb[k] += trans * c[3] * c[size_t(k)];
    trans *= 1 - c[3];
  };
  // fragment g's segment over [t0, t1] (its values interpolated where the
  // cut planes or the brick clip it)
  auto piece = [&](const Frag& g, double t0, double t1) {
    const double span = double(g.t1) - double(g.t0);
    auto at = [&](double t) {
      const double u = span > 0 ? (t - g.t0) / span : 0;
      Rgba v;
      for (size_t k = 0; k < 4; ++k) v[k] = float(g.v0[k] + u * (g.v1[k] - g.v0[k]));
      return v;
    };
    const bool clipped = t0 != double(g.t0) || t1 != double(g.t1);
    volume_piece(clipped ? at(t0) : g.v0, clipped ? at(t1) : g.v1, (t1 - t0) * scale, part.rgb, trans, stop);
  };
  for (size_t i = a; i < b; ++i)  // the first fragment in the kept part
    if (f[i].t1 >= kept.lo && f[i].t0 <= kept.hi) {
      part.depth = std::max<double>(f[i].t0, kept.lo);
      break;
    }
  if (scene_.cuts.empty()) {
    // no cut faces: runs of one constant value merged (see kRunUnit), the
    // run integrated before anything else on the ray
    bool run = false;
    Rgba rc{};
    uint64_t rlen = 0;
    auto flush = [&] {
      if (!run) return;
      volume_piece(rc, rc, double(rlen) * kRunUnit * scale, part.rgb, trans, stop);
      run = false;
      rlen = 0;
    };
    for (size_t i = a; i < b; ++i) {
      const Frag& g = f[i];
      if (g.kind == 0) {
        flush();
        if (!(trans > stop)) break;
        if (g.t0 >= kept.lo && g.t0 <= kept.hi) surface(g.v0);
        continue;
      }
      const double t0 = std::max<double>(g.t0, kept.lo), t1 = std::min<double>(g.t1, kept.hi);
      if (t0 > t1) continue;
      if (g.flat && t1 - t0 < kRunMaxPiece) {
        if (run && rc != g.v0) flush();
        if (!run) {
          if (!(trans > stop)) break;
          run = true;
          rc = g.v0;
        }
        rlen += run_length(t1 - t0);
        continue;
      }
      flush();
      if (!(trans > stop)) break;
      piece(g, t0, t1);
    }
    flush();
    return;
  }
  for (size_t i = a; i < b && trans > stop; ++i) {
    const Frag& g = f[i];
    if (g.kind == 0) {  // a surface hit, unless cut away
      if (g.t0 >= kept.lo && g.t0 <= kept.hi) surface(g.v0);
      continue;
    }
    const double t0 = std::max<double>(g.t0, kept.lo), t1 = std::min<double>(g.t1, kept.hi);
    if (t0 > t1) continue;
    // the cut face where the kept part of the ray enters the material
    // (once per ray, whichever brick holds it)
    if (kept.lo_plane >= 0 && !ray.capped && g.t0 <= kept.lo && kept.lo <= g.t1 && scene_.surface) {
      ray.capped = true;
      surface(shade_normal(shading_, cut_normal_[size_t(kept.lo_plane)], d));
    }
    piece(g, t0, t1);
    if (kept.hi_plane >= 0 && g.t0 <= kept.hi && kept.hi < g.t1 && scene_.surface) {
      surface(shade_normal(shading_, cut_normal_[size_t(kept.hi_plane)], d));
      ray.done = true;  // nothing behind the far cut, in this brick or a later one
      return;
    }
  }
}

void Renderer::render_tile(int tx, int y0, int y1, std::vector<uint8_t>& band, int band_y0, TileScratch& s) const {
  std::vector<Frag>& frags = s.frags;
  std::vector<Frag>& sorted = s.sorted;
  std::vector<uint32_t>& counts = s.counts;
  std::vector<uint64_t>& keys = s.keys;
  std::vector<uint32_t>& order = s.order;
  uint64_t& nfrags = s.n;
  const int ty = (y0 - setup_y0_) / kWork;
  const int x0 = tx * kWork, x1 = std::min(scene_.width, x0 + kWork);
  const int w = x1 - x0, th = y1 - y0;
  const size_t tile = size_t(ty * tiles_x_ + tx);
  const std::span<const uint64_t> items(tile_items_.data() + tile_first_[tile], tile_first_[tile + 1] - tile_first_[tile]);
  const Rgb& bg = scene_.background;
  // the tile's pixels, p = (y - y0) * kWork + (x - x0): their rays, the
  // part of each the cut planes keep and, in a periodic cell, the ray
  // parameters inside it (the copies' parts outside it are not drawn)
  s.rays.resize(size_t(kWork) * kWork);
  s.kept.resize(size_t(kWork) * kWork);
  s.cell.resize(size_t(kWork) * kWork * 2);
  RayState* const rays = s.rays.data();
  Kept* const kept = s.kept.data();
  double* const cell = s.cell.data();
  const size_t W = size_t(scene_.width);
  for (int y = y0; y < y1; ++y) {
    const size_t row = size_t(y - band_y0) * W + size_t(x0);
    for (int x = 0; x < w; ++x) {
      const size_t p = size_t(y - y0) * kWork + size_t(x);
      rays[p] = from_ >= 0 ? ray_in_[row + size_t(x)] : RayState{};
      kept[p] = kept_interval(scene_.cuts, rays_.origin(x0 + x, y), rays_.dir(x0 + x, y));
      cell[2 * p] = 0;
      cell[2 * p + 1] = std::numeric_limits<double>::infinity();
      if (clip_.active()) clip_.clip(rays_.origin(x0 + x, y), rays_.dir(x0 + x, y), cell[2 * p], cell[2 * p + 1]);
    }
  }
  // a ray that is opaque, or ends at the far cut, needs no later brick
  auto finished = [&](size_t p) { return !xray_ && (rays[p].done || rays[p].acc.trans <= 1 - kOpaque); };
  // One brick at a time, nearest first, over the whole tile: each record's
  // fragments on every row of the tile it covers (its record read once),
  // then each pixel's sorted by depth and composited into the brick's
  // partial pixel, which goes under the pixel's ray ("over").
  for (size_t first = 0; first < items.size();) {
    const uint32_t rank = uint32_t(items[first] >> 33);
    size_t last = first;
    while (last < items.size() && uint32_t(items[last] >> 33) == rank) ++last;
    frags.clear();
    for (size_t it = first; it < last; ++it) {
      const uint32_t index = uint32_t(items[it]);
      if (it + 4 < last && !(items[it + 4] >> 32 & 1)) {
        // the records lie scattered in the band's array: the one four
        // entries on, fetched while this one is drawn
        const char* const r = reinterpret_cast<const char*>(&tets_[uint32_t(items[it + 4])]);
        for (size_t o = 0; o < sizeof(TetRec); o += 64) __builtin_prefetch(r + o);
      }
      if (items[it] >> 32 & 1) {  // a surface triangle
        const TriRec& tr = tris_[index];
        const int ry0 = std::max(y0, tr.box.y0), ry1 = std::min(y1 - 1, tr.box.y1);
        const int px0 = std::max(x0, tr.box.x0), px1 = std::min(x1 - 1, tr.box.x1);
        for (int y = ry0; y <= ry1; ++y)
          for (int x = px0; x <= px1; ++x) {
            const size_t p = size_t(y - y0) * kWork + size_t(x - x0);
            if (finished(p)) continue;
            const Vec3 o = rays_.origin(x, y), d = rays_.dir(x, y);
            double t, bary[3];
            if (!hit_triangle(tr, o, d, t, bary)) continue;
            if (!(t >= cell[2 * p] && t < cell[2 * p + 1])) continue;  // a copy's part outside the cell
            if (!owns(tr.owners, rank, x, y, t)) continue;
            Frag f;
            f.t0 = f.t1 = float(t);
            f.kind = 0;
            f.flat = 0;
            f.pixel = uint16_t(p);
            f.key = tr.key;
            f.v0 = xray_ ? Rgba{0, 0, 0, 0} : shade(shading_, tr, bary, d);
            f.v1 = f.v0;
            frags.push_back(f);
          }
        continue;
      }
      const TetRec& t = tets_[index];
      const int ry0 = std::max(y0, t.box.y0), ry1 = std::min(y1 - 1, t.box.y1);
      for (int y = ry0; y <= ry1; ++y) {
        int px0 = std::max(x0, t.box.x0), px1 = std::min(x1 - 1, t.box.x1);
        if (t.spans && !row_span(t, y, px0, px1)) continue;
        double a0[4], ax[4], b0[4], bx[4];
        for (int i = 0; i < 4; ++i) {
          a0[i] = t.A[i] + t.Ay[i] * y;
          ax[i] = t.Ax[i];
          b0[i] = t.B[i] + t.By[i] * y;
          bx[i] = t.Bx[i];
        }
        const size_t prow = size_t(y - y0) * kWork;
        for (int x = px0; x <= px1; ++x) {
          const size_t p = prow + size_t(x - x0);
          if (finished(p)) continue;
          double lo = cell[2 * p], hi = cell[2 * p + 1];
          double a[4], bb[4];
          bool miss = false;
          for (int i = 0; i < 4; ++i) {
            a[i] = a0[i] + ax[i] * x;
            bb[i] = b0[i] + bx[i] * x;
            if (bb[i] > 0)
              lo = std::max(lo, -a[i] / bb[i]);
            else if (bb[i] < 0)
              hi = std::min(hi, -a[i] / bb[i]);
            else
              miss = miss || a[i] < 0;
          }
          if (miss || !(lo < hi) || !owns(t.owners, rank, x, y, lo)) continue;
          Frag f;
          f.t0 = float(lo);
          f.t1 = float(hi);
          f.kind = 1;
          f.flat = t.flat;
          f.pixel = uint16_t(p);
          f.key = t.key;
          if (t.flat) {  // a constant value: no interpolation (and no rounding of it)
            f.v0 = f.v1 = t.v[0];
            frags.push_back(f);
            continue;
          }
          f.v0 = f.v1 = Rgba{0, 0, 0, 0};
          for (int i = 0; i < 4; ++i) {  // barycentric interpolation of the vertex values, in float (SIMD)
            const float l0 = float(std::max(0.0, a[i] + lo * bb[i])), l1 = float(std::max(0.0, a[i] + hi * bb[i]));
            for (size_t k = 0; k < 4; ++k) {
              f.v0[k] += l0 * t.v[i][k];
              f.v1[k] += l1 * t.v[i][k];
            }
          }
          frags.push_back(f);
        }
      }
    }
    first = last;
    nfrags += frags.size();
    // Bucket the brick's fragments by pixel (indices only), then sort
    // each pixel's by depth through keys (the bits of a positive float
    // order as integers, then the fragment index); runs of equal depth
    // are ordered by the full rule, so the order never depends on the
    // order fragments were made in.
    if (frags.size() > 0xffffffffu) throw IoError("render: too many fragments in one work tile");
    const size_t npx = size_t(kWork) * kWork;
    counts.assign(npx + 1, 0);
    for (const Frag& f : frags) ++counts[size_t(f.pixel) + 1];
    for (size_t i = 1; i < counts.size(); ++i) counts[i] += counts[i - 1];
    order.resize(frags.size());
    {
      s.at.assign(counts.begin(), counts.end() - 1);
      uint32_t* const at = s.at.data();
      for (size_t i = 0; i < frags.size(); ++i) order[at[frags[i].pixel]++] = uint32_t(i);
    }
    for (int py = 0; py < th; ++py)
      for (int px = 0; px < w; ++px) {
        const size_t p = size_t(py) * kWork + size_t(px);
        const int x = x0 + px, y = y0 + py;
        const size_t lo = counts[p], hi = counts[p + 1];
        if (lo == hi) continue;
        if (!xray_ && scene_.cuts.empty()) {
          // every segment of one constant value: one run, whatever their
          // order (what composite_volume would integrate after the sort)
          const Rgba& c = frags[order[lo]].v0;
          bool one = true;
          for (size_t i = lo; i < hi && one; ++i) {
            const Frag& g = frags[order[i]];
            one = g.kind == 1 && g.flat && g.v0 == c && double(g.t1) - std::max<double>(g.t0, kept[p].lo) < kRunMaxPiece;
          }
          if (one) {
            uint64_t rlen = 0;
            double front = std::numeric_limits<double>::infinity();
            for (size_t i = lo; i < hi; ++i) {
              const Frag& g = frags[order[i]];
              const double t0 = std::max<double>(g.t0, kept[p].lo), t1 = std::min<double>(g.t1, kept[p].hi);
              if (g.t1 >= kept[p].lo && g.t0 <= kept[p].hi) front = std::min(front, t0);
              if (t0 <= t1) rlen += run_length(t1 - t0);
            }
            const Vec3 d = rays_.dir(x, y);
            const double scale = rays_.perspective ? norm(d) : 1.0;
            RayState& ray = rays[p];
            PartialPixel part;
            part.depth = front;
            if (rlen > 0)
              volume_piece(c, c, double(rlen) * kRunUnit * scale, part.rgb, part.trans, (1 - kOpaque) / ray.acc.trans);
            over(ray.acc, part);
            continue;
          }
        }
        keys.resize(hi - lo);
        for (size_t i = lo; i < hi; ++i) {
          uint32_t bits;
          std::memcpy(&bits, &frags[order[i]].t0, 4);
          keys[i - lo] = (uint64_t(bits) << 32) | order[i];
        }
        std::sort(keys.begin(), keys.end());
        for (size_t i = 0; i + 1 < keys.size();) {
          size_t j = i + 1;
          while (j < keys.size() && (keys[j] >> 32) == (keys[i] >> 32)) ++j;
          if (j - i > 1)
            std::sort(keys.begin() + long(i), keys.begin() + long(j), [&](uint64_t l, uint64_t r) {
              return frag_less(frags[uint32_t(l)], frags[uint32_t(r)]);
            });
          i = j;
        }
        sorted.resize(keys.size());
        for (size_t i = 0; i < keys.size(); ++i) sorted[i] = frags[uint32_t(keys[i])];
        const Vec3 d = rays_.dir(x, y);
        const double scale = rays_.perspective ? norm(d) : 1.0;
        RayState& ray = rays[p];
        if (xray_ && clip_.active()) {
          // a periodic cell: the chords of the tets' clipped copies, only
          // the kept part
          for (const Frag& g : sorted) {
            const double t0 = std::max<double>(g.t0, kept[p].lo), t1 = std::min<double>(g.t1, kept[p].hi);
            if (t1 > t0) {
              ray.len += (t1 - t0) * scale;
              ray.acc.depth = std::min(ray.acc.depth, t0);
            }
          }
          continue;
        }
        if (xray_) {
          // odd crossings enter, even ones leave; only the kept part counts
          for (const Frag& g : sorted) {
            if (!ray.inside) {
              ray.inside = true;
              ray.t_in = g.t0;
              continue;
            }
            ray.inside = false;
            const double t0 = std::max<double>(ray.t_in, kept[p].lo), t1 = std::min<double>(g.t0, kept[p].hi);
            if (t1 > t0) {
              ray.len += (t1 - t0) * scale;
              ray.acc.depth = std::min(ray.acc.depth, t0);
            }
          }
          continue;
        }
        PartialPixel part;
        composite_volume(sorted, 0, sorted.size(), scale, kept[p], d, part, (1 - kOpaque) / ray.acc.trans, ray);
        over(ray.acc, part);
      }
  }
  for (int y = y0; y < y1; ++y) {
    const size_t row = size_t(y - band_y0) * W + size_t(x0);
    const RayState* const rrow = rays + size_t(y - y0) * kWork;
    if (to_ >= 0) {  // the rank behind goes on with these rays
      std::copy(rrow, rrow + w, ray_out_ + row);
      continue;
    }
    for (int x = 0; x < w; ++x) {
      const RayState& ray = rrow[x];
      const double scale = rays_.perspective ? norm(rays_.dir(x0 + x, y)) : 1.0;
      double rgb[3], premul[3], alpha = 0;
      if (xray_) {
        alpha = scene_.xray_map == XrayMap::Linear ? std::min(1.0, ray.len / xray_max_)
                                                  : -std::expm1(-scene_.xray_mu * ray.len);
        for (int k = 0; k < 3; ++k) {
          premul[k] = scene_.xray_color[size_t(k)] * alpha;
          rgb[k] = bg[size_t(k)] * (1 - alpha) + premul[k];
        }
      } else {
        alpha = 1 - ray.acc.trans;
        for (int k = 0; k < 3; ++k) {
          premul[k] = ray.acc.rgb[k];
          rgb[k] = ray.acc.rgb[k] + ray.acc.trans * bg[size_t(k)];
        }
      }
      if (fsink_) {
        const size_t px = size_t(y - band_y0) * size_t(scene_.width) + size_t(x0 + x);
        for (int k = 0; k < 3; ++k) fband_[px * 4 + size_t(k)] = float(premul[k]);
        fband_[px * 4 + 3] = float(alpha);
        zband_[px] = float(ray.acc.depth * scale);
      }
      uint8_t* out = &band[(size_t(y - band_y0) * size_t(scene_.width) + size_t(x0 + x)) * 4];
      for (int k = 0; k < 3; ++k) out[k] = uint8_t(std::lround(std::clamp(rgb[k], 0.0, 1.0) * 255));
      out[3] = 255;
    }
  }
}


RenderReport Renderer::run(const Scene& view, const RowSink& sink, const FloatRowSink* fsink) {
  const Stopwatch clock;
  // the frame's camera and image; the colouring stays the first frame's
  scene_.width = view.width;
  scene_.height = view.height;
  scene_.tile = view.tile;
  scene_.view = view.view;
  scene_.azimuth = view.azimuth;
  scene_.elevation = view.elevation;
  scene_.fov = view.fov;
  scene_.orthographic = view.orthographic;
  scene_.zoom = view.zoom;
  scene_.eye = view.eye;
  scene_.target = view.target;
  scene_.up = view.up;
  fsink_ = fsink;
  const Comm& comm = world();
  ChainTrace trace(comm.rank());
  // A failure on a rank: a single process throws it at once; under mpirun
  // the rank keeps its place in the chain (passing a marker instead of
  // rays) and every rank throws the lowest rank's error at the frame's end.
  std::exception_ptr failed;
  auto guarded = [&](const auto& step) {
    if (failed) return;
    try {
      step();
    } catch (...) {
      if (comm.size() == 1) throw;
      failed = std::current_exception();
    }
  };
  // every rank sets the frame up (the same reads, the same result) and
  // hears of any rank's failure before the chain starts
  if (!coloured_) {
    guarded([&] { prepare_colour(); });
    if (comm.size() > 1 && (range_share_ || failed)) {
      // the value range, scanned once over the ranks: every rank's share,
      // joined by min and max (the single process's range, exactly)
      std::string mine(2 * sizeof(double), '\0');
      if (range_share_) std::memcpy(mine.data(), &*range_share_, sizeof(double) * 2);
      // (every rank scans, or every rank fails before the scan alike)
      const auto all = rank_exchange(comm, mine, failed);
      std::pair<double, double> range{std::numeric_limits<double>::infinity(), -std::numeric_limits<double>::infinity()};
      for (const std::string& a : all) {
        MVIS_CHECK(a.size() == 2 * sizeof(double));
        double v[2];
        std::memcpy(v, a.data(), sizeof v);
        range.first = std::min(range.first, v[0]);
        range.second = std::max(range.second, v[1]);
      }
      guarded([&] { finish_colour(&range); });
    }
    coloured_ = true;
  }
  guarded([&] { prepare_view(); });
  trace.mark("P", -1, -1);
  rank_exchange(comm, "", failed);
  const int W = scene_.width, H = scene_.height;
  // band height: the scene's tile, or taller while the band's pixels fit
  // a 64th of --mem (every band sets up again each tet over it, and reads
  // again the brick chunks the cache let go: a 1080p frame of 6.75M tets
  // read the mesh five times in bands of 256 rows), rounded to work tiles,
  // then lowered until the estimated setup of the band's tets fits half
  // the budget
  int band_h = std::max(kWork, scene_.tile / kWork * kWork);
  {
    // and no taller than its pixels fit a sixteenth of --mem (the band's
    // image, its floats for --exr, the rays passed along an mpirun chain),
    // so a wide image takes no more memory than a narrow one
    const double per_px = 4.0 + (fsink_ ? 20.0 : 0.0) + (to_ >= 0 ? 2.0 * sizeof(RayState) : 0.0) +
                          (from_ >= 0 ? double(sizeof(RayState)) : 0.0);
    const double rows = double(mem_) / 16 / per_px / double(W);
    const double tall = double(mem_) / 64 / per_px / double(W);
    // (a single process: the ranks of an mpirun chain keep the scene's
    // tile, their bands being the same whatever each one's buffers)
    if (comm.size() == 1) band_h = std::max(band_h, int(std::min(tall, 1e9)) / kWork * kWork);
    band_h = std::max(kWork, std::min(band_h, int(std::min(rows, 1e9)) / kWork * kWork));
  }
  auto estimate = [&](int y0, int y1) {
    double bytes = 0;
    for (const BrickView& b : bricks_) {
      const int o0 = std::max(y0, b.box.y0), o1 = std::min(y1 - 1, b.box.y1);
      if (o0 > o1) continue;
      const double share = double(o1 - o0 + 1) / double(b.box.y1 - b.box.y0 + 1);
      bytes += share * (double(b.tets) * sizeof(TetRec) * (xray_ && !clip_.active() ? 0 : 1) +
                        double(b.tris) * sizeof(TriRec) * (xray_ && clip_.active() ? 0 : 1));
    }
    return bytes;
  };
  RgbaImage legend;
  const int lscale = std::max(1, H / 1200), lpos = 12 * lscale;
  if (scene_.legend) legend = legend_image(legend_spec(), lscale);
  std::vector<uint8_t> band;
  Progress prog(std::string("render ") + to_string(scene_.mode), uint64_t(H), "rows");
  // every post of the frame is sent before it ends (the buffers are reused)
  struct SentAtEnd {
    const Comm& c;
    const uint64_t (&t)[2];
    ~SentAtEnd() { c.wait_sent(std::max(t[0], t[1])); }
  } sent_at_end{comm, buf_sent_};
  int out_buf = 0;
  for (int y = 0, band_no = 0; y < H; ++band_no) {
    // the band (the same on every rank), set up in parts when the set-up
    // outgrows the estimate
    int h = std::min(band_h, H - y);
    while (h > kWork && estimate(y, y + h) > double(mem_) / 2) h = std::max(kWork, h / 2 / kWork * kWork);
    const size_t px = size_t(W) * size_t(h);
    if (to_ >= 0) {
      const int k = band_no % 2;  // the buffer of two bands ago, once its posts are sent
      comm.wait_sent(buf_sent_[k]);
      ray_buf_[k].assign(px, RayState{});
      ray_out_ = ray_buf_[k].data();
      out_buf = k;
    } else {
      band.assign(px * 4, 0);
      if (fsink_) {
        fband_.assign(px * 4, 0.f);
        zband_.assign(px, 0.f);
      }
    }
    // The band is set up in parts (when the set-up outgrows the estimate)
    // and drawn in groups of rows: under mpirun one row of work tiles at a
    // time, whose rays come from the rank in front ("O" and the rays, or
    // "F": a rank in front failed) and go on to the rank behind, so the
    // ranks of the chain work on successive rows at once; the groups are
    // the same on every rank. A single process draws a set-up part whole.
    const bool chained = from_ >= 0 || to_ >= 0;
    bool upstream_ok = true;
    if (from_ >= 0) ray_in_.resize(px);
    int set_end = y;  // the rows set up so far end here
    bool columns = false;  // ... or are to be set up in column parts
    for (int gy0 = y; gy0 < y + h;) {
      if (gy0 >= set_end) {  // the next part
        int sh = y + h - gy0;
        if (upstream_ok)
          guarded([&] {
            columns = false;
            while (!setup_band(gy0, gy0 + sh)) {  // the estimate was low
              if (sh <= kWork) {  // too wide even one work tile high: column parts, as they are drawn
                columns = true;
                break;
              }
              sh = std::max(kWork, sh / 2 / kWork * kWork);
            }
            if (!columns) ++report_.bands;
          });
        set_end = failed || !upstream_ok ? y + h : gy0 + sh;
        trace.mark("S", band_no, gy0);
      }
      const int gy1 = std::min(set_end, chained ? gy0 + kWork : y + h);
      const size_t at = size_t(gy0 - y) * size_t(W), n = size_t(gy1 - gy0) * size_t(W);
      if (from_ >= 0) {
        const bool ok = comm.recv(from_) == "O";
        if (ok) {
          const std::string rays = comm.recv(from_);
          guarded([&] {
            MVIS_CHECK(rays.size() == n * sizeof(RayState));
            std::memcpy(static_cast<void*>(ray_in_.data() + at), rays.data(), rays.size());
          });
        }
        upstream_ok = upstream_ok && ok;
      }
      // the work tiles of columns [tx0, tx1) of the rows set up
      auto draw = [&](int tx0, int tx1) {
        const int tiles_y = (gy1 - gy0 + kWork - 1) / kWork, nx = tx1 - tx0;
        std::vector<uint64_t> tile_frags(size_t(nx * tiles_y), 0);
        tbb::parallel_for(size_t(0), size_t(nx * tiles_y), [&](size_t i) {
          thread_local TileScratch s;
          s.n = 0;
          const int tx = tx0 + int(i) % nx, ty = int(i) / nx;
          const int ty0 = gy0 + ty * kWork, ty1 = std::min(gy1, ty0 + kWork);
          render_tile(tx, ty0, ty1, band, y, s);
          tile_frags[i] = s.n;
          comm.poll();  // the rows posted move on meanwhile (on the MPI thread only)
        });
        for (uint64_t f : tile_frags) report_.fragments += f;
      };
      if (upstream_ok)
        guarded([&] {
          if (!columns) {
            draw(0, tiles_x_);
            return;
          }
          // set up and drawn a column part at a time, halved until it fits
          for (int tx = 0; tx < tiles_x_;) {
            int tw = tiles_x_ - tx;
            while (!setup_band(gy0, gy1, tx * kWork, (tx + tw) * kWork)) tw = std::max(1, tw / 2);
            ++report_.bands;
            draw(tx, tx + tw);
            tx += tw;
          }
        });
      trace.mark("D", band_no, gy0);
      if (to_ >= 0) {
        const bool good = !failed && upstream_ok;
        buf_sent_[out_buf] = comm.post(to_, good ? "O" : "F", 1);
        if (good) buf_sent_[out_buf] = comm.post(to_, ray_out_ + at, n * sizeof(RayState));
      }
      gy0 = gy1;
    }
    if (to_ < 0 && !failed && upstream_ok) {
      guarded([&] {
        if (scene_.legend) blend_legend(legend, lpos, lpos, band.data(), W, y, h);
        sink(band.data(), h);
        if (fsink_) (*fsink_)(fband_.data(), zband_.data(), h);  // no legend: data, not a picture
      });
      trace.mark("W", band_no, y);
    }
    y += h;
    prog.update(uint64_t(y));
  }
  prog.finish();
  comm.wait_sent(std::max(buf_sent_[0], buf_sent_[1]));
  tet_scratch_ = {};
  tri_scratch_ = {};
  box_scratch_ = {};
  ok_scratch_ = {};
  pending_scratch_ = {};
  if (comm.size() > 1) {
    // every rank's failure (the chain passed only markers), and the counts
    // summed over the ranks
    const auto all = rank_exchange(comm, fmt::format("{} {} {}", report_.tets, report_.triangles, report_.fragments),
                                   failed);
    report_.tets = report_.triangles = report_.fragments = 0;
    for (const std::string& a : all) {
      uint64_t t = 0, tr = 0, f = 0;
      std::istringstream in(a);
      MVIS_CHECK(in >> t >> tr >> f);
      report_.tets += t;
      report_.triangles += tr;
      report_.fragments += f;
    }
  }
  report_.peak_cache_bytes = verts_->peak_bytes();
  report_.seconds = clock.seconds();
  return report_;
}

}  // namespace

struct CpuRenderSession::Impl {
  Impl(const Store& store, const Scene& scene, uint64_t mem) : r(store, scene, mem) {}
  Renderer r;
};

CpuRenderSession::CpuRenderSession(const Store& store, const Scene& scene, uint64_t mem) {
  scene.validate("scene");
  impl_ = std::make_unique<Impl>(store, scene, mem);
}

CpuRenderSession::~CpuRenderSession() = default;

RenderReport CpuRenderSession::render(const Scene& view, const RowSink& sink, const FloatRowSink* floats) {
  view.validate("scene");
  return impl_->r.run(view, sink, floats);
}

RenderReport render_cpu(const Store& store, const Scene& scene, const RowSink& sink, uint64_t mem,
                        const FloatRowSink* floats) {
  CpuRenderSession session(store, scene, mem);
  return session.render(scene, sink, floats);
}

}  // namespace mvis
