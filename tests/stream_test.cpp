#include <gtest/gtest.h>
#include <tbb/parallel_for.h>

#include <random>

#include "partition/import.h"
#include "stream/brick_cache.h"
#include "test_util.h"

namespace mvis {
namespace {

using test::TempDir;

class StreamTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new TempDir;
    std::mt19937_64 rng(42);
    std::uniform_real_distribution<double> u(0, 1);
    const int n = 40000;
    std::string s = fmt::format("ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n{}\nITEM: BOX BOUNDS ff ff ff\n0 40\n0 30\n0 20\n"
                                "ITEM: ATOMS id type x y z\n", n);
    for (int i = 0; i < n; ++i)
      s += fmt::format("{} 1 {:.6f} {:.6f} {:.6f}\n", i + 1, 40 * u(rng), 30 * u(rng) * u(rng) + 0, 20 * u(rng));
    test::write_file(dir_->file("in.dump"), s);
    ImportOptions o;
    o.input = dir_->file("in.dump");
    o.output = dir_->file("s.h5");
    o.brick_atoms = 2500;
    o.mem_bytes = 64u << 20;
    import_atoms(o);
  }
  static void TearDownTestSuite() { delete dir_; }
  static TempDir* dir_;
};
TempDir* StreamTest::dir_ = nullptr;

TEST_F(StreamTest, HaloEqualsBruteForce) {
  auto st = Store::open(dir_->file("s.h5"));
  AtomBatch all;
  st->read_atoms(0, st->meta().atoms, all, false);
  BrickCache cache(*st, 8u << 20);
  for (double h : {0.0, 0.7, 2.5, 9.0}) {
    for (size_t b = 0; b < st->bricks().size(); ++b) {
      const BrickInfo& br = st->bricks()[b];
      Halo halo = halo_query(*st, cache, b, h);
      std::vector<uint64_t> expect;
      for (uint64_t r = 0; r < all.size(); ++r) {
        if (r >= br.offset && r < br.offset + br.count) continue;
        if (box_distance2(all.pos(r), br.lo, br.hi) <= h * h) expect.push_back(r);
      }
      ASSERT_EQ(halo.row, expect) << "brick " << b << " h " << h;  // same atoms, store order
      for (size_t i = 0; i < halo.row.size(); ++i) {
        ASSERT_EQ(halo.atoms.id[i], all.id[halo.row[i]]);
        ASSERT_EQ(halo.atoms.pos(i), all.pos(halo.row[i]));
      }
    }
  }
}

TEST_F(StreamTest, CacheStaysUnderBudgetAndEvicts) {
  auto st = Store::open(dir_->file("s.h5"));
  const uint64_t one = 2500 * (24 + 4 + 8);
  BrickCache cache(*st, 3 * one);  // about three bricks
  const size_t nb = st->bricks().size();
  ASSERT_GT(nb, 8u);
  for (int pass = 0; pass < 2; ++pass)
    for (size_t b = 0; b < nb; ++b) {
      auto a = cache.get(b);
      ASSERT_EQ(a->size(), st->bricks()[b].count);
      ASSERT_LE(cache.bytes(), cache.budget());
    }
  EXPECT_LE(cache.peak_bytes(), cache.budget());
  EXPECT_EQ(cache.loads(), 2 * nb) << "a sweep larger than the cache reloads every brick";
  // a hit does not load
  const uint64_t before = cache.loads();
  cache.get(nb - 1);
  EXPECT_EQ(cache.loads(), before);
}

TEST_F(StreamTest, ConcurrentReadsAgreeWithSerial) {
  auto st = Store::open(dir_->file("s.h5"));
  BrickCache cache(*st, 1u << 20);
  const size_t nb = st->bricks().size();
  std::vector<int64_t> serial(nb), parallel(nb);
  for (size_t b = 0; b < nb; ++b) {
    AtomBatch a;
    st->read_brick(b, a);
    for (auto id : a.id) serial[b] += id;
  }
  tbb::parallel_for(size_t(0), 4 * nb, [&](size_t t) {
    auto a = cache.get(t % nb);
    int64_t s = 0;
    for (auto id : a->id) s += id;
    if (t < nb) parallel[t] = s;
    else EXPECT_EQ(s, serial[t % nb]);
  });
  EXPECT_EQ(parallel, serial);
}

}  // namespace
}  // namespace mvis
