/// @file camera.h
/// @brief The camera every renderer shares (CPU cell projection, XRAY and
/// the GL modes), so images of one scene line up pixel for pixel: look-at,
/// perspective or orthographic, presets, auto-fit to the sample, orbit.
#pragma once

#include <array>
#include <string>
#include <vector>

#include "io/box.h"
#include "stream/visibility.h"

namespace mvis {

using Mat4 = std::array<double, 16>;  ///< row-major

struct Camera {
  Vec3 eye{0, 0, 10};
  Vec3 target{0, 0, 0};
  Vec3 up{0, 1, 0};
  double fov_deg = 30;        ///< vertical field of view (perspective)
  bool orthographic = false;
  double ortho_height = 10;   ///< visible height in world units (orthographic)
  double near_plane = 0.1, far_plane = 1000;

  /// A preset view direction: "iso" (from +x+y+z), "+x" (looking from +x
  /// towards -x), "-x", "+y", "-y", "+z", "-z". @throws UsageError.
  static Camera preset(const std::string& name);
  static std::vector<std::string> preset_names();

  /// Keeps the view direction and moves the eye so the box [lo, hi] fills
  /// the view (its bounding sphere touches the narrower image side), and
  /// sets near/far around it.
  void fit(const Vec3& lo, const Vec3& hi, double aspect, double margin = 1.05);
  /// Rotates the eye around the target: azimuth about `up`, elevation
  /// towards `up`, both in degrees.
  void orbit(double azimuth_deg, double elevation_deg);

  Vec3 forward() const;  ///< unit vector from eye to target
  Mat4 view() const;
  Mat4 projection(double aspect) const;
  /// Pixel coordinates (x right, y down, origin at the top-left corner of
  /// pixel (0,0)) and view depth (distance along forward) of a point.
  Vec3 project(const Vec3& p, int width, int height) const;
};

/// What the brick visibility order needs of a camera.
inline ViewPoint view_point(const Camera& c) { return {c.eye, c.orthographic, c.forward()}; }

}  // namespace mvis
