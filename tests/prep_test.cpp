#include <gtest/gtest.h>

#include <random>

#include "prep/certify.h"

namespace mvis {
namespace {

TEST(Circumsphere, AllVerticesOnTheSphere) {
  std::mt19937_64 rng(1);
  std::uniform_real_distribution<double> u(-5, 5);
  for (int t = 0; t < 1000; ++t) {
    Vec3 p[4];
    for (auto& x : p) x = {u(rng), u(rng), u(rng)};
    auto s = circumsphere(p[0], p[1], p[2], p[3]);
    if (!s) continue;
    for (auto& x : p) ASSERT_NEAR(norm(x - s->center), s->radius, 1e-9 * (1 + s->radius));
  }
  EXPECT_FALSE(circumsphere({0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {1, 1, 0}));  // coplanar
  auto unit = circumsphere({1, 0, 0}, {-1, 0, 0}, {0, 1, 0}, {0, 0, 1});
  ASSERT_TRUE(unit);
  EXPECT_NEAR(unit->radius, 1.0, 1e-14);
}

TEST(Certify, PassingSpheresNeverReachUnseenAtoms) {
  // Brute force: points of a certified sphere inside the atoms' box lie in
  // the grown brick.
  std::mt19937_64 rng(2);
  std::uniform_real_distribution<double> u(0, 1);
  const Vec3 all_lo{0, 0, 0}, all_hi{10, 10, 10}, lo{3, 3, 3}, hi{6, 6, 6};
  const double h = 1.0;
  int passed = 0, failed = 0;
  for (int t = 0; t < 4000; ++t) {
    Sphere s{{12 * u(rng) - 1, 12 * u(rng) - 1, 12 * u(rng) - 1}, 3 * u(rng)};
    if (!certified(s, Bounds3(lo, hi), h, Bounds3(all_lo, all_hi))) {
      ++failed;
      continue;
    }
    ++passed;
    for (int k = 0; k < 200; ++k) {
      Vec3 d{2 * u(rng) - 1, 2 * u(rng) - 1, 2 * u(rng) - 1};
      if (norm(d) > 1) continue;
      const Vec3 p = s.center + s.radius * d;
      bool in_all = true, in_grown = true;
      for (int a = 0; a < 3; ++a) {
        in_all &= p[a] >= all_lo[a] && p[a] <= all_hi[a];
        in_grown &= p[a] >= lo[a] - h && p[a] <= hi[a] + h;
      }
      ASSERT_TRUE(!in_all || in_grown) << "sphere " << s.center[0] << "," << s.center[1] << "," << s.center[2];
    }
  }
  EXPECT_GT(passed, 100);
  EXPECT_GT(failed, 100);
  // A sphere that reaches the next brick's atoms is not certified; one that
  // only pokes out of the sample is.
  EXPECT_FALSE(certified({{4.5, 4.5, 7.5}, 1.0}, Bounds3(lo, hi), h, Bounds3(all_lo, all_hi)));
  EXPECT_TRUE(certified({{4.5, 4.5, 10.5}, 1.5}, Bounds3({3, 3, 6}, {6, 6, 10}), h, Bounds3(all_lo, all_hi)));
  EXPECT_FALSE(certified({{4.5, 4.5, 10.5}, 1.5}, Bounds3({3, 3, 6}, {6, 6, 10}), h, Bounds3(all_lo, {10, 10, 100})));
  // A hull tet's huge sphere, centred far outside the sample: only its cap
  // dips into the atoms' box, above a brick at the top. Certified while the
  // cap stays over the grown brick (cap radius sqrt(10.2^2 - 10^2) = 2.01 <
  // 2.5), not once it spreads beyond (sqrt(10.5^2 - 10^2) = 3.2).
  EXPECT_TRUE(certified({{4.5, 4.5, 20}, 10.2}, Bounds3({3, 3, 6}, {6, 6, 10}), h, Bounds3(all_lo, all_hi)));
  EXPECT_FALSE(certified({{4.5, 4.5, 20}, 10.5}, Bounds3({3, 3, 6}, {6, 6, 10}), h, Bounds3(all_lo, all_hi)));
}

TEST(Certify, HaloOfTwoAlphaCertifiesEveryKeptTet) {
  // Tets with circumradius <= alpha and one vertex in the brick.
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> u(0, 1);
  const Vec3 all_lo{-100, -100, -100}, all_hi{100, 100, 100}, lo{0, 0, 0}, hi{5, 5, 5};
  const double alpha = 1.3;
  int kept = 0;
  for (int t = 0; t < 20000; ++t) {
    Vec3 p[4];
    p[0] = {5 * u(rng), 5 * u(rng), 5 * u(rng)};
    for (int i = 1; i < 4; ++i) p[i] = p[0] + Vec3{3 * u(rng) - 1.5, 3 * u(rng) - 1.5, 3 * u(rng) - 1.5};
    auto s = circumsphere(p[0], p[1], p[2], p[3]);
    if (!s || s->radius > alpha) continue;
    ++kept;
    ASSERT_TRUE(certified(*s, Bounds3(lo, hi), halo_for_alpha(alpha), Bounds3(all_lo, all_hi)));
  }
  EXPECT_GT(kept, 500);
}

TEST(Ownership, LowestIdVertex) {
  EXPECT_EQ(owner_vertex({7, 3, 9, 4}), 1);
  EXPECT_EQ(owner_vertex({1, 3, 9, 4}), 0);
  EXPECT_EQ(owner_vertex({8, 3, 9, -4}), 3);
}

}  // namespace
}  // namespace mvis
