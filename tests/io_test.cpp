#include <gtest/gtest.h>

#include <array>
#include <charconv>
#include <cmath>
#include <cstring>
#include <random>
#include <zlib.h>

#include "io/box.h"
#include "io/crystal.h"
#include "io/png.h"
#include "io/error.h"
#include "io/h5.h"
#include "io/lammps_dump.h"
#include "io/progress.h"
#include "io/reader.h"
#include "io/species.h"
#include "io/store.h"
#include "io/text_numbers.h"
#include "io/text_reader.h"
#include "test_util.h"

// HDF5's own sum (H5checksum.c, exported by libhdf5 though not in its
// public headers): the oracle for mvis's Fletcher32, which must give its
// bits exactly or every checksummed chunk mvis writes would fail its read.
extern "C" uint32_t H5_checksum_fletcher32(const void* data, size_t len);

namespace mvis {
namespace {

using test::TempDir;
using test::write_file;

std::vector<AtomBatch> read_all_batches(AtomReader& r, AtomBatch* joined) {
  std::vector<AtomBatch> out;
  uint64_t expect = 0;
  r.stream([&](const AtomBatch& b, uint64_t first) {
    EXPECT_EQ(first, expect);
    expect += b.size();
    out.push_back(b);
    for (size_t i = 0; i < b.size(); ++i) {
      joined->position.insert(joined->position.end(), {b.position[3 * i], b.position[3 * i + 1], b.position[3 * i + 2]});
      joined->id.push_back(b.id[i]);
      joined->species.push_back(b.species[i]);
    }
    joined->scalars.resize(b.scalars.size());
    for (size_t k = 0; k < b.scalars.size(); ++k)
      joined->scalars[k].insert(joined->scalars[k].end(), b.scalars[k].begin(), b.scalars[k].end());
  });
  return out;
}

std::string expect_input_error(const std::string& path, const DumpOptions& opt = {}) {
  try {
    LammpsDumpReader r(path, opt);
    r.stream([](const AtomBatch&, uint64_t) {});
  } catch (const InputError& e) {
    return e.what();
  }
  ADD_FAILURE() << "no InputError for " << path;
  return "";
}

TEST(Fletcher32, SameBitsAsHdf5) {
  std::mt19937 rng(5);
  std::vector<unsigned char> buf(1 << 20);
  for (auto& c : buf) c = static_cast<unsigned char>(rng());
  // odd and even lengths, around the 360-word fold, and a position chunk
  for (size_t n : {0ul, 1ul, 2ul, 3ul, 719ul, 720ul, 721ul, 722ul, 1441ul, 65536ul, 786432ul, 786433ul})
    EXPECT_EQ(h5::fletcher32(buf.data(), n), H5_checksum_fletcher32(buf.data(), n)) << n << " bytes";
  // all-ones words make the largest sums (the overflow the folds prevent)
  std::vector<unsigned char> ff(1 << 16, 0xff);
  for (size_t n : {720ul, 721ul, 65535ul, 65536ul})
    EXPECT_EQ(h5::fletcher32(ff.data(), n), H5_checksum_fletcher32(ff.data(), n)) << n << " bytes of 0xff";
}

TEST(Box, TriclinicFractionalRoundTrip) {
  Box b = Box::lammps_triclinic({1, 2, 3}, {11, 12, 13}, 2.0, -1.0, 0.5, {true, true, false});
  EXPECT_FALSE(b.is_orthogonal());
  EXPECT_DOUBLE_EQ(b.volume(), 1000.0);
  Vec3 f = b.to_fractional({5, 6, 7});
  Vec3 r = b.to_cartesian(f);
  for (int a = 0; a < 3; ++a) EXPECT_NEAR(r[a], (Vec3{5, 6, 7})[a], 1e-12);
}

// Box::wrap on a tilted cell with mixed flags: the result lies in [0, 1)
// along the periodic axes (also for points within rounding of a face), it
// is the input minus whole edge vectors, the non-periodic fractional
// coordinate is kept, and a point inside is left alone bit for bit.
TEST(Box, WrapIsWholeEdgesIntoTheHalfOpenCell) {
  const Box box = Box::lammps_triclinic({1, -2, 0.5}, {15, 10, 11.5}, 4, -3, 2.5, {true, false, true});
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> u(-3, 4);
  std::vector<Vec3> fr;
  for (int i = 0; i < 20000; ++i) fr.push_back({u(rng), 0.5 * u(rng), u(rng)});
  for (double t : {0.0, -1e-17, -1e-300, 1.0, 1 - 1e-17, 2.0, -1.0})
    fr.push_back({t, 0.25, t});  // on or within rounding of a face
  for (const Vec3& f0 : fr) {
    const Vec3 r0 = box.to_cartesian(f0);
    Vec3 r = r0;
    const bool moved = box.wrap(r);
    const Vec3 f = box.to_fractional(r);
    const Vec3 shift = box.to_fractional(r0) - f;
    for (size_t a : {size_t{0}, size_t{2}}) {
      ASSERT_TRUE(f[a] >= 0 && f[a] < 1) << f0[0] << " " << f0[2] << " -> " << f[a];
      ASSERT_NEAR(shift[a], std::round(shift[a]), 1e-9);
    }
    ASSERT_NEAR(f[1], box.to_fractional(r0)[1], 1e-12) << "the non-periodic axis is kept";
    if (!moved) {
      ASSERT_EQ(r, r0);
    }
  }
  Vec3 inside = box.to_cartesian({0.3, 0.7, 0.2});
  const Vec3 before = inside;
  EXPECT_FALSE(box.wrap(inside));
  EXPECT_EQ(inside, before);
  // orthogonal: a period out comes back exactly; the far face goes to 0
  const Box o = Box::orthogonal({0, -5, 2}, {10, 15, 6}, {true, true, true});
  Vec3 p{10.5, 15, -2};
  EXPECT_TRUE(o.wrap(p));
  EXPECT_EQ(p, (Vec3{0.5, -5, 2}));
}

TEST(Species, ElementDataAndUnknownTypes) {
  auto cu = find_element("cu");
  ASSERT_TRUE(cu);
  EXPECT_EQ(cu->z, 29);
  EXPECT_DOUBLE_EQ(cu->covalent_radius, 1.32);
  EXPECT_EQ(cu->cpk_rgb, 0xC88033u);
  SpeciesTable t;
  EXPECT_EQ(t.intern("Cu"), 0);
  EXPECT_EQ(t.intern("cu"), 0);  // normalised, not a second species
  EXPECT_EQ(t.intern("type2"), 1);
  EXPECT_EQ(t[1].z, 0);
  EXPECT_EQ(elements().size(), 96u);
}

TEST(Crystal, TomlRoundTripAndErrors) {
  CrystalSpec c = CrystalSpec::rocksalt("Na", "Cl", 5.64);
  CrystalSpec d = CrystalSpec::from_toml(c.to_toml(), "x.toml");
  ASSERT_EQ(d.basis.size(), 8u);
  for (size_t i = 0; i < 8; ++i) {
    EXPECT_EQ(d.basis[i].species, c.basis[i].species);
    for (int a = 0; a < 3; ++a) {
      EXPECT_DOUBLE_EQ(d.basis[i].fractional[a], c.basis[i].fractional[a]);
      EXPECT_GE(d.basis[i].fractional[a], 0.0);
      EXPECT_LT(d.basis[i].fractional[a], 1.0);
    }
  }
  EXPECT_DOUBLE_EQ(d.primitive[1][1], 5.64);
  try {
    CrystalSpec::from_toml("primitive = [[1,0,0],[0,1,0]]\n", "bad.toml");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("bad.toml: field 'primitive'"), std::string::npos) << e.what();
  }
  try {
    CrystalSpec::from_toml("primitive = [[1,0,0],[0,1,0],[0,0,1]]\n[[basis]]\nspecies='Cu'\nposition=[0,'x',0]\n", "b.toml");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("basis[1].position"), std::string::npos) << e.what();
  }
}

TEST(Png, BandByBandRoundTripAndNoHalfWrittenImage) {
  test::TempDir d;
  RgbaImage img;
  img.width = 37;
  img.height = 23;
  img.rgba.resize(size_t(img.width) * size_t(img.height) * 4);
  for (size_t i = 0; i < img.rgba.size(); ++i) img.rgba[i] = uint8_t((i * 7919u) >> 3);
  const std::string path = d.file("a.png");
  {
    PngWriter w(path, img.width, img.height, {{"Software", "mvis test"}});
    for (int y = 0; y < img.height; y += 5) w.write_rows(img.pixel(0, y), std::min(5, img.height - y));
    EXPECT_FALSE(std::filesystem::exists(path));  // only PATH.tmp until finished
    w.finish();
  }
  const RgbaImage back = read_png(path);
  EXPECT_EQ(back.width, img.width);
  EXPECT_EQ(back.height, img.height);
  EXPECT_EQ(back.rgba, img.rgba);
  {
    PngWriter w(d.file("b.png"), 4, 4);
    std::vector<uint8_t> row(16, 255);
    w.write_rows(row.data(), 1);
    EXPECT_THROW(w.finish(), UsageError);  // rows missing
    EXPECT_THROW(w.write_rows(row.data(), 4), UsageError);  // past the height
  }
  EXPECT_FALSE(std::filesystem::exists(d.file("b.png")));
  EXPECT_FALSE(std::filesystem::exists(d.file("b.png.tmp")));
  EXPECT_THROW(PngWriter(d.file("no/such/dir.png"), 4, 4), IoError);
  EXPECT_THROW(PngWriter(d.file("c.png"), 0, 4), UsageError);
  test::write_file(d.file("fake.png"), "not a png");
  EXPECT_THROW(read_png(d.file("fake.png")), InputError);
  EXPECT_THROW(read_png(d.file("missing.png")), IoError);
}

TEST(ParseSize, UnitsAndErrors) {
  EXPECT_EQ(parse_size("2G", "--mem"), 2ull << 30);
  EXPECT_EQ(parse_size("512M", "--mem"), 512ull << 20);
  EXPECT_EQ(parse_size("1.5GiB", "--mem"), 3ull << 29);
  EXPECT_EQ(parse_size("4096", "--mem"), 4096u);
  EXPECT_THROW(parse_size("lots", "--mem"), UsageError);
  EXPECT_THROW(parse_size("2Q", "--mem"), UsageError);
}

TEST(LineReader, PlainAndGzipAgree) {
  TempDir d;
  std::string text;
  for (int i = 0; i < 100000; ++i) text += fmt::format("line {}\r\n", i);
  text += "last without newline";
  write_file(d.file("a.txt"), text);
  gzFile g = gzopen(d.file("a.txt.gz").c_str(), "wb");
  gzwrite(g, text.data(), static_cast<unsigned>(text.size()));
  gzclose(g);
  for (const char* name : {"a.txt", "a.txt.gz"}) {
    LineReader in(d.file(name), 4096);  // small buffer: lines straddle refills
    std::string_view line;
    ASSERT_TRUE(in.next_line(line));
    EXPECT_EQ(line, "line 0");
    std::string block;
    EXPECT_EQ(in.take_lines(1000, 1u << 20, block), 1000u);
    EXPECT_EQ(test::count_lines(block), 1000u);
    EXPECT_EQ(block.substr(0, 8), "line 1\r\n");
    EXPECT_EQ(in.skip_lines(98998), 98998u);
    ASSERT_TRUE(in.next_line(line));
    EXPECT_EQ(line, "line 99999");
    ASSERT_TRUE(in.next_line(line));
    EXPECT_EQ(line, "last without newline");
    EXPECT_EQ(in.line_number(), 100001u);
    EXPECT_FALSE(in.next_line(line));
  }
}

// The fast paths of parse_double / parse_int must give the bits
// from_chars gives, and accept and refuse the same tokens.
TEST(TextNumbers, FastPathsMatchFromChars) {
  std::mt19937_64 rng(42);
  std::uniform_real_distribution<double> u(-1000, 1000);
  const char* fmts[] = {"%.6f", "%.17g", "%.3e", "%.2E", "%+.4f", "%.25f", "%.0f", "%.15g", "%a", "%.9f"};
  // parse (parse_double or parse_int) against from_chars on token t: the
  // same accept/refuse, and the same bits
  auto agree = [](auto parse, auto fast, auto ref, const std::string& t) {
    const bool ok = parse(t, fast);
    std::string_view r = t;
    if (!r.empty() && r[0] == '+') r.remove_prefix(1);
    auto res = std::from_chars(r.data(), r.data() + r.size(), ref);
    const bool ref_ok = !r.empty() && res.ec == std::errc() && res.ptr == r.data() + r.size();
    EXPECT_EQ(ok, ref_ok) << "'" << t << "'";
    if (ok && ref_ok) {
      EXPECT_EQ(std::memcmp(&fast, &ref, sizeof fast), 0) << "'" << t << "': " << fast << " vs " << ref;
    }
  };
  auto same_as_from_chars = [&](const std::string& t) {
    agree([](const std::string& x, double& v) { return parse_double(x, v); }, 12345.0, 67890.0, t);
  };
  char buf[128];
  for (int i = 0; i < 200000; ++i) {
    double v = u(rng);
    if (i % 7 == 0) v *= std::pow(10.0, static_cast<int>(rng() % 40) - 20);
    if (i % 11 == 0) v = std::round(v);
    std::snprintf(buf, sizeof buf, fmts[i % 10], v);
    same_as_from_chars(buf);
  }
  for (const char* t : {"0", "-0", "+0", "-0.0", "0e400", "1e22", "1e23", "9007199254740993", "9007199254740992e-22",
                        "123456789012345678901234", ".5", "5.", "-.5e1", "1e", "1e+", "e5", ".", "-", "+", "+-5", "--5",
                        "1.5x", "inf", "nan", "-inf", "1e-22", "4.9e-324", "1e-400", "1e400", "1.7976931348623157e308",
                        "00000000000000000000000001.5", "0.00000000000000000000000000000000001", "1,5", " 1", "1 "})
    same_as_from_chars(t);
  auto int_same = [&](const std::string& t) {
    agree([](const std::string& x, int64_t& v) { return parse_int(x, v); }, int64_t{5}, int64_t{6}, t);
  };
  for (const char* t : {"0", "-0", "+7", "-", "+", "123456789012345678", "-123456789012345678", "9223372036854775807",
                        "9223372036854775808", "-9223372036854775808", "99999999999999999999", "12a", "1.0", "+-3", "--3"})
    int_same(t);
  for (int i = 0; i < 10000; ++i) int_same(std::to_string(static_cast<int64_t>(rng()) >> (rng() % 64)));
}

// take_lines hands out the same lines as a plain split, whatever the
// buffer size and byte limit (lines straddle refills and the limit).
TEST(LineReader, TakeLinesMatchesPlainSplit) {
  TempDir d;
  std::mt19937 rng(3);
  std::vector<std::string> lines;
  std::string text;
  for (int i = 0; i < 20000; ++i) {
    std::string l(rng() % (i % 100 == 0 ? 300 : 40), 'a' + static_cast<char>(i % 26));
    lines.push_back(l);
    text += l + "\n";
  }
  text += "tail";
  lines.push_back("tail");
  write_file(d.file("l.txt"), text);
  for (size_t bufsize : {4096u, 65536u})
    for (size_t max_bytes : {1u, 50u, 1000u, 1u << 20})
      for (size_t max_lines : {1u, 7u, 1000u}) {
        LineReader in(d.file("l.txt"), bufsize);
        std::string block;
        size_t at = 0;
        bool unterminated = false;
        while (size_t got = in.take_lines(max_lines, max_bytes, block)) {
          unterminated = in.last_take_unterminated();
          ASSERT_LE(got, max_lines);
          std::string want;
          for (size_t k = 0; k < got; ++k) want += lines[at + k] + "\n";
          ASSERT_EQ(block, want) << bufsize << " " << max_bytes << " " << max_lines << " at " << at;
          // fewer lines only when the byte limit was reached (or at the end)
          if (got < max_lines && at + got < lines.size()) {
            ASSERT_GE(block.size(), max_bytes);
            ASSERT_LT(block.size() - lines[at + got - 1].size() - 1, max_bytes);
          }
          at += got;
        }
        EXPECT_EQ(at, lines.size());
        EXPECT_TRUE(unterminated);  // the file ends inside "tail"
        EXPECT_EQ(in.line_number(), lines.size());
      }
}

// Atom lines in many spellings (signs, exponents, long mantissas, tabs,
// CRLF, a '\r' inside a line): whether the one-sweep path or the general
// one reads a line, the values are from_chars' and bad lines still fail.
TEST(LammpsDump, AtomLinesParseAsFromChars) {
  TempDir d;
  std::mt19937_64 rng(5);
  const char* fmts[] = {"%.6f", "%.17g", "%.3e", "%+.4f", "%.25f", "%.0f", "%.2E", "%.21g"};
  std::string text;
  std::vector<std::array<std::string, 4>> toks;
  const int n = 3000;
  char buf[96];
  for (int i = 0; i < n; ++i) {
    std::array<std::string, 4> t;
    for (int k = 0; k < 4; ++k) {
      double v = std::uniform_real_distribution<double>(0, 10)(rng);
      if (k == 3) v = std::uniform_real_distribution<double>(-1e30, 1e30)(rng);
      std::snprintf(buf, sizeof buf, fmts[rng() % 8], v);
      t[k] = buf;
    }
    toks.push_back(t);
    const char* sep = i % 3 ? " " : "\t ";
    text += fmt::format("{}{}{}{}{}{}{}{}{} {}{}", i % 5 == 0 ? "+" : "", i + 1, sep, "Cu", sep, t[0], sep, t[1], sep,
                        t[2], " ");
    text += t[3] + (i % 4 == 0 ? "\r\n" : "\n");
  }
  write_file(d.file("a.dump"), fmt::format("ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n{}\nITEM: BOX BOUNDS pp pp pp\n"
                                           "0 10\n0 10\n0 10\nITEM: ATOMS id element x y z q\n",
                                           n) +
                                   text);
  LammpsDumpReader r(d.file("a.dump"));
  AtomBatch all;
  read_all_batches(r, &all);
  ASSERT_EQ(all.size(), static_cast<size_t>(n));
  auto ref = [](const std::string& t) {
    std::string_view s = t;
    if (s[0] == '+') s.remove_prefix(1);
    double v = 0;
    std::from_chars(s.data(), s.data() + s.size(), v);
    return v;
  };
  for (int i = 0; i < n; ++i) {
    EXPECT_EQ(all.id[i], i + 1);
    for (int k = 0; k < 3; ++k) EXPECT_EQ(all.position[3 * i + k], ref(toks[i][k])) << toks[i][k];
    EXPECT_EQ(all.scalars[0][i], ref(toks[i][3])) << toks[i][3];
  }
  // A '\r' inside a line is part of its token: not a number.
  write_file(d.file("b.dump"), "ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n2\nITEM: BOX BOUNDS pp pp pp\n0 10\n0 10\n0 10\n"
                               "ITEM: ATOMS id type x y z\n1 1 1 2 3\n2 1 1 2\r 3\n");
  EXPECT_NE(expect_input_error(d.file("b.dump")).find(":11: column 'y'"), std::string::npos)
      << expect_input_error(d.file("b.dump"));
}

const char* kOrtho =
    "ITEM: UNITS\nmetal\nITEM: TIME\n0.5\nITEM: TIMESTEP\n100\nITEM: NUMBER OF ATOMS\n3\n"
    "ITEM: BOX BOUNDS pp pp ff\n0 10\n0 20\n0 30\n"
    "ITEM: ATOMS z type id q x y\n"
    "3.0 2 7 0.25 1.0 2.0\n"
    "6.0 1 8 -0.5 4.0 5.0\n"
    "9.0 2 9 1e-3 7.0 8.0\n";

TEST(LammpsDump, ColumnsInAnyOrderWithScalars) {
  TempDir d;
  write_file(d.file("a.dump"), kOrtho);
  LammpsDumpReader r(d.file("a.dump"));
  const SampleHeader& h = r.header();
  EXPECT_EQ(h.atoms, 3u);
  EXPECT_EQ(h.timestep, 100);
  EXPECT_TRUE(h.has_time);
  EXPECT_DOUBLE_EQ(h.time, 0.5);
  EXPECT_EQ(h.units, "metal");
  EXPECT_TRUE(h.box.periodic[0]);
  EXPECT_FALSE(h.box.periodic[2]);
  ASSERT_EQ(h.scalar_names.size(), 1u);
  EXPECT_EQ(h.scalar_names[0], "q");
  AtomBatch all;
  read_all_batches(r, &all);
  ASSERT_EQ(all.size(), 3u);
  EXPECT_EQ(all.id[1], 8);
  EXPECT_DOUBLE_EQ(all.position[3], 4.0);
  EXPECT_DOUBLE_EQ(all.position[5], 6.0);
  EXPECT_DOUBLE_EQ(all.scalars[0][2], 1e-3);
  SpeciesTable final_table;
  auto remap = r.final_species_order(final_table);
  // types sorted by number: type1 first although type2 appears first
  EXPECT_EQ(final_table[0].name, "type1");
  EXPECT_EQ(final_table[1].name, "type2");
  EXPECT_EQ(remap[all.species[0]], 1);
  EXPECT_EQ(remap[all.species[1]], 0);
}

TEST(LammpsDump, TypeNamesAndElementColumn) {
  TempDir d;
  write_file(d.file("a.dump"), kOrtho);
  DumpOptions o;
  o.type_names = {"Cu", "Ni"};
  LammpsDumpReader r(d.file("a.dump"), o);
  AtomBatch all;
  read_all_batches(r, &all);
  EXPECT_EQ(r.species()[all.species[0]].name, "Ni");
  EXPECT_EQ(r.species()[all.species[1]].name, "Cu");
  write_file(d.file("e.dump"),
             "ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n2\nITEM: BOX BOUNDS pp pp pp\n0 1\n0 1\n0 1\n"
             "ITEM: ATOMS id element xs ys zs type\n1 Ga 0.5 0.5 0.5 3\n2 As 0.25 0 0 4\n");
  LammpsDumpReader e(d.file("e.dump"));
  AtomBatch b;
  read_all_batches(e, &b);
  EXPECT_EQ(e.species()[b.species[0]].name, "Ga");
  EXPECT_EQ(e.species()[b.species[1]].name, "As");
  EXPECT_EQ(e.header().scalar_names, std::vector<std::string>{"type"});  // kept, not the species
  EXPECT_DOUBLE_EQ(b.position[0], 0.5);
  EXPECT_DOUBLE_EQ(b.position[3], 0.25);
}

TEST(LammpsDump, TriclinicBoundsAndScaledCoordinates) {
  // LAMMPS writes the bounding box of the tilted cell: xlo_bound = xlo +
  // min(0, xy, xz, xy+xz) etc.
  const double xlo = 0, xhi = 10, ylo = 0, yhi = 10, zlo = 0, zhi = 10, xy = 2, xz = -1, yz = 3;
  const double xlob = xlo + std::min({0.0, xy, xz, xy + xz}), xhib = xhi + std::max({0.0, xy, xz, xy + xz});
  const double ylob = ylo + std::min(0.0, yz), yhib = yhi + std::max(0.0, yz);
  TempDir d;
  write_file(d.file("t.dump"), fmt::format("ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n1\n"
                                           "ITEM: BOX BOUNDS xy xz yz pp pp pp\n{} {} {}\n{} {} {}\n{} {} {}\n"
                                           "ITEM: ATOMS id type xs ys zs\n1 1 0.5 0.5 0.5\n",
                                           xlob, xhib, xy, ylob, yhib, xz, zlo, zhi, yz));
  LammpsDumpReader r(d.file("t.dump"));
  const Box& b = r.header().box;
  EXPECT_DOUBLE_EQ(b.origin[0], xlo);
  EXPECT_DOUBLE_EQ(b.edges[0][0], xhi - xlo);
  EXPECT_DOUBLE_EQ(b.edges[1][0], xy);
  EXPECT_DOUBLE_EQ(b.edges[1][1], yhi - ylo);
  EXPECT_DOUBLE_EQ(b.edges[2][0], xz);
  EXPECT_DOUBLE_EQ(b.edges[2][1], yz);
  AtomBatch all;
  read_all_batches(r, &all);
  // center of the cell: origin + (a + b + c)/2
  EXPECT_DOUBLE_EQ(all.position[0], 0.5 * (10 + xy + xz));
  EXPECT_DOUBLE_EQ(all.position[1], 0.5 * (10 + yz));
  EXPECT_DOUBLE_EQ(all.position[2], 5.0);
  // and the writer produces bounds the reader turns back into the same cell
  {
    LammpsDumpWriter w(d.file("w.dump"), b, 1, 0, {"id", "type", "x", "y", "z"});
    w.write("1 1 1 2 3\n");
    w.close();
  }
  LammpsDumpReader back(d.file("w.dump"));
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) EXPECT_NEAR(back.header().box.edges[i][j], b.edges[i][j], 1e-12);
}

std::string frames_text() {
  std::string s;
  for (int f = 0; f < 3; ++f) {
    s += fmt::format("ITEM: TIMESTEP\n{}\nITEM: NUMBER OF ATOMS\n{}\nITEM: BOX BOUNDS pp pp pp\n0 10\n0 10\n0 10\n"
                     "ITEM: ATOMS id type x y z\n",
                     f * 10, f + 1);
    for (int i = 0; i <= f; ++i) s += fmt::format("{} 1 {} 1 1\n", i + 1, f + i * 0.1);
  }
  return s;
}

TEST(LammpsDump, MultiFrameSelection) {
  TempDir d;
  write_file(d.file("m.dump"), frames_text());
  EXPECT_EQ(LammpsDumpReader::count_frames(d.file("m.dump")), 3u);
  DumpOptions o;
  o.frame = 1;
  LammpsDumpReader r1(d.file("m.dump"), o);
  EXPECT_EQ(r1.header().timestep, 10);
  AtomBatch a1;
  read_all_batches(r1, &a1);
  ASSERT_EQ(a1.size(), 2u);
  EXPECT_DOUBLE_EQ(a1.position[3], 1.1);
  o.frame = -1;
  LammpsDumpReader rl(d.file("m.dump"), o);
  EXPECT_EQ(rl.header().timestep, 20);
  EXPECT_EQ(rl.atom_line(0), 31u);  // frames 0 and 1 take 10 + 11 lines, then a 9-line header
  o.frame = 3;
  try {
    LammpsDumpReader bad(d.file("m.dump"), o);
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("has 3 frame(s); frame 3 does not exist"), std::string::npos) << e.what();
  }
}

TEST(LammpsDump, ParallelBlocksKeepOrder) {
  TempDir d;
  std::string s = "ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n50000\nITEM: BOX BOUNDS ff ff ff\n0 1\n0 1\n0 1\n"
                  "ITEM: ATOMS id type x y z\n";
  for (int i = 0; i < 50000; ++i) s += fmt::format("{} {} {} 0.5 0.5\n", 50000 - i, 1 + i % 3, i / 50000.0);
  write_file(d.file("p.dump"), s);
  DumpOptions o;
  o.block_lines = 777;
  LammpsDumpReader r(d.file("p.dump"), o);
  AtomBatch all;
  auto batches = read_all_batches(r, &all);
  EXPECT_GT(batches.size(), 60u);
  ASSERT_EQ(all.size(), 50000u);
  for (int i = 0; i < 50000; ++i) {
    ASSERT_EQ(all.id[i], 50000 - i);
    ASSERT_EQ(all.position[3 * i], i / 50000.0);  // from_chars: correctly rounded
  }
  EXPECT_EQ(r.species().size(), 3u);
}

struct BadCase {
  const char* name;
  std::string text;
  std::string expect;  ///< substring of the message (after the file name)
};

TEST(LammpsDump, BadInputNamesFileAndLine) {
  const std::string head = "ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n3\nITEM: BOX BOUNDS pp pp ff\n0 10\n0 10\n0 10\n";
  const std::string cols = "ITEM: ATOMS id type x y z\n";
  std::vector<BadCase> cases = {
      {"truncated", head + cols + "1 1 1 1 1\n2 1 2 2 2\n", ":12: truncated: NUMBER OF ATOMS says 3, but the file ends after 2 atom lines"},
      {"truncated_header", "ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n", ":4: truncated: expected the number of atoms"},
      {"too_many", head + cols + "1 1 1 1 1\n2 1 2 2 2\n3 1 3 3 3\n4 1 4 4 4\n", ":13: more atom lines than NUMBER OF ATOMS (3)"},
      {"next_item_early", head + cols + "1 1 1 1 1\nITEM: TIMESTEP\n", ":11: found 'ITEM: TIMESTEP' after 1 atom lines"},
      {"non_numeric", head + cols + "1 1 1 1 1\n2 1 2 abc 2\n3 1 3 3 3\n", ":11: column 'y': 'abc' is not a finite number"},
      {"nan", head + cols + "1 1 1 1 1\n2 1 2 nan 2\n3 1 3 3 3\n", ":11: column 'y': 'nan' is not a finite number"},
      {"inf", head + cols + "1 1 inf 1 1\n2 1 2 2 2\n3 1 3 3 3\n", ":10: column 'x': 'inf' is not a finite number"},
      {"bad_id", head + cols + "1 1 1 1 1\n2.5 1 2 2 2\n3 1 3 3 3\n", ":11: column 'id': '2.5' is not an integer"},
      {"bad_type", head + cols + "1 0 1 1 1\n2 1 2 2 2\n3 1 3 3 3\n", ":10: column 'type': '0' is not a positive integer"},
      {"columns", head + cols + "1 1 1 1\n2 1 2 2 2\n3 1 3 3 3\n", ":10: expected 5 columns, found 4"},
      {"no_position", head + "ITEM: ATOMS id type x y\n1 1 1 1\n", ":9: missing position columns"},
      {"outside_box", head + cols + "1 1 1 1 1\n2 1 2 2 10.5\n3 1 3 3 3\n", ":11: atom 2 lies outside the non-periodic box along z"},
      {"bad_count", "ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\nthree\n", ":4: NUMBER OF ATOMS is not a count"},
      {"bad_bounds", "ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n1\nITEM: BOX BOUNDS pp pp pp\n0 x\n", ":6: box bound 'x'"},
      {"not_a_dump", "hello world\n", ":1: expected an 'ITEM:' line"},
      {"empty", "", "empty file"},
      {"zero_volume", "ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n1\nITEM: BOX BOUNDS pp pp pp\n0 0\n0 1\n0 1\n", "zero or negative volume"},
  };
  TempDir d;
  for (const auto& c : cases) {
    const std::string path = d.file(std::string(c.name) + ".dump");
    write_file(path, c.text);
    const std::string msg = expect_input_error(path);
    EXPECT_EQ(msg.rfind(path, 0), 0u) << c.name << ": message must start with the file: " << msg;
    EXPECT_NE(msg.find(c.expect), std::string::npos) << c.name << ": " << msg;
    EXPECT_EQ(msg.find('\n'), std::string::npos) << c.name << ": one line";
  }
}

TEST(LammpsDump, ErrorsAreTheFirstInFileOrder) {
  // Two bad lines in different parallel blocks: the earlier one is reported.
  TempDir d;
  std::string s = "ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n20000\nITEM: BOX BOUNDS pp pp pp\n0 1\n0 1\n0 1\n"
                  "ITEM: ATOMS id type x y z\n";
  for (int i = 0; i < 20000; ++i) s += (i == 1234 || i == 17000) ? "1 1 x 0 0\n" : "1 1 0 0 0\n";
  write_file(d.file("two.dump"), s);
  DumpOptions o;
  o.block_lines = 100;
  for (int rep = 0; rep < 5; ++rep) {
    const std::string msg = expect_input_error(d.file("two.dump"), o);
    EXPECT_NE(msg.find(":1244:"), std::string::npos) << msg;
  }
}

TEST(LammpsDump, MissingFileIsAnIoError) {
  EXPECT_THROW(LammpsDumpReader("/nonexistent/file.dump"), IoError);
  TempDir d;
  EXPECT_THROW(LammpsDumpReader(d.path()), IoError);  // a directory
}

TEST(LammpsDump, CorruptGzipIsReported) {
  TempDir d;
  std::string s = frames_text();
  gzFile g = gzopen(d.file("c.dump.gz").c_str(), "wb");
  gzwrite(g, s.data(), static_cast<unsigned>(s.size()));
  gzclose(g);
  std::string z = test::read_file(d.file("c.dump.gz"));
  write_file(d.file("c.dump.gz"), z.substr(0, z.size() / 2));  // cut in half
  try {
    LammpsDumpReader r(d.file("c.dump.gz"), DumpOptions{-1, {}, 1u << 15});
    r.stream([](const AtomBatch&, uint64_t) {});
    FAIL() << "no error";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("c.dump.gz"), std::string::npos) << e.what();
  }
}

TEST(Reader, DetectsFormatByContent) {
  TempDir d;
  write_file(d.file("noext"), kOrtho);
  auto r = open_reader(d.file("noext"), {});
  EXPECT_EQ(r->format(), "lammps-dump");
  write_file(d.file("x.txt"), "2\n\nCu 0 0 0\nCu 1 1 1\n");
  EXPECT_EQ(open_reader(d.file("x.txt"), {})->format(), "extxyz");
  write_file(d.file("d.txt"), "a comment\n\n2 atoms\n");
  EXPECT_THROW(open_reader(d.file("d.txt"), {}), InputError);  // detected as LAMMPS data, then found incomplete
  write_file(d.file("CONTCAR"), "x\n1\n1 0 0\n0 1 0\n0 0 1\nCu\n1\nDirect\n0 0 0\n");
  EXPECT_EQ(open_reader(d.file("CONTCAR"), {})->format(), "poscar");
  write_file(d.file("u.txt"), "hello world\n");
  EXPECT_THROW(open_reader(d.file("u.txt"), {}), InputError);
  ReadOptions o;
  o.format = "pdb";
  EXPECT_THROW(open_reader(d.file("noext"), o), UsageError);
}

TEST(Store, WriteReadRoundTripAndNoOverwrite) {
  TempDir d;
  StoreMeta m;
  m.box = Box::orthogonal({0, 0, 0}, {4, 4, 4}, {true, false, true});
  m.species.intern("Cu");
  m.species.intern("type7");
  m.scalar_names = {"q", "c_pe[1]"};
  const uint64_t n = 100000;  // several chunks, a partial last one
  m.atoms = n;
  m.bounds.hi = {4, 4, 4};
  m.source = "unit";
  m.params_json = "{}";
  AtomBatch b;
  b.scalar_names = m.scalar_names;
  b.scalars.resize(2);
  for (uint64_t i = 0; i < n; ++i) {
    b.position.insert(b.position.end(), {i * 1e-5, 1.0 / (i + 1), -double(i)});
    b.species.push_back(static_cast<int32_t>(i % 2));
    b.id.push_back(static_cast<int64_t>(i * 3 + 1));
    b.scalars[0].push_back(0.5 * i);
    b.scalars[1].push_back(-1.0 * i);
  }
  std::vector<BrickInfo> bricks(2);
  bricks[0].count = 60000;
  bricks[1].offset = 60000;
  bricks[1].count = 40000;
  {
    StoreWriter w(d.file("s.h5"), false, m, 2);
    w.append_atoms(b, 0, 12345);  // uneven appends
    w.append_atoms(b, 12345, n - 12345);
    w.set_bricks(bricks);
    w.commit();
  }
  EXPECT_THROW(StoreWriter(d.file("s.h5"), false, m, 2), UsageError);
  auto st = Store::open(d.file("s.h5"));
  EXPECT_EQ(st->meta().atoms, n);
  EXPECT_EQ(st->meta().species[1].name, "type7");
  EXPECT_EQ(st->meta().species_count, (std::vector<uint64_t>{50000, 50000}));
  EXPECT_EQ(st->meta().scalar_names, m.scalar_names);
  EXPECT_TRUE(st->meta().box.periodic[0]);
  EXPECT_FALSE(st->meta().box.periodic[1]);
  EXPECT_EQ(st->stages().at("import"), StageStatus::Done);
  EXPECT_EQ(st->stages().at("tetra"), StageStatus::Absent);
  AtomBatch back;
  st->read_brick(1, back);
  ASSERT_EQ(back.size(), 40000u);
  for (size_t i = 0; i < back.size(); ++i) {
    const size_t g = 60000 + i;
    ASSERT_EQ(back.position[3 * i + 1], b.position[3 * g + 1]);
    ASSERT_EQ(back.id[i], b.id[g]);
    ASSERT_EQ(back.scalars[1][i], b.scalars[1][g]);
  }
  // A writer that is never committed leaves nothing behind.
  {
    StoreWriter w(d.file("t.h5"), false, m, 2);
    w.append_atoms(b, 0, 10);
  }
  EXPECT_FALSE(std::filesystem::exists(d.file("t.h5")));
  EXPECT_FALSE(std::filesystem::exists(d.file("t.h5.tmp")));
}

TEST(Store, RejectsWhatIsNotAStore) {
  TempDir d;
  write_file(d.file("x.h5"), "not hdf5 at all");
  EXPECT_THROW(Store::open(d.file("x.h5")), InputError);
  EXPECT_THROW(Store::open(d.file("missing.h5")), IoError);
}

}  // namespace
}  // namespace mvis
