#include <gtest/gtest.h>
#include <tbb/parallel_for.h>

#include <tbb/global_control.h>
#include <tbb/task_arena.h>

#include <chrono>
#include <cstdint>
#include <cstdlib>
#include <random>
#include <thread>
#include <array>
#include <atomic>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>

#include "io/error.h"
#include "io/h5.h"

#include "partition/import.h"
#include "stream/brick_cache.h"
#include "stream/brick_pipeline.h"
#include "stream/huge_pages.h"
#include "stream/lru_cache.h"
#include "stream/visibility.h"
#include "stream/reduce.h"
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
        if (br.region.distance2(all.pos(r)) <= h * h) expect.push_back(r);
      }
      ASSERT_EQ(halo.row, expect) << "brick " << b << " h " << h;  // same atoms, store order
      for (size_t i = 0; i < halo.row.size(); ++i) {
        ASSERT_EQ(halo.atoms.id[i], all.id[halo.row[i]]);
        ASSERT_EQ(halo.atoms.pos(i), all.pos(halo.row[i]));
      }
    }
  }
}

/// A store of n random atoms in a LAMMPS box with the given flags and tilt
/// (xy, xz, yz), atoms uniform in fractional coordinates.
std::unique_ptr<Store> periodic_store(const TempDir& d, const std::string& name, const Vec3& len, const Vec3& tilt,
                                      const std::string& flags, int n, uint64_t brick_atoms) {
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> u(0, 1);
  const double xy = tilt[0], xz = tilt[1], yz = tilt[2];
  std::string s = fmt::format("ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n{}\n", n);
  if (tilt == Vec3{0, 0, 0}) {
    s += fmt::format("ITEM: BOX BOUNDS {}\n0 {}\n0 {}\n0 {}\n", flags, len[0], len[1], len[2]);
  } else {
    s += fmt::format("ITEM: BOX BOUNDS xy xz yz {}\n{} {} {}\n{} {} {}\n0 {} {}\n", flags,
                     std::min({0.0, xy, xz, xy + xz}), len[0] + std::max({0.0, xy, xz, xy + xz}), xy,
                     std::min(0.0, yz), len[1] + std::max(0.0, yz), xz, len[2], yz);
  }
  s += "ITEM: ATOMS id type x y z\n";
  for (int i = 0; i < n; ++i) {
    const double f0 = u(rng), f1 = u(rng), f2 = u(rng);
    s += fmt::format("{} 1 {:.9f} {:.9f} {:.9f}\n", i + 1, f0 * len[0] + f1 * xy + f2 * xz, f1 * len[1] + f2 * yz,
                     f2 * len[2]);
  }
  test::write_file(d.file(name + ".dump"), s);
  ImportOptions o;
  o.input = d.file(name + ".dump");
  o.output = d.file(name + ".h5");
  o.brick_atoms = brick_atoms;
  o.mem_bytes = 64u << 20;
  import_atoms(o);
  return Store::open(o.output);
}

TEST(PeriodicHalo, EqualsBruteForceOverImagesForEveryCellKind) {
  TempDir d;
  struct Case {
    std::string name;
    Vec3 len, tilt;
    std::string flags;
    std::vector<double> h;
  };
  // orthogonal, mixed flags, triclinic, and a cell thinner than the halo
  // (several images of one atom along z)
  const std::vector<Case> cases = {
      {"ortho", {12, 10, 8}, {0, 0, 0}, "pp pp pp", {0.0, 1.5, 4.0}},
      {"mixed", {12, 10, 8}, {0, 0, 0}, "pp ff pp", {1.5, 4.0}},
      {"tri", {12, 10, 8}, {3.0, -2.0, 1.5}, "pp pp pp", {1.5, 4.0}},
      {"thin", {12, 10, 1.2}, {0, 0, 0}, "pp pp pp", {3.0}},
      // a primitive fcc cell (60 degree angles), the most skewed tilt LAMMPS allows
      {"skew", {15.336, 13.281, 12.523}, {7.668, 7.668, 4.427}, "pp pp pp", {1.5, 5.0}},
  };
  for (const Case& c : cases) {
    auto st = periodic_store(d, c.name, c.len, c.tilt, c.flags, 1500, 200);
    const Box& box = st->meta().box;
    ASSERT_TRUE(has_periodic_axes(st->meta())) << c.name;
    AtomBatch all;
    st->read_atoms(0, st->meta().atoms, all, false);
    BrickCache cache(*st, 8u << 20);
    ASSERT_GT(st->bricks().size(), 4u) << c.name;
    size_t images_seen = 0, multi = 0;
    for (double h : c.h)
      for (HaloShape shape : {HaloShape::Ball, HaloShape::Box})
        for (size_t b = 0; b < st->bricks().size(); ++b) {
          const BrickInfo& br = st->bricks()[b];
          const Halo halo = halo_query(*st, cache, b, h, shape, HaloImages::Periodic);
          ASSERT_EQ(halo.row.size(), halo.image.size());
          std::set<std::pair<uint64_t, ImageShift>> got, expect;
          for (size_t i = 0; i < halo.row.size(); ++i) {
            ASSERT_TRUE(got.insert({halo.row[i], halo.image[i]}).second) << "an image listed twice";
            ASSERT_EQ(halo.atoms.pos(i), all.pos(halo.row[i]) + image_offset(box, halo.image[i]));
            ASSERT_EQ(halo.atoms.id[i], all.id[halo.row[i]]);
            if (halo.image[i] != ImageShift{0, 0, 0}) ++images_seen;
          }
          const Bounds3 grown = br.region.grown(h);
          const int K = 4;
          for (uint64_t r = 0; r < all.size(); ++r)
            for (int i = -K; i <= K; ++i)
              for (int j = -K; j <= K; ++j)
                for (int k = -K; k <= K; ++k) {
                  const ImageShift n{i, j, k};
                  bool ok = true;
                  for (size_t a = 0; a < 3; ++a) ok &= box.periodic[a] || n[a] == 0;
                  if (!ok) continue;
                  if (n == ImageShift{0, 0, 0} && r >= br.offset && r < br.offset + br.count) continue;
                  const Vec3 p = all.pos(r) + image_offset(box, n);
                  const bool in = shape == HaloShape::Box ? grown.contains(p) : br.region.distance2(p) <= h * h;
                  if (in) expect.insert({r, n});
                }
          ASSERT_EQ(got, expect) << c.name << " brick " << b << " h " << h;
          std::map<uint64_t, int> per_row;
          for (const auto& [r, n] : got) ++per_row[r];
          for (const auto& [r, k] : per_row) multi += k > 1;
        }
    EXPECT_GT(images_seen, 0u) << c.name;
    if (c.name == "thin") {
      EXPECT_GT(multi, 0u) << "no atom seen as several images";
    }
  }
}

TEST(PeriodicHalo, NonPeriodicAxesAndImagesNoneGiveTheStoredPositionsOnly) {
  TempDir d;
  auto st = periodic_store(d, "pbc", {12, 10, 8}, {0, 0, 0}, "pp pp pp", 1200, 200);
  BrickCache cache(*st, 8u << 20);
  for (size_t b = 0; b < st->bricks().size(); ++b) {
    const Halo none = halo_query(*st, cache, b, 2.0, HaloShape::Ball, HaloImages::None);
    for (const ImageShift& n : none.image) ASSERT_EQ(n, (ImageShift{0, 0, 0}));
    const Halo with = halo_query(*st, cache, b, 2.0, HaloShape::Ball, HaloImages::Periodic);
    EXPECT_GT(with.row.size(), none.row.size()) << "brick " << b;
  }
  auto ff = periodic_store(d, "free", {12, 10, 8}, {0, 0, 0}, "ff ff ff", 1200, 200);
  BrickCache c2(*ff, 8u << 20);
  EXPECT_FALSE(has_periodic_axes(ff->meta()));
  for (size_t b = 0; b < ff->bricks().size(); ++b)
    EXPECT_EQ(halo_query(*ff, c2, b, 2.0, HaloShape::Ball, HaloImages::Periodic).row,
              halo_query(*ff, c2, b, 2.0, HaloShape::Ball, HaloImages::None).row);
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

TEST(LruCache, OneLoadPerKeyAtATimeAndItsErrorForEveryWaiter) {
  LruCache<int, int> cache(1000);
  std::atomic<int> calls{0};
  auto slow = [&](int v) {
    return [&calls, v] {
      ++calls;
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
      return std::make_shared<const int>(v);
    };
  };
  auto size = [](const int&) { return uint64_t{4}; };
  std::vector<std::shared_ptr<const int>> got(6);
  {
    std::vector<std::thread> ts;
    for (size_t t = 0; t < got.size(); ++t) ts.emplace_back([&, t] { got[t] = cache.get(7, slow(7), size); });
    for (auto& t : ts) t.join();
  }
  EXPECT_EQ(calls.load(), 1) << "threads missing the same key at once wait for the one load";
  EXPECT_EQ(cache.loads(), 1u);
  for (const auto& g : got) {
    ASSERT_TRUE(g);
    EXPECT_EQ(g.get(), got[0].get());
  }
  // a load that throws: every thread waiting on it gets its error, and the
  // key is not kept (a later get loads again)
  calls = 0;
  std::atomic<int> errors{0};
  {
    std::vector<std::thread> ts;
    for (int t = 0; t < 4; ++t)
      ts.emplace_back([&] {
        try {
          cache.get(
              9,
              [&]() -> std::shared_ptr<const int> {
                ++calls;
                std::this_thread::sleep_for(std::chrono::milliseconds(50));
                throw InputError("brick 9 is bad");
              },
              size);
        } catch (const InputError& e) {
          if (std::string(e.what()) == "brick 9 is bad") ++errors;
        }
      });
    for (auto& t : ts) t.join();
  }
  EXPECT_EQ(calls.load(), 1);
  EXPECT_EQ(errors.load(), 4);
  EXPECT_FALSE(cache.present_or_loading(9));
  EXPECT_EQ(*cache.get(9, slow(3), size), 3);
  EXPECT_EQ(calls.load(), 2);
  // a load with parallel work of its own, asked for by many tasks of an
  // outer parallel loop: the loading thread, waiting inside its load, must
  // not take up one of those tasks and wait on itself
  calls = 0;
  std::atomic<int> inner{0};
  // (more threads than cores: threads that steal the load's inner work
  // while others wait on the key)
  tbb::task_arena arena(8);
  arena.execute([&] {
  tbb::parallel_for(0, 64, [&](int) {
    const auto v = cache.get(
        11,
        [&] {
          ++calls;
          tbb::parallel_for(0, 256, [&](int) {
            std::this_thread::sleep_for(std::chrono::microseconds(200));
            ++inner;
          });
          return std::make_shared<const int>(11);
        },
        size);
    EXPECT_EQ(*v, 11);
  });
  });
  EXPECT_EQ(calls.load(), 1);
  EXPECT_EQ(inner.load(), 256);
}

TEST_F(StreamTest, ChunkDecodeOutsideTheLockEqualsHdf5sReadAndDamageIsStillCaught) {
  const std::string path = dir_->file("s.h5");
  auto st = Store::open(path);
  const uint64_t n = st->meta().atoms;
  // HDF5's own read of every row (H5Dread, filters inside the library)
  std::vector<double> pos(3 * n);
  std::vector<int32_t> species(n);
  std::vector<int64_t> id(n);
  // the first chunk of species (deflated: one species) and of positions
  // (stored: doubles barely shrink): where it is in the file
  std::array<haddr_t, 2> chunk_at{HADDR_UNDEF, HADDR_UNDEF};
  std::array<hsize_t, 2> chunk_bytes{0, 0};
  {
    h5::Lock lock;
    h5::Id f(h5::fopen_contained(path));
    h5::Id dp(h5::open_contained(f, "/particles/all/position")), ds(h5::open_contained(f, "/particles/all/species")),
        di(h5::open_contained(f, "/particles/all/id"));
    h5::read_rows(dp, H5T_NATIVE_DOUBLE, 0, n, 3, pos.data(), "position");
    h5::read_rows(ds, H5T_NATIVE_INT32, 0, n, 1, species.data(), "species");
    h5::read_rows(di, H5T_NATIVE_INT64, 0, n, 1, id.data(), "id");
    const hsize_t at[2] = {0, 0};
    unsigned mask = 0;
    ASSERT_GE(H5Dget_chunk_info_by_coord(ds, at, &mask, &chunk_at[0], &chunk_bytes[0]), 0);
    EXPECT_EQ(mask, 0u) << "species are deflated";
    ASSERT_GE(H5Dget_chunk_info_by_coord(dp, at, &mask, &chunk_at[1], &chunk_bytes[1]), 0);
  }
  // ranges inside one chunk, across chunk edges, from 0, to the end
  std::mt19937_64 rng(5);
  std::vector<std::pair<uint64_t, uint64_t>> ranges = {{0, n}, {0, 1}, {n - 1, 1}, {1, n - 2}};
  for (int k = 0; k < 20; ++k) {
    const uint64_t a = rng() % n, c = 1 + rng() % (n - a);
    ranges.push_back({a, c});
  }
  for (const auto& [a, c] : ranges) {
    AtomBatch b;
    st->read_atoms(a, c, b);
    ASSERT_EQ(b.size(), c);
    EXPECT_TRUE(std::equal(b.position.begin(), b.position.end(), pos.begin() + static_cast<ptrdiff_t>(3 * a)));
    EXPECT_TRUE(std::equal(b.species.begin(), b.species.end(), species.begin() + static_cast<ptrdiff_t>(a)));
    EXPECT_TRUE(std::equal(b.id.begin(), b.id.end(), id.begin() + static_cast<ptrdiff_t>(a))) << a << "+" << c;
  }
  st.reset();
  // one byte of the first species (deflated) or position (stored) chunk
  // changed: the read fails naming the file, as HDF5's checksum made it
  // fail before; the rows of the other chunks still read
  for (size_t which = 0; which < 2; ++which) {
    const std::string bad = dir_->file(fmt::format("damaged{}.h5", which));
    std::filesystem::copy_file(path, bad, std::filesystem::copy_options::overwrite_existing);
    {
      std::fstream f(bad, std::ios::in | std::ios::out | std::ios::binary);
      const auto at = static_cast<std::streamoff>(chunk_at[which] + chunk_bytes[which] / 2);
      f.seekg(at);
      char ch = 0;
      f.get(ch);
      f.seekp(at);
      f.put(static_cast<char>(ch ^ 0x5a));
    }
    auto damaged = Store::open(bad);
    AtomBatch b;
    try {
      damaged->read_atoms(0, 100, b);
      ADD_FAILURE() << "a damaged chunk was read (" << which << ")";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(bad), std::string::npos) << e.what();
    }
    AtomBatch tail;
    damaged->read_atoms(n - 10, 10, tail);
    EXPECT_TRUE(std::equal(tail.id.begin(), tail.id.end(), id.begin() + static_cast<ptrdiff_t>(n - 10)));
    EXPECT_TRUE(std::equal(tail.position.begin(), tail.position.end(), pos.begin() + static_cast<ptrdiff_t>(3 * (n - 10))));
  }
}

/// run_bricks over `n` bricks where the bricks in `bad` throw (in the step
/// `where`: 0 load, 1 compute, 2 write) after a random delay; the message of
/// the exception that comes out.
std::string pipeline_error(size_t n, const std::set<size_t>& bad, int where, unsigned seed, size_t in_flight,
                           std::vector<size_t>* written = nullptr) {
  struct Job {
    size_t b = 0;
  };
  std::mt19937 rng(seed);
  std::vector<int> delay_us(n);
  for (auto& d : delay_us) d = static_cast<int>(rng() % 3000);
  auto step = [&](size_t b, int here) {
    std::this_thread::sleep_for(std::chrono::microseconds(delay_us[b] / (here + 1)));
    if (here == where && bad.count(b)) throw InputError(fmt::format("brick {} is bad", b));
  };
  try {
    run_bricks<Job>(
        n, {"", in_flight},
        [&](size_t b, Job& j) {
          j.b = b;
          step(b, 0);
        },
        [&](Job& j) { step(j.b, 1); },
        [&](Job& j) {
          step(j.b, 2);
          if (written) written->push_back(j.b);
        });
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

TEST(BrickPipeline, TheLowestFailingBrickIsReportedEveryTime) {
  for (int threads : {1, 2, 4}) {
    tbb::global_control c(tbb::global_control::max_allowed_parallelism, threads);
    for (int where = 0; where < 3; ++where)
      for (unsigned seed = 0; seed < 8; ++seed)
        EXPECT_EQ(pipeline_error(40, {23, 9}, where, seed, 4), "brick 9 is bad")
            << "threads " << threads << " step " << where << " seed " << seed;
  }
}

TEST(BrickPipeline, WritesInBrickOrderAndStopsAfterAFailure) {
  tbb::global_control c(tbb::global_control::max_allowed_parallelism, 2);
  std::vector<size_t> written;
  EXPECT_EQ(pipeline_error(30, {}, 1, 3, 3, &written), "");
  std::vector<size_t> all(30);
  for (size_t i = 0; i < all.size(); ++i) all[i] = i;
  EXPECT_EQ(written, all);
  // every brick before the failing one is written (a rerun resumes after
  // them); none after it
  written.clear();
  EXPECT_EQ(pipeline_error(30, {12}, 1, 5, 3, &written), "brick 12 is bad");
  all.resize(12);
  EXPECT_EQ(written, all);
}

TEST(BrickPipeline, InFlightBricksStayWithinTheBound) {
  tbb::global_control c(tbb::global_control::max_allowed_parallelism, 4);
  struct Job {
    size_t b = 0;
  };
  std::atomic<int> live{0}, peak{0};
  run_bricks<Job>(
      64, {"", 2},
      [&](size_t b, Job& j) {
        j.b = b;
        peak = std::max(peak.load(), ++live);
      },
      [&](Job&) { std::this_thread::sleep_for(std::chrono::microseconds(300)); },
      [&](Job&) { --live; });
  EXPECT_LE(peak.load(), 2);
  EXPECT_GE(peak.load(), 1);
  EXPECT_EQ(bricks_in_flight(100, 30), std::min<size_t>(3, static_cast<size_t>(tbb::this_task_arena::max_concurrency())));
  EXPECT_EQ(bricks_in_flight(10, 30), 1u);
}

/// A random k-d split of [0, 10]^3 into n boxes.
std::vector<BrickInfo> kd_boxes(size_t n, std::mt19937& rng) {
  std::vector<BrickInfo> boxes(1);
  boxes[0].region.lo = {0, 0, 0};
  boxes[0].region.hi = {10, 10, 10};
  std::uniform_real_distribution<double> u(0.2, 0.8);
  while (boxes.size() < n) {
    const size_t i = rng() % boxes.size();
    const int k = static_cast<int>(rng() % 3);
    BrickInfo a = boxes[i], b = boxes[i];
    const double c = a.region.lo[k] + u(rng) * (a.region.hi[k] - a.region.lo[k]);
    a.region.hi[k] = c;
    b.region.lo[k] = c;
    boxes[i] = a;
    boxes.push_back(b);
  }
  return boxes;
}

TEST(Visibility, NoRayMeetsALaterBrickFirst) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> pos(-8, 18), dir(-1, 1);
  size_t checked = 0;
  for (int trial = 0; trial < 20; ++trial) {
    const auto boxes = kd_boxes(5 + rng() % 60, rng);
    for (int view = 0; view < 6; ++view) {
      ViewPoint vp;
      vp.orthographic = view % 3 == 2;
      vp.eye = {pos(rng), pos(rng), pos(rng)};
      vp.forward = normalized(Vec3{dir(rng), dir(rng), dir(rng)});
      if (vp.orthographic) vp.eye = Vec3{5, 5, 5} - 40.0 * vp.forward;  // rays along forward from far away
      const auto order = visibility_order(boxes, vp);
      ASSERT_EQ(order.size(), boxes.size());
      std::vector<size_t> rank(boxes.size(), boxes.size());
      for (size_t i = 0; i < order.size(); ++i) rank[order[i]] = i;
      for (size_t r : rank) ASSERT_LT(r, boxes.size());  // a permutation
      for (int ray = 0; ray < 200; ++ray) {
        Vec3 o = vp.eye, d = normalized(Vec3{dir(rng), dir(rng), dir(rng)});
        if (vp.orthographic) {
          d = vp.forward;
          o = vp.eye + Vec3{pos(rng) - 5, pos(rng) - 5, pos(rng) - 5};
        }
        std::vector<std::pair<double, size_t>> hits;  // entry distance, box
        for (size_t b = 0; b < boxes.size(); ++b) {
          double t0 = 0, t1 = INFINITY;
          for (int k = 0; k < 3; ++k) {
            if (d[k] == 0) {
              if (o[k] < boxes[b].region.lo[k] || o[k] >= boxes[b].region.hi[k]) t1 = -1;
              continue;
            }
            double a = (boxes[b].region.lo[k] - o[k]) / d[k], c = (boxes[b].region.hi[k] - o[k]) / d[k];
            if (a > c) std::swap(a, c);
            t0 = std::max(t0, a);
            t1 = std::min(t1, c);
          }
          if (t1 > t0 + 1e-9) hits.push_back({t0, b});
        }
        std::sort(hits.begin(), hits.end());
        for (size_t i = 1; i < hits.size(); ++i) {
          if (hits[i].first - hits[i - 1].first < 1e-9) continue;  // through an edge: either order
          EXPECT_LT(rank[hits[i - 1].second], rank[hits[i].second])
              << "trial " << trial << " view " << view << " ray " << ray;
          ++checked;
        }
      }
    }
  }
  EXPECT_GT(checked, 10000u);
}

TEST(Reduce, APeriodicCellHasNoBoundaryAndMixesAcrossItsFaces) {
  // Ga below x = 15, In above, cell pp ff pp: a Ga atom at x = 0.2 has In
  // neighbours across the periodic face at x = 0 = 30, and no atom is on a
  // boundary along x or z.
  TempDir d;
  std::mt19937_64 rng(9);
  std::uniform_real_distribution<double> u(0, 1);
  const int n = 9000;
  const double L = 30;
  std::string s = fmt::format("ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n{}\nITEM: BOX BOUNDS pp ff pp\n0 30\n0 30\n0 30\n"
                              "ITEM: ATOMS id element x y z\n", n);
  std::vector<Vec3> p(n);
  std::vector<int> sp(n);
  for (int i = 0; i < n; ++i) {
    p[i] = {L * u(rng), L * u(rng), L * u(rng)};
    for (int a = 0; a < 3; ++a) p[i][a] = std::stod(fmt::format("{:.6f}", p[i][a]));
    sp[i] = p[i][0] < 15 ? 0 : 1;
    s += fmt::format("{} {} {:.6f} {:.6f} {:.6f}\n", i + 1, sp[i] ? "In" : "Ga", p[i][0], p[i][1], p[i][2]);
  }
  test::write_file(d.file("in.dump"), s);
  const double dist = 1.2, frac = 0.05;
  double ylo = 1e9, yhi = -1e9;
  for (const auto& q : p) {
    ylo = std::min(ylo, q[1]);
    yhi = std::max(yhi, q[1]);
  }
  std::set<int64_t> expect;
  size_t across = 0;
  for (int i = 0; i < n; ++i) {
    bool keep = p[i][1] - ylo <= dist || yhi - p[i][1] <= dist;  // y is the only free axis
    for (int j = 0; j < n && !keep; ++j) {
      if (sp[j] == sp[i]) continue;
      for (int ix = -1; ix <= 1 && !keep; ++ix)
        for (int iz = -1; iz <= 1 && !keep; ++iz) {
          const Vec3 e = p[j] + Vec3{ix * L, 0, iz * L} - p[i];
          if (dot(e, e) <= dist * dist) {
            keep = true;
            across += ix != 0;
          }
        }
    }
    if (keep || in_uniform_sample(i + 1, 1, frac)) expect.insert(i + 1);
  }
  ASSERT_GT(across, 50u) << "the fixture must mix species across the periodic face";
  ImportOptions o;
  o.input = d.file("in.dump");
  o.output = d.file("full.h5");
  o.brick_atoms = 700;
  o.mem_bytes = 64u << 20;
  import_atoms(o);
  auto full = Store::open(d.file("full.h5"));
  ReduceOptions ro;
  ro.distance = dist;
  ro.fraction = frac;
  const ReduceReport r = reduce_store(*full, d.file("red.h5"), true, ro);
  auto red = Store::open(d.file("red.h5"));
  AtomBatch b;
  red->read_atoms(0, red->meta().atoms, b);
  EXPECT_EQ(std::set<int64_t>(b.id.begin(), b.id.end()), expect);
  EXPECT_EQ(r.kept, expect.size());
}

TEST(Reduce, KeepsExactlyWhatThePaperKeeps) {
  // Two species meeting at a wavy interface, a few strays of each in the
  // other; brute force decides which atoms must stay.
  TempDir d;
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> u(0, 1);
  const int n = 12000;
  std::string s = fmt::format("ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n{}\nITEM: BOX BOUNDS ff ff ff\n0 30\n0 30\n0 30\n"
                              "ITEM: ATOMS id element x y z\n", n);
  std::vector<Vec3> p(n);
  std::vector<int> sp(n);
  for (int i = 0; i < n; ++i) {
    p[i] = {30 * u(rng), 30 * u(rng), 30 * u(rng)};
    sp[i] = (p[i][0] < 15 + 3 * std::sin(p[i][1] / 4)) != (u(rng) < 0.01) ? 0 : 1;
    // the brute force uses the printed coordinates, read back exactly
    for (int a = 0; a < 3; ++a) p[i][a] = std::stod(fmt::format("{:.6f}", p[i][a]));
    s += fmt::format("{} {} {:.6f} {:.6f} {:.6f}\n", i + 1, sp[i] ? "In" : "Ga", p[i][0], p[i][1], p[i][2]);
  }
  test::write_file(d.file("in.dump"), s);
  const double dist = 1.2, frac = 0.1;
  Vec3 lo{1e9, 1e9, 1e9}, hi{-1e9, -1e9, -1e9};
  for (const auto& q : p)
    for (int a = 0; a < 3; ++a) {
      lo[a] = std::min(lo[a], q[a]);
      hi[a] = std::max(hi[a], q[a]);
    }
  std::set<int64_t> expect;
  for (int i = 0; i < n; ++i) {
    bool keep = false;
    for (int a = 0; a < 3; ++a) keep |= p[i][a] - lo[a] <= dist || hi[a] - p[i][a] <= dist;
    for (int j = 0; j < n && !keep; ++j)
      if (sp[j] != sp[i] && dot(p[j] - p[i], p[j] - p[i]) <= dist * dist) keep = true;
    if (keep || in_uniform_sample(i + 1, 1, frac)) expect.insert(i + 1);
  }
  std::set<int64_t> first;
  for (uint64_t brick : {500u, 3000u}) {
    ImportOptions o;
    o.input = d.file("in.dump");
    o.output = d.file("full.h5");
    o.brick_atoms = brick;
    o.mem_bytes = 64u << 20;
    o.force = true;
    import_atoms(o);
    auto full = Store::open(d.file("full.h5"));
    ReduceOptions ro;
    ro.distance = dist;
    ro.fraction = frac;
    ReduceReport r = reduce_store(*full, d.file("red.h5"), true, ro);
    auto red = Store::open(d.file("red.h5"));
    AtomBatch b;
    red->read_atoms(0, red->meta().atoms, b);
    std::set<int64_t> got(b.id.begin(), b.id.end());
    EXPECT_EQ(got, expect) << "brick atoms " << brick;
    for (auto id : expect)
      if (!got.count(id)) {
        const Vec3& q = p[id - 1];
        double best = 1e9;
        for (int j = 0; j < n; ++j)
          if (sp[j] != sp[id - 1]) best = std::min(best, norm(p[j] - q));
        ADD_FAILURE() << "missing " << id << " at " << q[0] << "," << q[1] << "," << q[2] << " nearest other species "
                      << best << " sampled " << in_uniform_sample(id, 1, frac);
      }
    EXPECT_EQ(r.kept, expect.size());
    EXPECT_EQ(r.boundary + r.mixed + r.sampled, r.kept);
    EXPECT_GT(r.mixed, 100u);
    EXPECT_LT(r.kept, static_cast<uint64_t>(n) / 2);
    // bricks keep their regions and own their atoms
    for (size_t k = 0; k < red->bricks().size(); ++k) {
      AtomBatch a;
      red->read_brick(k, a);
      for (size_t i = 0; i < a.size(); ++i) ASSERT_TRUE(red->bricks()[k].owns(a.pos(i)));
    }
  }
  auto full = Store::open(d.file("full.h5"));
  ReduceOptions bad;
  bad.distance = -1;
  EXPECT_THROW(reduce_store(*full, d.file("x.h5"), true, bad), UsageError);
}

TEST(HugePages, AllocatorAndFreshReserveKeepValuesAndAlignLargeBuffers) {
  const bool advised = !std::getenv("MVIS_NO_HUGE_PAGES");
  std::vector<double, HugePageAllocator<double>> big(size_t{3} << 18);  // 6 MiB: a mapping of its own
  if (advised) {
    EXPECT_EQ(reinterpret_cast<uintptr_t>(big.data()) % (uintptr_t{2} << 20), 0u);
  }
  for (size_t i = 0; i < big.size(); ++i) big[i] = static_cast<double>(i);
  big.resize(big.size() * 3 / 2, -1.0);  // grows into a new mapping: the old values move with it
  for (size_t i = 0; i < big.size(); ++i) ASSERT_EQ(big[i], i < (size_t{3} << 18) ? static_cast<double>(i) : -1.0) << i;
  std::vector<uint32_t, HugePageAllocator<uint32_t>> small(100, 7u);  // from operator new
  EXPECT_EQ(std::count(small.begin(), small.end(), 7u), 100);
  big.clear();
  big.shrink_to_fit();
  EXPECT_EQ(big.capacity(), 0u);

  // reserve_fresh: room for n (an eighth more), the old contents dropped;
  // nothing when there is room already
  std::vector<int64_t> v = {1, 2, 3};
  reserve_fresh(v, 3);
  EXPECT_EQ(v, (std::vector<int64_t>{1, 2, 3}));
  reserve_fresh(v, size_t{1} << 20);
  EXPECT_TRUE(v.empty());
  EXPECT_GE(v.capacity(), (size_t{1} << 20) + (size_t{1} << 17));
  v.resize(size_t{1} << 20, 5);
  EXPECT_EQ(std::count(v.begin(), v.end(), 5), int64_t{1} << 20);
  std::vector<double> exact;
  reserve_fresh(exact, 1000, false);
  EXPECT_EQ(exact.capacity(), 1000u);
}

}  // namespace
}  // namespace mvis
