// Atom probe inputs built byte by byte from the published layouts.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>

#include "io/apt.h"
#include "io/store.h"
#include "io/error.h"
#include "io/reader.h"
#include "test_util.h"

namespace mvis {
namespace {

using test::TempDir;

void put_be(std::string& s, float f) {
  uint32_t u;
  std::memcpy(&u, &f, 4);
  for (int k = 3; k >= 0; --k) s.push_back(static_cast<char>((u >> (8 * k)) & 0xFF));
}
void put_be(std::string& s, uint32_t u) {
  for (int k = 3; k >= 0; --k) s.push_back(static_cast<char>((u >> (8 * k)) & 0xFF));
}

struct Ion {
  float x, y, z, m;
};

std::string pos_bytes(const std::vector<Ion>& ions) {
  std::string s;
  for (const auto& i : ions) {
    put_be(s, i.x);
    put_be(s, i.y);
    put_be(s, i.z);
    put_be(s, i.m);
  }
  return s;
}

struct Got {
  AtomBatch atoms;
  SpeciesTable species;
  SampleHeader header;
};

Got read(const std::string& path, ReadOptions o = {}) {
  auto r = open_reader(path, o);
  Got g;
  r->stream([&](const AtomBatch& b, uint64_t) {
    for (size_t i = 0; i < b.size(); ++i) {
      g.atoms.position.insert(g.atoms.position.end(), {b.position[3 * i], b.position[3 * i + 1], b.position[3 * i + 2]});
      g.atoms.id.push_back(b.id[i]);
      g.atoms.species.push_back(b.species[i]);
    }
    g.atoms.scalars.resize(b.scalars.size());
    for (size_t k = 0; k < b.scalars.size(); ++k)
      g.atoms.scalars[k].insert(g.atoms.scalars[k].end(), b.scalars[k].begin(), b.scalars[k].end());
  });
  r->final_species_order(g.species);
  g.header = r->header();
  return g;
}

const char* kRrng =
    "[Ions]\nNumber=3\nIon1=Fe\nIon2=Cr\nIon3=O\n[Ranges]\nNumber=4\n"
    "Range1=27,5000 28,5000 Vol:0,01176 Fe:1 Color:FF0000\n"
    "Range2=25.5 26.5 Vol:0.012 Cr:1 Color:00FF00\n"
    "Range3=35.5 36.5 Vol:0.02 Fe:1 O:1 Color:0000FF\n"
    "Range4=55.5 56.5 Vol:0.01 Fe:1 Color:FF0000\n";

TEST(Apt, PosWithRrngRanging) {
  TempDir d;
  const std::vector<Ion> ions = {{1.5f, 2.5f, -3.25f, 28.0f}, {0, 0, 0, 26.0f}, {1, 1, 1, 36.0f},
                                 {2, 2, 2, 56.0f},             {3, 3, 3, 99.0f}, {4, 4, 4, 28.5f}};
  test::write_file(d.file("a.pos"), pos_bytes(ions));
  test::write_file(d.file("a.rrng"), kRrng);
  ReadOptions o;
  o.ranges = d.file("a.rrng");
  Got g = read(d.file("a.pos"), o);
  ASSERT_EQ(g.atoms.size(), 6u);
  EXPECT_EQ(g.header.units, "nm");
  EXPECT_DOUBLE_EQ(g.atoms.position[2], -3.25);
  auto name = [&](size_t i) { return g.species[g.atoms.species[i]].name; };
  EXPECT_EQ(name(0), "Fe");
  EXPECT_EQ(name(1), "Cr");
  EXPECT_EQ(name(2), "FeO");  // a molecular ion
  EXPECT_EQ(name(3), "Fe");   // second range of the same ion
  EXPECT_EQ(name(4), "unranged");
  EXPECT_EQ(name(5), "unranged");  // ranges are half-open: hi is outside
  EXPECT_EQ(g.atoms.scalars[0][2], 36.0);
  EXPECT_FLOAT_EQ(g.species[g.atoms.species[2]].color[2], 1.0f);  // colour from the range file
  o.drop_unranged = true;
  Got dropped = read(d.file("a.pos"), o);
  EXPECT_EQ(dropped.atoms.size(), 4u);
  EXPECT_EQ(dropped.atoms.id, (std::vector<int64_t>{1, 2, 3, 4}));
}

TEST(Apt, EposFieldsAndRngRanging) {
  TempDir d;
  std::string s;
  for (int i = 0; i < 3; ++i) {
    for (float v : {1.0f * i, 2.0f, 3.0f, i == 2 ? 13.5f : 27.0f, 500.0f + i, 4000.0f, 800.0f, -12.5f, 7.25f}) put_be(s, v);
    put_be(s, static_cast<uint32_t>(i));
    put_be(s, static_cast<uint32_t>(i == 1 ? 2 : 1));
  }
  ASSERT_EQ(s.size(), 3u * 44);
  test::write_file(d.file("b.epos"), s);
  test::write_file(d.file("b.rng"),
                   "2 2\nAl\nAl 1.0 0.0 0.0\nNi\nNi 0 1 0\n------------------- Al Ni\n. 26.5 27.5 1 0\n. 13.0 14.0 0 1\n");
  ReadOptions o;
  o.ranges = d.file("b.rng");
  Got g = read(d.file("b.epos"), o);
  ASSERT_EQ(g.atoms.size(), 3u);
  EXPECT_EQ(g.header.scalar_names.size(), 8u);
  EXPECT_EQ(g.species[g.atoms.species[0]].name, "Al");
  EXPECT_EQ(g.species[g.atoms.species[2]].name, "Ni");
  EXPECT_FLOAT_EQ(g.species[g.atoms.species[0]].color[0], 1.0f);
  EXPECT_EQ(g.atoms.scalars[1][1], 501.0);   // tof
  EXPECT_EQ(g.atoms.scalars[4][0], -12.5);   // det_x
  EXPECT_EQ(g.atoms.scalars[6][2], 2.0);     // pulse delta
  EXPECT_EQ(g.atoms.scalars[7][1], 2.0);     // multiplicity
}

TEST(Apt, BadInput) {
  TempDir d;
  std::string s = pos_bytes({{1, 2, 3, 4}, {5, 6, 7, 8}});
  test::write_file(d.file("cut.pos"), s.substr(0, 30));
  try {
    read(d.file("cut.pos"));
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("cut.pos: size 30 is not a multiple of 16"), std::string::npos) << e.what();
  }
  test::write_file(d.file("cut.epos"), std::string(45, '\0'));
  EXPECT_THROW(read(d.file("cut.epos")), InputError);
  test::write_file(d.file("nan.pos"), pos_bytes({{1, 2, 3, 4}, {NAN, 0, 0, 1}}));
  try {
    read(d.file("nan.pos"));
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("record 1"), std::string::npos) << e.what();
  }
  test::write_file(d.file("ok.pos"), s);
  const std::vector<std::pair<std::string, std::string>> ranges = {
      {"[Ranges]\nNumber=2\nRange1=10 12 Fe:1\nRange2=11 13 Cr:1\n", "ranges overlap: Fe [10, 12) and Cr [11, 13)"},
      {"[Ranges]\nNumber=1\nRange1=10 x Fe:1\n", ":3: a range needs 'low high'"},
      {"[Ranges]\nNumber=1\nRange1=12 10 Fe:1\n", "empty or reversed"},
      {"[Ranges]\nNumber=1\nRange1=10 12 Vol:1\n", ":3: a range names no ion"},
  };
  for (size_t i = 0; i < ranges.size(); ++i) {
    const std::string p = d.file(fmt::format("r{}.rrng", i));
    test::write_file(p, ranges[i].first);
    ReadOptions o;
    o.ranges = p;
    try {
      read(d.file("ok.pos"), o);
      ADD_FAILURE() << i;
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find(ranges[i].second), std::string::npos) << i << ": " << e.what();
      EXPECT_EQ(std::string(e.what()).rfind(p, 0), 0u) << e.what();
    }
  }
  test::write_file(d.file("bad.rng"), "2 1\nAl\nAl 1 0 0\nNi\nNi 0 1 0\n---- Al Ni\n. 26.5 27.5 1\n");
  ReadOptions o;
  o.ranges = d.file("bad.rng");
  EXPECT_THROW(read(d.file("ok.pos"), o), InputError);
}

// Issue 18 item 3: ion names match element symbols case-sensitively; a
// molecular ion stays what the range file calls it.
TEST(Apt, MolecularIonsAreNotElements) {
  TempDir d;
  test::write_file(d.file("m.pos"), pos_bytes({{0, 0, 0, 59.0f}, {1, 0, 0, 28.0f}, {2, 0, 0, 231.0f}, {3, 0, 0, 14.0f}}));
  // IVAS: "CO" by its elements, "Co" by its symbol, and a 3Depict-style name
  test::write_file(d.file("m.rrng"), "[Ions]\nNumber=3\nIon1=Co\nIon2=CO\nIon3=PA\n[Ranges]\nNumber=4\n"
                                     "Range1=58.5 59.5 Vol:0.011 Co:1 Color:0000FF\n"
                                     "Range2=27.5 28.5 Vol:0.02 C:1 O:1 Color:FF00FF\n"
                                     "Range3=230.5 231.5 Vol:0.02 Name:PA\n"
                                     "Range4=13.5 14.5 Vol:0.02 Name:n\n");
  ReadOptions o;
  o.ranges = d.file("m.rrng");
  Got g = read(d.file("m.pos"), o);
  ASSERT_EQ(g.atoms.size(), 4u);
  const Species& co = g.species[g.atoms.species[0]];
  const Species& mono = g.species[g.atoms.species[1]];
  const Species& pa = g.species[g.atoms.species[2]];
  EXPECT_EQ(co.name, "Co");
  EXPECT_EQ(co.z, 27);
  EXPECT_EQ(mono.name, "CO");
  EXPECT_EQ(mono.z, 0);
  EXPECT_NE(g.atoms.species[0], g.atoms.species[1]);
  EXPECT_FLOAT_EQ(mono.color[0], 1.0f);  // its range colour, not cobalt's
  EXPECT_EQ(pa.name, "PA");
  EXPECT_EQ(pa.z, 0);
  EXPECT_EQ(g.species[g.atoms.species[3]].name, "n");
  EXPECT_EQ(g.species[g.atoms.species[3]].z, 0);  // not nitrogen
  // .rng (Oak Ridge) names the ions in its header and '----' line
  test::write_file(d.file("m.rng"), "2 2\nCo\nCo 0 0 1\nCO\nCO 1 0 1\n---- Co CO\n. 58.5 59.5 1 0\n. 27.5 28.5 0 1\n");
  o.ranges = d.file("m.rng");
  Got r = read(d.file("m.pos"), o);
  EXPECT_EQ(r.species[r.atoms.species[0]].name, "Co");
  EXPECT_EQ(r.species[r.atoms.species[1]].name, "CO");
  EXPECT_EQ(r.species[r.atoms.species[1]].z, 0);
  // --mask CO leaves the molecular ion out and keeps cobalt
  auto imp = test::run_mvis(fmt::format("import {} -o {} --ranges {} --mask CO", d.file("m.pos"), d.file("m.h5"),
                                        d.file("m.rrng")));
  ASSERT_EQ(imp.code, 0) << imp.err;
  EXPECT_EQ(imp.err.find("does not occur"), std::string::npos) << imp.err;
  auto st = Store::open(d.file("m.h5"));
  EXPECT_EQ(st->meta().atoms, 3u);
  EXPECT_FALSE(st->meta().species.find("CO"));
  EXPECT_TRUE(st->meta().species.find("Co"));
}

// Issue 18 item 6: ranges listed before [Ranges], whose Number=0, are read
// with a warning instead of leaving every ion unranged without a word.
TEST(Apt, RangesBeforeTheRangesSection) {
  TempDir d;
  test::write_file(d.file("a.pos"), pos_bytes({{0, 0, 0, 27.0f}, {1, 0, 0, 56.0f}, {2, 0, 0, 99.0f}}));
  test::write_file(d.file("a.rrng"), "[Ions]\nNumber=2\nIon1=Al\nIon2=Fe\n"
                                     "Range1=26.5 27.5 Vol:0.0166 Al:1 Color:CCCCCC\nRange2=55.5 56.5 Vol:0.0118 Fe:1\n"
                                     "[Ranges]\nNumber=0\n");
  ReadOptions o;
  o.ranges = d.file("a.rrng");
  testing::internal::CaptureStderr();
  Got g = read(d.file("a.pos"), o);
  const std::string err = testing::internal::GetCapturedStderr();
  EXPECT_NE(err.find("a.rrng:5: 2 range lines stand outside [Ranges] (which lists Number=0)"), std::string::npos) << err;
  ASSERT_EQ(g.atoms.size(), 3u);
  EXPECT_EQ(g.species[g.atoms.species[0]].name, "Al");
  EXPECT_EQ(g.species[g.atoms.species[1]].name, "Fe");
  EXPECT_EQ(g.species[g.atoms.species[2]].name, "unranged");
  // a file with no ranges at all says so
  test::write_file(d.file("none.rrng"), "[Ions]\nNumber=1\nIon1=Al\n[Ranges]\nNumber=0\n");
  o.ranges = d.file("none.rrng");
  testing::internal::CaptureStderr();
  Got n = read(d.file("a.pos"), o);
  const std::string err2 = testing::internal::GetCapturedStderr();
  EXPECT_NE(err2.find("none.rrng: the range file holds no ranges: every ion is unranged"), std::string::npos) << err2;
}

// Issue 18 item 11: .rng lines without the '.', lowercase "vol:", and
// identical duplicate ranges merged with a warning.
TEST(Apt, RangeFileVariantsOfRealPrograms) {
  TempDir d;
  test::write_file(d.file("a.pos"), pos_bytes({{0, 0, 0, 27.0f}, {1, 0, 0, 13.5f}, {2, 0, 0, 40.0f}}));
  test::write_file(d.file("nodot.rng"), "2 2\nAl\nAl 1 0 0\nNi\nNi 0 1 0\n---- Al Ni\n26.5 27.5 1 0\n13.0 14.0 0 1\n");
  ReadOptions o;
  o.ranges = d.file("nodot.rng");
  Got g = read(d.file("a.pos"), o);
  EXPECT_EQ(g.species[g.atoms.species[0]].name, "Al");
  EXPECT_EQ(g.species[g.atoms.species[1]].name, "Ni");
  EXPECT_EQ(g.species[g.atoms.species[2]].name, "unranged");
  test::write_file(d.file("lower.rrng"), "[Ranges]\nNumber=2\nRange1=26.5 27.5 vol:0.0166 Al:1 color:00FF00\n"
                                         "Range2=13.0 14.0 VOL:0.01 Ni:1 name:Ni\n");
  o.ranges = d.file("lower.rrng");
  Got l = read(d.file("a.pos"), o);
  EXPECT_EQ(l.species[l.atoms.species[0]].name, "Al");
  EXPECT_FLOAT_EQ(l.species[l.atoms.species[0]].color[1], 1.0f);
  EXPECT_EQ(l.species[l.atoms.species[1]].name, "Ni");
  std::string dups = "[Ranges]\nNumber=5\n";
  for (int i = 1; i <= 4; ++i) dups += fmt::format("Range{}=26.5 27.5 Vol:0.0166 Al:1\n", i);
  dups += "Range5=13.0 14.0 Vol:0.01 Ni:1\n";
  test::write_file(d.file("dup.rrng"), dups);
  o.ranges = d.file("dup.rrng");
  testing::internal::CaptureStderr();
  Got u = read(d.file("a.pos"), o);
  const std::string err = testing::internal::GetCapturedStderr();
  EXPECT_NE(err.find("dup.rrng: 3 duplicate ranges (the same ion and bounds as another) merged"), std::string::npos)
      << err;
  EXPECT_EQ(u.species[u.atoms.species[0]].name, "Al");
  // the same bounds for another ion, or other bounds, still overlap
  test::write_file(d.file("clash.rrng"), "[Ranges]\nNumber=2\nRange1=26.5 27.5 Al:1\nRange2=26.5 27.5 Ni:1\n");
  o.ranges = d.file("clash.rrng");
  try {
    read(d.file("a.pos"), o);
    ADD_FAILURE();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("ranges overlap: Al [26.5, 27.5) and Ni [26.5, 27.5)"), std::string::npos)
        << e.what();
  }
  // Issue 18 item 14: the message says what a range line must start with
  test::write_file(d.file("word.rng"), "1 1\nAl\nAl 1 0 0\n---- Al\nx 26.5 27.5 1\n");
  o.ranges = d.file("word.rng");
  try {
    read(d.file("a.pos"), o);
    ADD_FAILURE();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("word.rng:5: a range line must start with '.' or its low m/n, found 'x'"),
              std::string::npos)
        << e.what();
  }
}

void put_le(std::string& s, uint64_t v, int bytes) {
  for (int k = 0; k < bytes; ++k) s.push_back(static_cast<char>((v >> (8 * k)) & 0xFF));
}
void put_utf16(std::string& s, const std::string& text, size_t chars) {
  for (size_t i = 0; i < chars; ++i) put_le(s, i < text.size() ? static_cast<unsigned char>(text[i]) : 0, 2);
}
std::string apt_file_header(uint64_t ions, uint32_t pad) {
  std::string s = std::string("APT") + '\0';
  put_le(s, 540 + pad, 4);
  put_le(s, 2, 4);
  put_utf16(s, "sample.apt", 256);
  put_le(s, 0x01D9000000000000ULL, 8);
  put_le(s, ions, 8);
  s += std::string(pad, '\0');
  return s;
}
std::string apt_section(const std::string& type, uint32_t relation, uint32_t dtype, uint32_t bits, uint32_t rec_size,
                        uint64_t records, const std::string& data, uint32_t pad = 0, const char* sig = "SEC") {
  std::string s = std::string(sig) + '\0';
  put_le(s, 148 + pad, 4);
  put_le(s, 2, 4);
  put_utf16(s, type, 32);
  put_le(s, 1, 4);         // section version
  put_le(s, relation, 4);  // 1 = one to one
  put_le(s, 1, 4);         // fixed-size records
  put_le(s, dtype, 4);
  put_le(s, bits, 4);
  put_le(s, rec_size, 4);
  put_utf16(s, "", 16);
  put_le(s, records, 8);
  put_le(s, data.size(), 8);
  s += std::string(pad, '\0');
  return s + data;
}
std::string le_floats(const std::vector<float>& v) {
  std::string s;
  for (float f : v) {
    uint32_t u;
    std::memcpy(&u, &f, 4);
    put_le(s, u, 4);
  }
  return s;
}

TEST(Apt, ApSuiteSectionsPaddingAndRanging) {
  TempDir d;
  std::string f = apt_file_header(3, 16);
  f += apt_section("Position", 1, 3, 32, 12, 3, le_floats({1, 2, 3, 4, 5, 6, -7, 8.5f, 9}), 12);  // padded header
  f += apt_section("Pulse", 2, 2, 32, 4, 2, std::string(8, '\1'));                              // not one-to-one: skipped
  f += apt_section("Mass", 1, 3, 32, 4, 3, le_floats({27.0f, 13.5f, 99.0f}));
  std::string det;
  for (uint32_t v : {10u, 20u, 30u, 40u, 50u, 60u}) put_le(det, v, 2);
  f += apt_section("Detector Coordinates", 1, 2, 16, 4, 3, det);
  test::write_file(d.file("s.apt"), f);
  test::write_file(d.file("s.rrng"), "[Ranges]\nNumber=2\nRange1=26.5 27.5 Al:1 Color:00FF00\nRange2=13 14 Al:1\n");
  ReadOptions o;
  o.ranges = d.file("s.rrng");
  Got g = read(d.file("s.apt"), o);
  ASSERT_EQ(g.atoms.size(), 3u);
  EXPECT_EQ(g.header.scalar_names,
            (std::vector<std::string>{"mass_to_charge", "Detector Coordinates_0", "Detector Coordinates_1"}));
  EXPECT_DOUBLE_EQ(g.atoms.position[6], -7.0);
  EXPECT_DOUBLE_EQ(g.atoms.position[7], 8.5);
  EXPECT_EQ(g.species[g.atoms.species[0]].name, "Al");
  EXPECT_EQ(g.species[g.atoms.species[2]].name, "unranged");
  EXPECT_FLOAT_EQ(g.species[g.atoms.species[0]].color[1], 1.0f);  // range colour, as for .pos
  EXPECT_EQ(g.atoms.scalars[1][2], 50.0);
  EXPECT_EQ(g.atoms.scalars[2][2], 60.0);
  EXPECT_EQ(g.header.units, "nm");
}

TEST(Apt, ApSuiteCorruptHeadersAreErrors) {
  TempDir d;
  const std::string pos = apt_section("Position", 1, 3, 32, 12, 2, le_floats({1, 2, 3, 4, 5, 6}));
  const std::vector<std::pair<std::string, std::string>> cases = {
      {std::string("XYZ") + '\0' + std::string(600, '\0'), "no 'APT' signature"},
      {apt_file_header(2, 0) + apt_section("Position", 1, 3, 32, 12, 2, le_floats({1, 2, 3, 4, 5, 6}), 0, "BAD"),
       "byte 540: corrupt section header"},
      {apt_file_header(2, 0) + pos.substr(0, pos.size() - 5), "claims 24 bytes"},
      {apt_file_header(2, 0) + apt_section("Position", 1, 3, 32, 12, 3, le_floats({1, 2, 3, 4, 5, 6})),
       "3 records of 12 bytes are not 24 bytes"},
      {apt_file_header(2, 0) + apt_section("Mass", 1, 3, 32, 4, 2, le_floats({1, 2})), "no 'Position' section"},
      {apt_file_header(2, 0) + pos + "SEC", "truncated section header"},
      {std::string("APT") + '\0', "too short"},
  };
  for (size_t i = 0; i < cases.size(); ++i) {
    const std::string p = d.file(fmt::format("{}.apt", i));
    test::write_file(p, cases[i].first);
    try {
      read(p);
      ADD_FAILURE() << i;
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find(cases[i].second), std::string::npos) << i << ": " << e.what();
      EXPECT_EQ(std::string(e.what()).rfind(p, 0), 0u) << e.what();
    }
  }
}

}  // namespace
}  // namespace mvis
