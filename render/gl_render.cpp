#include "stream/visibility.h"
#include "render/gl_render.h"

#define GL_GLEXT_PROTOTYPES
#include <GL/osmesa.h>
#include <GL/gl.h>
#include <GL/glext.h>
#include <fmt/format.h>
#include <tbb/task_arena.h>

#include <dlfcn.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdlib>
#include <functional>
#include <limits>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "io/defects.h"
#include "io/error.h"
#include "io/mesh.h"
#include "io/progress.h"
#include "io/store.h"
#include "render/cell_clip.h"
#include "render/legend.h"
#include "render/mesh_choice.h"
#include "render/surface_source.h"
#include "render/transfer.h"
#include "render/vertex_source.h"

namespace mvis {
namespace {

// ---------------------------------------------------------------- the GL library

// libOSMesa (with llvmpipe and LLVM) is loaded when a GL mode first runs,
// not at start-up: the other commands stay lean (LLVM alone maps ~100 MB),
// and without Mesa installed only the GL modes fail, with a clear message.
#define MVIS_GL_FUNCTIONS(X) \
  X(glActiveTexture) \
  X(glAttachShader) \
  X(glBindBuffer) \
  X(glBindFramebuffer) \
  X(glBindTexture) \
  X(glBindVertexArray) \
  X(glBlendFunc) \
  X(glBlendFunci) \
  X(glBufferData) \
  X(glCheckFramebufferStatus) \
  X(glClear) \
  X(glClearBufferfv) \
  X(glClearColor) \
  X(glClearDepth) \
  X(glColorMask) \
  X(glCompileShader) \
  X(glCreateProgram) \
  X(glCreateShader) \
  X(glCullFace) \
  X(glDeleteBuffers) \
  X(glDeleteShader) \
  X(glDeleteVertexArrays) \
  X(glDepthFunc) \
  X(glDepthMask) \
  X(glDisable) \
  X(glDrawArrays) \
  X(glDrawArraysInstanced) \
  X(glDrawBuffers) \
  X(glEnable) \
  X(glFinish) \
  X(glEnableVertexAttribArray) \
  X(glFramebufferTexture2D) \
  X(glGenBuffers) \
  X(glGenFramebuffers) \
  X(glGenTextures) \
  X(glGenVertexArrays) \
  X(glGetError) \
  X(glGetIntegerv) \
  X(glGetProgramInfoLog) \
  X(glGetProgramiv) \
  X(glGetShaderInfoLog) \
  X(glGetShaderiv) \
  X(glGetUniformLocation) \
  X(glLinkProgram) \
  X(glPixelStorei) \
  X(glReadPixels) \
  X(glScissor) \
  X(glShaderSource) \
  X(glTexImage2D) \
  X(glTexParameteri) \
  X(glUniform1f) \
  X(glUniform1fv) \
  X(glUniform1i) \
  X(glUniform3f) \
  X(glUniform3fv) \
  X(glUniform4fv) \
  X(glUniformMatrix4fv) \
  X(glUseProgram) \
  X(glVertexAttribDivisor) \
  X(glVertexAttribPointer) \
  X(glViewport) \
  X(OSMesaCreateContextAttribs) X(OSMesaDestroyContext) X(OSMesaMakeCurrent)

struct GlApi {
#define MVIS_GL_MEMBER(name) decltype(&::name) name = nullptr;
  MVIS_GL_FUNCTIONS(MVIS_GL_MEMBER)
#undef MVIS_GL_MEMBER
};

const GlApi& gl_api() {
  static const GlApi api = [] {
    GlApi a;
    // MVIS_OSMESA names another libOSMesa (a Mesa build of your own)
    const char* chosen = std::getenv("MVIS_OSMESA");
    void* lib = nullptr;
    if (chosen && *chosen) {
      lib = dlopen(chosen, RTLD_NOW | RTLD_LOCAL);
    } else {
      lib = dlopen("libOSMesa.so.8", RTLD_NOW | RTLD_LOCAL);
      if (!lib) lib = dlopen("libOSMesa.so", RTLD_NOW | RTLD_LOCAL);
    }
    if (!lib)
      throw IoError(fmt::format("no GL context: cannot load libOSMesa for the GL modes ({}); install Debian's "
                                "libosmesa6 (or set MVIS_OSMESA), or use the CPU modes volume-surface and xray",
                                dlerror()));
    auto get = reinterpret_cast<void* (*)(const char*)>(dlsym(lib, "OSMesaGetProcAddress"));
    if (!get) throw IoError("libOSMesa has no OSMesaGetProcAddress");
    std::string missing;
#define MVIS_GL_LOAD(name)                                                   \
  a.name = reinterpret_cast<decltype(a.name)>(dlsym(lib, #name));            \
  if (!a.name) a.name = reinterpret_cast<decltype(a.name)>(get(#name));      \
  if (!a.name) missing += std::string(missing.empty() ? "" : ", ") + #name;
    MVIS_GL_FUNCTIONS(MVIS_GL_LOAD)
#undef MVIS_GL_LOAD
    if (!missing.empty()) throw IoError(fmt::format("libOSMesa lacks OpenGL functions the GL modes need: {}", missing));
    return a;
  }();
  return api;
}
#define GL(f) (gl_api().f)

constexpr int kMaxTile = 4096;  ///< tile edge, within llvmpipe's 16384 limit
constexpr int kMaxCuts = 8;

// ---------------------------------------------------------------- context

/// An OSMesa OpenGL 3.3 core context with an offscreen framebuffer object
/// (RGBA8 colour, 24-bit depth) of the tile size.
class GlContext {
 public:
  /// A framebuffer of w x h, or less where the GL limits are lower.
  GlContext(int w, int h) : w_(w), h_(h), dummy_(4 * 16) {
    const int attrs[] = {OSMESA_FORMAT, OSMESA_RGBA, OSMESA_DEPTH_BITS, 24, OSMESA_PROFILE, OSMESA_CORE_PROFILE,
                         OSMESA_CONTEXT_MAJOR_VERSION, 3, OSMESA_CONTEXT_MINOR_VERSION, 3, 0};
    ctx_ = GL(OSMesaCreateContextAttribs)(attrs, nullptr);
    if (!ctx_)
      throw IoError("cannot create an OpenGL 3.3 core context through OSMesa (is Mesa's libosmesa6 installed, with "
                    "llvmpipe?); the CPU modes volume-surface and xray need no GL");
    if (!GL(OSMesaMakeCurrent)(ctx_, dummy_.data(), GL_UNSIGNED_BYTE, 4, 4))
      throw IoError("cannot make the OSMesa context current");
    GLint dims[2] = {0, 0};
    GL(glGetIntegerv)(GL_MAX_VIEWPORT_DIMS, dims);
    max_ = std::min({dims[0], dims[1], kMaxTile});
    w_ = w = std::min(w, max_);  // larger images are made of more tiles
    h_ = h = std::min(h, max_);
    GL(glGenFramebuffers)(1, &fbo_);
    GL(glBindFramebuffer)(GL_FRAMEBUFFER, fbo_);
    GL(glGenTextures)(1, &colour_);
    GL(glBindTexture)(GL_TEXTURE_2D, colour_);
    // float colour: the volume blends one translucent tet after another, and
    // an 8-bit target would round after each (a mesh of more, thinner tets
    // of the same colour would come out darker or lighter); rounded to bytes
    // once, when read
    GL(glTexImage2D)(GL_TEXTURE_2D, 0, GL_RGBA32F, w, h, 0, GL_RGBA, GL_FLOAT, nullptr);
    GL(glTexParameteri)(GL_TEXTURE_2D, GL_TEXTURE_MIN_FILTER, GL_NEAREST);
    GL(glFramebufferTexture2D)(GL_FRAMEBUFFER, GL_COLOR_ATTACHMENT0, GL_TEXTURE_2D, colour_, 0);
    GL(glGenTextures)(1, &depth_);
    GL(glBindTexture)(GL_TEXTURE_2D, depth_);
    GL(glTexImage2D)(GL_TEXTURE_2D, 0, GL_DEPTH_COMPONENT24, w, h, 0, GL_DEPTH_COMPONENT, GL_UNSIGNED_INT, nullptr);
    GL(glTexParameteri)(GL_TEXTURE_2D, GL_TEXTURE_MIN_FILTER, GL_NEAREST);  // read by texelFetch: complete without mipmaps
    GL(glTexParameteri)(GL_TEXTURE_2D, GL_TEXTURE_MAG_FILTER, GL_NEAREST);
    GL(glFramebufferTexture2D)(GL_FRAMEBUFFER, GL_DEPTH_ATTACHMENT, GL_TEXTURE_2D, depth_, 0);
    if (GL(glCheckFramebufferStatus)(GL_FRAMEBUFFER) != GL_FRAMEBUFFER_COMPLETE)
      throw IoError("OSMesa: the offscreen framebuffer is incomplete");
    GL(glViewport)(0, 0, w, h);
  }
  ~GlContext() {
    if (ctx_) GL(OSMesaDestroyContext)(ctx_);
  }
  GlContext(const GlContext&) = delete;
  GlContext& operator=(const GlContext&) = delete;

  static int max_tile() { return kMaxTile; }
  int width() const { return w_; }
  int height() const { return h_; }
  GLuint fbo() const { return fbo_; }
  GLuint depth_texture() const { return depth_; }

  /// The tile's top-left w x h pixels, top row first.
  void read(int w, int h, std::vector<uint8_t>& rgba) {
    std::vector<uint8_t> up(size_t(w) * size_t(h) * 4);
    GL(glBindFramebuffer)(GL_FRAMEBUFFER, fbo_);
    GL(glPixelStorei)(GL_PACK_ALIGNMENT, 1);
    GL(glReadPixels)(0, h_ - h, w, h, GL_RGBA, GL_UNSIGNED_BYTE, up.data());
    rgba.resize(up.size());
    for (int y = 0; y < h; ++y)
      std::copy_n(&up[size_t(h - 1 - y) * size_t(w) * 4], size_t(w) * 4, &rgba[size_t(y) * size_t(w) * 4]);
  }

 private:
  int w_, h_, max_ = 0;
  std::vector<uint8_t> dummy_;
  OSMesaContext ctx_ = nullptr;
  GLuint fbo_ = 0, colour_ = 0, depth_ = 0;
};

void check_gl(const char* what) {
  const GLenum e = GL(glGetError)();
  if (e != GL_NO_ERROR) throw InternalError(fmt::format("OpenGL error 0x{:x} in {}", unsigned(e), what));
}

GLuint compile(GLenum type, const std::string& src) {
  const GLuint s = GL(glCreateShader)(type);
  const char* p = src.c_str();
  GL(glShaderSource)(s, 1, &p, nullptr);
  GL(glCompileShader)(s);
  GLint ok = 0;
  GL(glGetShaderiv)(s, GL_COMPILE_STATUS, &ok);
  if (!ok) {
    char log[4096];
    GL(glGetShaderInfoLog)(s, sizeof log, nullptr, log);
    throw InternalError(fmt::format("GL shader does not compile: {}", log));
  }
  return s;
}

GLuint program(const std::string& vs, const std::string& fs) {
  const GLuint p = GL(glCreateProgram)();
  const GLuint v = compile(GL_VERTEX_SHADER, vs), f = compile(GL_FRAGMENT_SHADER, fs);
  GL(glAttachShader)(p, v);
  GL(glAttachShader)(p, f);
  GL(glLinkProgram)(p);
  GLint ok = 0;
  GL(glGetProgramiv)(p, GL_LINK_STATUS, &ok);
  if (!ok) {
    char log[4096];
    GL(glGetProgramInfoLog)(p, sizeof log, nullptr, log);
    throw InternalError(fmt::format("GL program does not link: {}", log));
  }
  GL(glDeleteShader)(v);
  GL(glDeleteShader)(f);
  return p;
}

// ---------------------------------------------------------------- shaders

const char* kCommon = R"(#version 330 core
uniform mat4 uView;   // world (shifted to the sample centre) -> eye
uniform mat4 uProj;   // eye -> clip, for this tile
uniform bool uOrtho;
uniform int uLights;
uniform vec3 uLight[4];  // towards each light, eye space, unit
uniform float uAmbient, uDiffuse, uSpecular, uShininess;
uniform int uCuts;
uniform vec4 uCut[8];  // eye space: keeps dot(xyz, p) + w <= 0
uniform int uCells;
uniform vec4 uCell[6];  // a periodic cell's faces, eye space: inside dot(xyz, p) + w <= 0
// the ray parameters of ro + t rd inside the periodic cell, intersected
// into [lo, hi]; the face where it enters (-1: none)
int cell_clip(vec3 ro, vec3 rd, inout float lo, inout float hi) {
  int entry = -1;
  for (int i = 0; i < uCells; ++i) {
    float nd = dot(uCell[i].xyz, rd), c = -(dot(uCell[i].xyz, ro) + uCell[i].w);
    if (nd > 0.0) hi = min(hi, c / nd);
    else if (nd < 0.0) { if (c / nd > lo) { lo = c / nd; entry = i; } }
    else if (c < 0.0) hi = lo - 1.0;
  }
  return entry;
}
bool in_cell(vec3 p) {
  for (int i = 0; i < uCells; ++i)
    if (dot(uCell[i].xyz, p) + uCell[i].w > 0.0) return false;
  return true;
}
vec3 phong(vec3 colour, vec3 n, vec3 v) {
  if (dot(n, v) < 0.0) n = -n;  // two-sided
  float diffuse = 0.0, spec = 0.0;
  for (int i = 0; i < uLights; ++i) {
    float ndl = max(dot(n, uLight[i]), 0.0);
    vec3 r = reflect(-uLight[i], n);
    diffuse += ndl;
    spec += ndl > 0.0 ? pow(max(dot(r, v), 0.0), uShininess) : 0.0;
  }
  return min(colour * (uAmbient + uDiffuse * diffuse) + vec3(uSpecular * spec), vec3(1.0));
}
float depth_of(vec3 p) {  // window depth of an eye-space point
  vec4 c = uProj * vec4(p, 1.0);
  return c.z / c.w * 0.5 + 0.5;
}
)";

const std::string kSurfaceVs = std::string(kCommon) + R"(
layout(location = 0) in vec3 aPos;
layout(location = 1) in vec3 aNormal;
out vec3 vPos;
out vec3 vNormal;
out float gl_ClipDistance[8];
void main() {
  vec4 e = uView * vec4(aPos, 1.0);
  vPos = e.xyz;
  vNormal = mat3(uView) * aNormal;
  for (int i = 0; i < 8; ++i) gl_ClipDistance[i] = i < uCuts ? -(dot(uCut[i].xyz, e.xyz) + uCut[i].w) : 1.0;
  gl_Position = uProj * e;
}
)";

// Opaque (uWeighted false) or weighted blended OIT accumulation (true).
// uCap: draw the cut face instead of the surface, for back faces that are
// the first surface behind a cut (the opaque pass culls the rest by the
// depth test against the front faces; the translucent one compares with
// the front faces' depth in uFrontDepth).
const std::string kSurfaceFs = std::string(kCommon) + R"(
in vec3 vPos;
in vec3 vNormal;
uniform vec3 uColour;
uniform float uOpacity;
uniform bool uSmooth, uWeighted, uCap;
uniform sampler2D uFrontDepth;
layout(location = 0) out vec4 oColour;
layout(location = 1) out float oReveal;
void main() {
  vec3 dir = uOrtho ? vec3(0.0, 0.0, -1.0) : normalize(vPos);
  vec3 n = normalize(cross(dFdx(vPos), dFdy(vPos)));
  if (uSmooth && length(vNormal) > 0.0) n = normalize(vNormal);
  float z = uOrtho ? -vPos.z : length(vPos);
  if (!uCap && !in_cell(vPos)) discard;  // a periodic copy's part outside the cell
  if (uCap) {
    if (uWeighted && gl_FragCoord.z >= texelFetch(uFrontDepth, ivec2(gl_FragCoord.xy), 0).r) discard;
    vec3 o = uOrtho ? vec3(vPos.xy, 0.0) : vec3(0.0);
    float lo = 0.0;
    int plane = -1;
    for (int i = 0; i < uCuts; ++i) {
      float nd = dot(uCut[i].xyz, dir), c = -(dot(uCut[i].xyz, o) + uCut[i].w);
      if (nd < 0.0 && c / nd > lo) { lo = c / nd; plane = i; }
    }
    if (plane < 0 || !in_cell(o + lo * dir)) discard;
    n = uCut[plane].xyz;
    z = uOrtho ? lo : lo;
  }
  vec3 c = phong(uColour, n, -dir);
  if (!uWeighted) {
    oColour = vec4(c, 1.0);
    oReveal = 0.0;
    return;
  }
  // McGuire & Bavoil's weight, eq. 10
  float w = uOpacity * clamp(10.0 / (1e-5 + pow(z / 200.0, 4.0)), 1e-2, 3e3);
  oColour = vec4(c * uOpacity, uOpacity) * w;
  oReveal = uOpacity;
}
)";

const char* kCompositeVs = R"(#version 330 core
void main() {
  vec2 p = vec2((gl_VertexID & 1) * 4.0 - 1.0, (gl_VertexID & 2) * 2.0 - 1.0);
  gl_Position = vec4(p, 0.0, 1.0);
}
)";

const char* kCompositeFs = R"(#version 330 core
uniform sampler2D uAccum;
uniform sampler2D uReveal;
out vec4 oColour;
void main() {
  ivec2 p = ivec2(gl_FragCoord.xy);
  vec4 a = texelFetch(uAccum, p, 0);
  float r = texelFetch(uReveal, p, 0).r;  // product of (1 - alpha)
  if (r >= 1.0) discard;
  vec3 c = a.rgb / max(a.a, 1e-5);
  oColour = vec4(c, 1.0 - r);  // blended over the background with (alpha, 1 - alpha)
}
)";

const std::string kAtomVs = std::string(kCommon) + R"(
layout(location = 0) in vec3 aCentre;
layout(location = 1) in float aRadius;
layout(location = 2) in vec4 aColour;
out vec3 vPos;
flat out vec3 vCentre;
flat out float vRadius;
flat out vec4 vColour;
void main() {
  vec3 c = (uView * vec4(aCentre, 1.0)).xyz;
  vec2 corner = vec2((gl_VertexID & 1) == 0 ? -1.0 : 1.0, (gl_VertexID & 2) == 0 ? -1.0 : 1.0);
  // The quad faces the eye through the centre, sized to the tangent cone
  // there: every ray that meets the sphere crosses it. (A quad in the near
  // tangent plane with depth_greater ran slower on llvmpipe, 3.3 s vs 2.9 s.)
  vec3 axis = uOrtho ? vec3(0.0, 0.0, 1.0) : normalize(c);
  float s = aRadius;
  if (!uOrtho) {
    float d = length(c);
    if (d <= aRadius * 1.0001) { gl_Position = vec4(2.0, 2.0, 2.0, 1.0); return; }  // the eye is inside
    s = aRadius * d / sqrt(d * d - aRadius * aRadius);
  }
  vec3 u = normalize(abs(axis.y) < 0.9 ? cross(axis, vec3(0.0, 1.0, 0.0)) : cross(axis, vec3(1.0, 0.0, 0.0)));
  vec3 v = cross(axis, u);
  vPos = c + s * (corner.x * u + corner.y * v);
  vCentre = c;
  vRadius = aRadius;
  vColour = aColour;
  gl_Position = uProj * vec4(vPos, 1.0);
}
)";

const std::string kAtomFs = std::string(kCommon) + R"(
in vec3 vPos;
flat in vec3 vCentre;
flat in float vRadius;
flat in vec4 vColour;
out vec4 oColour;
void main() {
  vec3 o = uOrtho ? vec3(vPos.xy, 0.0) : vec3(0.0);
  vec3 d = uOrtho ? vec3(0.0, 0.0, -1.0) : normalize(vPos);
  vec3 oc = o - vCentre;
  float b = dot(oc, d), c = dot(oc, oc) - vRadius * vRadius, disc = b * b - c;
  if (disc < 0.0) discard;
  // --wrap: the ball cut by the periodic cell's faces, the cut face flat
  float lo = -b - sqrt(disc), hi = -b + sqrt(disc);
  int face = cell_clip(o, d, lo, hi);
  if (!(lo <= hi)) discard;
  vec3 p = o + lo * d;
  vec3 n = face >= 0 ? uCell[face].xyz : (p - vCentre) / vRadius;
  gl_FragDepth = depth_of(p);
  oColour = vec4(phong(vColour.rgb, n, -d), vColour.a);
}
)";

// Projected tetrahedra, one instance per tet: its front faces are
// rasterised and each fragment integrates the ray's segment through the
// tet exactly as the CPU cell projection does (planes of the barycentric
// coordinates, linear values, pieces absorbing under 10 %). Brick boxes
// come back to front, each clipping its segments to the box (uBox), and
// inside a box its tets come sorted back to front; they blend with
// premultiplied "over".
const std::string kVolumeVs = std::string(kCommon) + R"(
layout(location = 0) in vec3 aP0;
layout(location = 1) in vec3 aP1;
layout(location = 2) in vec3 aP2;
layout(location = 3) in vec3 aP3;
layout(location = 4) in vec4 aV0;
layout(location = 5) in vec4 aV1;
layout(location = 6) in vec4 aV2;
layout(location = 7) in vec4 aV3;
out vec3 vPos;
flat out vec4 vM[4];
flat out vec4 vVal[4];
void main() {
  vec3 p[4] = vec3[4]((uView * vec4(aP0, 1.0)).xyz, (uView * vec4(aP1, 1.0)).xyz, (uView * vec4(aP2, 1.0)).xyz,
                      (uView * vec4(aP3, 1.0)).xyz);
  int f = gl_VertexID / 3, k = gl_VertexID % 3;
  int a = (f + 1) % 4, b = (f + 2) % 4, c = (f + 3) % 4;
  if (dot(cross(p[b] - p[a], p[c] - p[a]), p[f] - p[a]) > 0.0) { int t = b; b = c; c = t; }  // outward winding
  vPos = p[k == 0 ? a : (k == 1 ? b : c)];
  gl_Position = uProj * vec4(vPos, 1.0);
  vec3 e1 = p[1] - p[0], e2 = p[2] - p[0], e3 = p[3] - p[0];
  float det = dot(e1, cross(e2, e3));
  vec3 m1 = cross(e2, e3) / det, m2 = cross(e3, e1) / det, m3 = cross(e1, e2) / det;
  float k1 = -dot(m1, p[0]), k2 = -dot(m2, p[0]), k3 = -dot(m3, p[0]);
  vM[0] = vec4(-(m1 + m2 + m3), 1.0 - k1 - k2 - k3);
  vM[1] = vec4(m1, k1);
  vM[2] = vec4(m2, k2);
  vM[3] = vec4(m3, k3);
  vVal[0] = aV0;
  vVal[1] = aV1;
  vVal[2] = aV2;
  vVal[3] = aV3;
}
)";

const std::string kVolumeFs = std::string(kCommon) + R"(
in vec3 vPos;
flat in vec4 vM[4];
flat in vec4 vVal[4];
uniform bool uColormap;
uniform int uEntries;
uniform vec4 uEntry[64];     // value, r, g, b
uniform float uOpacity[64];  // opacity per A
uniform float uDensity;
uniform int uBoxes;
uniform vec4 uBox[6];  // the brick's box faces, eye space: inside dot(xyz, p) + w <= 0
out vec4 oColour;
vec3 acc = vec3(0.0);
float trans = 1.0;
// [lo, hi] of ro + t rd narrowed to the half-space dot(xyz, p) + w <= 0;
// false when the ray runs parallel to its plane outside it
bool keep_inside(vec4 h, vec3 ro, vec3 rd, inout float lo, inout float hi) {
  float nd = dot(h.xyz, rd), c = -(dot(h.xyz, ro) + h.w);
  if (nd > 0.0) hi = min(hi, c / nd);
  else if (nd < 0.0) lo = max(lo, c / nd);
  else if (c < 0.0) return false;
  return true;
}
void piece(vec4 c0, vec4 c1, float len) {  // colour and extinction linear over len
  if (!(len > 0.0)) return;
  int n = clamp(int(ceil(max(c0.a, c1.a) * len / 0.1)), 1, 256);
  float l = len / float(n);
  for (int p = 0; p < n; ++p) {
    float fa = float(p) / float(n), fb = float(p + 1) / float(n);
    float x = mix(c0.a, c1.a, 0.5 * (fa + fb)) * l;
    if (!(x > 0.0)) continue;
    float e = exp(-x), alpha = 1.0 - e;
    float g = x < 1e-4 ? x * (0.5 - x / 3.0) : alpha / x - e;
    vec3 ca = mix(c0.rgb, c1.rgb, fa), cb = mix(c0.rgb, c1.rgb, fb);
    acc += trans * (ca * alpha + (cb - ca) * g);
    trans *= e;
  }
}
vec4 map_at(float v) {  // colour and extinction of the colour map at v
  int i = 0;
  while (i + 1 < uEntries && uEntry[i + 1].x <= v) ++i;
  vec4 c;
  float a;
  if (v <= uEntry[0].x) { c = vec4(uEntry[0].yzw, 0.0); a = uOpacity[0]; }
  else if (i + 1 >= uEntries) { c = vec4(uEntry[uEntries - 1].yzw, 0.0); a = uOpacity[uEntries - 1]; }
  else {
    float f = (v - uEntry[i].x) / (uEntry[i + 1].x - uEntry[i].x);
    c = vec4(mix(uEntry[i].yzw, uEntry[i + 1].yzw, f), 0.0);
    a = mix(uOpacity[i], uOpacity[i + 1], f);
  }
  c.a = -log(1.0 - min(a, 0.999999)) * uDensity;
  return c;
}
void main() {
  vec3 ro = uOrtho ? vec3(vPos.xy, 0.0) : vec3(0.0);
  vec3 rd = uOrtho ? vec3(0.0, 0.0, -1.0) : vPos;
  float lo = 0.0, hi = 1e30;
  float a[4], b[4];
  for (int i = 0; i < 4; ++i) {
    a[i] = dot(vM[i].xyz, ro) + vM[i].w;
    b[i] = dot(vM[i].xyz, rd);
    if (b[i] > 0.0) lo = max(lo, -a[i] / b[i]);
    else if (b[i] < 0.0) hi = min(hi, -a[i] / b[i]);
  }
  for (int i = 0; i < uCuts; ++i)
    if (!keep_inside(uCut[i], ro, rd, lo, hi)) discard;
  for (int i = 0; i < uBoxes; ++i)  // the brick's box: its part of the segment
    if (!keep_inside(uBox[i], ro, rd, lo, hi)) discard;
  cell_clip(ro, rd, lo, hi);
  if (!(lo < hi)) discard;
  vec4 v0 = vec4(0.0), v1 = vec4(0.0);
  for (int i = 0; i < 4; ++i) {
    v0 += max(a[i] + lo * b[i], 0.0) * vVal[i];
    v1 += max(a[i] + hi * b[i], 0.0) * vVal[i];
  }
  float len = (hi - lo) * length(rd);
  if (!uColormap) {
    piece(v0, v1, len);
  } else {
    float s0 = v0.x, s1 = v1.x, from = 0.0;
    vec4 ca = map_at(s0);
    bool up = s1 > s0;
    for (int k = 0; k < uEntries; ++k) {
      int e = up ? k : uEntries - 1 - k;
      float v = uEntry[e].x;
      if (!(up ? (v > s0 && v < s1) : (v < s0 && v > s1))) continue;
      float to = (v - s0) / (s1 - s0);
      vec4 cb = map_at(v);
      piece(ca, cb, len * (to - from));
      from = to;
      ca = cb;
    }
    piece(ca, map_at(s1), len * (1.0 - from));
  }
  oColour = vec4(acc, 1.0 - trans);
}
)";

// ---------------------------------------------------------------- matrices

using Mat4f = std::array<float, 16>;  ///< row-major (uploaded transposed)

Mat4 mul(const Mat4& a, const Mat4& b) {
  Mat4 r{};
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j) {
      double s = 0;
      for (int k = 0; k < 4; ++k) s += a[size_t(4 * i + k)] * b[size_t(4 * k + j)];
      r[size_t(4 * i + j)] = s;
    }
  return r;
}

Mat4f to_float(const Mat4& m) {
  Mat4f f;
  for (size_t i = 0; i < 16; ++i) f[i] = float(m[i]);
  return f;
}

/// The projection of pixels [x0, x0 + w) x [y0, y0 + h) (y down) of a
/// W x H image as its own viewport: the full projection followed by the
/// scale and shift that map the tile's NDC range onto [-1, 1].
Mat4 tile_projection(const Mat4& proj, int W, int H, int x0, int y0, int w, int h) {
  const double a = 2.0 * x0 / W - 1, b = 2.0 * (x0 + w) / W - 1;
  const double top = 1 - 2.0 * y0 / H, bottom = 1 - 2.0 * (y0 + h) / H;
  const Mat4 m = {2 / (b - a), 0, 0, -(a + b) / (b - a), 0, 2 / (top - bottom), 0, -(top + bottom) / (top - bottom),
                  0, 0, 1, 0, 0, 0, 0, 1};
  return mul(m, proj);
}

/// An axis-aligned box `a` inside `b` (closed).
bool inside(const Bounds3& a, const Bounds3& b) {
  return a.lo[0] >= b.lo[0] && a.lo[1] >= b.lo[1] && a.lo[2] >= b.lo[2] && a.hi[0] <= b.hi[0] && a.hi[1] <= b.hi[1] &&
         a.hi[2] <= b.hi[2];
}

/// Boxes sharing interior points (touching faces do not count: a segment
/// there has no length).
bool overlaps(const Bounds3& a, const Bounds3& b) {
  return a.lo[0] < b.hi[0] && a.hi[0] > b.lo[0] && a.lo[1] < b.hi[1] && a.hi[1] > b.lo[1] && a.lo[2] < b.hi[2] &&
         a.hi[2] > b.lo[2];
}

/// Rows of the GL volume's bands: fixed, so the image does not depend on
/// --mem (each band draws every box once).
constexpr int kVolumeBand = 512;

// ---------------------------------------------------------------- the renderer

class GlRenderer {
 public:
  GlRenderer(const Store& store, const Scene& scene, uint64_t mem) : store_(store), scene_(scene), mem_(mem) {}
  RenderReport run(const RowSink& sink);

 private:
  void prepare();
  void upload_uniforms(GLuint prog, const Mat4& proj) const;
  void draw_surface(const Mat4& proj);
  void draw_atoms(const Mat4& proj);
  void prepare_volume();
  void draw_volume(const Mat4& proj);
  struct Geometry {
    GLuint vao = 0, vbo = 0;
    GLsizei count = 0;  ///< vertices (surface) or instances (atoms)
  };
  const Geometry& surface_of(size_t brick);
  LegendSpec legend_spec() const;

  const Store& store_;
  const Scene& scene_;
  uint64_t mem_;
  bool atoms_ = false;
  std::unique_ptr<MeshReader> mesh_;
  /// A periodic mesh (or --wrap atoms): copies at the translates that meet
  /// the cell, clipped to it
  CellClip clip_{Box()};
  std::unique_ptr<VertexSource> verts_;
  /// The density surface, drawn instead of the alpha one where prep made it
  std::unique_ptr<DensitySurfaceSource> dens_;
  uint64_t surface_triangles(size_t b) const { return dens_ ? dens_->count(b) : mesh_->triangle_brick_count()[b]; }
  std::unique_ptr<ColorMap> cmap_;
  Channel channel_;
  bool have_defects_ = false;
  Camera cam_;
  Vec3 centre_{};
  Mat4 view_{};  ///< world shifted by -centre_ -> eye
  std::vector<size_t> order_;  ///< bricks, nearest first
  std::unique_ptr<GlContext> gl_;
  GLuint surface_prog_ = 0, composite_prog_ = 0, atom_prog_ = 0;
  GLuint oit_fbo_ = 0, accum_ = 0, reveal_ = 0, empty_vao_ = 0;
  std::map<size_t, Geometry> surfaces_;
  uint64_t surface_bytes_ = 0;
  // atoms: opaque per brick, translucent sorted per tile
  std::map<size_t, Geometry> atoms_opaque_;
  struct Instance {
    float c[3], r, rgba[4];
  };
  std::vector<Instance> translucent_;
  bool collected_ = false;  ///< the translucent atoms are gathered on the first tile
  // volume: per brick box, back to front, the tets that reach into it,
  // sorted back to front (28 floats: 4 positions, 4 values)
  bool volume_ = false;
  struct VolTet {
    double d, d2;  ///< the sort keys (power distance, or depth then power distance)
    uint64_t ids;  ///< the atom ids' hash: ties
    std::array<float, 28> f;
  };
  /// What a drawn tet costs at once: its record, its sorted floats, their
  /// GL buffer and llvmpipe's copies (about 490 bytes a tet of resident set
  /// measured on 1.5M tets; bench/RESULTS.md).
  static constexpr uint64_t kVolTetBytes = 512;
  void volume_records(size_t b, const std::function<void(VolTet&&, const Bounds3&)>& sink);
  /// Draws the tets of brick b's box part `box` (and the straddlers there),
  /// split in halves, far one first, while they do not fit the budget.
  void draw_box(size_t b, const Bounds3& box, int depth);
  Bounds3 vol_domain_;  ///< the union of the bricks' regions
  /// The world half-space h . x + w <= 0 in eye space (4 floats).
  void eye_plane(const Vec3& h, double w, float* out) const;
  GLuint volume_prog_ = 0;
  std::vector<Bounds3> vol_box_;   ///< per brick: its region, infinite at the sample's outer faces
  std::vector<size_t> vol_order_;  ///< every brick, farthest first
  uint64_t vol_budget_ = 0;        ///< bytes of tets held at once (3/8 of --mem)
  bool vol_resident_ = true;       ///< every box's tets fit the budget: drawn from memory in every band
  std::vector<std::vector<VolTet>> vol_straddle_, vol_own_;
  std::map<size_t, Geometry> vol_geom_;
  RenderReport report_;
};

void GlRenderer::prepare() {
  atoms_ = scene_.mode == RenderMode::Atoms;
  volume_ = scene_.mode == RenderMode::Volume;
  const StoreMeta& m = store_.meta();
  if (m.atoms == 0) throw InputError(fmt::format("{}: the store has no atoms", store_.path()));
  DefectInfo di;
  have_defects_ = read_defect_info(store_, di);
  if (volume_) {
    mesh_ = std::make_unique<MeshReader>(store_, scene_mesh_kind(store_, scene_));
    report_.mesh = mesh_->kind() == MeshKind::Simplified ? "simplified" : "full";
    channel_ = resolve_channel(store_, scene_.color_by, have_defects_);
    report_.channel = channel_.kind == Channel::DefectFormula ? "defects (positional, extra, vacancy)" : channel_.name;
  } else if (!atoms_) {
    mesh_ = std::make_unique<MeshReader>(store_);  // says which prep to run when there is no mesh
    channel_.kind = Channel::Species;
    report_.channel = "surface";
  } else {
    MeshInfo mi;
    if (read_mesh_info(store_, mi)) mesh_ = std::make_unique<MeshReader>(store_);
    channel_ = resolve_channel(store_, scene_.atom_color_by, have_defects_, "atoms.color_by");
    if (scene_.clean_opacity < 1 && !have_defects_)
      throw InputError(fmt::format("{}: atoms.clean_opacity needs defect values; run 'mvis prep {} --crystal SPEC' "
                                   "first",
                                   store_.path(), store_.path()));
    if (channel_.kind == Channel::DefectFormula)
      throw InputError("atoms.color_by: 'defects' is the volume formula; colour atoms by species or by a channel "
                       "(e.g. defect_scalar)");
    report_.channel = channel_.name;
  }
  verts_ = std::make_unique<VertexSource>(store_, mesh_.get(), scene_, channel_, std::max<uint64_t>(mem_ / 4, 16u << 20),
                                          atoms_ && scene_.clean_opacity < 1);
  // atom balls take each species' own colour without a map; the volume
  // maps species like any channel (channel_colormap gives each its colour)
  if (channel_.kind != Channel::DefectFormula && (volume_ || channel_.kind != Channel::Species)) {
    cmap_ = std::make_unique<ColorMap>(channel_colormap(scene_, *verts_, store_.bricks().size(), channel_));
    report_.range_lo = cmap_->lo();
    report_.range_hi = cmap_->hi();
  }
  // atoms: a cut through a periodic cell asks for the images too, so the
  // cut face is filled up to the cell's faces as in the other modes
  if (atoms_ ? scene_.atoms_wrap || !scene_.cuts.empty() : mesh_->has_images()) clip_ = CellClip(m.box);
  if (!atoms_ && !volume_) dens_ = DensitySurfaceSource::open(store_);
  Bounds3 drawn = render_bounds(m);
  if (dens_) {  // the density surface lies a little outside the atoms
    drawn.extend(dens_->bounds().lo);
    drawn.extend(dens_->bounds().hi);
  }
  cam_ = scene_camera(scene_, drawn.lo, drawn.hi);
  centre_ = 0.5 * (drawn.lo + drawn.hi);
  // view of shifted coordinates: V (p' + c) = R p' + (R c + t)
  view_ = cam_.view();
  for (int i = 0; i < 3; ++i)
    view_[size_t(4 * i + 3)] += view_[size_t(4 * i)] * centre_[0] + view_[size_t(4 * i + 1)] * centre_[1] +
                                view_[size_t(4 * i + 2)] * centre_[2];
  // nearest first (stream/visibility.h), the same order as the CPU modes
  for (size_t b : visibility_order(store_.bricks(), view_point(cam_)))
    if (store_.bricks()[b].count) order_.push_back(b);

  // llvmpipe's rasteriser threads: mvis's thread count unless set
  if (!std::getenv("LP_NUM_THREADS"))
    setenv("LP_NUM_THREADS", std::to_string(tbb::this_task_arena::max_concurrency()).c_str(), 1);
  gl_ = std::make_unique<GlContext>(std::min(scene_.width, GlContext::max_tile()),
                                    std::min(scene_.height, volume_ ? kVolumeBand : GlContext::max_tile()));
  const int tw = gl_->width(), th = gl_->height();
  surface_prog_ = program(kSurfaceVs, kSurfaceFs);
  composite_prog_ = program(kCompositeVs, kCompositeFs);
  atom_prog_ = program(kAtomVs, kAtomFs);
  if (volume_) {
    volume_prog_ = program(kVolumeVs, kVolumeFs);
    prepare_volume();
  }
  GL(glGenVertexArrays)(1, &empty_vao_);
  if (!atoms_ && scene_.surface_opacity < 1) {
    GL(glGenFramebuffers)(1, &oit_fbo_);
    GL(glBindFramebuffer)(GL_FRAMEBUFFER, oit_fbo_);
    GL(glGenTextures)(1, &accum_);
    GL(glBindTexture)(GL_TEXTURE_2D, accum_);
    GL(glTexImage2D)(GL_TEXTURE_2D, 0, GL_RGBA32F, tw, th, 0, GL_RGBA, GL_FLOAT, nullptr);
    GL(glTexParameteri)(GL_TEXTURE_2D, GL_TEXTURE_MIN_FILTER, GL_NEAREST);  // no mipmaps: complete
    GL(glTexParameteri)(GL_TEXTURE_2D, GL_TEXTURE_MAG_FILTER, GL_NEAREST);
    GL(glFramebufferTexture2D)(GL_FRAMEBUFFER, GL_COLOR_ATTACHMENT0, GL_TEXTURE_2D, accum_, 0);
    GL(glGenTextures)(1, &reveal_);
    GL(glBindTexture)(GL_TEXTURE_2D, reveal_);
    GL(glTexImage2D)(GL_TEXTURE_2D, 0, GL_R32F, tw, th, 0, GL_RED, GL_FLOAT, nullptr);
    GL(glTexParameteri)(GL_TEXTURE_2D, GL_TEXTURE_MIN_FILTER, GL_NEAREST);
    GL(glTexParameteri)(GL_TEXTURE_2D, GL_TEXTURE_MAG_FILTER, GL_NEAREST);
    GL(glFramebufferTexture2D)(GL_FRAMEBUFFER, GL_COLOR_ATTACHMENT1, GL_TEXTURE_2D, reveal_, 0);
    // no depth attachment: the accumulation reads the front faces' depth as a texture
    if (GL(glCheckFramebufferStatus)(GL_FRAMEBUFFER) != GL_FRAMEBUFFER_COMPLETE)
      throw IoError("OSMesa: the transparency framebuffer is incomplete");
  }
  check_gl("setup");
}

void GlRenderer::upload_uniforms(GLuint prog, const Mat4& proj) const {
  GL(glUseProgram)(prog);
  const Mat4f v = to_float(view_), p = to_float(proj);
  GL(glUniformMatrix4fv)(GL(glGetUniformLocation)(prog, "uView"), 1, GL_TRUE, v.data());
  GL(glUniformMatrix4fv)(GL(glGetUniformLocation)(prog, "uProj"), 1, GL_TRUE, p.data());
  GL(glUniform1i)(GL(glGetUniformLocation)(prog, "uOrtho"), cam_.orthographic ? 1 : 0);
  std::vector<float> lights;  // the camera frame is GL's eye space
  for (const Vec3& l : scene_.lights)
    for (int k = 0; k < 3; ++k) lights.push_back(float(normalized(l)[k]));
  GL(glUniform1i)(GL(glGetUniformLocation)(prog, "uLights"), int(scene_.lights.size()));
  GL(glUniform3fv)(GL(glGetUniformLocation)(prog, "uLight"), GLsizei(scene_.lights.size()), lights.data());
  GL(glUniform1f)(GL(glGetUniformLocation)(prog, "uAmbient"), float(scene_.ambient));
  GL(glUniform1f)(GL(glGetUniformLocation)(prog, "uDiffuse"), float(scene_.diffuse));
  GL(glUniform1f)(GL(glGetUniformLocation)(prog, "uSpecular"), float(scene_.specular));
  GL(glUniform1f)(GL(glGetUniformLocation)(prog, "uShininess"), float(scene_.shininess));
  // cut planes: n . (x - p) <= 0 with x = world
  const int cuts = int(std::min<size_t>(scene_.cuts.size(), kMaxCuts));
  std::vector<float> planes(4 * kMaxCuts, 0.f);
  for (int i = 0; i < cuts; ++i) {
    const Vec3 n = normalized(scene_.cuts[size_t(i)].normal);
    eye_plane(n, -dot(n, scene_.cuts[size_t(i)].point), &planes[size_t(4 * i)]);
  }
  const auto faces = clip_.halfspaces();
  std::vector<float> cell(4 * 6, 0.f);
  for (size_t i = 0; i < faces.size(); ++i) {
    const Vec3 h{faces[i][0], faces[i][1], faces[i][2]};
    const double len = norm(h);  // unit normals: the atoms' cut face is shaded with them
    eye_plane((1 / len) * h, faces[i][3] / len, &cell[4 * i]);
  }
  GL(glUniform1i)(GL(glGetUniformLocation)(prog, "uCells"), int(faces.size()));
  GL(glUniform4fv)(GL(glGetUniformLocation)(prog, "uCell"), 6, cell.data());
  GL(glUniform1i)(GL(glGetUniformLocation)(prog, "uCuts"), cuts);
  GL(glUniform4fv)(GL(glGetUniformLocation)(prog, "uCut"), kMaxCuts, planes.data());
}

void GlRenderer::eye_plane(const Vec3& h, double w, float* out) const {
  // a world half-space h . x + w <= 0 is (R h) . e + w - (R h) . t <= 0 for
  // the eye point e = R x + t
  const Mat4 V = cam_.view();
  Vec3 ne{0, 0, 0};
  for (int r = 0; r < 3; ++r) ne[r] = V[size_t(4 * r)] * h[0] + V[size_t(4 * r + 1)] * h[1] + V[size_t(4 * r + 2)] * h[2];
  const Vec3 t{V[3], V[7], V[11]};
  out[0] = float(ne[0]);
  out[1] = float(ne[1]);
  out[2] = float(ne[2]);
  out[3] = float(w - dot(ne, t));
}

const GlRenderer::Geometry& GlRenderer::surface_of(size_t b) {
  auto it = surfaces_.find(b);
  if (it != surfaces_.end()) return it->second;
  const uint64_t n = surface_triangles(b);
  std::vector<float> data;
  data.reserve(size_t(n) * 18);
  std::vector<ImageShift> shifts{{0, 0, 0}};
  uint64_t copies = 0;
  // a placed triangle, at each copy that meets the cell (the shader clips)
  auto emit = [&](const Vec3 (&p)[3], const std::array<const std::array<float, 3>*, 3>& nv) {
    if (clip_.active()) clip_.shifts(p, 3, shifts);
    for (const ImageShift& sh : shifts) {
      const Vec3 off = image_offset(store_.meta().box, sh) - centre_;
      for (size_t k = 0; k < 3; ++k) {
        const Vec3 q = p[k] + off;
        data.insert(data.end(), {float(q[0]), float(q[1]), float(q[2]), (*nv[k])[0], (*nv[k])[1], (*nv[k])[2]});
      }
    }
    copies += shifts.size();
  };
  if (dens_) {
    PlacedTri t;
    for (size_t ti = 0; ti < n; ++ti) {
      dens_->place(b, ti, t);
      emit(t.p, {&t.n[0], &t.n[1], &t.n[2]});
    }
  } else {
    std::vector<std::array<int64_t, 3>> rows;
    mesh_->triangles(mesh_->triangle_brick_offset()[b], n, rows);
    std::vector<TriImages> images;  // a periodic cell: each vertex at its atom plus its image shift
    if (mesh_->has_images()) mesh_->triangle_images(mesh_->triangle_brick_offset()[b], n, images);
    const Box& cell = store_.meta().box;
    std::map<size_t, std::shared_ptr<const BrickVerts>> held;
    const BrickVerts* last = nullptr;
    for (size_t ti = 0; ti < rows.size(); ++ti) {
      Vec3 p[3];
      std::array<const std::array<float, 3>*, 3> nv{};
      for (size_t k = 0; k < 3; ++k) {
        const uint64_t row = uint64_t(rows[ti][k]);
        if (!last || row < last->first || row >= last->first + last->pos.size()) {  // most rows are the brick's own
          auto& h = held[verts_->brick_of(row)];
          if (!h) h = verts_->get(verts_->brick_of(row));
          last = h.get();
        }
        const size_t i = size_t(row - last->first);
        p[k] = last->pos[i];
        nv[k] = &last->normal[i];
        if (!images.empty()) p[k] = p[k] + image_offset(cell, image_of(images[ti], k));
      }
      emit(p, nv);
    }
  }
  Geometry g;
  GL(glGenVertexArrays)(1, &g.vao);
  GL(glBindVertexArray)(g.vao);
  GL(glGenBuffers)(1, &g.vbo);
  GL(glBindBuffer)(GL_ARRAY_BUFFER, g.vbo);
  GL(glBufferData)(GL_ARRAY_BUFFER, GLsizeiptr(data.size() * sizeof(float)), data.data(), GL_STATIC_DRAW);
  GL(glEnableVertexAttribArray)(0);
  GL(glVertexAttribPointer)(0, 3, GL_FLOAT, GL_FALSE, 6 * sizeof(float), nullptr);
  GL(glEnableVertexAttribArray)(1);
  GL(glVertexAttribPointer)(1, 3, GL_FLOAT, GL_FALSE, 6 * sizeof(float), reinterpret_cast<void*>(3 * sizeof(float)));
  g.count = GLsizei(copies * 3);
  surface_bytes_ += data.size() * sizeof(float);
  report_.triangles += n;
  return surfaces_[b] = g;
}

void GlRenderer::draw_surface(const Mat4& proj) {
  GL(glEnable)(GL_DEPTH_TEST);
  for (int i = 0; i < kMaxCuts; ++i)
    if (i < int(scene_.cuts.size())) GL(glEnable)(GLenum(GL_CLIP_DISTANCE0 + i));
  auto draw_all = [&] {
    for (size_t b : order_) {
      if (surface_triangles(b) == 0) continue;
      const Geometry& g = surface_of(b);
      GL(glBindVertexArray)(g.vao);
      GL(glDrawArrays)(GL_TRIANGLES, 0, g.count);
      // keep the GPU copies while they fit a quarter of the budget
      if (surface_bytes_ > mem_ / 4) {
        GL(glDeleteBuffers)(1, &g.vbo);
        GL(glDeleteVertexArrays)(1, &g.vao);
        surface_bytes_ -= uint64_t(g.count) * 6 * sizeof(float);
        surfaces_.erase(b);
      }
    }
  };
  GL(glUseProgram)(surface_prog_);
  upload_uniforms(surface_prog_, proj);
  const Rgb& c = scene_.surface_color;
  GL(glUniform3f)(GL(glGetUniformLocation)(surface_prog_, "uColour"), c[0], c[1], c[2]);
  GL(glUniform1f)(GL(glGetUniformLocation)(surface_prog_, "uOpacity"), float(scene_.surface_opacity));
  GL(glUniform1i)(GL(glGetUniformLocation)(surface_prog_, "uSmooth"), scene_.smooth ? 1 : 0);
  GL(glUniform1i)(GL(glGetUniformLocation)(surface_prog_, "uCap"), 0);
  GL(glUniform1i)(GL(glGetUniformLocation)(surface_prog_, "uFrontDepth"), 2);
  const bool cuts = !scene_.cuts.empty();
  auto cull = [](GLenum face) {
    GL(glEnable)(GL_CULL_FACE);
    GL(glCullFace)(face);
  };
  if (scene_.surface_opacity >= 1) {
    GL(glUniform1i)(GL(glGetUniformLocation)(surface_prog_, "uWeighted"), 0);
    GL(glDisable)(GL_BLEND);
    GL(glDepthMask)(GL_TRUE);
    GL(glDepthFunc)(GL_LESS);
    if (cuts) cull(GL_BACK);  // front faces first; the cut faces next, where no front face is nearer
    draw_all();
    if (cuts) {
      cull(GL_FRONT);
      GL(glUniform1i)(GL(glGetUniformLocation)(surface_prog_, "uCap"), 1);
      draw_all();
    }
    GL(glDisable)(GL_CULL_FACE);
  } else {
    if (cuts) {  // the front faces' depth, for the cut faces' test
      GL(glColorMask)(GL_FALSE, GL_FALSE, GL_FALSE, GL_FALSE);
      GL(glUniform1i)(GL(glGetUniformLocation)(surface_prog_, "uWeighted"), 0);
      GL(glDepthMask)(GL_TRUE);
      cull(GL_BACK);
      draw_all();
      GL(glDisable)(GL_CULL_FACE);
      GL(glColorMask)(GL_TRUE, GL_TRUE, GL_TRUE, GL_TRUE);
    }
    // weighted blended OIT: accumulate every layer, then composite over the background
    GL(glBindFramebuffer)(GL_FRAMEBUFFER, oit_fbo_);
    const GLenum bufs[2] = {GL_COLOR_ATTACHMENT0, GL_COLOR_ATTACHMENT1};
    GL(glDrawBuffers)(2, bufs);
    const float zero[4] = {0, 0, 0, 0}, one[4] = {1, 1, 1, 1};
    GL(glClearBufferfv)(GL_COLOR, 0, zero);
    GL(glClearBufferfv)(GL_COLOR, 1, one);
    GL(glActiveTexture)(GL_TEXTURE2);
    GL(glBindTexture)(GL_TEXTURE_2D, gl_->depth_texture());
    GL(glUniform1i)(GL(glGetUniformLocation)(surface_prog_, "uWeighted"), 1);
    GL(glDisable)(GL_DEPTH_TEST);
    GL(glDepthMask)(GL_FALSE);
    GL(glEnable)(GL_BLEND);
    GL(glBlendFunci)(0, GL_ONE, GL_ONE);
    GL(glBlendFunci)(1, GL_ZERO, GL_ONE_MINUS_SRC_COLOR);
    draw_all();
    if (cuts) {
      cull(GL_FRONT);
      GL(glUniform1i)(GL(glGetUniformLocation)(surface_prog_, "uCap"), 1);
      draw_all();
      GL(glDisable)(GL_CULL_FACE);
    }
    GL(glDepthMask)(GL_TRUE);
    GL(glBindFramebuffer)(GL_FRAMEBUFFER, gl_->fbo());
    const GLenum buf = GL_COLOR_ATTACHMENT0;
    GL(glDrawBuffers)(1, &buf);
    GL(glEnable)(GL_BLEND);
    GL(glBlendFunc)(GL_SRC_ALPHA, GL_ONE_MINUS_SRC_ALPHA);
    GL(glUseProgram)(composite_prog_);
    GL(glActiveTexture)(GL_TEXTURE0);
    GL(glBindTexture)(GL_TEXTURE_2D, accum_);
    GL(glActiveTexture)(GL_TEXTURE1);
    GL(glBindTexture)(GL_TEXTURE_2D, reveal_);
    GL(glUniform1i)(GL(glGetUniformLocation)(composite_prog_, "uAccum"), 0);
    GL(glUniform1i)(GL(glGetUniformLocation)(composite_prog_, "uReveal"), 1);
    GL(glBindVertexArray)(empty_vao_);
    GL(glDrawArrays)(GL_TRIANGLES, 0, 3);
    GL(glDisable)(GL_BLEND);
    GL(glActiveTexture)(GL_TEXTURE0);
  }
  for (int i = 0; i < kMaxCuts; ++i) GL(glDisable)(GLenum(GL_CLIP_DISTANCE0 + i));
}

void GlRenderer::draw_atoms(const Mat4& proj) {
  GL(glEnable)(GL_DEPTH_TEST);
  GL(glUseProgram)(atom_prog_);
  upload_uniforms(atom_prog_, proj);
  const auto& species = store_.meta().species;
  auto instance = [&](const BrickVerts& v, size_t i, const Vec3& at, Instance& in) {
    const Vec3 p = at - centre_;
    in.c[0] = float(p[0]);
    in.c[1] = float(p[1]);
    in.c[2] = float(p[2]);
    const int32_t s = v.species[i];
    in.r = float(species[s].radius * scene_.radius_scale);
    Rgb col = species[s].color;
    if (cmap_) {
      const Rgba c = cmap_->at(v.value[i][0]);
      col = {c[0], c[1], c[2]};
    }
    const bool clean = !v.defect_scalar.empty() && v.defect_scalar[i] <= scene_.defect_threshold;
    in.rgba[0] = col[0];
    in.rgba[1] = col[1];
    in.rgba[2] = col[2];
    in.rgba[3] = clean ? float(scene_.clean_opacity) : 1.f;
  };
  auto kept = [&](const Vec3& p) {
    for (const auto& c : scene_.cuts)
      if (dot(c.normal, p - c.point) > 0) return false;
    return true;
  };
  auto upload = [&](const std::vector<Instance>& data, Geometry& g) {
    GL(glGenVertexArrays)(1, &g.vao);
    GL(glBindVertexArray)(g.vao);
    GL(glGenBuffers)(1, &g.vbo);
    GL(glBindBuffer)(GL_ARRAY_BUFFER, g.vbo);
    GL(glBufferData)(GL_ARRAY_BUFFER, GLsizeiptr(data.size() * sizeof(Instance)), data.data(), GL_STATIC_DRAW);
    GL(glEnableVertexAttribArray)(0);
    GL(glVertexAttribPointer)(0, 3, GL_FLOAT, GL_FALSE, sizeof(Instance), nullptr);
    GL(glVertexAttribDivisor)(0, 1);
    GL(glEnableVertexAttribArray)(1);
    GL(glVertexAttribPointer)(1, 1, GL_FLOAT, GL_FALSE, sizeof(Instance), reinterpret_cast<void*>(3 * sizeof(float)));
    GL(glVertexAttribDivisor)(1, 1);
    GL(glEnableVertexAttribArray)(2);
    GL(glVertexAttribPointer)(2, 4, GL_FLOAT, GL_FALSE, sizeof(Instance), reinterpret_cast<void*>(4 * sizeof(float)));
    GL(glVertexAttribDivisor)(2, 1);
    g.count = GLsizei(data.size());
  };
  // opaque atoms, brick by brick; the translucent ones are collected once
  const bool collect = !collected_;
  GL(glDisable)(GL_BLEND);
  GL(glDepthMask)(GL_TRUE);
  uint64_t bytes = 0;
  for (const auto& [b, g] : atoms_opaque_) bytes += uint64_t(g.count) * sizeof(Instance);
  for (size_t b : order_) {
    auto it = atoms_opaque_.find(b);
    Geometry g;
    if (it != atoms_opaque_.end()) {
      g = it->second;
    } else {
      const auto v = verts_->get(b);
      std::vector<Instance> opaque;
      const Box& cell = store_.meta().box;
      std::vector<ImageShift> shifts{{0, 0, 0}};
      for (size_t i = 0; i < v->pos.size(); ++i) {
        // each atom once, wrapped into a periodic cell (import stored it so
        // already); --wrap: also each image whose ball reaches into the
        // cell, the shader cutting every ball at the faces
        Vec3 at = v->pos[i];
        cell.wrap(at);
        if (clip_.active()) {
          const double r = store_.meta().species[v->species[i]].radius * scene_.radius_scale;
          Vec3 corners[8];
          for (int c = 0; c < 8; ++c)
            corners[c] = at + Vec3{c & 1 ? r : -r, c & 2 ? r : -r, c & 4 ? r : -r};
          clip_.shifts(corners, 8, shifts);
        }
        for (const ImageShift& sh : shifts) {
          const Vec3 p = at + image_offset(cell, sh);
          if (!kept(p)) continue;
          Instance in;
          instance(*v, i, p, in);
          if (in.rgba[3] >= 1)
            opaque.push_back(in);
          else if (collect && in.rgba[3] > 0)
            translucent_.push_back(in);
          if (collect) ++report_.atoms;
        }
      }
      upload(opaque, g);
    }
    GL(glBindVertexArray)(g.vao);
    GL(glDrawArraysInstanced)(GL_TRIANGLE_STRIP, 0, 4, g.count);
    if (it == atoms_opaque_.end()) {
      if (bytes + uint64_t(g.count) * sizeof(Instance) <= mem_ / 4) {
        atoms_opaque_[b] = g;
        bytes += uint64_t(g.count) * sizeof(Instance);
      } else {
        GL(glDeleteBuffers)(1, &g.vbo);
        GL(glDeleteVertexArrays)(1, &g.vao);
      }
    }
  }
  collected_ = true;
  if (translucent_.empty()) return;
  // translucent atoms back to front (the paper sorts atoms), blended over
  // the opaque ones; depth tested, not written
  std::vector<std::pair<float, uint32_t>> depth(translucent_.size());
  const Mat4 V = view_;
  for (size_t i = 0; i < translucent_.size(); ++i) {
    const float* c = translucent_[i].c;
    const double z = V[8] * c[0] + V[9] * c[1] + V[10] * c[2] + V[11];  // eye z, negative in front
    const double x = V[0] * c[0] + V[1] * c[1] + V[2] * c[2] + V[3], y = V[4] * c[0] + V[5] * c[1] + V[6] * c[2] + V[7];
    const double dist = cam_.orthographic ? -z : std::sqrt(x * x + y * y + z * z);
    depth[i] = {float(-dist), uint32_t(i)};  // farthest first; ties by index
  }
  std::sort(depth.begin(), depth.end());
  std::vector<Instance> sorted(translucent_.size());
  for (size_t i = 0; i < depth.size(); ++i) sorted[i] = translucent_[depth[i].second];
  Geometry g;
  upload(sorted, g);
  GL(glEnable)(GL_BLEND);
  GL(glBlendFunc)(GL_SRC_ALPHA, GL_ONE_MINUS_SRC_ALPHA);
  GL(glDepthMask)(GL_FALSE);
  GL(glBindVertexArray)(g.vao);
  GL(glDrawArraysInstanced)(GL_TRIANGLE_STRIP, 0, 4, g.count);
  GL(glDepthMask)(GL_TRUE);
  GL(glDisable)(GL_BLEND);
  GL(glDeleteBuffers)(1, &g.vbo);
  GL(glDeleteVertexArrays)(1, &g.vao);
}

void GlRenderer::prepare_volume() {
  // Sort-last by bricks, as the CPU modes: the bricks' boxes are disjoint
  // and tile the sample, so drawing them back to front, each clipped to its
  // own box, is an exact visibility order between bricks. A box draws every
  // tet that reaches into it: its own and its neighbours' that straddle its
  // faces (the shader clips each ray segment to the box). Inside a box the
  // tets go back to front by the power distance of the eye to their
  // circumspheres: an exact visibility order for Delaunay tets (and for
  // their alpha subsets, and for the pieces a box clips off them).
  // Orthographic: the eye at infinity, so the circumcentre's depth, then
  // the power distance. Ties by atom ids.
  const auto& bricks = store_.bricks();
  Bounds3& domain = vol_domain_;
  for (const BrickInfo& bi : bricks) domain.extend(bi.region);
  vol_box_.resize(bricks.size());
  for (size_t b = 0; b < bricks.size(); ++b) {
    // the sample's outer faces do not clip: nothing lies beyond them but
    // what the cell clip or the cut planes already decide
    Bounds3 box = bricks[b].region;
    for (size_t k = 0; k < 3; ++k) {
      if (box.lo[k] <= domain.lo[k]) box.lo[k] = -Bounds3::kInf;
      if (box.hi[k] >= domain.hi[k]) box.hi[k] = Bounds3::kInf;
    }
    vol_box_[b] = box;
  }
  // every box, empty ones too (a neighbour's tets may cross them), back to front
  const auto near_first = visibility_order(bricks, view_point(cam_));
  vol_order_.assign(near_first.rbegin(), near_first.rend());
  // three eighths of --mem: the vertex cache takes a quarter, OSMesa
  // (about 200 MiB of its own) and the image the rest
  vol_budget_ = std::max<uint64_t>(mem_ / 8 * 3, 1u << 20);
  // One pass over the bricks: the straddlers go to the boxes they reach;
  // the bricks' own tets are kept too while everything fits the budget
  // (then each box is drawn from memory in every band), else dropped and
  // read again box by box when drawn.
  vol_straddle_.assign(bricks.size(), {});
  vol_own_.assign(bricks.size(), {});
  uint64_t straddlers = 0, owned = 0;  // tets held
  vol_resident_ = true;
  // stream: read each box's own tets again when it is drawn
  auto stream = [&] {
    vol_resident_ = false;
    for (auto& o : vol_own_) std::vector<VolTet>().swap(o);
    owned = 0;
  };
  for (size_t b : near_first) {
    const uint64_t n = mesh_->tet_brick_count()[b];
    if (!n) continue;
    const Bounds3& ob = vol_box_[b];
    if (vol_resident_ && owned + straddlers + n > vol_budget_ / kVolTetBytes) stream();
    if (vol_resident_) vol_own_[b].reserve(size_t(n));
    auto keep_own = [&](VolTet&& t) {
      if (!vol_resident_) return;
      vol_own_[b].push_back(std::move(t));
      if (++owned + straddlers > vol_budget_ / kVolTetBytes) stream();
    };
    volume_records(b, [&](VolTet&& t, const Bounds3& tb) {
      if (inside(tb, ob)) return keep_own(std::move(t));
      for (size_t c = 0; c < bricks.size(); ++c) {
        if (!overlaps(tb, vol_box_[c])) continue;
        if (c == b) {
          keep_own(VolTet(t));
        } else {
          vol_straddle_[c].push_back(t);
          if (++straddlers > vol_budget_ / sizeof(VolTet))
            throw InputError(fmt::format("{}: the GL volume mode holds the tets that cross brick faces, more than "
                                         "3/8 of --mem ({} of {} bytes); raise --mem or render volume-surface "
                                         "(--no-surface) on the CPU",
                                         store_.path(), straddlers * sizeof(VolTet), vol_budget_));
        }
      }
    });
  }
  report_.tets = mesh_->info().tets;
}

void GlRenderer::volume_records(size_t b, const std::function<void(VolTet&&, const Bounds3&)>& sink) {
  const Vec3 f = cam_.forward();
  std::vector<std::array<int64_t, 4>> rows;
  const uint64_t off = mesh_->tet_brick_offset()[b], cnt = mesh_->tet_brick_count()[b];
  const Box& cell = store_.meta().box;
  std::vector<ImageShift> shifts{{0, 0, 0}};
  for (uint64_t at = 0; at < cnt; at += 1 << 18) {
    const uint64_t n = std::min<uint64_t>(1 << 18, cnt - at);
    mesh_->tets(off + at, n, rows);
    std::vector<TetImages> images;  // a periodic cell: each vertex at its atom plus its image shift
    if (mesh_->has_images()) mesh_->tet_images(off + at, n, images);
    std::map<size_t, std::shared_ptr<const BrickVerts>> held;
    for (size_t ti = 0; ti < rows.size(); ++ti) {
      const auto& t = rows[ti];
      Vec3 p[4];
      Rgba v[4];
      std::array<int64_t, 4> ids;
      for (int k = 0; k < 4; ++k) {
        const size_t kb = verts_->brick_of(uint64_t(t[size_t(k)]));
        auto& bv = held[kb];
        if (!bv) bv = verts_->get(kb);
        const size_t i = size_t(uint64_t(t[size_t(k)]) - bv->first);
        p[k] = bv->pos[i];
        if (!images.empty()) p[k] = p[k] + image_offset(cell, image_of(images[ti], size_t(k)));
        v[k] = bv->value[i];
        ids[size_t(k)] = bv->id[i];
      }
      const auto sph0 = circumsphere(p[0], p[1], p[2], p[3]);
      if (!sph0) continue;
      std::sort(ids.begin(), ids.end());
      uint64_t idkey = 1469598103934665603ULL;
      for (int64_t id : ids) idkey = (idkey ^ uint64_t(id)) * 1099511628211ULL;
      // the copies that meet a periodic cell (the shader clips them): the
      // translates of a periodic Delaunay tet keep the power order exact
      if (clip_.active()) clip_.shifts(p, 4, shifts);
      for (const ImageShift& s : shifts) {
        const Vec3 to_copy = image_offset(cell, s);
        Sphere sph = *sph0;
        sph.center = sph.center + to_copy;
        const double pow = dot(sph.center - cam_.eye, sph.center - cam_.eye) - sph.radius * sph.radius;
        VolTet r;
        r.d = cam_.orthographic ? dot(sph.center, f) : pow;
        r.d2 = pow;
        r.ids = idkey;
        Bounds3 tb;
        for (int k = 0; k < 4; ++k) {
          const Vec3 w = p[k] + to_copy;
          tb.extend(w);
          const Vec3 q = w - centre_;
          for (int x = 0; x < 3; ++x) r.f[size_t(3 * k + x)] = float(q[size_t(x)]);
          for (int x = 0; x < 4; ++x) r.f[size_t(12 + 4 * k + x)] = v[k][size_t(x)];
        }
        sink(std::move(r), tb);
      }
    }
  }
}

void GlRenderer::draw_volume(const Mat4& proj) {
  GL(glUseProgram)(volume_prog_);
  upload_uniforms(volume_prog_, proj);
  const bool cmap = bool(cmap_);
  GL(glUniform1i)(GL(glGetUniformLocation)(volume_prog_, "uColormap"), cmap ? 1 : 0);
  GL(glUniform1f)(GL(glGetUniformLocation)(volume_prog_, "uDensity"), float(scene_.density));
  if (cmap) {
    const auto& e = cmap_->entries();
    const int n = int(std::min<size_t>(e.size(), 64));
    std::vector<float> entry(4 * 64, 0.f), opacity(64, 0.f);
    for (int i = 0; i < n; ++i) {
      for (int k = 0; k < 4; ++k) entry[size_t(4 * i + k)] = float(e[size_t(i)][size_t(k)]);
      opacity[size_t(i)] = float(e[size_t(i)][4]);
    }
    GL(glUniform1i)(GL(glGetUniformLocation)(volume_prog_, "uEntries"), n);
    GL(glUniform4fv)(GL(glGetUniformLocation)(volume_prog_, "uEntry"), 64, entry.data());
    GL(glUniform1fv)(GL(glGetUniformLocation)(volume_prog_, "uOpacity"), 64, opacity.data());
  }
  GL(glDisable)(GL_DEPTH_TEST);
  GL(glEnable)(GL_CULL_FACE);
  GL(glCullFace)(GL_BACK);
  GL(glEnable)(GL_BLEND);
  GL(glBlendFunc)(GL_ONE, GL_ONE_MINUS_SRC_ALPHA);
  for (size_t b : vol_order_) draw_box(b, vol_box_[b], 0);
  GL(glDisable)(GL_BLEND);
  GL(glDisable)(GL_CULL_FACE);
}

void GlRenderer::draw_box(size_t b, const Bounds3& box, int depth) {
  Geometry g;
  auto it = vol_geom_.find(b);
  if (it != vol_geom_.end()) {
    g = it->second;
  } else {
    std::vector<VolTet> tets;
    const uint64_t most = vol_budget_ / kVolTetBytes;
    bool split = false;
    if (vol_resident_) {
      tets = std::move(vol_own_[b]);
      std::vector<VolTet>().swap(vol_own_[b]);
    } else if (mesh_->tet_brick_count()[b]) {
      tets.reserve(size_t(std::min<uint64_t>(most + 1, mesh_->tet_brick_count()[b] + vol_straddle_[b].size())));
      volume_records(b, [&](VolTet&& t, const Bounds3& tb) {
        if (split || !overlaps(tb, box)) return;
        tets.push_back(std::move(t));
        split = tets.size() > most && depth < 24;
      });
    }
    for (const VolTet& t : vol_straddle_[b]) {
      if (split) break;
      // a part of the box (a split): the straddler's bounds from its floats,
      // widened by their rounding so none is lost (storing the bounds would
      // cost 48 bytes more a straddler)
      if (depth > 0) {
        Bounds3 tb;
        for (int k = 0; k < 4; ++k) tb.extend(centre_ + Vec3{t.f[size_t(3 * k)], t.f[size_t(3 * k + 1)], t.f[size_t(3 * k + 2)]});
        const double pad = 1e-5 * (1 + norm(tb.hi - tb.lo) + norm(centre_));
        if (!overlaps(Bounds3(tb.lo - Vec3{pad, pad, pad}, tb.hi + Vec3{pad, pad, pad}), box)) continue;
      }
      tets.push_back(t);
      split = !vol_resident_ && tets.size() > most && depth < 24;
    }
    if (split) {
      // halves of the box's finite part along its longest axis, far one first
      std::vector<VolTet>().swap(tets);
      Bounds3 fin = box;
      size_t axis = 0;
      for (size_t k = 0; k < 3; ++k) {
        fin.lo[k] = std::max(fin.lo[k], vol_domain_.lo[k]);
        fin.hi[k] = std::min(fin.hi[k], vol_domain_.hi[k]);
        if (fin.hi[k] - fin.lo[k] > fin.hi[axis] - fin.lo[axis]) axis = k;
      }
      const double cut = 0.5 * (fin.lo[axis] + fin.hi[axis]);
      Bounds3 lower = box, upper = box;
      lower.hi[axis] = cut;
      upper.lo[axis] = cut;
      const bool lower_near = cam_.orthographic ? cam_.forward()[axis] > 0 : cam_.eye[axis] < cut;
      draw_box(b, lower_near ? upper : lower, depth + 1);
      draw_box(b, lower_near ? lower : upper, depth + 1);
      return;
    }
    // sorted as keys (moving the 136-byte records in the sort cost more)
    struct Key {
      double d, d2;
      uint64_t ids;
      size_t index;
    };
    std::vector<Key> keys(tets.size());
    for (size_t i = 0; i < tets.size(); ++i) keys[i] = {tets[i].d, tets[i].d2, tets[i].ids, i};
    std::sort(keys.begin(), keys.end(), [](const Key& x, const Key& y) {
      if (x.d != y.d) return x.d > y.d;  // farthest first
      if (x.d2 != y.d2) return x.d2 > y.d2;
      return x.ids < y.ids;
    });
    g.count = GLsizei(tets.size());
    if (g.count) {
      std::vector<float> data(tets.size() * 28);
      for (size_t i = 0; i < tets.size(); ++i) std::copy_n(tets[keys[i].index].f.data(), 28, &data[i * 28]);
      std::vector<VolTet>().swap(tets);
      std::vector<Key>().swap(keys);
      GL(glGenVertexArrays)(1, &g.vao);
      GL(glBindVertexArray)(g.vao);
      GL(glGenBuffers)(1, &g.vbo);
      GL(glBindBuffer)(GL_ARRAY_BUFFER, g.vbo);
      GL(glBufferData)(GL_ARRAY_BUFFER, GLsizeiptr(data.size() * sizeof(float)), data.data(), GL_STATIC_DRAW);
      const GLsizei stride = 28 * sizeof(float);
      for (GLuint k = 0; k < 8; ++k) {
        GL(glEnableVertexAttribArray)(k);
        const size_t at = k < 4 ? 3 * k : 12 + 4 * (k - 4);
        GL(glVertexAttribPointer)(k, k < 4 ? 3 : 4, GL_FLOAT, GL_FALSE, stride,
                                  reinterpret_cast<void*>(at * sizeof(float)));
        GL(glVertexAttribDivisor)(k, 1);
      }
    }
    if (vol_resident_) {
      vol_geom_[b] = g;
      std::vector<VolTet>().swap(vol_straddle_[b]);
    }
  }
  if (g.count) {
    // the box's finite faces as eye-space half-spaces
    std::vector<float> planes(4 * 6, 0.f);
    int nb = 0;
    for (size_t k = 0; k < 3; ++k) {
      Vec3 h{0, 0, 0};
      h[k] = -1;
      if (std::isfinite(box.lo[k])) eye_plane(h, box.lo[k], &planes[size_t(4 * nb++)]);  // x_k >= lo
      h[k] = 1;
      if (std::isfinite(box.hi[k])) eye_plane(h, -box.hi[k], &planes[size_t(4 * nb++)]);  // x_k <= hi
    }
    GL(glUniform1i)(GL(glGetUniformLocation)(volume_prog_, "uBoxes"), nb);
    GL(glUniform4fv)(GL(glGetUniformLocation)(volume_prog_, "uBox"), 6, planes.data());
    GL(glBindVertexArray)(g.vao);
    GL(glDrawArraysInstanced)(GL_TRIANGLES, 0, 12, g.count);
    if (!vol_resident_) {
      // llvmpipe keeps a buffer and the binned triangles until its draw has
      // run: finish it, so one box's tets are held at a time
      GL(glFinish)();
      GL(glDeleteBuffers)(1, &g.vbo);
      GL(glDeleteVertexArrays)(1, &g.vao);
    }
  }
}

LegendSpec GlRenderer::legend_spec() const {
  LegendSpec l;
  if (volume_) return cmap_ ? channel_legend(store_, scene_, channel_, *cmap_) : defect_legend(scene_);
  if (!atoms_) return l;
  if (cmap_) return channel_legend(store_, scene_, channel_, *cmap_);
  return species_legend(store_);
}

RenderReport GlRenderer::run(const RowSink& sink) {
  const Stopwatch clock;
  prepare();
  const int W = scene_.width, H = scene_.height;
  const int tw = gl_->width(), th = gl_->height();
  // the volume draws every box once per band: bands as tall as its tile
  const int band_h = volume_ ? th : std::min(th, std::max(16, scene_.tile));
  const Mat4 proj = cam_.projection(double(W) / H);
  const LegendSpec ls = legend_spec();
  const bool legend = scene_.legend && (!ls.bar.empty() || !ls.swatches.empty());
  RgbaImage legend_img;
  const int lscale = std::max(1, H / 1200), lpos = 12 * lscale;
  if (legend) legend_img = legend_image(ls, lscale);
  std::vector<uint8_t> band, tile;
  Progress prog(std::string("render ") + to_string(scene_.mode), uint64_t(H), "rows");
  const Rgb& bg = scene_.background;
  for (int y = 0; y < H; y += band_h) {
    const int h = std::min(band_h, H - y);
    band.assign(size_t(W) * size_t(h) * 4, 0);
    for (int x = 0; x < W; x += tw) {
      const int w = std::min(tw, W - x);
      GL(glBindFramebuffer)(GL_FRAMEBUFFER, gl_->fbo());
      const GLenum buf = GL_COLOR_ATTACHMENT0;
      GL(glDrawBuffers)(1, &buf);
      // the tile occupies the framebuffer's top-left w x h pixels
      GL(glViewport)(0, th - h, w, h);
      GL(glEnable)(GL_SCISSOR_TEST);
      GL(glScissor)(0, th - h, w, h);
      GL(glClearColor)(bg[0], bg[1], bg[2], 1);
      GL(glClearDepth)(1);
      GL(glClear)(GL_COLOR_BUFFER_BIT | GL_DEPTH_BUFFER_BIT);
      const Mat4 tp = tile_projection(proj, W, H, x, y, w, h);
      if (volume_)
        draw_volume(tp);
      else if (atoms_)
        draw_atoms(tp);
      else
        draw_surface(tp);
      GL(glDisable)(GL_SCISSOR_TEST);
      check_gl("draw");
      gl_->read(w, h, tile);
      for (int r = 0; r < h; ++r)
        std::copy_n(&tile[size_t(r) * size_t(w) * 4], size_t(w) * 4, &band[(size_t(r) * size_t(W) + size_t(x)) * 4]);
    }
    for (size_t i = 3; i < band.size(); i += 4) band[i] = 255;
    if (legend) blend_legend(legend_img, lpos, lpos, band.data(), W, y, h);
    sink(band.data(), h);
    ++report_.bands;
    prog.update(uint64_t(y + h));
  }
  prog.finish();
  report_.peak_cache_bytes = verts_->peak_bytes();
  report_.seconds = clock.seconds();
  return report_;
}

}  // namespace

RenderReport render_gl(const Store& store, const Scene& scene, const RowSink& sink, uint64_t mem) {
  scene.validate("scene");
  GlRenderer r(store, scene, mem);
  return r.run(sink);
}

}  // namespace mvis
