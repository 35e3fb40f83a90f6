#include "render/camera.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>

#include "io/error.h"

namespace mvis {

namespace {
constexpr double kPi = 3.14159265358979323846;
/// Rotation of v about unit axis k by angle t (Rodrigues).
Vec3 rotate(const Vec3& v, const Vec3& k, double t) {
  return std::cos(t) * v + std::sin(t) * cross(k, v) + (dot(k, v) * (1 - std::cos(t))) * k;
}
}  // namespace

std::vector<std::string> Camera::preset_names() { return {"iso", "+x", "-x", "+y", "-y", "+z", "-z"}; }

Camera Camera::preset(const std::string& name) {
  Camera c;
  Vec3 dir;  // from target to eye
  if (name == "iso") dir = {1, 1, 1};
  else if (name == "+x") dir = {1, 0, 0};
  else if (name == "-x") dir = {-1, 0, 0};
  else if (name == "+y") dir = {0, 1, 0};
  else if (name == "-y") dir = {0, -1, 0};
  else if (name == "+z") dir = {0, 0, 1};
  else if (name == "-z") dir = {0, 0, -1};
  else
    throw UsageError(fmt::format("unknown camera preset '{}' (known: iso, +x, -x, +y, -y, +z, -z)", name));
  c.target = {0, 0, 0};
  c.eye = (10.0 / norm(dir)) * dir;
  // z is up unless we look along z; then y is up.
  c.up = std::abs(dir[2]) > 0 && dir[0] == 0 && dir[1] == 0 ? Vec3{0, 1, 0} : Vec3{0, 0, 1};
  return c;
}

Vec3 Camera::forward() const { return normalized(target - eye); }

void Camera::fit(const Vec3& lo, const Vec3& hi, double aspect, double margin) {
  const Vec3 center = 0.5 * (lo + hi);
  const double radius = std::max(0.5 * norm(hi - lo), 1e-9) * margin;
  const Vec3 f = forward();
  const double vfov = fov_deg * kPi / 180;
  // the narrower of the two fields of view must hold the sphere
  const double half = std::min(vfov / 2, std::atan(std::tan(vfov / 2) * aspect));
  const double dist = orthographic ? 2 * radius : radius / std::sin(half);
  target = center;
  eye = center - dist * f;
  ortho_height = 2 * radius * std::max(1.0, 1.0 / aspect);
  near_plane = std::max(dist - radius, dist * 1e-4);
  far_plane = dist + radius;
}

void Camera::orbit(double azimuth_deg, double elevation_deg) {
  const Vec3 k = normalized(up);
  Vec3 off = eye - target;
  off = rotate(off, k, azimuth_deg * kPi / 180);
  Vec3 side = normalized(cross(off, k));
  if (norm(side) == 0) return;  // looking along up: elevation undefined
  // keep away from the pole so the view stays defined
  const double cur = std::asin(std::clamp(dot(normalized(off), k), -1.0, 1.0));
  const double lim = 89.0 * kPi / 180;
  const double want = std::clamp(cur + elevation_deg * kPi / 180, -lim, lim);
  off = rotate(off, side, want - cur);  // side x off points towards up
  eye = target + off;
}

Mat4 Camera::view() const {
  const Vec3 f = forward();
  const Vec3 s = normalized(cross(f, up));
  const Vec3 u = cross(s, f);
  return {s[0], s[1], s[2], -dot(s, eye), u[0], u[1], u[2], -dot(u, eye),
          -f[0], -f[1], -f[2], dot(f, eye), 0, 0, 0, 1};
}

Mat4 Camera::projection(double aspect) const {
  const double n = near_plane, f = far_plane;
  if (orthographic) {
    const double t = ortho_height / 2, r = t * aspect;
    return {1 / r, 0, 0, 0, 0, 1 / t, 0, 0, 0, 0, -2 / (f - n), -(f + n) / (f - n), 0, 0, 0, 1};
  }
  const double t = 1.0 / std::tan(fov_deg * kPi / 360);
  return {t / aspect, 0, 0, 0, 0, t, 0, 0, 0, 0, -(f + n) / (f - n), -2 * f * n / (f - n), 0, 0, -1, 0};
}

Vec3 Camera::project(const Vec3& p, int width, int height) const {
  const double aspect = static_cast<double>(width) / height;
  const Mat4 v = view(), pr = projection(aspect);
  double e[4] = {p[0], p[1], p[2], 1}, ve[4], ce[4];
  for (int i = 0; i < 4; ++i) ve[i] = v[4 * i] * e[0] + v[4 * i + 1] * e[1] + v[4 * i + 2] * e[2] + v[4 * i + 3] * e[3];
  for (int i = 0; i < 4; ++i)
    ce[i] = pr[4 * i] * ve[0] + pr[4 * i + 1] * ve[1] + pr[4 * i + 2] * ve[2] + pr[4 * i + 3] * ve[3];
  const double ndc_x = ce[0] / ce[3], ndc_y = ce[1] / ce[3];
  return {(ndc_x + 1) * 0.5 * width, (1 - ndc_y) * 0.5 * height, -ve[2]};
}

}  // namespace mvis
